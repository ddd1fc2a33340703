#!/usr/bin/env bash
# Makes the README's main-job sample from the YCB test split: 025_mug turned from YCB's
# z-up frame to the project's y-up object frame ((x, y, z) -> (x, z, -y), as
# src/eval/ycb.rs loads it) into assets/objects/ycb_025_mug.stl, and a virtual scan of it
# (the project's scanner: 1 mm noise, 10 % occlusion, 5 % dropout; view 0 of 8, seed 0)
# into assets/samples/ycb_025_mug_{partial.ply,complete.npy,scan.json}. The files are
# committed; this script says how they were made. Needs a release build of tosc.
set -euo pipefail
cd "$(dirname "$0")/.."
STL="$(bash scripts/ycb.sh | tail -n1)"
python3 - "$STL/025_mug.stl" assets/objects/ycb_025_mug.stl <<'PY'
import struct, sys
src, dst = sys.argv[1], sys.argv[2]
data = open(src, "rb").read()
n = struct.unpack("<I", data[80:84])[0]
out = bytearray(data[:84])
for k in range(n):
    rec = bytearray(data[84 + 50 * k: 84 + 50 * (k + 1)])
    for v in range(4):  # the facet normal, then the three vertices
        x, y, z = struct.unpack("<3f", rec[12 * v: 12 * v + 12])
        rec[12 * v: 12 * v + 12] = struct.pack("<3f", x, z, -y)
    out += rec
open(dst, "wb").write(out)
PY
TMP="$(mktemp -d)"
./target/release/tosc scan assets/objects/ycb_025_mug.stl --views 8 --seed 0 --dropout 0.05 -o "$TMP" -q
cp "$TMP/view_000/partial_point_cloud.ply" assets/samples/ycb_025_mug_partial.ply
cp "$TMP/view_000/complete.npy" assets/samples/ycb_025_mug_complete.npy
cp "$TMP/view_000/scan.json" assets/samples/ycb_025_mug_scan.json
rm -rf "$TMP"
