"""Writes a random-init, contract-valid FlowGrasp pair (for tests of the Rust side only).

    python training/flowgrasp/export_untrained.py --out DIR [--seed 0]
"""

import argparse
import os
import sys

import torch

sys.path.insert(0, os.path.dirname(__file__))
from export import export  # noqa: E402
from flownet import build  # noqa: E402


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", required=True)
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args()
    torch.manual_seed(a.seed)
    enc, vel = build()
    # Untrained output layers start small: make the field non-trivial so tests see motion.
    with torch.no_grad():
        vel.out[1].weight.normal_(0, 0.05)
    for p in export(enc, vel, a.out, "off", {"untrained": True, "seed": a.seed}):
        print(p)


if __name__ == "__main__":
    main()
