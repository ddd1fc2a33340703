#!/usr/bin/env bash
# Times the Rust kernels (criterion) and their peers (Open3D 0.20, point-cloud-utils, SciPy)
# on the same input files in one run, then writes docs/performance.md with both sides and
# the ratios. Run from anywhere: bash benches/peers/run.sh   (about 10 minutes on 2 cores)
set -euo pipefail
cd "$(dirname "$0")/../.."
root=$(pwd)
venv=benches/peers/.venv
if [ ! -x "$venv/bin/python" ] || ! "$venv/bin/python" -c 'import open3d, point_cloud_utils, scipy' 2>/dev/null; then
  python3 -m venv "$venv"
  "$venv/bin/pip" install -q -r benches/peers/requirements.txt
fi
export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-$root/target}"
inputs=out/bench-inputs
mkdir -p "$inputs"

echo "== criterion: sampling, HPR, depth (writes $inputs/manifest.json)"
cargo bench --locked --bench sampling_hpr_depth -- --noplot
echo "== criterion: ICP, metrics, kd-tree"
cargo bench --locked --bench icp_metrics -- --noplot

echo "== inputs of the ICP and metric peers (the same sample_mesh calls as the bench)"
cargo build --locked --release -q
for n in 2048 100000; do
  for s in 1 2 3 4; do
    "$CARGO_TARGET_DIR/release/tosc" sample assets/objects/pybullet_mug.obj -n $n --seed $s -o "$inputs/mug_${n}_s${s}.npy" -q
  done
done

echo "== peers"
"$venv/bin/python" benches/peers/peers.py "$inputs" > "$inputs/peers.json"

echo "== report"
"$venv/bin/python" benches/peers/report.py "$inputs/peers.json" "$CARGO_TARGET_DIR/criterion" > docs/performance.md.tmp
mv docs/performance.md.tmp docs/performance.md
echo "wrote docs/performance.md"
