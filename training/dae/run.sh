#!/usr/bin/env bash
# The whole DAE recipe: venv, data from our own `tosc dataset dae`, training on CPU, ONNX
# export to assets/models/dae.onnx (+ dae.train.json with the loss and validation history).
#   bash training/dae/run.sh            # DATA=/tmp/dae-data MINUTES=38 by default
set -euo pipefail
cd "$(dirname "$0")/../.."
DATA="${DATA:-/tmp/dae-data}"
MINUTES="${MINUTES:-38}"
TOSC="${TOSC:-}"

if [ ! -x training/.venv/bin/python ]; then
  python3 -m venv training/.venv
  training/.venv/bin/pip install -r training/requirements.txt
fi
if [ -z "$TOSC" ]; then
  cargo build --bin tosc
  TOSC="${CARGO_TARGET_DIR:-target}/debug/tosc"
fi
# Training and validation streams; tests/dae_quality.rs holds out seed 20261213.
[ -f "$DATA/train/input.npy" ] || "$TOSC" dataset dae --count 16000 --seed 1 -o "$DATA/train"
[ -f "$DATA/val/input.npy" ] || "$TOSC" dataset dae --count 1000 --seed 2 -o "$DATA/val"
mkdir -p assets/models
training/.venv/bin/python training/dae/train.py --train "$DATA/train" --val "$DATA/val" \
  --out assets/models/dae.onnx --epochs 8 --minutes "$MINUTES" --threads 2 --eval-every 150
