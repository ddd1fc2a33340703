"""Writes tiny contract-valid FlowGrasp ONNX pairs (random weights) for the Rust tests.

Not a model: the encoder pools the masked patches and the text through one linear layer,
the velocity net is a one-hidden-layer MLP. Run with any Python that has `onnx` and `numpy`:

    python tests/data/flowgrasp/make_fixtures.py tests/data/flowgrasp

Files: `flowgrasp_encoder.onnx` + `flowgrasp_velocity.onnx` (valid), `bad_hand/` (velocity
says tosc.hand = mano), `bad_shape/` (velocity input x is [batch, 30]), `bad_cond/` (encoder
cond_dim 48 against the velocity's 32), `text_encoder.onnx` + `tokenizer.json` (a user text
encoder named `fixture-words-v1`) with `text_user/` (a pair trained on it).
"""

import json
import os
import sys

import numpy as np
import onnx
from onnx import TensorProto, helper, numpy_helper

G, K, DIMS, TEXT, COND, HIDDEN = 64, 32, 31, 64, 32, 48
rng = np.random.default_rng(0)


def meta(model, kind, cond=COND, hand="shadow", text_encoder="builtin-hash-v1"):
    values = {
        "tosc.model": kind,
        "tosc.version": "1",
        "tosc.hand": hand,
        "tosc.dims": str(DIMS),
        "tosc.n_points": "2048",
        "tosc.n_groups": str(G),
        "tosc.group_size": str(K),
        "tosc.cond_dim": str(cond),
        "tosc.text_dim": str(TEXT),
        "tosc.text_encoder": text_encoder,
        "tosc.normalisation": "bbox_centre",
        "tosc.guidance": "off",
        "tosc.training": json.dumps({"fixture": True}),
    }
    for k, v in values.items():
        p = model.metadata_props.add()
        p.key, p.value = k, v


def init(name, shape, scale):
    return numpy_helper.from_array((rng.standard_normal(shape) * scale).astype(np.float32), name)


def encoder(cond=COND, **kw):
    inputs = [
        helper.make_tensor_value_info("centres", TensorProto.FLOAT, [1, G, 3]),
        helper.make_tensor_value_info("neighbourhoods", TensorProto.FLOAT, [1, G, K, 3]),
        helper.make_tensor_value_info("mask", TensorProto.FLOAT, [1, G, K]),
        helper.make_tensor_value_info("text", TensorProto.FLOAT, [1, TEXT]),
    ]
    out = helper.make_tensor_value_info("cond", TensorProto.FLOAT, [1, cond])
    nodes = [
        helper.make_node("ReduceMean", ["centres"], ["c_mean"], axes=[1], keepdims=0),
        helper.make_node("Unsqueeze", ["mask", "last"], ["mask4"]),
        helper.make_node("Mul", ["neighbourhoods", "mask4"], ["masked"]),
        helper.make_node("ReduceMean", ["masked"], ["n_mean"], axes=[1, 2], keepdims=0),
        helper.make_node("ReduceMean", ["mask"], ["m_mean"], axes=[2], keepdims=0),
        helper.make_node("Concat", ["c_mean", "n_mean", "m_mean", "text"], ["feat"], axis=1),
        helper.make_node("Gemm", ["feat", "w", "b"], ["pre"]),
        helper.make_node("Tanh", ["pre"], ["cond"]),
    ]
    inits = [
        numpy_helper.from_array(np.array([3], dtype=np.int64), "last"),
        init("w", [3 + 3 + G + TEXT, cond], 0.3),
        init("b", [cond], 0.1),
    ]
    graph = helper.make_graph(nodes, "flowgrasp_encoder", inputs, [out], inits)
    m = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)])
    m.ir_version = 8
    meta(m, "flowgrasp_encoder", cond=cond, **kw)
    onnx.checker.check_model(m)
    return m


