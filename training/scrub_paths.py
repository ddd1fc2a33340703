"""Rewrites the shipped models' logs and metadata without machine paths (portable.py).

    python3 training/scrub_paths.py assets/models   # needs `onnx` (training/requirements.txt)

Only the `tosc.training` metadata of each ONNX file and the JSON logs beside them change;
the graphs and weights stay as they are (checked: every other field of the protobuf is
equal before and after).
"""

import glob
import json
import os
import sys

import onnx

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from portable import portable  # noqa: E402


def scrub_onnx(path):
    m = onnx.load(path)
    before = onnx.load(path)
    changed = False
    for p in m.metadata_props:
        if p.key == "tosc.training":
            new = json.dumps(portable(json.loads(p.value)), sort_keys=True)
            changed |= new != p.value
            p.value = new
    if not changed:
        return False
    del before.metadata_props[:]
    check = onnx.ModelProto()
    check.CopyFrom(m)
    del check.metadata_props[:]
    assert check == before, f"{path}: more than the metadata would change"
    tmp = path + ".tmp"
    onnx.save(m, tmp)
    os.replace(tmp, path)
    return True


def scrub_json(path):
    with open(path) as f:
        card = json.load(f)
    new = portable(card)
    if new == card:
        return False
    tmp = path + ".tmp"
    with open(tmp, "w") as f:
        json.dump(new, f, indent=1)
    os.replace(tmp, path)
    return True


def main():
    root = sys.argv[1] if len(sys.argv) > 1 else "assets/models"
    for path in sorted(glob.glob(os.path.join(root, "**", "*.onnx"), recursive=True)):
        print(("scrubbed " if scrub_onnx(path) else "clean    ") + path)
    for path in sorted(glob.glob(os.path.join(root, "**", "*.json"), recursive=True)):
        print(("scrubbed " if scrub_json(path) else "clean    ") + path)


if __name__ == "__main__":
    main()
