#!/usr/bin/env bash
# Reproduces the embedded default model (model/assets/default.pt) from scratch (the demo speech: scripts/make_demo_speech.py).
# Measured on the 2-core build machine: synth 21 s, prepare 30 s, training 70 min (its timeout; see README).
set -euo pipefail
work=${1:-/tmp/gesturecast-default}
rm -rf "$work" && mkdir -p "$work"
gesturecast synth --out "$work/corpus" --minutes 76 --seed 7
# the style region height > 0.7 and extent < 0.4 never appears in training (zero-shot evaluation)
python "$(dirname "$0")/split_corpus.py" "$work/corpus" --train "$work/train" --held-out "$work/held_out" \
    --region "height>0.7,extent<0.4"
gesturecast prepare "$work/train" --format folder --config default --out "$work/prepared" --min-hand-speed 2
timeout 4200 gesturecast train --config default --data "$work/prepared" --out "$work/run" --max-steps 6000 \
    --log-every 50 --checkpoint-every 250 --threads 2 || [ $? -eq 124 ]
cp "$work/run/model.pt" "$(dirname "$0")/../model/assets/default.pt"
