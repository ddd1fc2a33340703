"""Trains the DAE on data from `tosc dataset dae` and exports assets/models/dae.onnx.

    python training/dae/train.py --train DATA/train --val DATA/val --out assets/models/dae.onnx

Losses (paper §TOSC Selection and Restoration): L = L_KL(pos) + L_KL(neg) + w_r L_restore
+ w_m L_mask. Plausible posteriors are pulled to N(0, 1), implausible ones to N(1, 1), so
the score s = sigmoid(KL(d||N(1,1)) - KL(d||N(0,1))) = sigmoid(sum_j (1/2 - mu_j)) is high
for plausible shapes (Eq. 7). L_restore is the chamfer distance (l1 form plus `--w-l2` times
the squared l2 form that tests/dae_quality.rs measures, full clouds, normalised units) to the
clean shape; sabotaged samples count with weight `--neg-restore`. The decoder is residual
(model.py): it corrects the candidate's own patch points. L_mask is
the MSE between the features of the visible tokens with ~40 % of the tokens masked (never
the task-segment ones) and their features on the full input (stop-gradient), plausible
samples only.

Validation (every `--eval-every` steps and at the end) logs the AUROC, the mean CD-l1, and
for plausible samples the share whose restored cloud is closer (CD-l2) to the clean shape
than the candidate itself, and the mean ratio CD-l2(restored) / CD-l2(candidate): the two
bars of tests/dae_quality.rs. The exported model is the best validated state by AUROC +
share.
"""

import argparse
import json
import math
import os
import sys
import time

import numpy as np
import torch

sys.path.insert(0, os.path.dirname(__file__))
from model import Dae, patchify  # noqa: E402
sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
from portable import portable  # noqa: E402

MODEL_VERSION = "1"


def normalise(inp, tgt):
    """Bounding-box centre and largest radius of the candidate (as src/models/dae.rs)."""
    lo, hi = inp.min(1, keepdims=True), inp.max(1, keepdims=True)
    c = 0.5 * (lo + hi)
    r = np.linalg.norm(inp - c, axis=-1).max(1)[:, None, None]
    r = np.maximum(r, 1e-6)
    return (inp - c) / r, (tgt - c) / r


def load(d, n_groups, group_size, limit=None):
    """The set in folder d, normalised and patchified (cached beside it as .pt)."""
    cache = os.path.join(d, f"patches-{n_groups}x{group_size}-{limit or 'all'}.pt")
    if os.path.exists(cache):
        return torch.load(cache)
    data = _load(d, n_groups, group_size, limit)
    try:
        torch.save(data, cache)
    except OSError:
        pass  # a read-only data folder: patchify again next time
    return data


def _load(d, n_groups, group_size, limit=None):
    inp = np.load(os.path.join(d, "input.npy"))
    tgt = np.load(os.path.join(d, "target.npy"))
    task = np.load(os.path.join(d, "task.npy"))
    pl = np.load(os.path.join(d, "plausible.npy"))
    if limit:
        inp, tgt, task, pl = inp[:limit], tgt[:limit], task[:limit], pl[:limit]
    inp, tgt = normalise(inp.astype(np.float32), tgt.astype(np.float32))
    inp, tgt = torch.from_numpy(inp), torch.from_numpy(tgt)
    cs, ns, ts = [], [], []
    task_t = torch.from_numpy(task.astype(np.float32))
    for i in range(0, len(inp), 256):
        c, n, knn = patchify(inp[i : i + 256], n_groups, group_size)
        t = task_t[i : i + 256]
        b = t.shape[0]
        pt = t[torch.arange(b).view(b, 1, 1), knn].mean(-1)  # task share per patch
        cs.append(c), ns.append(n), ts.append(pt > 0.25)
    return dict(
        centres=torch.cat(cs), neigh=torch.cat(ns), task=torch.cat(ts),
        input=inp, target=tgt, plausible=torch.from_numpy(pl.astype(np.float32)),
    )


def nearest(q, db, chunk=4):
    """Index in db (B, M, 3) of each query's (B, N, 3) nearest point, without gradient.

    |y|^2 - 2 x.y by batched matmul, a few samples at a time so the (N, M) block stays in
    cache (the argmin dominates a training step)."""
    out = []
    with torch.no_grad():
        for i in range(0, q.shape[0], chunk):
            x, y = q[i : i + chunk], db[i : i + chunk]
            d = torch.baddbmm((y * y).sum(-1).unsqueeze(1), x, y.transpose(1, 2), alpha=-2)
            out.append(d.argmin(2))
    return torch.cat(out)


