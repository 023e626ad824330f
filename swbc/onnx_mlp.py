"""Read a feed-forward ONNX policy (an MLP) into dense layers that :mod:`swbc.policy` evaluates in numpy.

Policies trained in Isaac Lab, mjlab or rsl_rl are usually exported to ONNX as a chain such as
``Gemm → Elu → Gemm → Elu → Gemm`` (``torch.onnx.export`` of an ``nn.Sequential`` of ``Linear`` and
activation modules), sometimes with the observation normaliser baked in front (``Sub``/``Div`` by
constants). This reader accepts exactly that family and nothing else, so a graph it cannot represent fails
at load time with the node named, never at the first control tick:

* linear nodes: ``Gemm`` (any ``alpha``, ``beta``, ``transB``; ``transA = 0``), or ``MatMul`` by a constant,
  optionally followed by ``Add`` of a constant bias;
* element-wise affine nodes by a constant (``Add``, ``Sub``, ``Mul``, ``Div``, either operand order for
  ``Add`` and ``Mul``): folded into the neighbouring linear layer (before the first one, they act on the
  observation);
* activations ``Relu``, ``Tanh``, ``Elu`` (α = 1 only), and ``Identity`` / ``Flatten`` of a batch of vectors;
* constants as graph initializers or ``Constant`` nodes.

The graph must have one (non-initializer) input of shape (batch, n) or (n) and one output; the nodes
must form a single chain from it.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

#: ONNX activation op → the activation name used by swbc.policy.
ACTIVATION_OPS = {"Relu": "relu", "Tanh": "tanh", "Elu": "elu"}
AFFINE_OPS = ("Add", "Sub", "Mul", "Div")


class OnnxGraphError(ValueError):
    """The file is not an ONNX MLP this reader can represent (the message names the node)."""


@dataclass
class _Layer:
    weight: np.ndarray          # (out, in)
    bias: np.ndarray            # (out,)
    activation: str = "identity"


def _attrs(node) -> dict:
    import onnx

    return {a.name: onnx.helper.get_attribute_value(a) for a in node.attribute}


def read_onnx_mlp(path: str | Path) -> tuple[list[tuple[np.ndarray, np.ndarray, str]], dict[str, np.ndarray]]:
    """The dense layers ``[(weight (out, in), bias (out,), activation), ...]`` of the ONNX MLP at ``path``,
    and its constant tensors by name (float64). Raises :class:`OnnxGraphError`."""
    try:
        import onnx
        from onnx import numpy_helper
    except ImportError as err:           # pragma: no cover - onnx is a declared dependency
        raise OnnxGraphError(f"reading ONNX needs the 'onnx' package ({err})") from None
    try:
        model = onnx.load(str(path))
    except Exception as err:  # noqa: BLE001 - onnx raises DecodeError, ValueError, OSError ...
        raise OnnxGraphError(f"not a readable ONNX file: {type(err).__name__}: {err}") from None
    graph = model.graph
    consts: dict[str, np.ndarray] = {t.name: numpy_helper.to_array(t).astype(np.float64) for t in graph.initializer}
    inputs = [i for i in graph.input if i.name not in consts]
    if len(inputs) != 1 or len(graph.output) != 1:
        raise OnnxGraphError(f"expected one input and one output, got {len(inputs)} and {len(graph.output)}")
    cur = inputs[0].name
    layers: list[_Layer] = []
    # pending element-wise affine map on the current tensor: x ↦ a·x + c (a, c broadcast as vectors)
    a: np.ndarray | float = 1.0
    c: np.ndarray | float = 0.0
    after_linear = False         # the current tensor is a linear layer's output with no activation yet

    def const(name: str, where: str) -> np.ndarray:
        if name not in consts:
            raise OnnxGraphError(f"{where}: operand {name!r} is not a constant")
        return consts[name]

    def flush_output() -> None:
        """Fold the pending affine map into the last linear layer's output."""
        nonlocal a, c
        last = layers[-1]
        scale = np.broadcast_to(np.asarray(a, dtype=float), last.bias.shape)
        shift = np.broadcast_to(np.asarray(c, dtype=float), last.bias.shape)
        last.weight = scale[:, None] * last.weight
        last.bias = scale * last.bias + shift
        a, c = 1.0, 0.0

    def add_linear(w: np.ndarray, b: np.ndarray, where: str) -> None:
        nonlocal a, c, after_linear
        if after_linear:
            flush_output()
        elif np.ndim(a) or np.ndim(c) or a != 1.0 or c != 0.0:
            # affine map on this layer's input: W (a·x + c) + b = (W·diag(a)) x + (W c + b)
            n_in = w.shape[1]
            scale = np.broadcast_to(np.asarray(a, dtype=float), (n_in,))
            shift = np.broadcast_to(np.asarray(c, dtype=float), (n_in,))
            b = b + w @ shift
            w = w * scale[None, :]
            a, c = 1.0, 0.0
        if layers and layers[-1].weight.shape[0] != w.shape[1]:
            raise OnnxGraphError(f"{where}: input size {w.shape[1]} does not match the previous output "
                                 f"{layers[-1].weight.shape[0]}")
        layers.append(_Layer(w, b))
        after_linear = True

    for i, node in enumerate(graph.node):
        where = f"node {i} ({node.op_type} {node.name!r})"
        op = node.op_type
        if op == "Constant":
            value = _attrs(node).get("value")
            if value is None:
                raise OnnxGraphError(f"{where}: only tensor-valued Constant nodes are supported")
            consts[node.output[0]] = numpy_helper.to_array(value).astype(np.float64)
            continue
        if cur not in node.input:
            raise OnnxGraphError(f"{where}: the graph is not a single chain (the node does not read {cur!r})")
        others = [x for x in node.input if x != cur and x != ""]
        if op == "Gemm":
            at = _attrs(node)
            if at.get("transA", 0):
                raise OnnxGraphError(f"{where}: transA = 1 is not supported")
            if node.input[0] != cur:
                raise OnnxGraphError(f"{where}: the chain must be Gemm's first operand")
            bmat = const(node.input[1], where)
            if bmat.ndim != 2:
                raise OnnxGraphError(f"{where}: B has shape {bmat.shape}, expected a matrix")
            w = at.get("alpha", 1.0) * (bmat if at.get("transB", 0) else bmat.T)
            b = np.zeros(w.shape[0])
            if len(node.input) > 2 and node.input[2]:
                cvec = np.asarray(const(node.input[2], where), dtype=float).reshape(-1)
                b = at.get("beta", 1.0) * np.broadcast_to(cvec, (w.shape[0],))
            add_linear(w, b.copy(), where)
        elif op == "MatMul":
            if node.input[0] != cur:
                raise OnnxGraphError(f"{where}: the chain must be MatMul's first operand")
            m = const(node.input[1], where)
            if m.ndim != 2:
                raise OnnxGraphError(f"{where}: the constant has shape {m.shape}, expected a matrix")
            add_linear(m.T.copy(), np.zeros(m.shape[1]), where)
        elif op in AFFINE_OPS:
            if len(others) != 1:
                raise OnnxGraphError(f"{where}: expected the chain and one constant")
            k = np.asarray(const(others[0], where), dtype=float)
            if k.ndim > 2 or (k.ndim == 2 and k.shape[0] != 1):
                raise OnnxGraphError(f"{where}: constant of shape {k.shape} is not a vector")
            k = k.reshape(-1) if k.ndim else float(k)
            chain_first = node.input[0] == cur
            if op == "Add":
                c = c + k
            elif op == "Mul":
                a, c = a * k, c * k
            elif op == "Sub":
                if not chain_first:
                    a, c = -a, k - c          # k − x
                else:
                    c = c - k
            else:  # Div
                if not chain_first:
                    raise OnnxGraphError(f"{where}: a constant divided by the chain is not affine")
                if np.any(np.asarray(k) == 0):
                    raise OnnxGraphError(f"{where}: division by zero")
                a, c = a / k, c / k
        elif op in ACTIVATION_OPS:
            if not layers or not after_linear:
                raise OnnxGraphError(f"{where}: an activation must follow a linear layer")
            if op == "Elu" and abs(_attrs(node).get("alpha", 1.0) - 1.0) > 1e-12:
                raise OnnxGraphError(f"{where}: only Elu with alpha = 1 is supported")
            flush_output()
            layers[-1].activation = ACTIVATION_OPS[op]
            after_linear = False
        elif op in ("Identity", "Flatten"):
            pass
        else:
            raise OnnxGraphError(f"{where}: op {op} is not supported (supported: Gemm, MatMul, "
                                 f"{', '.join(AFFINE_OPS)}, {', '.join(ACTIVATION_OPS)}, Identity, Flatten, "
                                 "Constant)")
        cur = node.output[0]
    if cur != graph.output[0].name:
        raise OnnxGraphError(f"the chain ends at {cur!r}, not at the graph output {graph.output[0].name!r}")
    if not layers:
        raise OnnxGraphError("the graph has no linear layer")
    if after_linear:
        flush_output()
    elif np.ndim(a) or np.ndim(c) or a != 1.0 or c != 0.0:
        raise OnnxGraphError("an affine map after the last activation is not supported")
    out = []
    for j, layer in enumerate(layers):
        if not (np.all(np.isfinite(layer.weight)) and np.all(np.isfinite(layer.bias))):
            raise OnnxGraphError(f"layer {j} has non-finite weights")
        out.append((layer.weight, layer.bias, layer.activation))
    return out, consts
