#!/usr/bin/env bash
# Reproduces the embedded default model (model/assets/default.pt) from scratch (the demo speech: scripts/make_demo_speech.py).
# Measured on the 2-core build machine: synth 2 x 20 s, noise 2 x 7 s, prepare 4 x 30-55 s, training
# 34 + 16 + 25 + 15 + 15 + 24 + 18 + 31 + 20 min (180 min of training in all, on 2 threads; phases 7-9 shared
# the machine with other work, at 1.1-1.4 steps/s).
# Phases 1-6 ran before the place and turn profiles and train.style_clip existed, phases 1-8 before the mirror
# profile: configs/default.toml now turns them all on, so re-running this script uses them from phase 1 on: a
# different recipe. One from-scratch run of today's config (8400 steps on the noisy_listening data below,
# 90 minutes at the quiet 1.56 steps/s) matched the shipped model's style and timing figures but missed
# stability: docs/evaluation.md.
set -euo pipefail
work=${1:-/tmp/gesturecast-default}
scripts=$(dirname "$0")
rm -rf "$work" && mkdir -p "$work"
region="height>0.7,extent<0.4"  # this style region never appears in training (zero-shot evaluation)
# phases 1-3: the corpus without listening silences (made before they existed)
gesturecast synth --out "$work/corpus" --minutes 76 --seed 7 --listening 0
python "$scripts/split_corpus.py" "$work/corpus" --train "$work/train" --held-out "$work/held_out" --region "$region"
python "$scripts/add_room_noise.py" "$work/train" --out "$work/train_noisy"
# phases 4-5: the same seed with listening silences (15 % of the pauses are 2-5 s rests), room noise
gesturecast synth --out "$work/corpus_listening" --minutes 76 --seed 7
python "$scripts/split_corpus.py" "$work/corpus_listening" --train "$work/train_listening" \
    --held-out "$work/held_out_listening" --region "$region"
python "$scripts/add_room_noise.py" "$work/train_listening" --out "$work/train_listening_noisy"
gesturecast prepare "$work/train" --format folder --config default --out "$work/speech" --min-hand-speed 2
gesturecast prepare "$work/train" --format folder --config default --out "$work/pauses" --min-hand-speed 2 \
    --max-silence inf
gesturecast prepare "$work/train_noisy" --format folder --config default --out "$work/noisy_pauses" \
    --min-hand-speed 2 --max-silence inf
gesturecast prepare "$work/train_listening_noisy" --format folder --config default --out "$work/noisy_listening" \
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
# 4. 1000 steps with listening silences: the corpus's hands moved as fast in its pauses (<= 1.6 s, filled by
#    retractions) as in speech, so the model kept gesturing through a silent microphone (ratio 1.02 after 3).
#    It ran on commit 9d88366, whose seeded training windows started from the mean pose, not the rest pose.
train 1500 --data "$work/noisy_listening" --out "$work/run4" --init "$work/run3/model.pt" --max-steps 1000
# 5. 1000 steps, seeded windows (and streams) starting from the data's rest pose (commit bbf6bb4).
train 1500 --data "$work/noisy_listening" --out "$work/run5" --init "$work/run4/model.pt" --max-steps 1000
# 6. 2000 steps on the same takes prepared with the causal gain's noise gate (commit 46ed874 and later).
#    Phases 4 and 5 were prepared before it existed: their features differ where steady room noise above
#    -50 LUFS was gained up (the start of takes with loud noise, long noisy pauses); this script prepares
#    all three phases with the gate.
train 1800 --data "$work/noisy_listening" --out "$work/run6" --init "$work/run5/model.pt" --max-steps 2000
# 7. 1000 steps with the place and turn profiles (sorted joint positions and turning speeds per window): the MAE
#    terms shrank every gesture and kept the head still (generated head 1.3 deg/s vs the data's 14). It ran on
#    commit 9d6bfe2, whose turn profile read the predicted angular-velocity features; the model learned to move
#    those and not its rotations, so phase 8 measures turning on the decoded rotations (as this code does here).
train 1500 --data "$work/noisy_listening" --out "$work/run7" --init "$work/run6/model.pt" --max-steps 1000
# 8. 2000 steps with that turn profile (each joint on its own scale) and style clips taken elsewhere in the
#    window's take (train.style_clip = "elsewhere"), as an exemplar from another take is at inference.
train 2700 --data "$work/noisy_listening" --out "$work/run8" --init "$work/run7/model.pt" --max-steps 2000
# 9. 1500 steps with the mirror profile (how left and right joints move together): the hands moved as mirror
#    images more than the data's (symmetry statistic 0.76 vs 0.58 after phase 8; 0.61 after this phase).
train 1800 --data "$work/noisy_listening" --out "$work/run9" --init "$work/run8/model.pt" --max-steps 1500
cp "$work/run9/model.pt" "$scripts/../model/assets/default.pt"
