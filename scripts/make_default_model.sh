#!/usr/bin/env bash
# Reproduces the embedded default model (model/assets/default.pt) from scratch (the demo speech: scripts/make_demo_speech.py).
# Measured on the 2-core build machine: synth 21 s, noise 7 s, prepare 3 x 30-55 s, training 34 + 16 + 25 min.
set -euo pipefail
work=${1:-/tmp/gesturecast-default}
scripts=$(dirname "$0")
rm -rf "$work" && mkdir -p "$work"
gesturecast synth --out "$work/corpus" --minutes 76 --seed 7
# the style region height > 0.7 and extent < 0.4 never appears in training (zero-shot evaluation)
python "$scripts/split_corpus.py" "$work/corpus" --train "$work/train" --held-out "$work/held_out" \
    --region "height>0.7,extent<0.4"
python "$scripts/add_room_noise.py" "$work/train" --out "$work/train_noisy"
gesturecast prepare "$work/train" --format folder --config default --out "$work/speech" --min-hand-speed 2
gesturecast prepare "$work/train" --format folder --config default --out "$work/pauses" --min-hand-speed 2 \
    --max-silence inf
gesturecast prepare "$work/train_noisy" --format folder --config default --out "$work/noisy_pauses" \
    --min-hand-speed 2 --max-silence inf
train() { timeout "$1" gesturecast train --config default --log-every 50 --checkpoint-every 250 --threads 2 "${@:2}" \
    || [ $? -eq 124 ]; }
# 1. 3000 steps on speech only (pauses over 0.5 s cut, as the paper prepares its data).
train 2100 --data "$work/speech" --out "$work/run1" --max-steps 3000
# 2. 1000 steps on the same takes with their pauses: a live microphone is silent much of the time, and a model
#    that never saw a pause gestures through it (real-speech speaking/pause hand-speed ratio 0.6 after phase 1).
train 1200 --data "$work/pauses" --out "$work/run2" --init "$work/run1/model.pt" --max-steps 1000
# 3. 25 minutes on them with room noise under the speech: espeak's pauses are nearly digital silence, a
#    microphone's are not (ratio still 0.8 after phase 2, the model moving more in noisy pauses than in speech).
train 1500 --data "$work/noisy_pauses" --out "$work/run3" --init "$work/run2/model.pt" --max-steps 3000
cp "$work/run3/model.pt" "$scripts/../model/assets/default.pt"
