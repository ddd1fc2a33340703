"""The weights of an exported stage-2 DAE (ONNX) as a state dict of model.Dae, so a recipe can
fine-tune from a shipped model whose PyTorch checkpoint is gone.

    python training/dae/onnx_weights.py MODEL.onnx OUT.pt   # converts and checks

The tracer names the biases and norms after their modules but folds every Linear's weight
into an anonymous MatMul operand (transposed); the weight is found through the graph: the
Add that adds `X.bias` takes the MatMul whose second operand is `X.weight`ᵀ. Three cases
are special: the split tokenizer (split_tokenizer.py: `second` as two MatMuls on the
per-point and the max-pooled features), `cls + cls_pos` (folded into one constant: it all
goes to `cls`), and the Gemms of the 2-D heads (named weights). `check` runs the converted
model against ONNX Runtime.
"""

import os
import sys

import numpy as np
import onnx
import torch
from onnx import numpy_helper

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from model import Dae  # noqa: E402


def state_dict_from_onnx(path, model):
    m = onnx.load(path)
    inits = {i.name: numpy_helper.to_array(i) for i in m.graph.initializer}
    producers = {o: n for n in m.graph.node for o in n.output}
    own = model.state_dict()
    out = {}
    for k in own:
        if k in inits and inits[k].shape == tuple(own[k].shape):
            out[k] = torch.from_numpy(inits[k].copy())
    for n in m.graph.node:
        if n.op_type != "Add":
            continue
        bias = [x for x in n.input if x.endswith(".bias") and x in inits]
        if not bias:
            continue
        name = bias[0][: -len(".bias")]
        other = [x for x in n.input if x != bias[0]][0]
        mm = producers.get(other)
        if mm is None or mm.op_type != "MatMul" or mm.input[1] not in inits:
            continue
        w = inits[mm.input[1]]
        key = name + ".weight"
        if key in own and tuple(own[key].shape) == w.T.shape:
            out[key] = torch.from_numpy(w.T.copy())
    if "/tokenizer/second/MatMul_W_max" in inits and "tokenizer.second.weight" in own:
        # model.MiniPointNet: linear(f, w[:, h:]) + linear(g, w[:, :h]), g the max-pool.
        w_max, w_f = inits["/tokenizer/second/MatMul_W_max"], inits["/tokenizer/second/MatMul_W_f"]
        out["tokenizer.second.weight"] = torch.from_numpy(np.concatenate([w_max.T, w_f.T], 1).copy())
    expands = [v for k, v in inits.items() if k.startswith("onnx::Expand") and v.shape == tuple(own["cls"].shape)]
    if len(expands) == 1:
        out["cls"] = torch.from_numpy(expands[0].copy())
        out["cls_pos"] = torch.zeros_like(own["cls_pos"])
    missing = [k for k in own if k not in out]
    return out, missing


def check(path, model, n_groups=64, group_size=32):
    import onnxruntime as ort

    g = torch.Generator().manual_seed(0)
    c = torch.rand(3, n_groups, 3, generator=g) * 2 - 1
    nb = (torch.rand(3, n_groups, group_size, 3, generator=g) * 2 - 1) * 0.1
    sess = ort.InferenceSession(path, providers=["CPUExecutionProvider"])
    names = [i.name for i in sess.get_inputs()]
    mu_ort = sess.run(["mu"], {names[0]: c.numpy(), names[1]: nb.numpy()})[0]
    model.eval()
    with torch.no_grad():
        mu, _, _ = model(c, nb)
    err = float(np.abs(mu.numpy() - mu_ort).max())
    return err


def main():
    src, dst = sys.argv[1], sys.argv[2]
    model = Dae(64, 32, latent=16, head="residual")
    sd, missing = state_dict_from_onnx(src, model)
    if missing:
        raise SystemExit(f"{src}: no weights found for {missing}")
    model.load_state_dict(sd)
    err = check(src, model)
    print(f"{len(sd)} tensors; mu differs from ONNX Runtime's by at most {err:.2e}")
    if err > 1e-4:
        raise SystemExit(f"{src}: the converted model does not reproduce the ONNX model")
    torch.save(sd, dst)


if __name__ == "__main__":
    main()
