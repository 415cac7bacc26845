#!/usr/bin/env bash
# Reproduces the embedded default model (model/assets/default.pt) from scratch (the demo speech: scripts/make_demo_speech.py).
# How long it takes, and how the result scores: docs/evaluation.md ("Results: the default model"). The scripts of the
# models shipped before it are in the git history of this file; docs/evaluation.md compares them.
set -euo pipefail
work=${1:-/tmp/gesturecast-default}
scripts=$(dirname "$0")
rm -rf "$work" && mkdir -p "$work"
region="height>0.7,extent<0.4"  # this style region never appears in training (zero-shot evaluation)
gesturecast synth --out "$work/corpus" --minutes 200 --seed 7
python "$scripts/split_corpus.py" "$work/corpus" --train "$work/train" --held-out "$work/held_out" --region "$region"
python "$scripts/add_room_noise.py" "$work/train" --out "$work/train_noisy"
gesturecast prepare "$work/train_noisy" --format folder --config default --out "$work/prepared" \
    --min-hand-speed 2 --max-silence inf
gesturecast train --config default --data "$work/prepared" --out "$work/run" --threads 2 --max-steps 3000
cp "$work/run/model.pt" "$scripts/../model/assets/default.pt"
