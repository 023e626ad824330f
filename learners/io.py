"""Pickle-free persistence for policy weights and whole learner states, on safetensors.

Two file kinds, both one ``.safetensors`` file written atomically (temp file, fsync, rename):

- **weights** (:func:`save_weights` / :func:`load_weights`): the tensors of a :class:`~learners.core.Weights`
  plus metadata ``format``, ``version``, ``sha256`` (:func:`content_hash` of the tensors, checked on load),
  optionally ``spec`` (a :class:`~learners.model.PolicySpec` as JSON) and caller-supplied string entries.
- **learner state** (:func:`save_learner_state` / :func:`load_learner_state`): any nested state made of
  dicts (str or int keys), lists, tuples, bools, ints, floats, strings and None with torch tensors or numpy
  arrays as leaves — e.g. ``PPOLearner.state_dict()`` with its Adam state. Every array leaf becomes one
  safetensors tensor; the nesting and the scalars become a JSON skeleton in the ``state`` metadata entry.
  Dtypes, shapes, bytes, key types and tuple-vs-list are all preserved, so a resumed learner is bitwise the
  one that was saved.

Any unreadable, truncated, tampered or foreign file raises :class:`WeightsFileError` (a ``ValueError``).
"""

from __future__ import annotations

import json
import struct
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import safetensors.numpy
import torch

from common.files import atomic_write, tensor_hash
from learners.core import Weights
from learners.model import PolicySpec

WEIGHTS_FORMAT = "penalty-league/weights/1"
STATE_FORMAT = "penalty-league/learner-state/1"
_RESERVED = ("format", "version", "sha256", "spec", "state")


class WeightsFileError(ValueError):
    """A weights or learner-state file is missing, unreadable, corrupt or of the wrong kind."""


#: The content hash of a weights file's tensors: the project's one tensor hash, shared with the pool and
#: deploy (:func:`common.files.tensor_hash`).
content_hash = tensor_hash


def _read(path: str | Path, expected_format: str) -> tuple[dict[str, np.ndarray], dict[str, str]]:
    p = Path(path)
    if not p.is_file():
        raise WeightsFileError(f"{p}: file not found")
    data = p.read_bytes()
    try:
        (header_len,) = struct.unpack("<Q", data[:8])
        if header_len > len(data) - 8:
            raise ValueError("header runs past the end of the file")
        header = json.loads(data[8:8 + header_len])
        metadata = header.get("__metadata__") or {}
        tensors = safetensors.numpy.load(data)
    except Exception as err:  # struct.error, JSON errors, SafetensorError: all mean "not a valid file"
        raise WeightsFileError(f"{p}: not a readable safetensors file ({type(err).__name__}: {err})") from None
    if metadata.get("format") != expected_format:
        raise WeightsFileError(f"{p}: expected format {expected_format!r}, found {metadata.get('format')!r}")
    if content_hash(tensors) != metadata.get("sha256"):
        raise WeightsFileError(f"{p}: content hash mismatch (file corrupt or modified)")
    return tensors, dict(metadata)


# ------------------------------------------------------------------------------------------- weights
def save_weights(path: str | Path, weights: Weights, spec: PolicySpec | None = None,
                 metadata: Mapping[str, str] | None = None) -> str:
    """Write ``weights`` (and optionally its ``spec``) to ``path``; return the content hash."""
    extra = dict(metadata or {})
    clash = sorted(set(extra) & set(_RESERVED))
    if clash:
        raise ValueError(f"save_weights: metadata keys {clash} are reserved")
    if not all(isinstance(k, str) and isinstance(v, str) for k, v in extra.items()):
        raise ValueError("save_weights: metadata must map strings to strings")
    tensors = {k: np.asarray(v, order="C") for k, v in weights.tensors.items()}
    digest = content_hash(tensors)
    meta = {**extra, "format": WEIGHTS_FORMAT, "version": str(weights.version), "sha256": digest}
    if spec is not None:
        meta["spec"] = spec.to_json()
    atomic_write(Path(path), safetensors.numpy.save(tensors, metadata=meta))
    return digest


def load_weights(path: str | Path) -> Weights:
    """Read a file written by :func:`save_weights` (hash-checked)."""
    tensors, meta = _read(path, WEIGHTS_FORMAT)
    try:
        version = int(meta["version"])
    except (KeyError, ValueError):
        raise WeightsFileError(f"{path}: missing or invalid 'version' metadata") from None
    return Weights(version=version, tensors=tensors)


