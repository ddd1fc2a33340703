"""Stage 3 of the DAE recipe: a per-point restoration head on the frozen DAE (contract v2).

    python training/dae/point_head.py --base assets/models/dae.onnx --train DATA/train \
        --val DATA/val --out assets/models/dae.onnx

Why: the stage-2 head corrects the points of the 64 x 32 patches, and overlapping patches
return some input points twice and miss ~22 % of them, so its restored cloud covers the
surface less evenly than the candidate and loses to it on the chamfer distance. This head
restores every input point once: restored_i = p_i + 0.02 * MLP(features of p_i), from
- the point's `K` nearest other points minus it (`point_neighbours`, computed in Rust like
  the patches): a shared MLP per neighbour, max- and mean-pooled, plus their mean offset;
  what it needs to denoise towards the local surface and to even out the spacing;
- the DAE's decoded patch tokens (the Transformer decoder's output, the encoder and decoder
  frozen), softly assigned to the point by its distance to the patch centres: the shape
  context;
- the point itself.
It is trained with the squared chamfer distance (CD-l2, the measure of tests/dae_quality.rs)
to a dense sample of the clean surface (`tosc dataset dae --dense`), plausible samples only.
The encoder, the plausibility heads and the decoder are the base model's, unchanged: mu and
sigma of the merged model are the base's bit for bit.

The merged file takes two more inputs (`points`, `point_neighbours`), declares
`tosc.version = 2` and `tosc.point_k`, and drops the stage-2 head (docs/models.md).
Linear layers of concatenated features are written as sums of linear layers (the same
function): tract's optimiser refuses some concat forms (see split_tokenizer.py).
"""

import argparse
import json
import math
import os
import sys
import time

import numpy as np
import onnx
import onnxruntime as ort
import torch
from onnx import helper, numpy_helper
from torch import nn

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
from portable import portable  # noqa: E402

sys.path.insert(0, os.path.dirname(__file__))
from model import patchify  # noqa: E402
from train import nearest, nearest_pairs, normalise  # noqa: E402

SCALE = 20.0  # point spacing is ~0.05 normalised units: scale offsets to ~1


def gelu(x):
    # Written out (Erf), as model.py: the graph then holds only ops tract runs.
    return 0.5 * x * (1.0 + torch.erf(x / math.sqrt(2.0)))


def knn_index(points, k, chunk=8):
    """Indices of each point's k nearest other points: (B, N, 3) -> (B, N, k) int64."""
    out = []
    with torch.no_grad():
        for i in range(0, points.shape[0], chunk):
            p = points[i : i + chunk]
            d = torch.cdist(p, p)
            d.diagonal(dim1=1, dim2=2).fill_(float("inf"))
            out.append(d.topk(k, dim=-1, largest=False).indices)
    return torch.cat(out)


def gather_neighbours(points, idx):
    """Neighbour offsets from indices: (B, N, 3), (B, N, k) -> (B, N, k, 3)."""
    b = points.shape[0]
    return points[torch.arange(b).view(b, 1, 1), idx.long()] - points.unsqueeze(2)


def point_neighbours(points, k):
    """Each point's k nearest other points minus it (the `point_neighbours` input)."""
    return gather_neighbours(points, knn_index(points, k))


class PointHead(nn.Module):
    def __init__(self, dim=128, hidden=32, width=64):
        super().__init__()
        self.e_off = nn.Linear(3, 16)
        self.e_len = nn.Linear(1, 16, bias=False)
        self.e2 = nn.Linear(16, hidden)
        self.tok = nn.Linear(dim, hidden)
        self.f_max = nn.Linear(hidden, width)
        self.f_mean = nn.Linear(hidden, width, bias=False)
        self.f_tok = nn.Linear(hidden, width, bias=False)
        self.f_pos = nn.Linear(3, width, bias=False)
        self.f_off = nn.Linear(3, width, bias=False)
        self.m1 = nn.Linear(width, 32)
        self.m2 = nn.Linear(32, 3)
        # Starts as the identity: the candidate itself.
        nn.init.zeros_(self.m2.weight)
        nn.init.zeros_(self.m2.bias)

    def forward(self, tokens, centres, points, pn):
        s = pn * SCALE
        length = torch.sqrt((s * s).sum(-1, keepdim=True) + 1e-8)
        # The neighbour MLP is most of the head's cost on tract (2048 x 16 rows; flattening
        # them to one matrix product per layer did not change it, nor did ReLU for the Erf).
        e = self.e2(gelu(self.e_off(s) + self.e_len(length)))  # (B, N, K, h)
        e_max, e_mean = e.max(2).values, e.mean(2)
        # Soft assignment of each point to the patch centres (their spacing is ~0.2).
        d2 = (points * points).sum(-1, keepdim=True) - 2 * torch.matmul(points, centres.transpose(1, 2))
        d2 = d2 + (centres * centres).sum(-1).unsqueeze(1)
        w = torch.softmax(-d2 / 0.01, -1)
        t = torch.matmul(w, self.tok(tokens))  # (B, N, h)
        h = gelu(self.f_max(e_max) + self.f_mean(e_mean) + self.f_tok(t) + self.f_pos(points)
                 + self.f_off(s.mean(2)))
        h = gelu(self.m1(h))
        return points + self.m2(h) * 0.02


