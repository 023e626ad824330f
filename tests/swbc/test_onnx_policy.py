"""ONNX policies: swbc.onnx_mlp reads exported MLPs exactly, refuses other graphs by name, and a manifest
with ``network.format: onnx`` drives a robot like the same network in safetensors."""

from __future__ import annotations

import hashlib
import json
import warnings
from pathlib import Path

import numpy as np
import onnx
import pytest
import torch
from onnx import TensorProto, helper, numpy_helper

from swbc.onnx_mlp import OnnxGraphError, read_onnx_mlp
from swbc.policy import (
    DEMO_OBSERVATION,
    ManifestError,
    PolicySWBC,
    export_policy_manifest,
    load_manifest,
    mlp_forward,
    term_size,
)
from swbc.robots import go2


def _export(module: torch.nn.Module, n_in: int, path: Path) -> Path:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")           # the legacy exporter's deprecation notice
        torch.onnx.export(module, torch.zeros(1, n_in), str(path), dynamo=False, input_names=["obs"],
                          output_names=["actions"], dynamic_axes={"obs": {0: "batch"}, "actions": {0: "batch"}})
    return path


def _forward(layers, x: np.ndarray) -> np.ndarray:
    for w, b, act in layers:
        x = w @ x + b
        x = {"elu": lambda v: np.where(v > 0, v, np.expm1(np.minimum(v, 0))), "relu": lambda v: np.maximum(v, 0),
             "tanh": np.tanh, "identity": lambda v: v}[act](x)
    return x


def _mlp(sizes, act=torch.nn.ELU, seed=0) -> torch.nn.Sequential:
    torch.manual_seed(seed)
    mods = []
    for i, (a, b) in enumerate(zip(sizes, sizes[1:], strict=False)):
        mods.append(torch.nn.Linear(a, b))
        if i < len(sizes) - 2:
            mods.append(act())
    return torch.nn.Sequential(*mods).eval()


def test_torch_export_reads_back_exactly(tmp_path) -> None:
    net = _mlp([7, 16, 16, 3])
    layers, _ = read_onnx_mlp(_export(net, 7, tmp_path / "p.onnx"))
    assert [a for _, _, a in layers] == ["elu", "elu", "identity"]
    x = np.random.default_rng(0).normal(size=(20, 7)).astype(np.float32)
    want = net(torch.from_numpy(x)).detach().numpy()
    got = np.stack([_forward(layers, xi.astype(np.float64)) for xi in x])
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-5)


class _Normalised(torch.nn.Module):
    """rsl_rl-style export: (obs − mean) / (std + eps) in front of the actor."""

    def __init__(self, net: torch.nn.Module, n: int) -> None:
        super().__init__()
        g = torch.Generator().manual_seed(1)
        self.register_buffer("mean", torch.randn(n, generator=g))
        self.register_buffer("std", torch.rand(n, generator=g) + 0.5)
        self.net = net

    def forward(self, x):
        return self.net((x - self.mean) / (self.std + 1e-2))


def test_baked_in_normaliser_is_folded_into_the_first_layer(tmp_path) -> None:
    model = _Normalised(_mlp([5, 8, 2], act=torch.nn.Tanh), 5).eval()
    layers, _ = read_onnx_mlp(_export(model, 5, tmp_path / "n.onnx"))
    assert len(layers) == 2 and layers[0][2] == "tanh"
    x = np.random.default_rng(1).normal(size=(10, 5)).astype(np.float32)
    want = model(torch.from_numpy(x)).detach().numpy()
    got = np.stack([_forward(layers, xi.astype(np.float64)) for xi in x])
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-5)


def _graph(nodes, inits, n_in=3, n_out=2, inputs=None) -> onnx.ModelProto:
    ins = inputs or [helper.make_tensor_value_info("x", TensorProto.FLOAT, [None, n_in])]
    out = helper.make_tensor_value_info("y", TensorProto.FLOAT, [None, n_out])
    g = helper.make_graph(nodes, "g", ins, [out],
                          [numpy_helper.from_array(np.asarray(v, np.float32), k) for k, v in inits.items()])
    return helper.make_model(g)


def test_matmul_add_and_affine_ops_on_either_side(tmp_path) -> None:
    rng = np.random.default_rng(2)
    w1, b1, w2 = rng.normal(size=(3, 4)), rng.normal(size=4), rng.normal(size=(4, 2))
    k, s = rng.normal(size=3), rng.uniform(0.5, 2, size=4)
    nodes = [helper.make_node("Sub", ["k", "x"], ["t0"]),            # k − x
             helper.make_node("MatMul", ["t0", "w1"], ["t1"]),
             helper.make_node("Add", ["b1", "t1"], ["t2"]),
             helper.make_node("Mul", ["t2", "s"], ["t3"]),           # scale before the activation
             helper.make_node("Relu", ["t3"], ["t4"]),
             helper.make_node("MatMul", ["t4", "w2"], ["t5"]),
             helper.make_node("Div", ["t5", "two"], ["y"])]
    path = tmp_path / "m.onnx"
    onnx.save(_graph(nodes, {"w1": w1, "b1": b1, "w2": w2, "k": k, "s": s, "two": [2.0]}), str(path))
    layers, _ = read_onnx_mlp(path)
    x = rng.normal(size=3)
    want = (np.maximum(((k - x) @ w1 + b1) * s, 0) @ w2) / 2.0
    np.testing.assert_allclose(_forward(layers, x), want, atol=1e-5)


