"""The 3D discriminative autoencoder (paper §TOSC Selection and Restoration).

Patches come in already grouped (FPS + KNN, centred; the Rust side does this at run time,
`patchify` below at training time). A mini-PointNet turns each patch into a token, a
Transformer encoder reads the tokens plus a learned [CLS] token, MLP heads map the [CLS]
output l_can to mu and sigma (Eq. 5), and a Transformer decoder turns the patch tokens plus a
token made from mu into the restored cloud: each patch token emits `group_size` points as
offsets from its centre, so the restored cloud has n_groups * group_size points.

Attention, LayerNorm and GELU are written out so the ONNX graph holds only MatMul, Softmax,
LayerNormalization, Erf and elementwise ops (all of which tract runs).
"""

import math

import torch
from torch import nn


def patchify(points: torch.Tensor, n_groups: int, group_size: int):
    """FPS (start at index 0) + KNN (the centre included), as src/models/patch.rs.

    points: (B, N, 3) -> centres (B, G, 3), neighbourhoods (B, G, K, 3) centred.
    """
    b, n, _ = points.shape
    idx = torch.zeros(b, n_groups, dtype=torch.long)
    dist = torch.full((b, n), float("inf"))
    far = torch.zeros(b, dtype=torch.long)
    ar = torch.arange(b)
    for i in range(n_groups):
        idx[:, i] = far
        c = points[ar, far].unsqueeze(1)
        d = ((points - c) ** 2).sum(-1)
        dist = torch.minimum(dist, d)
        far = dist.argmax(-1)
    centres = points[ar.unsqueeze(1), idx]
    d = torch.cdist(centres, points)
    knn = d.topk(group_size, dim=-1, largest=False).indices
    neigh = points[ar.view(b, 1, 1), knn] - centres.unsqueeze(2)
    return centres, neigh, knn


