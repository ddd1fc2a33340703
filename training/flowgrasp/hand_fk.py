"""Differentiable Shadow-hand forward kinematics in PyTorch, from the JSON that
`tosc hand --kinematics OUT.json` writes (docs/hands.md, "Kinematics export").

Used only by the training guidance (penetration, self-penetration, task contact); the Rust
side (src/hand/) is the reference, and the export's test checks the JSON against it.
"""

import json

import torch


def rot6d_to_matrix(r):
    """(B, 6) -> (B, 3, 3): the 6D vector is the first two columns (src/hand/rotation.rs)."""
    a1, a2 = r[:, 0:3], r[:, 3:6]
    b1 = a1 / (a1.norm(dim=-1, keepdim=True) + 1e-8)
    b2 = a2 - (b1 * a2).sum(-1, keepdim=True) * b1
    b2 = b2 / (b2.norm(dim=-1, keepdim=True) + 1e-8)
    b3 = torch.cross(b1, b2, dim=-1)
    return torch.stack([b1, b2, b3], dim=-1)


def axis_angle(axis, q):
    """Rodrigues: unit axis (3,), angles (B,) -> (B, 3, 3)."""
    k = axis / axis.norm()
    kx = torch.tensor([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    s, c = torch.sin(q)[:, None, None], torch.cos(q)[:, None, None]
    eye = torch.eye(3).expand(q.shape[0], 3, 3)
    return eye + s * kx + (1 - c) * (kx @ kx)


class HandFk:
    """FK of a palm-rooted hand: vector (B, 31) physical -> posed points (B, P, 3)."""

    def __init__(self, path):
        with open(path) as f:
            k = json.load(f)
        self.k = k
        links = k["links"]
        self.n_links = len(links)
        self.root = k["root"]
        self.joints = []
        for j in k["joints"]:
            o = torch.tensor(j["origin"], dtype=torch.float32).reshape(4, 4)
            self.joints.append((j["parent"], j["child"], o, torch.tensor(j["axis"], dtype=torch.float32),
                                j.get("index"), j["type"]))
        pts, nrm, owner, contact = [], [], [], []
        for li, l in enumerate(links):
            p = torch.tensor(l["points"], dtype=torch.float32).reshape(-1, 3)
            pts.append(p)
            nrm.append(torch.tensor(l["normals"], dtype=torch.float32).reshape(-1, 3))
            owner += [li] * p.shape[0]
            base = sum(x.shape[0] for x in pts[:-1])
            contact += [base + c for c in l.get("contact", [])]
        self.points = torch.cat(pts)  # (P, 3) local
        self.normals = torch.cat(nrm)
        self.owner = torch.tensor(owner)
        self.contact = torch.tensor(contact, dtype=torch.long)
        adj = torch.eye(self.n_links, dtype=torch.bool)
        for a, b in k["adjacent"]:
            adj[a, b] = adj[b, a] = True
        # Point pairs that may not come closer than the margin: different, non-adjacent links.
        self.far_pairs = ~adj[self.owner][:, self.owner]

    def link_frames(self, x):
        """x (B, 31) physical -> rotations (L, B, 3, 3) and translations (L, B, 3)."""
        b = x.shape[0]
        rot = [None] * self.n_links
        tra = [None] * self.n_links
        rot[self.root] = rot6d_to_matrix(x[:, 3:9])
        tra[self.root] = x[:, 0:3]
        for parent, child, o, axis, index, kind in self.joints:
            r = o[:3, :3].expand(b, 3, 3)
            t = o[:3, 3].expand(b, 3)
            if kind == "revolute" and index is not None:
                r = r @ axis_angle(axis, x[:, index])
            rot[child] = rot[parent] @ r
            tra[child] = tra[parent] + (rot[parent] @ t.unsqueeze(-1)).squeeze(-1)
        return rot, tra

    def surface(self, x):
        """Posed points and normals (B, P, 3) in the object frame."""
        rot, tra = self.link_frames(x)
        r = torch.stack(rot)[self.owner]  # (P, B, 3, 3)
        t = torch.stack(tra)[self.owner]  # (P, B, 3)
        p = (r @ self.points[:, None, :, None]).squeeze(-1) + t
        n = (r @ self.normals[:, None, :, None]).squeeze(-1)
        return p.transpose(0, 1), n.transpose(0, 1)
