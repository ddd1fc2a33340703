#!/usr/bin/env bash
# Writes docs/performance.md whole, from one run (issue 15 §5): every criterion bench
# (benches/*.rs), the peers (Open3D, point-cloud-utils, SciPy; pinned in requirements.txt)
# on the same input files, the app's start-up, batch throughput and huge clouds; then
# report.py puts the page together with every target and whether this run met it.
#
#   bash benches/peers/run.sh      # about an hour on 2 cores; run it on an idle machine
#
# Environment: TOSC_ONNXRUNTIME_LIB (an ONNX Runtime library: adds the `ort` rows of the
# pipeline and the DAE), BATCH_RATES / BATCH_LONG (cases of scripts/batch_throughput.sh,
# default 10 / 300), HUGE_SIZES (scripts/huge_clouds.sh, default "1000000 10000000"),
# SKIP (space-separated steps to leave out: kernels pipeline dae flowgrasp grasp synth
# render startup batch huge; a step left out shows as "not measured").
set -euo pipefail
cd "$(dirname "$0")/../.."
root=$(pwd)
venv=benches/peers/.venv
# System packages: Open3D's wheel links libusb; the app's start-up runs under Xvfb.
if ! dpkg -s libusb-1.0-0 xvfb xauth >/dev/null 2>&1; then
  apt-get update -qq
  DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends \
    libusb-1.0-0 xvfb xauth >/dev/null
fi
if [ ! -x "$venv/bin/python" ] || ! "$venv/bin/python" -c 'import open3d, point_cloud_utils, scipy' 2>/dev/null; then
  python3 -m venv "$venv"
  "$venv/bin/pip" install -q -r benches/peers/requirements.txt
fi
export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-$root/target}"
export XDG_RUNTIME_DIR="${XDG_RUNTIME_DIR:-/tmp/tosc-xdg-$(id -u)}"
mkdir -p "$XDG_RUNTIME_DIR" && chmod 0700 "$XDG_RUNTIME_DIR"
SKIP=" ${SKIP:-} "
want() { [[ "$SKIP" != *" $1 "* ]]; }
inputs=out/bench-inputs
run=out/performance
criterion="$CARGO_TARGET_DIR/criterion"
mkdir -p "$inputs"
rm -rf "$run" "$criterion"
mkdir -p "$run"
load_before=$(cut -d' ' -f1-3 /proc/loadavg)

echo "== builds (release binary, every bench)"
cargo build --locked --release -q --bin tosc
tosc="$CARGO_TARGET_DIR/release/tosc"
cargo bench --locked --no-run -q

"$venv/bin/python" - "$run/machine.json" "$tosc" "$load_before" <<'EOF'
import datetime, json, os, platform, subprocess, sys
cpu = next((l.split(":", 1)[1].strip() for l in open("/proc/cpuinfo") if l.startswith("model name")), platform.machine())
mem = next(int(l.split()[1]) for l in open("/proc/meminfo") if l.startswith("MemTotal"))
json.dump({
    "date": datetime.date.today().isoformat(),
    "cores": os.cpu_count(),
    "cpu": cpu,
    "memory_gib": round(mem / 2**20),
    "os": f"{platform.system()} {platform.release()}",
    "tosc": subprocess.run([sys.argv[2], "--version"], capture_output=True, text=True).stdout.strip(),
    "load_before": sys.argv[3],
}, open(sys.argv[1], "w"))
EOF

bench() { echo "== cargo bench --bench $*"; cargo bench --locked -q --bench "$@" -- --noplot; }
if want kernels; then
  bench sampling_hpr_depth   # also writes $inputs/manifest.json and the HPR/FPS clouds
  bench icp_metrics
  echo "== inputs of the ICP and metric peers (the same sample_mesh calls as the bench)"
  for n in 2048 100000; do
    for s in 1 2 3 4; do
      "$tosc" sample assets/objects/pybullet_mug.obj -n $n --seed $s -o "$inputs/mug_${n}_s${s}.npy" -q
    done
  done
  echo "== peers"
  "$venv/bin/python" benches/peers/peers.py "$inputs" > "$run/peers.json"
fi
if want pipeline; then
  (unset TOSC_ONNXRUNTIME_LIB; bench pipeline)
  if [ -n "${TOSC_ONNXRUNTIME_LIB:-}" ]; then bench pipeline; fi
fi
if want dae; then
  TOSC_DAE_BENCH_BACKEND=tract bench dae
  if [ -n "${TOSC_ONNXRUNTIME_LIB:-}" ]; then TOSC_DAE_BENCH_BACKEND="ort:$TOSC_ONNXRUNTIME_LIB" bench dae; fi
fi
want flowgrasp && bench flowgrasp
want grasp && bench grasp_metrics
want synth && bench synth
if want render; then
  # Screenshots' adapter (lavapipe without a GPU), then the app's (llvmpipe through GL).
  WGPU_BACKEND=vulkan cargo bench --locked -q --bench render -- --noplot render_points
  cargo bench --locked -q --bench render -- --noplot render_lod
fi

if want startup && command -v xvfb-run >/dev/null; then
  echo "== app start-up"
  : > "$run/startup.log"
  for _ in 1 2 3 4 5; do
    # A fresh persistence folder each time: no saved layout or recent files to restore.
    home=$(mktemp -d)
    HOME="$home" XDG_DATA_HOME="$home" RUST_LOG=tosc=info xvfb-run -a -s "-screen 0 1280x800x24" \
      /usr/bin/time -f "wall %e" "$tosc" view --quit-after-frames 1 >> "$run/startup.log" 2>&1
    rm -rf "$home"
  done
  "$venv/bin/python" - "$run/startup.log" "$run/startup.json" <<'EOF'
import json, re, sys
log = open(sys.argv[1]).read()
first = [float(m) for m in re.findall(r'first frame drawn ms="?([0-9.]+)', log)]
wall = [float(m) for m in re.findall(r"^wall ([0-9.]+)", log, re.M)]
adapter = re.search(r"adapter[^:]*: ([^\n]+)", log)
if len(first) != len(wall) or not wall:
    sys.exit(f"the start-up log lacks its timings:\n{log}")
json.dump({"first_frame_ms": first, "wall_seconds": wall, "display": "Xvfb 1280×800",
           "adapter": adapter.group(1).strip() if adapter else "the adapter the app picks"},
          open(sys.argv[2], "w"))
EOF
fi
if want batch; then
  echo "== batch throughput"
  TOSC="$tosc" bash scripts/batch_throughput.sh "${BATCH_RATES:-10}" "${BATCH_LONG:-300}" > "$run/batch.md"
fi
if want huge; then
  echo "== huge clouds"
  TOSC="$tosc" bash scripts/huge_clouds.sh "${HUGE_SIZES:-1000000 10000000}" > "$run/huge.md"
fi

echo "== report"
"$venv/bin/python" benches/peers/report.py "$run" "$criterion" > docs/performance.md.tmp
mv docs/performance.md.tmp docs/performance.md
echo "wrote docs/performance.md"
