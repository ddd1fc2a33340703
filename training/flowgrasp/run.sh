#!/usr/bin/env bash
# The whole FlowGrasp recipe: venv, grasps from our own synthesiser (`tosc dataset grasps`),
# the Shadow hand's kinematics (`tosc hand --kinematics`), training on CPU with and without
# the guidance of §FlowGrasp, ONNX export to assets/models/ (guided) and
# assets/models/flowgrasp_noguide/ (the ablation), each with its .train.json.
#   bash training/flowgrasp/run.sh    # DATA=/tmp/flowgrasp-data MINUTES=25 OBJECTS=300 by default
set -euo pipefail
cd "$(dirname "$0")/../.."
DATA="${DATA:-/tmp/flowgrasp-data}"
MINUTES="${MINUTES:-25}"
OBJECTS="${OBJECTS:-300}"
GRASPS="${GRASPS:-12}"
TOSC="${TOSC:-}"

if [ ! -x training/.venv/bin/python ]; then
  python3 -m venv training/.venv
  training/.venv/bin/pip install -r training/requirements.txt
fi
if [ -z "$TOSC" ]; then
  cargo build --release --bin tosc
  TOSC="${CARGO_TARGET_DIR:-target}/release/tosc"
fi
mkdir -p "$DATA" assets/models
[ -f "$DATA/kinematics.json" ] || "$TOSC" hand --kinematics "$DATA/kinematics.json"
# Training and validation objects; tests/flowgrasp_quality.rs holds out seeds >= 7,000,000.
[ -f "$DATA/train/grasps.npy" ] || "$TOSC" dataset grasps --objects "$OBJECTS" --grasps "$GRASPS" --seed 1 -o "$DATA/train"
[ -f "$DATA/val/grasps.npy" ] || "$TOSC" dataset grasps --objects 24 --grasps 4 --seed 2 -o "$DATA/val"
PY=training/.venv/bin/python
# The two runs share the 2 cores: one thread each, side by side.
"$PY" training/flowgrasp/train.py --train "$DATA/train" --val "$DATA/val" --kinematics "$DATA/kinematics.json" \
  --out assets/models --guidance on --minutes "$MINUTES" --threads 1 &
"$PY" training/flowgrasp/train.py --train "$DATA/train" --val "$DATA/val" --kinematics "$DATA/kinematics.json" \
  --out assets/models --guidance off --minutes "$MINUTES" --threads 1 &
wait