def nearest_pairs(a, b, queries=None, gen=None):
    """Differences a->B and b->A to the nearest points (pairs found without gradient).

    With `queries` < N each direction uses a random subset of its query points against the
    whole other cloud: the means stay unbiased and the neighbours exact, at a fraction of
    the cost."""
    qa, qb = a, b
    if queries is not None and queries < a.shape[1]:
        qa = a[:, torch.randperm(a.shape[1], generator=gen)[:queries]]
    if queries is not None and queries < b.shape[1]:
        qb = b[:, torch.randperm(b.shape[1], generator=gen)[:queries]]
    bb = torch.arange(a.shape[0])[:, None]
    return qa - b[bb, nearest(qa, b)], qb - a[bb, nearest(qb, a)]


def chamfer_l2(a, b, queries=None, gen=None):
    """Symmetric mean squared nearest distance per sample (CD-l2, as the tests measure)."""
    d1, d2 = nearest_pairs(a, b, queries, gen)
    return (d1**2).sum(-1).mean(1) + (d2**2).sum(-1).mean(1)


def chamfer_l1(a, b, queries=None, gen=None):
    """Symmetric mean nearest distance per sample."""
    d1, d2 = nearest_pairs(a, b, queries, gen)
    return 0.5 * (d1.norm(dim=-1).mean(1) + d2.norm(dim=-1).mean(1))


def chamfer_l1_l2(a, b, queries=None, gen=None):
    """(CD-l1, CD-l2) per sample from one neighbour search."""
    d1, d2 = nearest_pairs(a, b, queries, gen)
    l1 = 0.5 * (d1.norm(dim=-1).mean(1) + d2.norm(dim=-1).mean(1))
    return l1, (d1**2).sum(-1).mean(1) + (d2**2).sum(-1).mean(1)


def kl_to(mu, log_sigma, m):
    """KL(N(mu, sigma) || N(m, 1)) per sample, averaged over the latent dimensions."""
    return 0.5 * (torch.exp(2 * log_sigma) + (mu - m) ** 2 - 1 - 2 * log_sigma).mean(1)


def auroc(scores, labels):
    order = np.argsort(scores)
    ranks = np.empty(len(scores))
    ranks[order] = np.arange(1, len(scores) + 1)
    pos = labels == 1
    n_pos, n_neg = pos.sum(), (~pos).sum()
    return (ranks[pos].sum() - n_pos * (n_pos + 1) / 2) / max(n_pos * n_neg, 1)


def evaluate(model, data, bs=64):
    model.eval()
    logits, cds, l2_rest = [], [], []
    if "cd_candidate" not in data:  # a constant of the set: computed once
        data["cd_candidate"] = torch.cat([
            chamfer_l2(data["input"][i : i + bs], data["target"][i : i + bs])
            for i in range(0, len(data["input"]), bs)])
    with torch.no_grad():
        for i in range(0, len(data["centres"]), bs):
            c, n = data["centres"][i : i + bs], data["neigh"][i : i + bs]
            tgt = data["target"][i : i + bs]
            mu, _, rest = model(c, n)
            logits.append((0.5 - mu).sum(1))
            l1, l2 = chamfer_l1_l2(rest, tgt)
            cds.append(l1)
            l2_rest.append(l2)
    model.train()
    logit = torch.cat(logits).numpy()
    cd = torch.cat(cds).numpy()
    ratio = (torch.cat(l2_rest) / data["cd_candidate"]).numpy()
    lab = data["plausible"].numpy()
    pos = lab == 1
    return dict(
        auroc=float(auroc(logit, lab)), cd_pos=float(cd[pos].mean()), cd_neg=float(cd[~pos].mean()),
        closer=float((ratio[pos] < 1).mean()), ratio=float(ratio[pos].mean()),
    )


def validate(model, val, epoch, step, t_train, history, best):
    """Logs one validation; returns the best (score, state) so far, score = AUROC + share."""
    ev = evaluate(model, val)
    ev.update(epoch=round(epoch, 3), step=step, minutes=(time.time() - t_train) / 60)
    history.append(ev)
    print("val", json.dumps(ev), flush=True)
    score = ev["auroc"] + ev["closer"]
    if best is None or score > best[0]:
        best = (score, {k: v.clone() for k, v in model.state_dict().items()})
    return best


