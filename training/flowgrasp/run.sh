#!/usr/bin/env bash
# The whole FlowGrasp recipe: venv, grasps from our own synthesiser (`tosc dataset grasps`),
# the Shadow hand's kinematics (`tosc hand --kinematics`), training on CPU with and without
# the guidance of §FlowGrasp, ONNX export to assets/models/ (guided) and
# assets/models/flowgrasp_noguide/ (the ablation), each with its .train.json.
#   bash training/flowgrasp/run.sh    # the shipped models' recipe (assets/models/flowgrasp.md):
#   OBJECTS=1200 GRASPS=16 bash training/flowgrasp/run.sh   (defaults: 300 objects × 12, faster)
# A share of the training objects (YCB_SHARE, default 0.3) are real meshes of the YCB train
# split (`--ycb-train-share`; never a test object; bash scripts/ycb.sh installs them); the
# validation objects stay procedural, comparable with earlier runs. YCB_SHARE=0 gives the
# procedural-only recipe of the models before issue 18.
set -euo pipefail
cd "$(dirname "$0")/../.."
DATA="${DATA:-/tmp/flowgrasp-data}"
OBJECTS="${OBJECTS:-300}"
GRASPS="${GRASPS:-12}"
YCB_SHARE="${YCB_SHARE:-0.3}"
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
if [ "$YCB_SHARE" != 0 ] && [ -z "${TOSC_YCB_DIR:-}" ]; then bash scripts/ycb.sh; fi
[ -f "$DATA/train/grasps.npy" ] || "$TOSC" dataset grasps --objects "$OBJECTS" --grasps "$GRASPS" --seed 1 \
  --ycb-train-share "$YCB_SHARE" -o "$DATA/train"
[ -f "$DATA/val/grasps.npy" ] || "$TOSC" dataset grasps --objects 24 --grasps 4 --seed 2 -o "$DATA/val"
PY=training/.venv/bin/python
# Two stages for each model, step for step the same (same seed: the same batches; the
# cosine decay over the steps): from scratch, then continued at a lower rate. The two runs
# share the 2 cores: one thread each, side by side (about 40 minutes).
STEPS1="${STEPS1:-4000}"
STEPS2="${STEPS2:-6405}"
WORK="${WORK:-$DATA/runs}"
common=(--train "$DATA/train" --val "$DATA/val" --kinematics "$DATA/kinematics.json" --threads 1
        --schedule steps --minutes 100000 --eval-every 2000)
stage() { # guidance out-dir steps [extra args]
  local g="$1" out="$2" steps="$3"; shift 3
  "$PY" training/flowgrasp/train.py "${common[@]}" --guidance "$g" --out "$out" --max-steps "$steps" "$@"
}
both() {
  stage on "$WORK/guided1" "$STEPS1" --w-pen 4 --clip 2
  stage on assets/models "$STEPS2" --w-pen 4 --clip 2 --lr 2e-4 --init "$WORK/guided1/flowgrasp.pt"
}
plain() {
  stage off "$WORK/plain1" "$STEPS1"
  stage off assets/models "$STEPS2" --lr 2e-4 --init "$WORK/plain1/flowgrasp_noguide/flowgrasp_noguide.pt"
}
both &
plain &
wait
# Every stage's log in the repository (args, curve, time; paths kept portable).
cp "$WORK/guided1/flowgrasp.train.json" assets/models/flowgrasp.stage1.train.json
cp "$WORK/plain1/flowgrasp_noguide/flowgrasp_noguide.train.json" \
  assets/models/flowgrasp_noguide/flowgrasp_noguide.stage1.train.json
# tract 0.23 reduces with a slow generic loop: the encoders' three max-pools become trees of
# elementwise Max (the same numbers bit for bit; the script checks that with ONNX Runtime).
for enc in assets/models/flowgrasp_encoder.onnx assets/models/flowgrasp_noguide/flowgrasp_encoder.onnx; do
  "$PY" training/max_tree.py "$enc" "$enc"
done
