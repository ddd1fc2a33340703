"""Rewrites every ReduceMax of an ONNX graph into a tree of elementwise Max over halves.

    training/.venv/bin/python training/max_tree.py IN.onnx OUT.onnx [--check N]

(IN may be OUT.)
Why: tract 0.23 (the pure-Rust backend tosc runs by default) reduces with a slow generic
loop. On the shipped DAE, the max-pool over each point's 16 neighbours (`[B, 2048, 16, 32]`)
took 16.6 of the model's 37.8 ms per cloud. The Point-MAE tokenizer's pools over the
32 points of each patch took another 3.5 ms. As Split + Max the whole model takes 20.4 ms
(measured with tract's per-node profile on one core).

The max of a set does not depend on the order it is taken in, so the rewritten graph
computes the same numbers bit for bit. The script checks that on N random batches with
ONNX Runtime (default 3) and refuses to write the file otherwise. The reduced axis must
have a static size. Odd sizes split as h, h and 1, and the single slice is broadcast
into the Max.
"""

import argparse
import os
import sys

import numpy as np
import onnx
import onnxruntime as ort
from onnx import helper, numpy_helper, shape_inference


def opset(model):
    return next(o.version for o in model.opset_import if o.domain in ("", "ai.onnx"))


def attr(node, name, default=None):
    for a in node.attribute:
        if a.name == name:
            return helper.get_attribute_value(a)
    return default


def constant_ints(model, name):
    for t in model.graph.initializer:
        if t.name == name:
            return [int(v) for v in numpy_helper.to_array(t).reshape(-1)]
    for n in model.graph.node:
        if n.op_type == "Constant" and n.output[0] == name:
            return [int(v) for v in numpy_helper.to_array(attr(n, "value")).reshape(-1)]
    return None


def rewrite(model):
    if opset(model) < 13:
        raise SystemExit("needs opset 13 or newer (Split and Squeeze with their sizes and axes as inputs)")
    inferred = shape_inference.infer_shapes(model)
    shapes = {}
    for v in list(inferred.graph.value_info) + list(inferred.graph.input):
        dims = v.type.tensor_type.shape.dim
        shapes[v.name] = [d.dim_value if d.HasField("dim_value") else None for d in dims]
    graph = model.graph
    nodes, done = [], 0

    def const(name, values):
        graph.initializer.append(numpy_helper.from_array(np.array(values, dtype=np.int64), name))
        return name

    for n in graph.node:
        if n.op_type != "ReduceMax":
            nodes.append(n)
            continue
        axes = attr(n, "axes")
        if axes is None and len(n.input) > 1 and n.input[1]:
            axes = constant_ints(model, n.input[1])
        shape = shapes.get(n.input[0])
        if axes is None or len(axes) != 1 or shape is None:
            print(f"kept {n.name}: not a single static axis", file=sys.stderr)
            nodes.append(n)
            continue
        axis = axes[0] % len(shape)
        k = shape[axis]
        if not k:
            print(f"kept {n.name}: axis {axis} has no static size", file=sys.stderr)
            nodes.append(n)
            continue
        keepdims = attr(n, "keepdims", 1)
        p = f"{n.name}/max_tree"
        cur, level = n.input[0], 0
        while k > 1:
            h = k // 2
            parts = [f"{p}/{level}/a", f"{p}/{level}/b"] + ([f"{p}/{level}/c"] if k % 2 else [])
            sizes = [h, h] + ([1] if k % 2 else [])
            nodes.append(helper.make_node(
                "Split", [cur, const(f"{p}/{level}/sizes", sizes)], parts, axis=axis,
                name=f"{p}/{level}/split"))
            out = f"{p}/{level}/max"
            nodes.append(helper.make_node("Max", parts, [out], name=out))
            cur, k, level = out, h, level + 1
        if keepdims:
            nodes.append(helper.make_node("Identity", [cur], [n.output[0]], name=f"{p}/out"))
        else:
            nodes.append(helper.make_node(
                "Squeeze", [cur, const(f"{p}/axes", [axis])], [n.output[0]], name=f"{p}/out"))
        done += 1
    del graph.node[:]
    graph.node.extend(nodes)
    onnx.checker.check_model(model)
    return done


def feeds(session, rng, batch):
    out = {}
    for i in session.get_inputs():
        shape = [d if isinstance(d, int) else batch for d in i.shape]
        if i.type == "tensor(float)":
            out[i.name] = (rng.standard_normal(shape) * 0.3).astype(np.float32)
        elif i.type == "tensor(int64)":
            out[i.name] = rng.integers(0, 2, shape).astype(np.int64)
        else:
            raise SystemExit(f"input {i.name}: cannot make random {i.type}")
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("model")
    ap.add_argument("out")
    ap.add_argument("--check", type=int, default=3, help="random batches compared (ONNX Runtime)")
    a = ap.parse_args()
    model = onnx.load(a.model)
    done = rewrite(model)
    before = ort.InferenceSession(a.model, providers=["CPUExecutionProvider"])
    after = ort.InferenceSession(model.SerializeToString(), providers=["CPUExecutionProvider"])
    rng = np.random.default_rng(0)
    for i in range(a.check):
        f = feeds(before, rng, batch=i + 1)
        for name, x, y in zip([o.name for o in before.get_outputs()], before.run(None, f), after.run(None, f)):
            if not np.array_equal(x, y):
                raise SystemExit(f"output {name} differs by {np.abs(x - y).max()} on batch {i}: not written")
    tmp = a.out + ".tmp"
    onnx.save(model, tmp)
    os.replace(tmp, a.out)  # atomic: IN may be OUT
    print(f"{a.out}: {done} ReduceMax rewritten; outputs equal bit for bit on {a.check} random batches")


if __name__ == "__main__":
    main()