def export(model, path, args, card):
    model.eval()
    g, k = args.n_groups, args.group_size
    c = torch.zeros(2, g, 3)
    n = torch.zeros(2, g, k, 3)
    torch.onnx.export(
        model, (c, n), path, input_names=["centres", "neighbourhoods"],
        output_names=["mu", "sigma", "restored"], opset_version=17, dynamo=False,
        dynamic_axes={"centres": {0: "batch"}, "neighbourhoods": {0: "batch"}, "mu": {0: "batch"},
                      "sigma": {0: "batch"}, "restored": {0: "batch"}},
    )
    import onnx

    m = onnx.load(path)
    meta = {
        "tosc.model": "dae", "tosc.version": MODEL_VERSION, "tosc.n_groups": str(g),
        "tosc.group_size": str(k), "tosc.latent_dim": str(args.latent),
        "tosc.n_points": "2048", "tosc.restored_points": str(g * k),
        "tosc.normalisation": "bbox_centre_max_radius",
        "tosc.training": json.dumps(card, sort_keys=True),
    }
    # The tracer leaves the restored cloud's size symbolic; the contract fixes it.
    out = {o.name: o for o in m.graph.output}["restored"]
    dims = out.type.tensor_type.shape.dim
    dims[1].Clear()
    dims[1].dim_value = g * k
    dims[2].Clear()
    dims[2].dim_value = 3
    del m.metadata_props[:]
    for key, v in meta.items():
        p = m.metadata_props.add()
        p.key, p.value = key, v
    onnx.save(m, path)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--train", required=True)
    ap.add_argument("--val", required=True)
    ap.add_argument("--out", required=True)
    ap.add_argument("--epochs", type=int, default=12)
    ap.add_argument("--minutes", type=float, default=35.0, help="stop training after this wall time")
    ap.add_argument("--batch", type=int, default=32)
    ap.add_argument("--lr", type=float, default=5e-4)
    ap.add_argument("--wd", type=float, default=0.05)
    ap.add_argument("--n-groups", type=int, default=64)
    ap.add_argument("--group-size", type=int, default=32)
    ap.add_argument("--latent", type=int, default=16)
    ap.add_argument("--mask-ratio", type=float, default=0.4)
    ap.add_argument("--w-restore", type=float, default=20.0)
    ap.add_argument("--w-mask", type=float, default=1.0)
    ap.add_argument("--neg-restore", type=float, default=0.1)
    ap.add_argument("--init", help="start from this state dict (.pt), e.g. to fine-tune; tensors that do not fit stay new")
    ap.add_argument("--head", choices=["residual", "centre"], default="residual",
                    help="restoration head: corrections to the patch points, or the first release's offsets from the centre")
    ap.add_argument("--warmup", type=int, default=200, help="linear learning-rate warm-up steps")
    ap.add_argument("--val-limit", type=int, help="validate on the first this many samples")
    ap.add_argument("--w-l2", type=float, default=20.0, help="weight of CD-l2 added to CD-l1 in L_restore")
    ap.add_argument("--chamfer-points", type=int, default=1024,
                    help="query points per direction in the training chamfer (random subset; neighbours among all points)")
    ap.add_argument("--eval-every", type=int, default=250, help="validate every this many steps")
    ap.add_argument("--eval-only", action="store_true",
                    help="validate the --init model on --val (printed) and stop: the figures before a fine-tune")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    torch.manual_seed(args.seed)
    t0 = time.time()
    val = load(args.val, args.n_groups, args.group_size, args.val_limit)
    if args.eval_only:
        train = {"centres": []}
    else:
        train = load(args.train, args.n_groups, args.group_size)
    print(f"data: {len(train['centres'])} train, {len(val['centres'])} val, {time.time() - t0:.0f} s", flush=True)
    model = Dae(args.n_groups, args.group_size, latent=args.latent, head=args.head)
    if args.init:
        # Everything that fits (a "centre"-head checkpoint gives all but the new head).
        own = model.state_dict()
        init = {k: v for k, v in torch.load(args.init).items() if k in own and own[k].shape == v.shape}
        model.load_state_dict(init, strict=False)
        print(f"init from {args.init}: {len(init)} of {len(own)} tensors", flush=True)
    if args.eval_only:
        print("val", json.dumps(evaluate(model, val)), flush=True)
        return
    n_params = sum(p.numel() for p in model.parameters())
    print(f"parameters: {n_params}", flush=True)
    opt = torch.optim.AdamW(model.parameters(), lr=args.lr, weight_decay=args.wd)
    n = len(train["centres"])
    steps_per_epoch = n // args.batch
    total = steps_per_epoch * args.epochs
    step, epoch, t_train = 0, 0, time.time()

    def progress(s):
        # Cosine decay over whichever budget runs out first: the epochs or the wall time.
        return min(max(s / total, (time.time() - t_train) / (args.minutes * 60)), 1.0)

    sched = torch.optim.lr_scheduler.LambdaLR(
        opt, lambda s: min(1.0, (s + 1) / args.warmup) * (0.02 + 0.98 * 0.5 * (1 + math.cos(math.pi * progress(s)))))
    gen = torch.Generator().manual_seed(args.seed)
    history = []
    best = None
    while epoch < args.epochs and (time.time() - t_train) < args.minutes * 60:
        perm = torch.randperm(n, generator=gen)
        acc = np.zeros(4)
        for bi in range(steps_per_epoch):
            if (time.time() - t_train) > args.minutes * 60:
                break
            idx = perm[bi * args.batch : (bi + 1) * args.batch]
            c, nb = train["centres"][idx], train["neigh"][idx]
            pl = train["plausible"][idx]
            emb = model.embed(c, nb)
            tokens, l_can = model.encode(emb)
            mu, log_sigma = model.heads(l_can)
            restored = model.decode(tokens, c, nb, mu)
            l_pos = (kl_to(mu, log_sigma, 0.0) * pl).sum() / pl.sum().clamp(min=1)
            l_neg = (kl_to(mu, log_sigma, 1.0) * (1 - pl)).sum() / (1 - pl).sum().clamp(min=1)
            w = pl + args.neg_restore * (1 - pl)
            # Random query subsets, neighbours among all points of the other cloud: exact
            # nearest distances (evening out the density needs them), half the cost.
            l1, l2 = chamfer_l1_l2(restored, train["target"][idx], args.chamfer_points, gen)
            # CD-l2 (what the test measures) on plausible samples only: on sabotaged ones the
            # removed segment and scattered patches are far away, and squared distances would
            # let them dominate the shared decoder.
            cd = l1 + args.w_l2 * l2 * pl
            l_rest = (cd * w).sum() / w.sum()
            # Token masking on plausible samples, sparing task-segment patches.
            task = train["task"][idx]
            r = torch.rand(task.shape, generator=gen)
            masked = (r < args.mask_ratio) & ~task & (pl[:, None] > 0.5)
            key_bias = masked.float() * -1e4
            vis_tokens, _ = model.encode(emb, key_bias)
            vis = (~masked).float() * pl[:, None]
            l_mask = (((vis_tokens - tokens.detach()) ** 2).mean(-1) * vis).sum() / vis.sum().clamp(min=1)
            loss = l_pos + l_neg + args.w_restore * l_rest + args.w_mask * l_mask
            opt.zero_grad()
            loss.backward()
            torch.nn.utils.clip_grad_norm_(model.parameters(), 1.0)
            opt.step()
            sched.step()
            step += 1
            acc += [l_pos.item(), l_neg.item(), l_rest.item(), l_mask.item()]
            if step % 50 == 0:
                a = acc / 50
                acc[:] = 0
                print(f"step {step} ep {epoch} kl+ {a[0]:.3f} kl- {a[1]:.3f} cd {a[2]:.4f} mask {a[3]:.4f} "
                      f"lr {sched.get_last_lr()[0]:.2e} {time.time() - t_train:.0f}s", flush=True)
            if step % args.eval_every == 0:
                best = validate(model, val, epoch + bi / steps_per_epoch, step, t_train, history, best)
        epoch += 1
    if not history or history[-1]["step"] != step:
        best = validate(model, val, epoch, step, t_train, history, best)
    model.load_state_dict(best[1])
    card = dict(args=portable(vars(args)), parameters=n_params, history=history, train_samples=n)
    torch.save(model.state_dict(), os.path.splitext(args.out)[0] + ".pt")
    export(model, args.out, args, card)
    with open(os.path.splitext(args.out)[0] + ".train.json", "w") as f:
        json.dump(card, f, indent=1)
    print("exported", args.out, os.path.getsize(args.out), "bytes", flush=True)


if __name__ == "__main__":
    main()