@pytest.mark.parametrize("case, message", [
    ("softmax", "op Softmax is not supported"),
    ("two_inputs", "expected one input and one output"),
    ("branch", "not a single chain"),
    ("elu_alpha", "only Elu with alpha = 1"),
    ("garbage", "not a readable ONNX file"),
])
def test_unsupported_graphs_are_refused_by_name(tmp_path, case, message) -> None:
    w = np.ones((3, 2))
    path = tmp_path / f"{case}.onnx"
    if case == "garbage":
        path.write_bytes(b"\x00not onnx at all" * 10)
    else:
        nodes = {"softmax": [helper.make_node("MatMul", ["x", "w"], ["t"]), helper.make_node("Softmax", ["t"], ["y"])],
                 "two_inputs": [helper.make_node("Add", ["x", "x2"], ["t"]), helper.make_node("MatMul", ["t", "w"], ["y"])],
                 "branch": [helper.make_node("MatMul", ["x", "w"], ["t"]), helper.make_node("Relu", ["t"], ["u"]),
                            helper.make_node("Add", ["t", "t"], ["y"])],
                 "elu_alpha": [helper.make_node("MatMul", ["x", "w"], ["t"]),
                               helper.make_node("Elu", ["t"], ["y"], alpha=0.5)]}[case]
        extra = ([helper.make_tensor_value_info("x", TensorProto.FLOAT, [None, 3]),
                  helper.make_tensor_value_info("x2", TensorProto.FLOAT, [None, 3])] if case == "two_inputs" else None)
        onnx.save(_graph(nodes, {"w": w}, inputs=extra), str(path))
    with pytest.raises(OnnxGraphError, match=message):
        read_onnx_mlp(path)


def _onnx_manifest(tmp_path: Path, net: torch.nn.Module, n_in: int, *, network=None) -> Path:
    """The same network as a safetensors manifest and as an ONNX one (returns the ONNX manifest)."""
    layers = [(m.weight.detach().numpy().astype(np.float64), m.bias.detach().numpy().astype(np.float64), "identity")
              for m in net if isinstance(m, torch.nn.Linear)]
    for i in range(len(layers) - 1):
        layers[i] = (layers[i][0], layers[i][1], "elu")
    st = export_policy_manifest(tmp_path / "st", robot="go2", layers=layers, observation=DEMO_OBSERVATION)
    onnx_path = _export(net, n_in, tmp_path / "st" / "policy.onnx")
    doc = json.loads(st.read_text())
    doc["weights"] = {"file": "policy.onnx", "sha256": hashlib.sha256(onnx_path.read_bytes()).hexdigest()}
    doc["network"] = network if network is not None else {"format": "onnx"}
    out = tmp_path / "st" / "onnx.json"
    out.write_text(json.dumps(doc))
    return out


def _n_obs() -> int:
    nj = len(go2.JOINTS)
    return sum(term_size(t if isinstance(t, str) else t["name"], "go2", nj) for t in DEMO_OBSERVATION)


def test_onnx_manifest_drives_the_robot_like_the_safetensors_one(tmp_path) -> None:
    from actors.env import PenaltyEnv
    from configs.loader import load
    from configs.schema import RunConfig

    n = _n_obs()
    net = _mlp([n, 32, len(go2.JOINTS)], seed=3)
    manifest = _onnx_manifest(tmp_path, net, n)
    a, b = load_manifest(manifest), load_manifest(tmp_path / "st" / "policy.json")
    x = np.random.default_rng(4).normal(size=n)
    np.testing.assert_array_equal(mlp_forward(a.layers, x), mlp_forward(b.layers, x))
    runs = []
    for m in (manifest, tmp_path / "st" / "policy.json"):
        env = PenaltyEnv(load(RunConfig, overrides=["env.skills.keeper=policy", f"env.skills.keeper_policy={m}",
                                                    "env.skills.shooter=hold"]).env)
        assert isinstance(env.keeper, PolicySWBC)
        env.reset(seed=0)
        for _ in range(3):
            env.step_commands(None)
        runs.append(env.data.qpos.copy())
    np.testing.assert_array_equal(runs[0], runs[1])


def test_onnx_manifest_errors_name_the_key(tmp_path) -> None:
    n = _n_obs()
    with pytest.raises(ManifestError, match="network.layers"):
        load_manifest(_onnx_manifest(tmp_path / "a", _mlp([n, 8, len(go2.JOINTS)]), n,
                                     network={"format": "onnx", "layers": []}))
    with pytest.raises(ManifestError, match="network.format: onnx"):
        load_manifest(_onnx_manifest(tmp_path / "b", _mlp([n, 8, len(go2.JOINTS)]), n, network={}))
    bad = _onnx_manifest(tmp_path / "c", _mlp([n, 8, len(go2.JOINTS)]), n)
    _export(_mlp([n, 8, 5]), n, bad.parent / "policy.onnx")      # wrong output size, sha updated below
    doc = json.loads(bad.read_text())
    doc["weights"]["sha256"] = hashlib.sha256((bad.parent / "policy.onnx").read_bytes()).hexdigest()
    bad.write_text(json.dumps(doc))
    with pytest.raises(ManifestError, match="weights.file.*outputs 5 values"):
        load_manifest(bad)