def velocity(cond=COND, dims=DIMS, **kw):
    inputs = [
        helper.make_tensor_value_info("x", TensorProto.FLOAT, ["batch", dims]),
        helper.make_tensor_value_info("t", TensorProto.FLOAT, ["batch", 1]),
        helper.make_tensor_value_info("cond", TensorProto.FLOAT, ["batch", cond]),
    ]
    out = helper.make_tensor_value_info("v", TensorProto.FLOAT, ["batch", dims])
    nodes = [
        helper.make_node("Concat", ["x", "t", "cond"], ["h0"], axis=1),
        helper.make_node("Gemm", ["h0", "w1", "b1"], ["h1"]),
        helper.make_node("Tanh", ["h1"], ["a1"]),
        helper.make_node("Gemm", ["a1", "w2", "b2"], ["mlp"]),
        # A pull towards the origin, so the fixture flow stays in the normalised box.
        helper.make_node("Sub", ["mlp", "x"], ["v"]),
    ]
    inits = [
        init("w1", [dims + 1 + cond, HIDDEN], 0.3),
        init("b1", [HIDDEN], 0.1),
        init("w2", [HIDDEN, dims], 0.3),
        init("b2", [dims], 0.1),
    ]
    graph = helper.make_graph(nodes, "flowgrasp_velocity", inputs, [out], inits)
    m = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)])
    m.ir_version = 8
    meta(m, "flowgrasp_velocity", cond=cond, **kw)
    onnx.checker.check_model(m)
    return m


def text_encoder(vocab_size):
    inputs = [helper.make_tensor_value_info("input_ids", TensorProto.INT64, [1, "length"])]
    out = helper.make_tensor_value_info("embedding", TensorProto.FLOAT, [1, TEXT])
    nodes = [
        helper.make_node("Gather", ["table", "input_ids"], ["e"], axis=0),
        helper.make_node("ReduceMean", ["e"], ["embedding"], axes=[1], keepdims=0),
    ]
    graph = helper.make_graph(
        nodes, "text_encoder", inputs, [out], [init("table", [vocab_size, TEXT], 1.0)]
    )
    m = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)])
    m.ir_version = 8
    for k, v in {
        "tosc.model": "text_encoder",
        "tosc.version": "1",
        "tosc.text_encoder": "fixture-words-v1",
        "tosc.text_dim": str(TEXT),
    }.items():
        p = m.metadata_props.add()
        p.key, p.value = k, v
    onnx.checker.check_model(m)
    return m


def save(model, *parts):
    path = os.path.join(*parts)
    os.makedirs(os.path.dirname(path), exist_ok=True)
    onnx.save(model, path)


def main(out):
    save(encoder(), out, "flowgrasp_encoder.onnx")
    save(velocity(), out, "flowgrasp_velocity.onnx")
    save(encoder(), out, "bad_hand", "flowgrasp_encoder.onnx")
    save(velocity(hand="mano"), out, "bad_hand", "flowgrasp_velocity.onnx")
    save(encoder(), out, "bad_shape", "flowgrasp_encoder.onnx")
    save(velocity(dims=30), out, "bad_shape", "flowgrasp_velocity.onnx")
    save(encoder(cond=48), out, "bad_cond", "flowgrasp_encoder.onnx")
    save(velocity(), out, "bad_cond", "flowgrasp_velocity.onnx")
    words = ["pour", "water", "from", "the", "mug", "hold", "handle", "cup", "drink"]
    vocab = {w: i + 2 for i, w in enumerate(words)}
    save(text_encoder(len(vocab) + 2), out, "text_encoder.onnx")
    with open(os.path.join(out, "tokenizer.json"), "w") as f:
        json.dump(
            {"vocab": vocab, "unk_id": 1, "pad_id": 0, "max_length": 16},
            f,
            indent=1,
        )
    save(encoder(text_encoder="fixture-words-v1"), out, "text_user", "flowgrasp_encoder.onnx")
    save(velocity(text_encoder="fixture-words-v1"), out, "text_user", "flowgrasp_velocity.onnx")


if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else os.path.dirname(os.path.abspath(__file__)))