def load_from_onnx(head, path):
    """The head's weights from a merged file (its MatMul weights are the transposed ones)."""
    m = onnx.load(path)
    inits = {t.name: numpy_helper.to_array(t) for t in m.graph.initializer}
    nodes = {n.name: n for n in m.graph.node}
    state = {}
    for name, mod in head.named_children():
        node = nodes[f"point_head//{name}/MatMul"]
        state[f"{name}.weight"] = torch.from_numpy(inits[node.input[1]].T.copy())
        if mod.bias is not None:
            state[f"{name}.bias"] = torch.from_numpy(inits[f"point_head/{name}.bias"].copy())
    head.load_state_dict(state)


def tokens_name(model):
    """The decoder's patch tokens: the input of the stage-2 head's token layer."""
    for n in model.graph.node:
        if n.name == "/head/tok/MatMul":
            return n.input[0]
    raise SystemExit("the base model has no stage-2 head (/head/tok/MatMul): cannot find its tokens")


def prepare(d, base_path, dense_limit, limit, threads, k):
    """Plausible samples of folder d, normalised, with the frozen DAE's tokens (cached)."""
    cache = os.path.join(d, f"point-head-{limit or 'all'}-{dense_limit}-k{k}.pt")
    if os.path.exists(cache):
        return torch.load(cache)
    inp = np.load(os.path.join(d, "input.npy"))
    dense = np.load(os.path.join(d, "dense.npy"), mmap_mode="r")
    pl = np.load(os.path.join(d, "plausible.npy")).astype(bool)
    keep = np.flatnonzero(pl)
    if limit:
        keep = keep[:limit]
    inp = inp[keep].astype(np.float32)
    dense = np.asarray(dense[keep][:, :dense_limit], dtype=np.float32)
    inp, dense = normalise(inp, dense)
    inp, dense = torch.from_numpy(inp), torch.from_numpy(dense)
    base = onnx.load(base_path)
    name = tokens_name(base)
    base.graph.output.append(helper.make_tensor_value_info(name, onnx.TensorProto.FLOAT, None))
    opts = ort.SessionOptions()
    opts.intra_op_num_threads = threads
    sess = ort.InferenceSession(base.SerializeToString(), opts, providers=["CPUExecutionProvider"])
    cs, toks = [], []
    for i in range(0, len(inp), 64):
        c, n, _ = patchify(inp[i : i + 64], 64, 32)
        (t,) = sess.run([name], {"centres": c.numpy(), "neighbourhoods": n.numpy()})
        cs.append(c)
        toks.append(torch.from_numpy(t))
    # Neighbour indices once (int16: N = 2048), the offsets gathered per batch.
    knn = knn_index(inp, k).to(torch.int16)
    data = dict(points=inp, dense=dense, centres=torch.cat(cs), tokens=torch.cat(toks), knn=knn)
    try:
        torch.save(data, cache)
    except OSError:
        pass
    return data


def cd_l2(a, b):
    """Exact symmetric CD-l2 per sample (nearest pairs without gradient, as train.py)."""
    bb = torch.arange(a.shape[0])[:, None]
    d1 = a - b[bb, nearest(a, b)]
    d2 = b - a[bb, nearest(b, a)]
    return (d1**2).sum(-1).mean(1) + (d2**2).sum(-1).mean(1)


def evaluate(head, data, k, bs=32):
    head.eval()
    ratios = []
    with torch.no_grad():
        for i in range(0, len(data["points"]), bs):
            p = data["points"][i : i + bs]
            pn = gather_neighbours(p, data["knn"][i : i + bs])
            r = head(data["tokens"][i : i + bs], data["centres"][i : i + bs], p, pn)
            g = data["dense"][i : i + bs]
            ratios.append(cd_l2(r, g) / cd_l2(p, g))
    head.train()
    ratio = torch.cat(ratios).numpy()
    return dict(closer=float((ratio < 1).mean()), ratio=float(ratio.mean()), median=float(np.median(ratio)))