class Attention(nn.Module):
    def __init__(self, dim: int, heads: int):
        super().__init__()
        self.heads = heads
        self.qkv = nn.Linear(dim, 3 * dim)
        self.proj = nn.Linear(dim, dim)

    def forward(self, x, key_bias=None):
        b, t, d = x.shape
        h = self.heads
        qkv = self.qkv(x).reshape(b, t, 3, h, d // h).permute(2, 0, 3, 1, 4)
        q, k, v = qkv[0], qkv[1], qkv[2]
        att = torch.matmul(q, k.transpose(-1, -2)) * (1.0 / math.sqrt(d // h))
        if key_bias is not None:
            att = att + key_bias[:, None, None, :]
        att = att.softmax(-1)
        y = torch.matmul(att, v).transpose(1, 2).reshape(b, t, d)
        return self.proj(y)


class Block(nn.Module):
    """Pre-LN Transformer block."""

    def __init__(self, dim: int, heads: int, mlp: int = 2):
        super().__init__()
        self.n1 = nn.LayerNorm(dim)
        self.att = Attention(dim, heads)
        self.n2 = nn.LayerNorm(dim)
        self.mlp = nn.Sequential(nn.Linear(dim, mlp * dim), nn.GELU(), nn.Linear(mlp * dim, dim))

    def forward(self, x, key_bias=None):
        x = x + self.att(self.n1(x), key_bias)
        return x + self.mlp(self.n2(x))


class MiniPointNet(nn.Module):
    """Point-MAE's patch encoder, smaller: shared MLP, max-pool, concat, MLP, max-pool."""

    def __init__(self, dim: int):
        super().__init__()
        self.first = nn.Sequential(nn.Linear(3, 32), nn.GELU(), nn.Linear(32, 64))
        self.second = nn.Linear(128, dim)

    def forward(self, neigh):  # (B, G, K, 3)
        f = self.first(neigh)
        g = f.max(dim=2, keepdim=True).values
        # second(cat(g.expand, f)) as two matmuls and a broadcast add (W split by columns):
        # the same function, but a graph tract's optimiser accepts (it refuses the concat).
        w, h = self.second.weight, f.shape[-1]
        f = nn.functional.linear(f, w[:, h:], self.second.bias) + nn.functional.linear(g, w[:, :h])
        return f.max(dim=2).values  # (B, G, D)


class PointHead(nn.Module):
    """Per-point correction from the decoded patch token and where the point lies.

    Overlapping patches return some input points twice and miss others, so besides the
    point's local coordinates and KNN rank the head sees whether the point is "owned" by its
    patch (its own centre is its nearest centre) or a duplicate owned by a neighbour, the
    distance to the nearest other centre and the (soft) direction away from the other
    centres: what it needs to move duplicates into the gaps. The last layer starts at zero
    (identity)."""

    def __init__(self, dim: int, n_groups: int, group_size: int, hidden: int = 64):
        super().__init__()
        self.tok = nn.Linear(dim, hidden)
        self.pt = nn.Linear(9, hidden)
        self.rank = nn.Parameter(torch.zeros(1, 1, group_size, hidden))
        self.mlp = nn.Sequential(nn.GELU(), nn.Linear(hidden, hidden), nn.GELU(), nn.Linear(hidden, 3))
        nn.init.zeros_(self.mlp[-1].weight)
        nn.init.zeros_(self.mlp[-1].bias)
        # Added to a point's squared distance to its own centre so "other centres" excludes it.
        self.register_buffer("own", torch.eye(n_groups).view(1, n_groups, 1, n_groups) * 1e4, persistent=False)

    def features(self, centres, neigh):
        b, g, k, _ = neigh.shape
        p = (centres.unsqueeze(2) + neigh).reshape(b, g * k, 3)
        # Squared distances of every patch point to every centre, |p|^2 - 2 p.c + |c|^2.
        d2 = (p * p).sum(-1, keepdim=True) - 2 * torch.matmul(p, centres.transpose(1, 2))
        d2 = (d2 + (centres * centres).sum(-1).unsqueeze(1)).reshape(b, g, k, g).clamp(min=0)
        d_own = (neigh * neigh).sum(-1, keepdim=True)
        other = d2 + self.own
        d_other = other.min(-1, keepdim=True).values
        owned = torch.sigmoid((d_other - d_own) * 1e4)  # 1 when the own centre is nearest (no compare op: tract)
        # Away from the other centres, weighted by closeness (patch spacing ~0.2 units).
        w = torch.softmax(-other / 0.01, -1)
        away = p.reshape(b, g, k, 3) - torch.matmul(w, centres.unsqueeze(1))
        # Patch radii are ~0.1 normalised units: scale distances to ~1.
        return torch.cat([neigh * 10.0, away * 10.0, d_other.sqrt() * 10.0, d_own.sqrt() * 10.0, owned], -1)

    def forward(self, x, centres, neigh):  # (B, G, D), (B, G, 3), (B, G, K, 3) -> (B, G, K, 3)
        h = self.tok(x).unsqueeze(2) + self.pt(self.features(centres, neigh)) + self.rank
        # Scaled down to the size of the corrections (~0.01-0.05): Adam moves the last layer
        # by ~lr per weight whatever the gradient, which would otherwise jolt the points by
        # far more than the noise the head should remove.
        return self.mlp(h) * 0.05


class Dae(nn.Module):
    def __init__(self, n_groups=64, group_size=32, dim=128, heads=4, enc_depth=3, dec_depth=2, latent=16,
                 head="residual"):
        super().__init__()
        self.residual = head == "residual"
        self.n_groups, self.group_size, self.latent = n_groups, group_size, latent
        self.tokenizer = MiniPointNet(dim)
        self.pos = nn.Sequential(nn.Linear(3, 128), nn.GELU(), nn.Linear(128, dim))
        self.cls = nn.Parameter(torch.zeros(1, 1, dim))
        self.cls_pos = nn.Parameter(torch.randn(1, 1, dim) * 0.02)
        self.encoder = nn.ModuleList([Block(dim, heads) for _ in range(enc_depth)])
        self.enc_norm = nn.LayerNorm(dim)
        self.mu = nn.Sequential(nn.Linear(dim, dim), nn.GELU(), nn.Linear(dim, latent))
        self.log_sigma = nn.Sequential(nn.Linear(dim, dim), nn.GELU(), nn.Linear(dim, latent))
        self.from_latent = nn.Linear(latent, dim)
        self.dec_pos = nn.Sequential(nn.Linear(3, 128), nn.GELU(), nn.Linear(128, dim))
        self.decoder = nn.ModuleList([Block(dim, heads) for _ in range(dec_depth)])
        self.dec_norm = nn.LayerNorm(dim)
        # "centre": the first release's head (group_size points per patch as offsets from its
        # centre), kept to reproduce the first training stage (run.sh).
        self.head = PointHead(dim, n_groups, group_size) if self.residual else nn.Linear(dim, group_size * 3)

    def embed(self, centres, neigh):
        """Patch tokens plus positional embeddings (B, G, D)."""
        return self.tokenizer(neigh) + self.pos(centres)

    def encode(self, x, key_bias=None):
        """Token features (B, G, D) and l_can (B, D) from embedded tokens."""
        b = x.shape[0]
        cls = (self.cls + self.cls_pos).expand(b, -1, -1)
        x = torch.cat([cls, x], 1)
        if key_bias is not None:
            key_bias = torch.cat([torch.zeros(b, 1), key_bias], 1)
        for blk in self.encoder:
            x = blk(x, key_bias)
        x = self.enc_norm(x)
        return x[:, 1:], x[:, 0]

    def heads(self, l_can):
        return self.mu(l_can), self.log_sigma(l_can).clamp(-6.0, 3.0)

    def decode(self, tokens, centres, neigh, mu):
        b, g, _ = tokens.shape
        z = self.from_latent(mu).unsqueeze(1)
        x = torch.cat([z, tokens + self.dec_pos(centres)], 1)
        for blk in self.decoder:
            x = blk(x)
        x = self.dec_norm(x)[:, 1:]
        if not self.residual:
            off = self.head(x).reshape(b, g, self.group_size, 3)
            return (centres.unsqueeze(2) + off).reshape(b, g * self.group_size, 3)
        # Residual: the candidate's own patch points plus a learned correction.
        off = self.head(x, centres, neigh)
        return (centres.unsqueeze(2) + neigh + off).reshape(b, g * self.group_size, 3)

    def forward(self, centres, neigh):
        tokens, l_can = self.encode(self.embed(centres, neigh))
        mu, log_sigma = self.heads(l_can)
        restored = self.decode(tokens, centres, neigh, mu)
        return mu, log_sigma.exp(), restored
