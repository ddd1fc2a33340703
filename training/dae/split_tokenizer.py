"""Rewrites an exported DAE (or any graph with Point-MAE's patch tokenizer) so tract can
optimise it: `MatMul(Concat(Expand(max_f), f), W)` becomes `MatMul(max_f, W_top) +
MatMul(f, W_bottom)`, the same function (W split by rows), without the Concat/Expand that
tract 0.23's declutter pass refuses (docs/performance.md).

    python training/dae/split_tokenizer.py IN.onnx OUT.onnx

Checks the rewrite with onnxruntime on random patches (max |difference| printed, must be
< 1e-4) before writing OUT atomically. Metadata is kept.
"""

import os
import sys

import numpy as np
import onnx
from onnx import helper, numpy_helper


def rewrite(m):
    g = m.graph
    prod = {o: n for n in g.node for o in n.output}
    inits = {i.name: i for i in g.initializer}
    done = 0
    for mm in list(g.node):
        if mm.op_type != "MatMul":
            continue
        cat = prod.get(mm.input[0])
        if cat is None or cat.op_type != "Concat" or len(cat.input) != 2:
            continue
        exp = prod.get(cat.input[0])
        if exp is None or exp.op_type != "Expand" or mm.input[1] not in inits:
            continue
        w = numpy_helper.to_array(inits[mm.input[1]])
        f_name, max_name = cat.input[1], exp.input[0]
        half = w.shape[0] // 2
        top, bot = mm.name + "_W_max", mm.name + "_W_f"
        g.initializer.extend([numpy_helper.from_array(w[:half].copy(), top),
                              numpy_helper.from_array(w[half:].copy(), bot)])
        a, b = mm.name + "_max_out", mm.name + "_f_out"
        i = list(g.node).index(mm)
        new = [helper.make_node("MatMul", [max_name, top], [a], name=mm.name + "_max"),
               helper.make_node("MatMul", [f_name, bot], [b], name=mm.name + "_f"),
               helper.make_node("Add", [b, a], [mm.output[0]], name=mm.name + "_sum")]
        g.node.remove(mm)
        for k, n in enumerate(new):
            g.node.insert(i + k, n)
        done += 1
    # Drop what no longer feeds anything (the Concat, Expand, Shape, the old weight).
    while True:
        used = {x for n in g.node for x in n.input} | {o.name for o in g.output}
        dead = [n for n in g.node if not any(o in used for o in n.output)]
        if not dead:
            break
        for n in dead:
            g.node.remove(n)
    used = {x for n in g.node for x in n.input}
    for init in list(g.initializer):
        if init.name not in used:
            g.initializer.remove(init)
    return done


def main():
    src, dst = sys.argv[1], sys.argv[2]
    m = onnx.load(src)
    n = rewrite(m)
    if n == 0:
        sys.exit(f"{src}: no Concat(Expand(max), f) -> MatMul pattern found")
    onnx.checker.check_model(m)
    import onnxruntime as ort

    tmp = dst + ".tmp"
    onnx.save(m, tmp)
    a = ort.InferenceSession(src)
    b = ort.InferenceSession(tmp)
    rng = np.random.default_rng(0)
    feeds = {}
    for i in a.get_inputs():
        shape = [2 if isinstance(d, str) or d is None else d for d in i.shape]
        feeds[i.name] = (rng.normal(size=shape) * 0.1).astype(np.float32)
    worst = max(float(np.abs(x - y).max()) for x, y in zip(a.run(None, feeds), b.run(None, feeds)))
    print(f"{n} tokenizer layer(s) split; max |difference| {worst:.2e}")
    if worst > 1e-4:
        os.remove(tmp)
        sys.exit("the rewrite changed the outputs")
    os.replace(tmp, dst)


if __name__ == "__main__":
    main()