def rename_all(graph, mapping, prefix, keep):
    """Prefixes every tensor and node name of graph except those in keep; mapping renames."""
    def new(x):
        if x == "" or x in keep:
            return x
        return mapping.get(x, prefix + x)
    for n in graph.node:
        n.name = prefix + n.name
        n.input[:] = [new(x) for x in n.input]
        n.output[:] = [new(x) for x in n.output]
    for t in graph.initializer:
        t.name = new(t.name)
    for v in list(graph.input) + list(graph.output) + list(graph.value_info):
        v.name = new(v.name)


def merge(base_path, head_path, out_path, k, card):
    """Base graph + head graph wired to the base's tokens; the stage-2 head pruned."""
    base, head = onnx.load(base_path), onnx.load(head_path)
    tok = tokens_name(base)
    rename_all(head.graph, {"tokens": tok}, "point_head/", {"centres", "points", "point_neighbours", "restored"})
    g = base.graph
    # The base's restored output becomes a dead end, pruned below.
    for n in g.node:
        n.output[:] = ["stage2_restored" if x == "restored" else x for x in n.output]
    g.node.extend(head.graph.node)
    g.initializer.extend(head.graph.initializer)
    for v in head.graph.input:
        if v.name in ("points", "point_neighbours"):
            g.input.append(v)
    outs = [o for o in g.output if o.name != "restored"]
    head_out = [o for o in head.graph.output if o.name == "restored"][0]
    del g.output[:]
    g.output.extend(outs + [head_out])
    # Dead-code elimination from the outputs back.
    needed = {o.name for o in g.output}
    kept = []
    for n in reversed(list(g.node)):
        if any(x in needed for x in n.output):
            kept.append(n)
            needed.update(x for x in n.input if x)
    del g.node[:]
    g.node.extend(reversed(kept))
    inits = [t for t in g.initializer if t.name in needed]
    del g.initializer[:]
    g.initializer.extend(inits)
    vi = [v for v in g.value_info if v.name in needed]
    del g.value_info[:]
    g.value_info.extend(vi)
    meta = {p.key: p.value for p in base.metadata_props}
    base_card = json.loads(meta.get("tosc.training", "{}"))
    meta.update({
        "tosc.version": "2", "tosc.point_k": str(k), "tosc.restored_points": meta["tosc.n_points"],
        "tosc.training": json.dumps({"base": base_card, "point_head": card}, sort_keys=True),
    })
    del base.metadata_props[:]
    for key, v in meta.items():
        p = base.metadata_props.add()
        p.key, p.value = key, v
    onnx.checker.check_model(base)
    tmp = out_path + ".tmp"
    onnx.save(base, tmp)
    os.replace(tmp, out_path)


def export_head(head, path, k):
    head.eval()
    t, c = torch.zeros(2, 64, 128), torch.zeros(2, 64, 3)
    p, pn = torch.zeros(2, 2048, 3), torch.zeros(2, 2048, k, 3)
    torch.onnx.export(
        head, (t, c, p, pn), path, input_names=["tokens", "centres", "points", "point_neighbours"],
        output_names=["restored"], opset_version=17, dynamo=False,
        dynamic_axes={x: {0: "batch"} for x in ["tokens", "centres", "points", "point_neighbours", "restored"]},
    )
    m = onnx.load(path)
    out = m.graph.output[0].type.tensor_type.shape.dim
    for i, v in [(1, 2048), (2, 3)]:
        out[i].Clear()
        out[i].dim_value = v
    onnx.save(m, path)


