"""ONNX export of a FlowGrasp encoder + velocity pair with the contract's metadata
(docs/models.md, "FlowGrasp")."""

import json

import torch

VERSION = "1"


def _meta(model_name, cond_dim, guidance, card):
    return {
        "tosc.model": model_name, "tosc.version": VERSION, "tosc.hand": "shadow", "tosc.dims": "31",
        "tosc.n_points": "2048", "tosc.n_groups": "64", "tosc.group_size": "32",
        "tosc.cond_dim": str(cond_dim), "tosc.text_dim": "64", "tosc.text_encoder": "builtin-hash-v1",
        "tosc.normalisation": "bbox_centre", "tosc.guidance": guidance,
        "tosc.training": json.dumps(card, sort_keys=True),
    }


def _stamp(path, meta):
    import onnx

    m = onnx.load(path)
    del m.metadata_props[:]
    for k, v in meta.items():
        p = m.metadata_props.add()
        p.key, p.value = k, v
    onnx.save(m, path)


def export(enc, vel, out_dir, guidance, card, n_groups=64, group_size=32):
    import os

    os.makedirs(out_dir, exist_ok=True)
    enc.eval()
    vel.eval()
    e_path = os.path.join(out_dir, "flowgrasp_encoder.onnx")
    v_path = os.path.join(out_dir, "flowgrasp_velocity.onnx")
    c = torch.zeros(1, n_groups, 3)
    n = torch.zeros(1, n_groups, group_size, 3)
    m = torch.zeros(1, n_groups, group_size)
    t = torch.zeros(1, 64)
    with torch.no_grad():
        torch.onnx.export(enc, (c, n, m, t), e_path, input_names=["centres", "neighbourhoods", "mask", "text"],
                          output_names=["cond"], opset_version=17, dynamo=False)
        cond_dim = enc.cond_dim
        x = torch.zeros(2, 31)
        tt = torch.zeros(2, 1)
        cc = torch.zeros(2, cond_dim)
        torch.onnx.export(vel, (x, tt, cc), v_path, input_names=["x", "t", "cond"], output_names=["v"],
                          opset_version=17, dynamo=False,
                          dynamic_axes={"x": {0: "batch"}, "t": {0: "batch"}, "cond": {0: "batch"}, "v": {0: "batch"}})
    _stamp(e_path, _meta("flowgrasp_encoder", cond_dim, guidance, card))
    _stamp(v_path, _meta("flowgrasp_velocity", cond_dim, guidance, card))
    return e_path, v_path
