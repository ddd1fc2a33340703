"""Trains FlowGrasp on the synthesiser's grasps (`tosc dataset grasps`) and exports the
encoder + velocity ONNX pair (docs/models.md, "FlowGrasp").

    python training/flowgrasp/train.py --train DATA/train --val DATA/val \
        --kinematics DATA/shadow_kinematics.json --out assets/models [--guidance on|off]

Conditional flow matching (rectified flow): x_0 ~ N(0, I), x_1 a normalised grasp,
x_t = (1 - t) x_0 + t x_1, target velocity u = x_1 - x_0. With `--guidance on` the target is
corrected as in the paper, u* = u - alpha(t) grad_x sum_i w_i g_i(x_t), alpha(t) = 1 - t, with
g_i: penetration of the hand into the shape, self-penetration, and the distance of the
hand's contact candidates to the task region (`hand_fk.py` poses the hand). Unlike the
reference, the gradient is taken **per sample**: the energies are summed (not averaged) over
the batch, so each sample's gradient is its own and does not shrink with the batch size. Each
sample's correction is clipped to norm `--clip` (the energies are in metres; without the
clip a deeply penetrating noise sample would swamp u).

Augmentation: a random rotation about the vertical (y) axis of the shape and its grasps.
Validation: K grasps per held-out object with 10 Euler steps, scored with the same
(approximate, point-based) terms: mean penetration depth, contact share, task distance.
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
from export import export  # noqa: E402
from flownet import build, patchify  # noqa: E402
from hand_fk import HandFk  # noqa: E402
sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
from portable import portable  # noqa: E402

G, K = 64, 32


def load(d):
    a = {n: np.load(os.path.join(d, n + ".npy")) for n in ["points", "mask", "text", "grasps", "grasp_object"]}
    nrm = os.path.join(d, "normals.npy")
    a["normals"] = np.load(nrm) if os.path.exists(nrm) else None
    with open(os.path.join(d, "meta.json")) as f:
        a["meta"] = json.load(f)
    t = {k: torch.from_numpy(np.ascontiguousarray(v)) for k, v in a.items() if isinstance(v, np.ndarray)}
    t["points"] = t["points"].float()
    t["mask"] = t["mask"].float()
    t["text"] = t["text"].float()
    t["grasps"] = t["grasps"].float()
    t["grasp_object"] = t["grasp_object"].long()
    if a["normals"] is not None:
        t["normals"] = t["normals"].float()
    t["meta"] = a["meta"]
    with torch.no_grad():
        c, n, knn = patchify(t["points"], G, K)
    t["centres"], t["neigh"] = c, n
    t["pmask"] = torch.gather(t["mask"].unsqueeze(1).expand(-1, G, -1), 2, knn)
    return t


class Layout:
    def __init__(self, meta):
        self.lo = torch.tensor(meta["lower"], dtype=torch.float32)
        self.hi = torch.tensor(meta["upper"], dtype=torch.float32)

    def denorm(self, xn):
        return self.lo + (xn + 1) * 0.5 * (self.hi - self.lo)

    def norm(self, x):
        return (x - self.lo) / (self.hi - self.lo) * 2 - 1


def yaw(theta):
    c, s = torch.cos(theta), torch.sin(theta)
    z, o = torch.zeros_like(c), torch.ones_like(c)
    return torch.stack([torch.stack([c, z, s], -1), torch.stack([z, o, z], -1), torch.stack([-s, z, c], -1)], -2)


def rotate_grasps(x, r, lay):
    """Rotates physical grasps (B,31) by r (B,3,3) about the origin (the shape's centre)."""
    x = x.clone()
    x[:, 0:3] = (r @ x[:, 0:3, None]).squeeze(-1)
    x[:, 3:6] = (r @ x[:, 3:6, None]).squeeze(-1)
    x[:, 6:9] = (r @ x[:, 6:9, None]).squeeze(-1)
    return x


class Energy:
    """The guidance terms g_i per sample (metres), on subsampled points."""

    def __init__(self, fk, hand_points=128, obj_points=256, task_points=128, margin=0.01):
        self.fk = fk
        gen = torch.Generator().manual_seed(0)
        self.hidx = torch.randperm(fk.points.shape[0], generator=gen)[:hand_points]
        self.far = fk.far_pairs[self.hidx][:, self.hidx]
        # One FK pass poses the penetration samples and the contact candidates together.
        self.idx = torch.cat([self.hidx, fk.contact])
        self.obj_points, self.task_points, self.margin = obj_points, task_points, margin

    def terms(self, x, pts, nrm, mask):
        """x (B,31) physical; pts/nrm (B,N,3), mask (B,N) -> dict of (B,) energies."""
        hp, _ = self.fk.surface(x, self.idx)
        nh = self.hidx.shape[0]
        hsub, cp = hp[:, :nh], hp[:, nh:]
        b, n, _ = pts.shape
        sel = torch.randint(0, n, (self.obj_points,))
        o, on = pts[:, sel], nrm[:, sel]
        d = torch.cdist(hsub, o)  # (B, H, No)
        j = d.argmin(-1)
        near = torch.gather(o, 1, j.unsqueeze(-1).expand(-1, -1, 3))
        near_n = torch.gather(on, 1, j.unsqueeze(-1).expand(-1, -1, 3))
        signed = ((hsub - near) * near_n).sum(-1)
        pen = torch.relu(-signed)
        dd = torch.cdist(hsub, hsub)
        spen = (torch.relu(self.margin - dd) * self.far).sum((-1, -2)) * 0.5
        # Task contact: each contact candidate's distance to the nearest task point.
        w = mask + 1e-3  # rows without a task region fall back to the whole shape
        tsel = torch.multinomial(w, self.task_points, replacement=True)
        tp = torch.gather(pts, 1, tsel.unsqueeze(-1).expand(-1, -1, 3))
        task = torch.cdist(cp, tp).min(-1).values
        return {"pen": pen.sum(-1), "pen_max": pen.max(-1).values, "spen": spen, "task": task.mean(-1),
                "contact": (signed < 0.005).any(-1).float()}


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--train", required=True)
    ap.add_argument("--val", required=True)
    ap.add_argument("--kinematics", required=True)
    ap.add_argument("--out", required=True)
    ap.add_argument("--guidance", choices=["on", "off"], default="on")
    ap.add_argument("--minutes", type=float, default=25)
    ap.add_argument("--max-steps", type=int, default=100000)
    ap.add_argument("--schedule", choices=["time", "steps"], default="time",
                    help="the cosine learning-rate decay runs over --minutes (time) or --max-steps (steps); "
                         "steps makes two runs comparable step for step on a busy machine")
    ap.add_argument("--objects", type=int, default=16, help="objects per batch")
    ap.add_argument("--per-object", type=int, default=8, help="grasps per object per batch")
    ap.add_argument("--lr", type=float, default=5e-4)
    ap.add_argument("--w-pen", type=float, default=1.0)
    ap.add_argument("--w-spen", type=float, default=0.3)
    ap.add_argument("--w-task", type=float, default=1.0)
    ap.add_argument("--clip", type=float, default=1.0)
    ap.add_argument("--eval-every", type=int, default=200)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--init", help="start from a state saved by an earlier run (its .pt)")
    a = ap.parse_args()
    torch.set_num_threads(a.threads)
    torch.manual_seed(a.seed)
    tr, va = load(a.train), load(a.val)
    lay = Layout(tr["meta"])
    fk = HandFk(a.kinematics)
    energy = Energy(fk)
    if tr.get("normals") is None:
        sys.exit("train data has no normals.npy: the guidance needs oriented points")
    enc, vel = build()
    if a.init:
        state = torch.load(a.init)
        enc.load_state_dict(state["encoder"])
        vel.load_state_dict(state["velocity"])
        print(f"init from {a.init}", flush=True)
    params = list(enc.parameters()) + list(vel.parameters())
    opt = torch.optim.AdamW(params, lr=a.lr, weight_decay=1e-4)
    n_params = sum(p.numel() for p in params)
    by_obj = {}
    for i, o in enumerate(tr["grasp_object"].tolist()):
        by_obj.setdefault(o, []).append(i)
    objs = torch.tensor(sorted(by_obj))
    lists = {o: torch.tensor(v) for o, v in by_obj.items()}
    print(f"{len(objs)} objects, {tr['grasps'].shape[0]} grasps, {n_params} parameters", flush=True)
    history = []
    t0 = time.time()
    step = 0
    budget = a.minutes * 60
    while step < a.max_steps and time.time() - t0 < budget:
        frac = (time.time() - t0) / budget if a.schedule == "time" else step / a.max_steps
        for gr in opt.param_groups:
            gr["lr"] = a.lr * min(1.0, (step + 1) / 100) * 0.5 * (1 + math.cos(math.pi * min(frac, 1.0)))
        ob = objs[torch.randint(0, len(objs), (a.objects,))]
        gi = torch.stack([lists[int(o)][torch.randint(0, len(lists[int(o)]), (a.per_object,))] for o in ob]).reshape(-1)
        theta = torch.rand(a.objects) * 2 * math.pi
        r = yaw(theta)
        c = (r.unsqueeze(1) @ tr["centres"][ob].unsqueeze(-1)).squeeze(-1)
        nb = (r[:, None, None] @ tr["neigh"][ob].unsqueeze(-1)).squeeze(-1)
        cond = enc(c, nb, tr["pmask"][ob], tr["text"][ob]).repeat_interleave(a.per_object, 0)
        rr = r.repeat_interleave(a.per_object, 0)
        x1 = lay.norm(rotate_grasps(lay.denorm(tr["grasps"][gi]), rr, lay)).clamp(-1.5, 1.5)
        x0 = torch.randn_like(x1)
        t = torch.rand(x1.shape[0], 1)
        xt = (1 - t) * x0 + t * x1
        u = x1 - x0
        logs = {}
        if a.guidance == "on":
            xg = xt.detach().requires_grad_(True)
            pts = (rr.unsqueeze(1) @ tr["points"][ob].repeat_interleave(a.per_object, 0).unsqueeze(-1)).squeeze(-1)
            nrm = (rr.unsqueeze(1) @ tr["normals"][ob].repeat_interleave(a.per_object, 0).unsqueeze(-1)).squeeze(-1)
            e = energy.terms(lay.denorm(xg), pts, nrm, tr["mask"][ob].repeat_interleave(a.per_object, 0))
            total = (a.w_pen * e["pen"] + a.w_spen * e["spen"] + a.w_task * e["task"]).sum()
            (grad,) = torch.autograd.grad(total, xg)
            gn = grad.norm(dim=-1, keepdim=True)
            grad = grad * torch.clamp(a.clip / (gn + 1e-9), max=1.0)
            u = u - (1 - t) * grad
            logs["grad"] = float(gn.mean())
        v = vel(xt, t, cond)
        loss = ((v - u) ** 2).mean()
        opt.zero_grad()
        loss.backward()
        torch.nn.utils.clip_grad_norm_(params, 1.0)
        opt.step()
        step += 1
        if step % 50 == 0:
            print(f"step {step} loss {loss.item():.4f} {logs} {time.time() - t0:.0f}s", flush=True)
        if step % a.eval_every == 0:
            history.append({"step": step, "loss": loss.item(), **validate(enc, vel, va, lay, energy)})
            print(history[-1], flush=True)
    final = validate(enc, vel, va, lay, energy)
    history.append({"step": step, "loss": loss.item(), **final})
    print(final, flush=True)
    card = {"args": portable(vars(a)), "parameters": n_params, "steps": step, "minutes": (time.time() - t0) / 60,
            "train_objects": len(objs), "train_grasps": int(tr["grasps"].shape[0]), "history": history}
    suffix = "" if a.guidance == "on" else "_noguide"
    out = a.out if a.guidance == "on" else os.path.join(a.out, "flowgrasp_noguide")
    paths = export(enc, vel, out, a.guidance, card)
    torch.save({"encoder": enc.state_dict(), "velocity": vel.state_dict()},
               os.path.join(out, f"flowgrasp{suffix}.pt"))
    with open(os.path.join(out, f"flowgrasp{suffix}.train.json"), "w") as f:
        json.dump(card, f, indent=1, sort_keys=True)
    print(paths)


@torch.no_grad()
def validate(enc, vel, va, lay, energy, k=20, steps=10, max_objects=24):
    enc.eval()
    vel.eval()
    n = min(max_objects, va["points"].shape[0])
    pens, conts, tasks = [], [], []
    gen = torch.Generator().manual_seed(1)
    for o in range(n):
        cond = enc(va["centres"][o:o + 1], va["neigh"][o:o + 1], va["pmask"][o:o + 1], va["text"][o:o + 1])
        cond = cond.expand(k, -1)
        x = torch.randn(k, 31, generator=gen)
        for s in range(steps):
            t = torch.full((k, 1), s / steps)
            x = x + vel(x, t, cond) / steps
        e = energy.terms(lay.denorm(x), va["points"][o:o + 1].expand(k, -1, -1),
                         va["normals"][o:o + 1].expand(k, -1, -1), va["mask"][o:o + 1].expand(k, -1))
        pens.append(e["pen_max"].mean())
        conts.append(e["contact"].mean())
        tasks.append(e["task"].mean())
    enc.train()
    vel.train()
    return {"val_pen_depth_cm": float(torch.stack(pens).mean()) * 100,
            "val_contact": float(torch.stack(conts).mean()),
            "val_task_dist_cm": float(torch.stack(tasks).mean()) * 100}


if __name__ == "__main__":
    main()