def check(base_path, out_path, head, val, k):
    """The merged model: mu and sigma the base's exactly, restored the trained head's."""
    b, m = ort.InferenceSession(base_path), ort.InferenceSession(out_path)
    p = val["points"][:4]
    c, n, _ = patchify(p, 64, 32)
    pn = point_neighbours(p, k)
    mu0, s0, _ = b.run(None, {"centres": c.numpy(), "neighbourhoods": n.numpy()})
    mu1, s1, r1 = m.run(None, {"centres": c.numpy(), "neighbourhoods": n.numpy(), "points": p.numpy(),
                               "point_neighbours": pn.numpy()})
    with torch.no_grad():
        r = head(val["tokens"][:4], val["centres"][:4], p, pn).numpy()
    diff = float(np.abs(r - r1).max())
    print(f"merged: mu equal {np.array_equal(mu0, mu1)}, sigma equal {np.array_equal(s0, s1)}, "
          f"restored max |diff| vs torch {diff:.2e}", flush=True)
    if not (np.array_equal(mu0, mu1) and np.array_equal(s0, s1) and diff < 1e-4):
        raise SystemExit("the merged model does not reproduce the base and the head")


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--base", required=True, help="the stage-2 DAE (contract v1)")
    ap.add_argument("--train", required=True)
    ap.add_argument("--val", required=True)
    ap.add_argument("--out", required=True)
    ap.add_argument("--k", type=int, default=16)
    ap.add_argument("--dense", type=int, default=4096, help="dense target points used in training")
    ap.add_argument("--batch", type=int, default=16)
    ap.add_argument("--queries", type=int, default=1024, help="query points per chamfer direction")
    ap.add_argument("--lr", type=float, default=1e-3)
    ap.add_argument("--minutes", type=float, default=20)
    ap.add_argument("--max-steps", type=int, default=100000)
    ap.add_argument("--eval-every", type=int, default=250)
    ap.add_argument("--val-limit", type=int, default=300)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--reexport", metavar="MERGED",
                    help="no training: take the head's weights from this merged file and export "
                         "them again with this code's graph (the card is the file's own)")
    args = ap.parse_args()
    torch.manual_seed(args.seed)
    torch.set_num_threads(args.threads)

    t0 = time.time()
    tr = prepare(args.train, args.base, args.dense, None, args.threads, args.k)
    val = prepare(args.val, args.base, 8192, args.val_limit, args.threads, args.k)
    print(f"data: {len(tr['points'])} train, {len(val['points'])} val plausible samples "
          f"({time.time() - t0:.0f} s)", flush=True)
    head = PointHead()
    print("parameters", sum(p.numel() for p in head.parameters()), flush=True)
    if args.reexport:
        load_from_onnx(head, args.reexport)
        meta = {p.key: p.value for p in onnx.load(args.reexport).metadata_props}
        card = json.loads(meta["tosc.training"])["point_head"]
        card["reexported"] = "weights from the merged file, graph from this code"
        print("re-export:", evaluate(head, val, args.k), flush=True)
        finish(head, args, card, val)
        return
    opt = torch.optim.AdamW(head.parameters(), lr=args.lr, weight_decay=1e-4)
    history = [dict(step=0, **evaluate(head, val, args.k))]
    print(history[-1], flush=True)
    best = (history[-1]["closer"] - history[-1]["ratio"], {k: v.clone() for k, v in head.state_dict().items()}, 0)
    gen = torch.Generator().manual_seed(args.seed)
    budget = args.minutes * 60
    t_start, step = time.time(), 0
    n = len(tr["points"])
    while step < args.max_steps and time.time() - t_start < budget:
        frac = min((time.time() - t_start) / budget, 1.0)
        for grp in opt.param_groups:
            grp["lr"] = args.lr * (min(1.0, (step + 1) / 100)) * 0.5 * (1 + math.cos(math.pi * frac))
        idx = torch.randint(0, n, (args.batch,), generator=gen)
        p = tr["points"][idx]
        rest = head(tr["tokens"][idx], tr["centres"][idx], p, gather_neighbours(p, tr["knn"][idx]))
        # Half the query points per direction, exact neighbours: unbiased, half the cost.
        d1, d2 = nearest_pairs(rest, tr["dense"][idx], args.queries, gen)
        loss = ((d1**2).sum(-1).mean(1) + (d2**2).sum(-1).mean(1)).mean() * 1e3
        opt.zero_grad()
        loss.backward()
        opt.step()
        step += 1
        if step % 50 == 0:
            print(f"step {step} loss {loss.item():.4f} ({time.time() - t_start:.0f} s)", flush=True)
        if step % args.eval_every == 0:
            history.append(dict(step=step, **evaluate(head, val, args.k)))
            print(history[-1], flush=True)
            h = history[-1]
            if h["closer"] - h["ratio"] > best[0]:
                best = (h["closer"] - h["ratio"], {k: v.clone() for k, v in head.state_dict().items()}, step)
    history.append(dict(step=step, **evaluate(head, val, args.k)))
    print(history[-1], flush=True)
    h = history[-1]
    if h["closer"] - h["ratio"] > best[0]:
        best = (h["closer"] - h["ratio"], {k: v.clone() for k, v in head.state_dict().items()}, step)
    head.load_state_dict(best[1])
    card = dict(args=portable(vars(args)), steps=step, exported_step=best[2],
                minutes=round((time.time() - t_start) / 60, 1), history=history,
                parameters=sum(p.numel() for p in head.parameters()))
    finish(head, args, card, val)


def finish(head, args, card, val):
    """Exports the head, merges it into the base and checks the merged file."""
    head_path = args.out + ".head.onnx"
    export_head(head, head_path, args.k)
    out_tmp = args.out + ".merged.onnx"
    merge(args.base, head_path, out_tmp, args.k, card)
    check(args.base, out_tmp, head, val, args.k)
    os.replace(out_tmp, args.out)
    os.remove(head_path)
    with open(os.path.splitext(args.out)[0] + ".point_head.json", "w") as f:
        json.dump(card, f, indent=1)
    print("exported", args.out, os.path.getsize(args.out), "bytes", flush=True)


if __name__ == "__main__":
    main()
