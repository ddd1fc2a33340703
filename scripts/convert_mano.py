#!/usr/bin/env python3
"""Convert a MANO model pickle (MANO_RIGHT.pkl, from the MANO authors) to the .npz that
TOSC Inspector reads (`tosc hand --hand mano:FILE.npz`).

Usage: python3 scripts/convert_mano.py MANO_RIGHT.pkl MANO_RIGHT.npz

Needs numpy, and scipy when the pickle holds sparse matrices. The original pickle was
written by Python 2 with chumpy arrays; this script reads it without chumpy by mapping
chumpy's classes to plain numpy arrays (their `x` attribute is the value).

Keys written (float64 unless said otherwise):
  v_template    N x 3        rest template (metres)
  faces         F x 3 int64  triangles (MANO: 1538; the open wrist is closed at load)
  J_regressor   J x N        joint regressor, dense
  weights       N x J        skinning weights
  kintree_table 2 x J int64  row 0: parent of each joint (-1 for the root)
  shapedirs     N x 3 x B    shape blend shapes (B = 10)
  posedirs      N x 3 x 9(J-1) pose blend shapes on flattened (R - I), row-major
  hands_mean    3(J-1)       MANO's mean finger pose (kept for reference; not applied,
                             as in the reference, which uses the flat hand mean)
"""

import pickle
import sys
import types

import numpy as np


class _Chumpy:
    """Stand-in for chumpy arrays: keep the state, expose the value."""

    def __init__(self, *args, **kwargs):
        self.__dict__["_state"] = {}

    def __setstate__(self, state):
        self.__dict__["_state"] = state

    def value(self):
        state = self.__dict__["_state"]
        if isinstance(state, dict) and "x" in state:
            return np.asarray(state["x"])
        raise ValueError("unknown chumpy object in the pickle")


class _Unpickler(pickle.Unpickler):
    def find_class(self, module, name):
        if module.startswith("chumpy"):
            return _Chumpy
        return super().find_class(module, name)


def dense(a):
    if isinstance(a, _Chumpy):
        a = a.value()
    if hasattr(a, "toarray"):  # scipy sparse
        a = a.toarray()
    return np.asarray(a)


def main():
    if len(sys.argv) != 3:
        sys.exit(__doc__)
    src, dst = sys.argv[1], sys.argv[2]
    with open(src, "rb") as f:
        model = _Unpickler(f, encoding="latin1").load()
    out = {
        "v_template": dense(model["v_template"]).astype(np.float64),
        "faces": dense(model["f"]).astype(np.int64),
        "J_regressor": dense(model["J_regressor"]).astype(np.float64),
        "weights": dense(model["weights"]).astype(np.float64),
        "kintree_table": dense(model["kintree_table"]).astype(np.int64),
        "shapedirs": dense(model["shapedirs"]).astype(np.float64),
        "posedirs": dense(model["posedirs"]).astype(np.float64),
    }
    if "hands_mean" in model:
        out["hands_mean"] = dense(model["hands_mean"]).astype(np.float64)
    kin = out["kintree_table"]
    # The root's parent is stored as 2^32 - 1 in MANO; write -1.
    kin[0][(kin[0] < 0) | (kin[0] >= kin.shape[1])] = -1
    n = out["v_template"].shape[0]
    j = kin.shape[1]
    assert out["J_regressor"].shape == (j, n), out["J_regressor"].shape
    assert out["weights"].shape == (n, j), out["weights"].shape
    assert out["shapedirs"].shape[:2] == (n, 3), out["shapedirs"].shape
    assert out["posedirs"].shape == (n, 3, 9 * (j - 1)), out["posedirs"].shape
    np.savez(dst, **out)
    print(f"{dst}: {n} vertices, {out['faces'].shape[0]} faces, {j} joints, "
          f"{out['shapedirs'].shape[2]} betas")


if __name__ == "__main__":
    main()
