#!/usr/bin/env bash
# Reproduces the embedded default model (model/assets/default.pt) from scratch (the demo speech: scripts/make_demo_speech.py).
# Measured on the 2-core build machine (2026-12-13): the four data commands 43 s; training 8400 steps in 79.5 minutes
# on 2 threads (1.6-1.8 steps/s, nothing else running). The 180-minute model shipped before it was trained in nine
# phases on this data and its predecessors (git history of this script); docs/evaluation.md compares the two.
set -euo pipefail
work=${1:-/tmp/gesturecast-default}
scripts=$(dirname "$0")
rm -rf "$work" && mkdir -p "$work"
region="height>0.7,extent<0.4"  # this style region never appears in training (zero-shot evaluation)
gesturecast synth --out "$work/corpus" --minutes 76 --seed 7
python "$scripts/split_corpus.py" "$work/corpus" --train "$work/train" --held-out "$work/held_out" --region "$region"
python "$scripts/add_room_noise.py" "$work/train" --out "$work/train_noisy"
gesturecast prepare "$work/train_noisy" --format folder --config default --out "$work/prepared" \
    --min-hand-speed 2 --max-silence inf
gesturecast train --config default --data "$work/prepared" --out "$work/run" --threads 2 --max-steps 8400
cp "$work/run/model.pt" "$scripts/../model/assets/default.pt"
