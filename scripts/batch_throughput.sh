#!/usr/bin/env bash
# Measures `tosc batch` (docs/batch.md, "Measured"): cases per second with and without
# grasps and recordings, and peak memory over a long batch (VmHWM of the process when case
# 100 finishes and at the end). Prints a markdown section to stdout.
#
#   bash scripts/batch_throughput.sh [CASES_FOR_RATES=20] [CASES_FOR_MEMORY=1000]
#
# TOSC names the binary (default: the release build, which is what the figures mean:
# cargo build --release --bin tosc). Every case is a procedural benchmark case: a virtual
# scan of a held-out procedural object by the project's scanner.
set -euo pipefail
cd "$(dirname "$0")/.."
RATES=${1:-20}
LONG=${2:-1000}
TOSC=${TOSC:-${CARGO_TARGET_DIR:-target}/release/tosc}
[ -x "$TOSC" ] || { echo "no binary at $TOSC (cargo build --release --bin tosc)" >&2; exit 1; }
export XDG_RUNTIME_DIR="${XDG_RUNTIME_DIR:-/tmp/tosc-xdg-$(id -u)}"
mkdir -p "$XDG_RUNTIME_DIR" && chmod 0700 "$XDG_RUNTIME_DIR"
# BATCH_WORK keeps the runs (and rss.txt, the memory samples) in that folder.
if [ -n "${BATCH_WORK:-}" ]; then
  WORK=$BATCH_WORK
  mkdir -p "$WORK"
else
  WORK=$(mktemp -d)
  trap 'rm -rf "$WORK"' EXIT
fi
MAX=$(( RATES > LONG ? RATES : LONG ))

# The benchmark's scans, written once (--shard 0/MAX runs only its first case), then listed
# in a manifest so that each measured run starts at its first case.
"$TOSC" batch --benchmark "procedural:$MAX" --shard "0/$MAX" --no-thumbnails -o "$WORK/bench" --quiet --json >/dev/null
manifest() {
  python3 - "$WORK/bench/inputs" "$1" > "$WORK/m$1.jsonl" <<'EOF'
import json, os, sys
root, n = sys.argv[1], int(sys.argv[2])
for d in sorted(os.listdir(root))[:n]:
    j = json.load(open(os.path.join(root, d, "partial.json")))
    for k in ("input", "object", "truth"):
        j[k] = os.path.join(root, d, j[k])
    print(json.dumps(j))
EOF
}
manifest "$RATES"
manifest "$LONG"

rate() {  # label, extra args…
  local label=$1; shift
  local t0 t1
  t0=$(date +%s.%N)
  "$TOSC" batch "$WORK/m$RATES.jsonl" -o "$WORK/r$RANDOM" --jobs 2 --quiet --json "$@" >/dev/null
  t1=$(date +%s.%N)
  python3 -c "import sys; n,a,b=int(sys.argv[1]),float(sys.argv[2]),float(sys.argv[3]); print(f'| {sys.argv[4]} | {n} | {b-a:.1f} | {n/(b-a):.3f} |')" "$RATES" "$t0" "$t1" "$label"
}

echo "## Measured"
echo
case "$TOSC" in */release/*) BUILD="release build" ;; *) BUILD="not a release build ($TOSC)" ;; esac
echo "$(date -u +%F), $(nproc) cores ($(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2 | xargs)), $("$TOSC" --version), $BUILD; \`bash scripts/batch_throughput.sh $RATES $LONG\`. Cases: procedural benchmark cases (virtual scans)."
echo
echo "| run (\`--jobs 2\`, thumbnails on) | cases | seconds | cases/s |"
echo "| --- | --- | --- | --- |"
rate "stages 0–8"
rate "stages 0–8, \`--rrd per-case\`" --rrd per-case
rate "stages 0–9, \`--grasps 10\`" --grasps 10
rate "stages 0–9, \`--grasps 10 --rrd per-case\`" --grasps 10 --rrd per-case

# Memory over the long batch: the process's VmHWM sampled each second beside the number of
# finished cases.
"$TOSC" batch "$WORK/m$LONG.jsonl" -o "$WORK/long" --jobs 2 --quiet --json >/dev/null &
pid=$!
: > "$WORK/rss.txt"
while kill -0 "$pid" 2>/dev/null; do
  n=$( (find "$WORK/long/cases" -name report.json 2>/dev/null || true) | wc -l)
  hwm=$(awk '/VmHWM/{print $2}' "/proc/$pid/status" 2>/dev/null || true)
  rss=$(awk '/VmRSS/{print $2}' "/proc/$pid/status" 2>/dev/null || true)
  [ -n "$hwm" ] && echo "$n $hwm $rss" >> "$WORK/rss.txt"
  sleep 1
done
wait "$pid"
python3 - "$WORK/rss.txt" "$LONG" <<'EOF'
import sys
rows = [tuple(map(int, l.split())) for l in open(sys.argv[1]) if len(l.split()) == 3]
n = int(sys.argv[2])
at = lambda k: next((r for r in rows if r[0] >= k), rows[-1])
first = max(1, min(100, n // 10))
a, b = at(first), rows[-1]
print()
print(f"Over {n} cases (`--jobs 2`, thumbnails on): peak RSS {a[1]/1024:.0f} MiB when case {a[0]} finished, "
      f"{b[1]/1024:.0f} MiB at case {b[0]} ({100*(b[1]-a[1])/a[1]:+.1f} %); resident at the end {b[2]/1024:.0f} MiB.")
EOF
