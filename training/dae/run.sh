#!/usr/bin/env bash
# The whole DAE recipe: venv, data from our own `tosc dataset dae`, training on CPU in three
# stages, ONNX export to assets/models/dae.onnx (+ dae.train.json with the loss and
# validation history).
#   bash training/dae/run.sh    # DATA=/tmp/dae-data MINUTES1=38 MINUTES=30 MINUTES2R=30 MINUTES3=20

# Stage 1 is the first release's recipe (encoder, plausibility heads, decoder; restoration
# head "centre": offsets from the patch centre) and is skipped when $STAGE1 exists (the
# shipped model started from the first release's own stage-1 weights). Stage 2 replaces the
# head by the residual one (corrections to the candidate's patch points, model.py) and
# fine-tunes everything with CD-l2 on plausible samples, into $STAGE2. Stage 3
# (point_head.py) freezes that model, trains a head that restores every input point from its
# neighbourhood and the decoded tokens (contract version 2) and merges it into
# assets/models/dae.onnx; training/max_tree.py then rewrites its max-pools for tract. The
# procedural stage 2 is git's assets/models/dae.onnx at 149a25b: with STAGE2_GIT=149a25b (the
# default) and no $STAGE2, it is taken from git (its weights read back by onnx_weights.py,
# which checks them against ONNX Runtime), else stages 1-2 train it as before.
# Stage 2r (issue 18 §4) fine-tunes that stage 2 on procedural + real data: 40 % of the
# (plausible, sabotaged) pairs from the YCB train split (`--ycb-train-share 0.4`; never a
# test object, bash scripts/ycb.sh installs the meshes); stage 3 then trains its point head on
# data of the same mix.
set -euo pipefail
cd "$(dirname "$0")/../.."
DATA="${DATA:-/tmp/dae-data}"
MINUTES1="${MINUTES1:-38}"
MINUTES="${MINUTES:-30}"
MINUTES2R="${MINUTES2R:-30}"
MINUTES3="${MINUTES3:-20}"
SHARE="${SHARE:-0.4}"
STAGE2_GIT="${STAGE2_GIT:-149a25b}"
STAGE1="${STAGE1:-$DATA/stage1.pt}"
STAGE2="${STAGE2:-$DATA/stage2.onnx}"
TOSC="${TOSC:-}"

if [ ! -x training/.venv/bin/python ]; then
  python3 -m venv training/.venv
  training/.venv/bin/pip install -r training/requirements.txt
fi
if [ -z "$TOSC" ]; then
  cargo build --bin tosc
  TOSC="${CARGO_TARGET_DIR:-target}/debug/tosc"
fi
# Data streams (seeds 1-4); tests/dae_quality.rs holds out seed 20261213.
# Stage 3's sets carry dense clean targets (the coverage the tests measure).
REAL="$DATA/real"
R=(--ycb-train-share "$SHARE")
[ -f "$REAL/train/input.npy" ] || "$TOSC" dataset dae --count 16000 --seed 1 "${R[@]}" -o "$REAL/train"
[ -f "$REAL/val/input.npy" ] || "$TOSC" dataset dae --count 1000 --seed 2 "${R[@]}" -o "$REAL/val"
[ -f "$REAL/train3/dense.npy" ] || "$TOSC" dataset dae --count 16000 --seed 3 --dense 4096 "${R[@]}" -o "$REAL/train3"
[ -f "$REAL/val3/dense.npy" ] || "$TOSC" dataset dae --count 600 --seed 4 --dense 8192 "${R[@]}" -o "$REAL/val3"
mkdir -p assets/models
PY=training/.venv/bin/python
if [ ! -f "$STAGE2" ] && [ -n "$STAGE2_GIT" ]; then
  git show "$STAGE2_GIT:assets/models/dae.onnx" > "$STAGE2.part" && mv "$STAGE2.part" "$STAGE2"
fi
if [ ! -f "$STAGE2" ]; then
  [ -f "$DATA/train/input.npy" ] || "$TOSC" dataset dae --count 16000 --seed 1 -o "$DATA/train"
  [ -f "$DATA/val/input.npy" ] || "$TOSC" dataset dae --count 1000 --seed 2 -o "$DATA/val"
  if [ ! -f "$STAGE1" ]; then
    "$PY" training/dae/train.py --train "$DATA/train" --val "$DATA/val" --out "${STAGE1%.pt}.onnx" \
      --head centre --w-l2 0 --neg-restore 0.3 --epochs 3 --minutes "$MINUTES1" --threads 2
  fi
  "$PY" training/dae/train.py --train "$DATA/train" --val "$DATA/val" --out "$STAGE2" \
    --init "$STAGE1" --lr 3e-4 --warmup 50 --epochs 8 --minutes "$MINUTES" --threads 2 \
    --eval-every 100 --val-limit 500
fi
STAGE2R="$REAL/stage2r.onnx"
if [ ! -f "$STAGE2R" ]; then
  # train.py leaves its state dict beside its ONNX file; git's stage 2 has none.
  [ -f "${STAGE2%.onnx}.pt" ] || "$PY" training/dae/onnx_weights.py "$STAGE2" "${STAGE2%.onnx}.pt"
  "$PY" training/dae/train.py --train "$REAL/train" --val "$REAL/val" --out "$STAGE2R" \
    --init "${STAGE2%.onnx}.pt" --lr 1.5e-4 --warmup 50 --epochs 4 --minutes "$MINUTES2R" --threads 2 \
    --eval-every 100 --val-limit 500
fi
cp "${STAGE2R%.onnx}.train.json" assets/models/dae.train.json
"$PY" training/dae/point_head.py --base "$STAGE2R" --train "$REAL/train3" --val "$REAL/val3" \
  --out assets/models/dae.onnx --minutes "$MINUTES3" --threads 2
# tract's ReduceMax is slow: the same pools as trees of elementwise Max (bit for bit).
"$PY" training/max_tree.py assets/models/dae.onnx assets/models/dae.onnx
