#!/usr/bin/env python3
"""Convert the reference's sampling output (`res_diffuser.pkl`) to one .npz per sample.

Usage: python3 scripts/convert_reference_grasps.py res_diffuser.pkl OUT_DIR

The pickle holds `{"sample_qpos": {"{cat}-{intent}-{oid}": float64 array (K, 61)}}` (K = 20
in the reference): de-normalised MANO grasps [pose 48 | betas 10 | translation 3] in the
bounding-box-centred object frame (../shared/reference/REFERENCE-NOTES.md, docs/hands.md).
Each sample becomes OUT_DIR/{cat}-{intent}-{oid}.npz with one array `sample_qpos` (K, 61,
float32), which `tosc grasp-metrics --hand mano:MANO.npz --grasps FILE` and
`tosc hand --hand mano:MANO.npz --grasp FILE --index k -o hand.ply` read directly
(physical units, not normalised). OUT_DIR/index.json lists the samples with their shapes.
Only numpy is needed; characters outside [A-Za-z0-9._-] in a key become "_".
"""

import json
import os
import pickle
import re
import sys

import numpy as np


def main(argv):
    if len(argv) != 3:
        sys.exit(__doc__)
    src, out = argv[1], argv[2]
    with open(src, "rb") as f:
        try:
            data = pickle.load(f)
        except Exception as e:  # noqa: BLE001 - the message names the file either way
            sys.exit(f"{src}: not a readable pickle: {e}")
    if isinstance(data, dict) and "sample_qpos" in data:
        data = data["sample_qpos"]
    if not isinstance(data, dict) or not data:
        sys.exit(f"{src}: expected a dict 'sample_qpos' of name -> (K, 61) arrays")
    os.makedirs(out, exist_ok=True)
    index = []
    for key in sorted(data):
        a = np.asarray(data[key], dtype=np.float64)
        if a.ndim == 1:
            a = a[None]
        if a.ndim != 2 or a.shape[1] != 61:
            sys.exit(f"{src}: sample {key!r} has shape {a.shape}, expected (K, 61)")
        if not np.isfinite(a).all():
            sys.exit(f"{src}: sample {key!r} has non-finite values")
        name = re.sub(r"[^A-Za-z0-9._-]", "_", str(key))
        tmp = os.path.join(out, f".{name}.tmp.npz")
        np.savez(tmp, sample_qpos=a.astype(np.float32))
        os.replace(tmp, os.path.join(out, f"{name}.npz"))
        index.append({"key": str(key), "file": f"{name}.npz", "grasps": int(a.shape[0])})
    with open(os.path.join(out, "index.json.tmp"), "w") as f:
        json.dump({"source": os.path.abspath(src), "samples": index}, f, indent=1)
    os.replace(os.path.join(out, "index.json.tmp"), os.path.join(out, "index.json"))
    print(f"{len(index)} samples -> {out}")


if __name__ == "__main__":
    main(sys.argv)
