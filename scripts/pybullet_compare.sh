#!/usr/bin/env bash
# The six-direction test and the displacement in PyBullet beside tosc's rapier3d set-up, on
# the same grasps of six YCB test meshes (issue 16 §2; scripts/pybullet_six_direction.py).
# Installs PyBullet (scripts/pybullet-requirements.txt) into the cache folder, builds tosc
# (release) and the YCB meshes if needed, and prints the table of assets/models/flowgrasp.md.
#   bash scripts/pybullet_compare.sh [--k 10] [--objects ID ...]
set -euo pipefail
cd "$(dirname "$0")/.."
VENV="${XDG_CACHE_HOME:-$HOME/.cache}/tosc-inspector/pybullet-venv"
if ! "$VENV/bin/python" -c "import pybullet" >/dev/null 2>&1; then
  python3 -m venv "$VENV"
  "$VENV/bin/pip" install -q -r scripts/pybullet-requirements.txt
fi
YCB="$(bash scripts/ycb.sh | tail -n1)"
TOSC="${TOSC_BIN:-}"
if [ -z "$TOSC" ]; then
  cargo build --release --locked -q
  TOSC="${CARGO_TARGET_DIR:-target}/release/tosc"
fi
exec "$VENV/bin/python" scripts/pybullet_six_direction.py --tosc "$TOSC" --ycb "$YCB" "$@"
