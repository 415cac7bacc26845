#!/usr/bin/env bash
# Reproduces the embedded default model (model/assets/default.pt) from scratch (the demo speech: scripts/make_demo_speech.py).
# Measured on the 2-core build machine: synth 21 s, prepare 2 x 30-55 s, training 33 + 37 min (see README).
set -euo pipefail
work=${1:-/tmp/gesturecast-default}
rm -rf "$work" && mkdir -p "$work"
gesturecast synth --out "$work/corpus" --minutes 76 --seed 7
# the style region height > 0.7 and extent < 0.4 never appears in training (zero-shot evaluation)
python "$(dirname "$0")/split_corpus.py" "$work/corpus" --train "$work/train" --held-out "$work/held_out" \
    --region "height>0.7,extent<0.4"
gesturecast prepare "$work/train" --format folder --config default --out "$work/speech" --min-hand-speed 2
gesturecast prepare "$work/train" --format folder --config default --out "$work/with_pauses" --min-hand-speed 2 \
    --max-silence inf
# Phase 1, 3000 steps on speech only (pauses over 0.5 s cut, as the paper prepares its data).
timeout 2100 gesturecast train --config default --data "$work/speech" --out "$work/run1" --max-steps 3000 \
    --log-every 50 --checkpoint-every 250 --threads 2 || [ $? -eq 124 ]
# Phase 2, from those weights, on the same takes with their pauses kept: a live microphone is silent much of
# the time, and a model that never saw a pause gestures through it (real-speech speaking/pause speed ratio 0.6).
timeout 2220 gesturecast train --config default --data "$work/with_pauses" --out "$work/run2" \
    --init "$work/run1/model.pt" --max-steps 3500 --log-every 50 --checkpoint-every 250 --threads 2 || [ $? -eq 124 ]
cp "$work/run2/model.pt" "$(dirname "$0")/../model/assets/default.pt"
