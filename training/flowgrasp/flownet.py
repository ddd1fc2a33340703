"""FlowGrasp (paper §FlowGrasp): a conditional flow-matching model over grasp vectors.

Two networks, exported as two ONNX files (contract: docs/models.md, "FlowGrasp"):
- `Encoder`: the shape's FPS+KNN patches (metres, centred at the bounding-box centre), the
  task-region mask on the patch points and the task-text embedding -> one condition vector.
  Run once per object.
- `Velocity`: (x_t, t, cond) -> v, run once per ODE step for all K grasps in one batch. A
  small residual MLP whose layers are modulated by the condition and a sinusoidal time
  embedding (FiLM), so that 20 grasps x 10 Euler steps stay far below 50 ms.

Only MatMul/Gemm, LayerNormalization, Erf/Sigmoid, Sin/Cos and elementwise ops, so tract runs
both graphs.
"""

import math
import os
import sys

import torch
from torch import nn

sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "dae"))
from model import Block, patchify  # noqa: E402,F401  (the DAE's; patchify is src/models/patch.rs)

DIMS = 31
TEXT_DIM = 64


class PatchEncoder(nn.Module):
    """Mini-PointNet over (offset, mask) per patch point, plus the centre: one token per patch."""

    def __init__(self, dim: int):
        super().__init__()
        self.first = nn.Sequential(nn.Linear(4, 32), nn.GELU(), nn.Linear(32, 64))
        # Linear(cat(max, f)) written as two matmuls and a broadcast add: the same function,
        # but a graph tract's optimiser accepts (its declutter refuses the concat form).
        self.second_max = nn.Linear(64, dim, bias=False)
        self.second = nn.Linear(64, dim)
        self.centre = nn.Sequential(nn.Linear(4, dim), nn.GELU(), nn.Linear(dim, dim))

    def forward(self, centres, neigh, mask):  # (B,G,3) (B,G,K,3) (B,G,K)
        # Offsets are ~1-3 cm and centres ~10 cm: scale both to ~1.
        m = mask.unsqueeze(-1)
        f = self.first(torch.cat([neigh * 30.0, m], -1))
        g = f.max(dim=2, keepdim=True).values
        f = (self.second(f) + self.second_max(g)).max(dim=2).values
        frac = mask.mean(-1, keepdim=True)
        return f + self.centre(torch.cat([centres * 8.0, frac], -1))


class Encoder(nn.Module):
    def __init__(self, dim=128, heads=4, depth=2, cond_dim=256):
        super().__init__()
        self.patch = PatchEncoder(dim)
        self.blocks = nn.ModuleList([Block(dim, heads) for _ in range(depth)])
        self.norm = nn.LayerNorm(dim)
        # Text enters after pooling, as its own projection added to the condition.
        self.text = nn.Sequential(nn.Linear(TEXT_DIM, dim), nn.GELU(), nn.Linear(dim, cond_dim))
        self.out = nn.Sequential(nn.Linear(3 * dim, cond_dim), nn.GELU(), nn.Linear(cond_dim, cond_dim))
        self.cond_dim = cond_dim

    def forward(self, centres, neigh, mask, text):
        x = self.patch(centres, neigh, mask)
        for b in self.blocks:
            x = b(x)
        x = self.norm(x)
        # Mask-weighted pooling keeps where the task region is; max and mean keep the rest.
        w = mask.mean(-1)
        w = w / (w.sum(-1, keepdim=True) + 1e-6)
        task = (x * w.unsqueeze(-1)).sum(1)
        pooled = torch.cat([x.max(1).values, task, x.mean(1)], -1)
        return self.out(pooled) + self.text(text)


def time_embedding(t, dim=64):
    """Sinusoidal embedding of t in [0, 1] (B,1) -> (B, dim)."""
    half = dim // 2
    freqs = torch.exp(torch.arange(half, dtype=torch.float32) * (-math.log(1000.0) / (half - 1)))
    a = t * 1000.0 * freqs.unsqueeze(0) / 10.0
    return torch.cat([torch.sin(a), torch.cos(a)], -1)


class FilmBlock(nn.Module):
    def __init__(self, width: int, cdim: int):
        super().__init__()
        self.norm = nn.LayerNorm(width, elementwise_affine=False)
        self.film = nn.Linear(cdim, 2 * width)
        self.mlp = nn.Sequential(nn.Linear(width, width), nn.SiLU(), nn.Linear(width, width))
        nn.init.zeros_(self.mlp[-1].weight)
        nn.init.zeros_(self.mlp[-1].bias)

    def forward(self, h, c):
        scale, shift = self.film(c).chunk(2, -1)
        return h + self.mlp(self.norm(h) * (1 + scale) + shift)


class Velocity(nn.Module):
    def __init__(self, cond_dim=256, width=384, depth=4, tdim=64):
        super().__init__()
        self.tdim = tdim
        self.inp = nn.Linear(DIMS, width)
        self.cond = nn.Sequential(nn.Linear(cond_dim + tdim, width), nn.SiLU())
        self.blocks = nn.ModuleList([FilmBlock(width, width) for _ in range(depth)])
        self.out = nn.Sequential(nn.LayerNorm(width), nn.Linear(width, DIMS))

    def forward(self, x, t, cond):
        c = self.cond(torch.cat([cond, time_embedding(t, self.tdim)], -1))
        h = self.inp(x)
        for b in self.blocks:
            h = b(h, c)
        return self.out(h)


def build(cond_dim=256):
    enc = Encoder(cond_dim=cond_dim)
    return enc, Velocity(cond_dim=cond_dim)