def read_weights_metadata(path: str | Path) -> dict[str, str]:
    """The string metadata of a weights file (hash-checked), including ``spec`` when it was saved."""
    return _read(path, WEIGHTS_FORMAT)[1]


def load_policy_spec(path: str | Path) -> PolicySpec:
    """The :class:`PolicySpec` stored with a weights file."""
    meta = read_weights_metadata(path)
    if "spec" not in meta:
        raise WeightsFileError(f"{path}: no 'spec' metadata (saved without a PolicySpec)")
    try:
        return PolicySpec.from_json(meta["spec"])
    except (ValueError, KeyError, TypeError) as err:
        raise WeightsFileError(f"{path}: invalid 'spec' metadata: {err}") from None


# ------------------------------------------------------------------------------------------- learner state
def _encode(node: Any, path: str, tensors: dict[str, np.ndarray]) -> Any:
    """JSON skeleton of ``node``; array leaves are moved into ``tensors`` under their dotted path."""
    if isinstance(node, torch.Tensor):
        return _put(node.detach().cpu().numpy(), path, tensors, kind="torch")
    if isinstance(node, np.ndarray):
        return _put(node, path, tensors, kind="numpy")
    if isinstance(node, np.generic):
        return _put(np.asarray(node), path, tensors, kind="numpy-scalar")
    if isinstance(node, Mapping):
        items = []
        for k, v in node.items():
            if isinstance(k, bool) or not isinstance(k, (str, int)):
                raise TypeError(f"state key {k!r} at {path or '<root>'}: only str and int keys are supported")
            items.append([k, _encode(v, f"{path}.{k}" if path else str(k), tensors)])
        return {"$dict": items}
    if isinstance(node, tuple):
        return {"$tuple": [_encode(v, f"{path}.{i}", tensors) for i, v in enumerate(node)]}
    if isinstance(node, list):
        return [_encode(v, f"{path}.{i}", tensors) for i, v in enumerate(node)]
    if node is None or isinstance(node, (bool, int, float, str)):
        return node
    raise TypeError(f"state value at {path or '<root>'} has unsupported type {type(node).__name__}")


def _put(arr: np.ndarray, path: str, tensors: dict[str, np.ndarray], kind: str) -> dict[str, str]:
    name = path or "<root>"
    if name in tensors:
        raise ValueError(f"state tensor name collision at {name!r}")
    tensors[name] = np.array(arr, order="C", copy=True)
    return {"$tensor": name, "kind": kind}


def _decode(node: Any, tensors: Mapping[str, np.ndarray]) -> Any:
    if isinstance(node, list):
        return [_decode(v, tensors) for v in node]
    if isinstance(node, dict):
        if "$tensor" in node:
            arr = tensors[node["$tensor"]]
            if node["kind"] == "torch":
                return torch.from_numpy(arr.copy())
            if node["kind"] == "numpy-scalar":
                return arr[()]
            return arr.copy()
        if "$tuple" in node:
            return tuple(_decode(v, tensors) for v in node["$tuple"])
        if "$dict" in node:
            return {k: _decode(v, tensors) for k, v in node["$dict"]}
        raise ValueError(f"unknown skeleton node with keys {sorted(node)}")
    return node


def save_learner_state(path: str | Path, state: Mapping[str, Any]) -> str:
    """Write a learner's ``state_dict()`` to ``path`` (atomic); return the content hash of its tensors."""
    tensors: dict[str, np.ndarray] = {}
    skeleton = _encode(state, "", tensors)
    digest = content_hash(tensors)
    meta = {"format": STATE_FORMAT, "sha256": digest, "state": json.dumps(skeleton, separators=(",", ":"))}
    atomic_write(Path(path), safetensors.numpy.save(tensors, metadata=meta))
    return digest


def load_learner_state(path: str | Path) -> dict[str, Any]:
    """Read a file written by :func:`save_learner_state` back into the same nested structure."""
    tensors, meta = _read(path, STATE_FORMAT)
    try:
        state = _decode(json.loads(meta["state"]), tensors)
    except (KeyError, ValueError, TypeError) as err:
        raise WeightsFileError(f"{path}: invalid learner-state skeleton ({type(err).__name__}: {err})") from None
    if not isinstance(state, dict):
        raise WeightsFileError(f"{path}: learner state must be a mapping at the top level")
    return state


__all__ = [
    "STATE_FORMAT", "WEIGHTS_FORMAT", "WeightsFileError", "atomic_write", "content_hash", "load_learner_state", "load_policy_spec",
    "load_weights", "read_weights_metadata", "save_learner_state", "save_weights",
]
