#!/usr/bin/env bash
# Huge clouds through the command line (issue 15 §3): wall time and peak memory
# (/usr/bin/time's maximum resident set) of `tosc sample`, `info`, `hpr`, `render` and `run`
# (its stage 0 timed apart, from its JSON) on clouds of each size, and how each grows from
# the smallest size to the largest. Prints a markdown section to stdout.
#
#   bash scripts/huge_clouds.sh [SIZES="1000000 10000000"]
#
# TOSC names the binary (default: the release build: cargo build --release --bin tosc).
# The clouds are `tosc sample` of the bundled YCB mug mesh (area-weighted surface samples,
# seed 1), written as binary PLY. Rendering runs on whatever adapter `tosc render` opens
# (on a machine without a GPU, lavapipe), 800×600.
set -euo pipefail
cd "$(dirname "$0")/.."
SIZES=${1:-"1000000 10000000"}
TOSC=${TOSC:-${CARGO_TARGET_DIR:-target}/release/tosc}
[ -x "$TOSC" ] || { echo "no binary at $TOSC (cargo build --release --bin tosc)" >&2; exit 1; }
export XDG_RUNTIME_DIR="${XDG_RUNTIME_DIR:-/tmp/tosc-xdg-$(id -u)}"
mkdir -p "$XDG_RUNTIME_DIR" && chmod 0700 "$XDG_RUNTIME_DIR"
WORK=$(mktemp -d)
trap 'rm -rf "$WORK"' EXIT
MESH=assets/objects/ycb_025_mug.stl

# label, size, command…: one row "label|size|seconds|MiB" into $WORK/rows.
measure() {
  local label=$1 n=$2
  shift 2
  if ! /usr/bin/time -f "%e %M" -o "$WORK/time" "$@" > "$WORK/stdout" 2> "$WORK/stderr"; then
    echo "$label on $n points failed:" >&2
    cat "$WORK/stderr" >&2
    exit 1
  fi
  read -r secs kb < "$WORK/time"
  echo "$label|$n|$secs|$((kb / 1024))" >> "$WORK/rows"
}

: > "$WORK/rows"
for n in $SIZES; do
  cloud="$WORK/cloud_$n.ply"
  measure "\`sample\` (mesh → cloud, written)" "$n" "$TOSC" -q sample "$MESH" -n "$n" --seed 1 -o "$cloud"
  measure "\`info\`" "$n" "$TOSC" -q info "$cloud"
  measure "\`hpr\` (visible points written)" "$n" "$TOSC" -q hpr "$cloud" --camera 0.3,0.2,0.4 -o "$WORK/hpr_$n.ply"
  measure "\`render\` 800×600" "$n" "$TOSC" -q render "$cloud" --size 800x600 -o "$WORK/render_$n.png"
  measure "\`run\` (read + stages 0–8)" "$n" "$TOSC" -q --json run "$cloud" --category mug
  python3 - "$WORK/stdout" "$n" >> "$WORK/rows" <<'EOF'
import json, sys
j = json.load(open(sys.argv[1]))
s = next(s["seconds"] for s in j["stages"] if s["stage"] == "input")
print(f"`run`: stage 0 alone (to {j['input_points']} points)|{sys.argv[2]}|{s:.4f}|")
EOF
done

python3 - "$WORK/rows" "$TOSC" <<'EOF'
import platform, subprocess, sys, datetime
rows = [l.rstrip("\n").split("|") for l in open(sys.argv[1]) if l.strip()]
sizes = sorted({int(r[1]) for r in rows})
labels = list(dict.fromkeys(r[0] for r in rows))
cell = {(r[0], int(r[1])): (float(r[2]), r[3]) for r in rows}
version = subprocess.run([sys.argv[2], "--version"], capture_output=True, text=True).stdout.strip()
cores = subprocess.run(["nproc"], capture_output=True, text=True).stdout.strip()
print("## Huge clouds (`scripts/huge_clouds.sh`)")
print()
print(f"{datetime.date.today()}, {cores} cores, {platform.machine()}, {version}; "
      f"`bash scripts/huge_clouds.sh \"{' '.join(map(str, sizes))}\"`. Clouds: `tosc sample` of "
      "the YCB mug mesh. Seconds are wall time of the whole command (reading included), "
      "memory is its peak resident set (`/usr/bin/time`).")
print()
head = " | ".join(f"{n:,} pts: s / MiB" for n in sizes)
print(f"| command | {head} | time × from {sizes[0]:,} to {sizes[-1]:,} |")
print("| --- | " + " | ".join("---" for _ in sizes) + " | --- |")
for label in labels:
    vals = []
    for n in sizes:
        s, m = cell.get((label, n), (None, ""))
        vals.append("–" if s is None else (f"{s:g} / {m}" if m else f"{s:g}"))
    a, b = cell.get((label, sizes[0])), cell.get((label, sizes[-1]))
    growth = f"{b[0] / a[0]:.1f}×" if a and b and a[0] > 0 else "–"
    print(f"| {label} | " + " | ".join(vals) + f" | {growth} |")
print()
print(f"Points grow {sizes[-1] / sizes[0]:g}× between the columns; a ratio near that is linear "
      "growth.")
EOF
