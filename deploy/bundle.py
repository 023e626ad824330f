"""Signed policy bundles: what ``deploy/`` carries from a finished pool member to a robot.

A bundle is a directory, or an uncompressed ``.tar`` of the same three files at its top level:

* ``policy.safetensors`` — the actor's tensors only (no critic), float32, flat names (``actor.0.weight`` …),
  plus the optional observation-normaliser tensors ``obs_mean`` / ``obs_var``;
* ``manifest.json`` — :class:`Manifest`: format, role, robot, observation layout, action names, the network
  as an explicit layer list, the source pool member, the sha256 of ``policy.safetensors`` and the creation time;
* ``signature`` — JSON ``{"format", "algorithm": "ed25519", "key_id", "signature"}``: an Ed25519 signature
  over :func:`signed_message` (a domain tag, the canonical manifest bytes and the weights sha256).

Verification (:func:`load_bundle`) checks, in order: the three files exist, the manifest parses and is
well-formed, the signature was made by the given public key over this manifest, the weights file hashes to the
signed value, and the tensors fit the declared layers. Any failure raises :class:`BundleError` with one line.

Calling loop (the lead exports once; the robot verifies at every start)::

    keys = generate_keypair(key_dir)                                    # or: python -m deploy.bundle keygen
    member = read_pool_member(run_dir / "pool" / "responder-0007")     # hash-checked pool snapshot
    export_bundle(member, load_private_key(keys.private), out_dir)     # or: ... export --member ...
    bundle = load_bundle(out_dir, load_public_key(keys.public))        # on the robot; BundleError if bad
    policy = MlpPolicy(bundle)                                          # deploy.policy_runtime

CLI: ``python -m deploy.bundle keygen|export|verify|info`` (see ``--help``). Bad input prints one line on
stderr and exits 2; an existing output is never overwritten without ``--force``.
"""

from __future__ import annotations

import argparse
import base64
import hashlib
import io
import json
import math
import os
import re
import shutil
import sys
import tarfile
import tempfile
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import safetensors.numpy
from cryptography.exceptions import InvalidSignature
from cryptography.hazmat.primitives import serialization
from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PrivateKey, Ed25519PublicKey

BUNDLE_FORMAT = "penalty-league/bundle/1"
SIGNATURE_FORMAT = "penalty-league/bundle-signature/1"
WEIGHTS_FILE = "policy.safetensors"
MANIFEST_FILE = "manifest.json"
SIGNATURE_FILE = "signature"
BUNDLE_FILES = (WEIGHTS_FILE, MANIFEST_FILE, SIGNATURE_FILE)
PRIVATE_KEY_FILE = "signing_key.pem"
PUBLIC_KEY_FILE = "signing_key.pub.pem"

ROLES = ("initiator", "responder")
ROBOTS = ("g1", "go2")
#: The robot each role plays in the paper: the G1 humanoid shoots, the Go2 quadruped keeps.
ROLE_ROBOT = {"initiator": "g1", "responder": "go2"}
ACTIVATIONS = ("identity", "tanh", "relu", "elu", "sigmoid")
NORM_MEAN = "obs_mean"
NORM_VAR = "obs_var"
#: Largest file a bundle may hold (a game policy is a few hundred kB).
MAX_FILE_BYTES = 256 * 1024 * 1024

_HEX64 = re.compile(r"[0-9a-f]{64}")
_SIGNING_DOMAIN = b"penalty-league/bundle-signature/1\n"


class BundleError(ValueError):
    """A bundle, key or pool member is missing, malformed, tampered or signed by someone else (one line)."""


# ------------------------------------------------------------------------------------------- manifest
@dataclass(frozen=True)
class ObsLayout:
    """Observation histories ``[history_len, frame_dim]``, oldest frame first; ``fields`` names the columns.

    ``norm_eps`` / ``norm_clip`` apply when the bundle carries ``obs_mean`` / ``obs_var``:
    ``clip((x - mean) / sqrt(var + eps), -clip, clip)``.
    """

    history_len: int
    frame_dim: int
    fields: tuple[str, ...]
    norm_eps: float = 1e-8
    norm_clip: float = 10.0

    def __post_init__(self) -> None:
        _check_int(self.history_len, "obs.history_len", 1)
        _check_int(self.frame_dim, "obs.frame_dim", 1)
        fields = _str_tuple(self.fields, "obs.fields")
        if len(fields) != self.frame_dim:
            raise BundleError(f"manifest obs.fields has {len(fields)} names but obs.frame_dim is {self.frame_dim}")
        object.__setattr__(self, "fields", fields)
        for name in ("norm_eps", "norm_clip"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v <= 0:
                raise BundleError(f"manifest obs.{name} must be a finite number > 0, got {v!r}")
            object.__setattr__(self, name, float(v))

    @property
    def flat_dim(self) -> int:
        """Input size of the network: ``history_len * frame_dim``."""
        return self.history_len * self.frame_dim


@dataclass(frozen=True)
class Layer:
    """One affine layer ``y = act(x @ W.T + b)``; ``bias`` may be None (no bias tensor)."""

    weight: str
    bias: str | None
    activation: str

    def __post_init__(self) -> None:
        if not isinstance(self.weight, str) or not self.weight:
            raise BundleError(f"manifest layer weight name must be a non-empty string, got {self.weight!r}")
        if self.bias is not None and (not isinstance(self.bias, str) or not self.bias):
            raise BundleError(f"manifest layer bias name must be a non-empty string or null, got {self.bias!r}")
        if self.activation not in ACTIVATIONS:
            raise BundleError(f"manifest layer activation must be one of {ACTIVATIONS}, got {self.activation!r}")


@dataclass(frozen=True)
class Network:
    """An MLP actor with a Categorical head: ``layers`` in evaluation order, the last one giving logits."""

    hidden: tuple[int, ...]
    activation: str
    layers: tuple[Layer, ...]
    head: str = "categorical"

    def __post_init__(self) -> None:
        hidden = tuple(self.hidden) if isinstance(self.hidden, (list, tuple)) else None
        if hidden is None or not all(isinstance(h, int) and not isinstance(h, bool) and h >= 1 for h in hidden):
            raise BundleError(f"manifest network.hidden must be a list of positive ints, got {self.hidden!r}")
        object.__setattr__(self, "hidden", hidden)
        if self.activation not in ACTIVATIONS:
            raise BundleError(f"manifest network.activation must be one of {ACTIVATIONS}, got {self.activation!r}")
        if self.head != "categorical":
            raise BundleError(f"manifest network.head must be 'categorical', got {self.head!r}")
        if not isinstance(self.layers, (list, tuple)) or not self.layers:
            raise BundleError("manifest network.layers must be a non-empty list")
        if not all(isinstance(layer, Layer) for layer in self.layers):
            raise BundleError("manifest network.layers must hold Layer entries")
        if len(self.layers) != len(hidden) + 1:
            raise BundleError(f"manifest network has {len(self.layers)} layers for {len(hidden)} hidden sizes "
                              f"(expected {len(hidden) + 1})")
        object.__setattr__(self, "layers", tuple(self.layers))


@dataclass(frozen=True)
class Source:
    """The pool member a bundle was exported from."""

    member: str
    member_id: int
    content_hash: str
    hash_scheme: str

    def __post_init__(self) -> None:
        if not isinstance(self.member, str) or not self.member:
            raise BundleError(f"manifest source.member must be a non-empty string, got {self.member!r}")
        _check_int(self.member_id, "source.member_id", 0)
        if not isinstance(self.content_hash, str) or not _HEX64.fullmatch(self.content_hash):
            raise BundleError(f"manifest source.content_hash must be a hex sha256, got {self.content_hash!r}")
        if not isinstance(self.hash_scheme, str) or not self.hash_scheme:
            raise BundleError(f"manifest source.hash_scheme must be a non-empty string, got {self.hash_scheme!r}")


@dataclass(frozen=True)
class Manifest:
    """Everything a robot needs to know about a bundle's policy (``manifest.json``)."""

    role: str
    robot: str
    obs: ObsLayout
    actions: tuple[str, ...]
    network: Network
    source: Source
    weights_sha256: str
    created_time: float
    format: str = BUNDLE_FORMAT
    extra: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.format != BUNDLE_FORMAT:
            raise BundleError(f"manifest format must be {BUNDLE_FORMAT!r}, got {self.format!r}")
        if self.role not in ROLES:
            raise BundleError(f"manifest role must be one of {ROLES}, got {self.role!r}")
        if self.robot not in ROBOTS:
            raise BundleError(f"manifest robot must be one of {ROBOTS}, got {self.robot!r}")
        actions = _str_tuple(self.actions, "actions")
        if len(actions) < 2:
            raise BundleError(f"manifest actions needs at least 2 names, got {list(actions)}")
        object.__setattr__(self, "actions", actions)
        if not isinstance(self.weights_sha256, str) or not _HEX64.fullmatch(self.weights_sha256):
            raise BundleError(f"manifest weights_sha256 must be a hex sha256, got {self.weights_sha256!r}")
        t = self.created_time
        if isinstance(t, bool) or not isinstance(t, (int, float)) or not math.isfinite(t) or t < 0:
            raise BundleError(f"manifest created_time must be a finite unix time, got {t!r}")
        object.__setattr__(self, "created_time", float(t))
        if not isinstance(self.extra, Mapping) or not all(isinstance(k, str) for k in self.extra):
            raise BundleError("manifest extra must be an object with string keys")

    @property
    def safe_action(self) -> int | None:
        """Index of the ``defer`` action (the responder's safe choice), or None (the shooter's safe act is to stand)."""
        return self.actions.index("defer") if "defer" in self.actions else None

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON form (the inverse of :meth:`from_dict`)."""
        return {
            "format": self.format,
            "role": self.role,
            "robot": self.robot,
            "obs": {"history_len": self.obs.history_len, "frame_dim": self.obs.frame_dim,
                    "fields": list(self.obs.fields), "norm_eps": self.obs.norm_eps,
                    "norm_clip": self.obs.norm_clip},
            "actions": list(self.actions),
            "network": {"head": self.network.head, "hidden": list(self.network.hidden),
                        "activation": self.network.activation,
                        "layers": [[lay.weight, lay.bias, lay.activation] for lay in self.network.layers]},
            "source": {"member": self.source.member, "member_id": self.source.member_id,
                       "content_hash": self.source.content_hash, "hash_scheme": self.source.hash_scheme},
            "weights_sha256": self.weights_sha256,
            "created_time": self.created_time,
            "extra": dict(self.extra),
        }

    @classmethod
    def from_dict(cls, data: Any) -> Manifest:
        """Strictly parse a manifest object: every key known, every value typed (:class:`BundleError` if not)."""
        top = _object(data, "manifest", required=("format", "role", "robot", "obs", "actions", "network",
                                                  "source", "weights_sha256", "created_time"),
                      optional=("extra",))
        obs = _object(top["obs"], "manifest obs", required=("history_len", "frame_dim", "fields"),
                      optional=("norm_eps", "norm_clip"))
        net = _object(top["network"], "manifest network", required=("hidden", "activation", "layers"),
                      optional=("head",))
        src = _object(top["source"], "manifest source",
                      required=("member", "member_id", "content_hash", "hash_scheme"))
        if not isinstance(net["layers"], list):
            raise BundleError("manifest network.layers must be a list of [weight, bias, activation]")
        layers = []
        for i, entry in enumerate(net["layers"]):
            if not isinstance(entry, list) or len(entry) != 3:
                raise BundleError(f"manifest network.layers[{i}] must be [weight, bias, activation], got {entry!r}")
            layers.append(Layer(weight=entry[0], bias=entry[1], activation=entry[2]))
        return cls(
            format=top["format"], role=top["role"], robot=top["robot"],
            obs=ObsLayout(history_len=obs["history_len"], frame_dim=obs["frame_dim"], fields=obs["fields"],
                          norm_eps=obs.get("norm_eps", 1e-8), norm_clip=obs.get("norm_clip", 10.0)),
            actions=top["actions"],
            network=Network(hidden=net["hidden"], activation=net["activation"], layers=tuple(layers),
                            head=net.get("head", "categorical")),
            source=Source(member=src["member"], member_id=src["member_id"], content_hash=src["content_hash"],
                          hash_scheme=src["hash_scheme"]),
            weights_sha256=top["weights_sha256"], created_time=top["created_time"],
            extra=top.get("extra", {}),
        )


def _object(value: Any, what: str, required: Sequence[str], optional: Sequence[str] = ()) -> dict[str, Any]:
    if not isinstance(value, dict):
        raise BundleError(f"{what} must be a JSON object, got {type(value).__name__}")
    missing = [k for k in required if k not in value]
    if missing:
        raise BundleError(f"{what} is missing {', '.join(missing)}")
    unknown = sorted(set(value) - set(required) - set(optional))
    if unknown:
        raise BundleError(f"{what} has unknown keys {', '.join(unknown)}")
    return value


def _check_int(value: Any, name: str, minimum: int) -> None:
    if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
        raise BundleError(f"manifest {name} must be an int >= {minimum}, got {value!r}")


def _str_tuple(value: Any, name: str) -> tuple[str, ...]:
    if not isinstance(value, (list, tuple)) or not all(isinstance(v, str) and v for v in value):
        raise BundleError(f"manifest {name} must be a list of non-empty strings")
    if len(set(value)) != len(value):
        raise BundleError(f"manifest {name} has duplicate names")
    return tuple(value)


def canonical_json(data: Mapping[str, Any]) -> bytes:
    """The signed byte form of a manifest: sorted keys, no spaces, ASCII only."""
    try:
        return json.dumps(data, sort_keys=True, separators=(",", ":"), ensure_ascii=True,
                          allow_nan=False).encode("ascii")
    except ValueError as exc:
        raise BundleError(f"manifest is not canonical JSON: {exc}") from None


def signed_message(manifest: Manifest) -> bytes:
    """What the Ed25519 signature covers: domain tag, canonical manifest, newline, weights sha256."""
    return _SIGNING_DOMAIN + canonical_json(manifest.to_dict()) + b"\n" + manifest.weights_sha256.encode("ascii")


# ------------------------------------------------------------------------------------------- keys
@dataclass(frozen=True)
class KeyPair:
    """Paths of a saved signing key pair."""

    private: Path
    public: Path


def key_id(public_key: Ed25519PublicKey) -> str:
    """Short fingerprint of a public key: the first 16 hex digits of sha256 over its raw 32 bytes."""
    raw = public_key.public_bytes(serialization.Encoding.Raw, serialization.PublicFormat.Raw)
    return hashlib.sha256(raw).hexdigest()[:16]


def generate_keypair(out_dir: str | Path, *, force: bool = False) -> KeyPair:
    """Create an Ed25519 key pair in ``out_dir`` (private key mode 0600); refuse existing files unless ``force``."""
    out = Path(out_dir)
    pair = KeyPair(private=out / PRIVATE_KEY_FILE, public=out / PUBLIC_KEY_FILE)
    for path in (pair.private, pair.public):
        if path.exists() and not force:
            raise BundleError(f"refusing to overwrite existing {path} (use --force)")
    if out.exists() and not out.is_dir():
        raise BundleError(f"key directory {out} exists and is not a directory")
    out.mkdir(parents=True, exist_ok=True)
    key = Ed25519PrivateKey.generate()
    private_pem = key.private_bytes(serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8,
                                    serialization.NoEncryption())
    public_pem = key.public_key().public_bytes(serialization.Encoding.PEM,
                                               serialization.PublicFormat.SubjectPublicKeyInfo)
    _atomic_write(pair.private, private_pem, mode=0o600)
    _atomic_write(pair.public, public_pem, mode=0o644)
    return pair


def _key_path(path: str | Path, default_name: str) -> Path:
    p = Path(path)
    return p / default_name if p.is_dir() else p


def load_private_key(path: str | Path) -> Ed25519PrivateKey:
    """An Ed25519 private key from a PEM file (or a key directory made by :func:`generate_keypair`)."""
    p = _key_path(path, PRIVATE_KEY_FILE)
    data = _read_file(p, "private key")
    try:
        key = serialization.load_pem_private_key(data, password=None)
    except (ValueError, TypeError) as exc:
        raise BundleError(f"{p} is not an unencrypted PEM private key ({exc})") from None
    if not isinstance(key, Ed25519PrivateKey):
        raise BundleError(f"{p} holds a {type(key).__name__}, not an Ed25519 private key")
    return key


def load_public_key(path: str | Path) -> Ed25519PublicKey:
    """An Ed25519 public key from a PEM file (or a key directory made by :func:`generate_keypair`)."""
    p = _key_path(path, PUBLIC_KEY_FILE)
    data = _read_file(p, "public key")
    try:
        key = serialization.load_pem_public_key(data)
    except (ValueError, TypeError) as exc:
        raise BundleError(f"{p} is not a PEM public key ({exc})") from None
    if not isinstance(key, Ed25519PublicKey):
        raise BundleError(f"{p} holds a {type(key).__name__}, not an Ed25519 public key")
    return key


# ------------------------------------------------------------------------------------------- pool members
#: Default observation column names, in the order ``actors.env.PenaltyEnv`` builds its frames. Used only when
#: the member's metadata and the command line name none; any other frame size gets ``frame_<i>`` names.
_INITIATOR_FIELDS = (
    "t_norm", "ball_x", "ball_y", "ball_z", "ball_vx", "ball_vy", "ball_vz",
    "pelvis_rel_ball_x", "pelvis_rel_ball_y", "pelvis_rel_ball_z", "pelvis_vx", "pelvis_vy", "pelvis_vz",
    "yaw_cos", "yaw_sin", "keeper_rel_goal_x", "keeper_rel_goal_y", "keeper_vx", "keeper_vy", "aim_target_y",
    "can_act",
)
_RESPONDER_FIELDS = (
    "t_norm", "ball_x", "ball_y", "ball_z", "ball_vx", "ball_vy", "ball_vz",
    "pelvis_x", "pelvis_y", "pelvis_z", "pelvis_vx", "pelvis_vy", "pelvis_vz",
    "left_foot_rel_ball_x", "left_foot_rel_ball_y", "left_foot_rel_ball_z",
    "right_foot_rel_ball_x", "right_foot_rel_ball_y", "right_foot_rel_ball_z",
    "shooter_yaw_cos", "shooter_yaw_sin", "keeper_rel_goal_x", "keeper_rel_goal_y", "keeper_vx", "keeper_vy",
    "keeper_z", "keeper_up_z", "keeper_mode", "keeper_target_y", "can_act",
)


def default_fields(role: str, frame_dim: int, num_regions: int) -> tuple[str, ...]:
    """Column names for a ``role`` frame of ``frame_dim`` values (the env's layout where it matches)."""
    if role == "initiator" and frame_dim == len(_INITIATOR_FIELDS):
        return _INITIATOR_FIELDS
    if role == "responder" and frame_dim == len(_RESPONDER_FIELDS):
        return _RESPONDER_FIELDS
    if role == "responder" and frame_dim == len(_RESPONDER_FIELDS) + num_regions:
        return _RESPONDER_FIELDS + tuple(f"y_hat_{k}" for k in range(num_regions))
    return tuple(f"frame_{i}" for i in range(frame_dim))


def action_names(role: str, n_actions: int) -> tuple[str, ...]:
    """``region_k`` for the initiator (K actions); ``defer`` then ``cover_k`` for the responder (K + 1)."""
    if role == "initiator":
        return tuple(f"region_{k}" for k in range(n_actions))
    return ("defer", *(f"cover_{k}" for k in range(n_actions - 1)))


def _hash_pool_v1(tensors: Mapping[str, np.ndarray]) -> str:
    """The league pool's content hash: per sorted name, length-prefixed JSON [name, dtype, shape] and bytes."""
    h = hashlib.sha256()
    for name in sorted(tensors):
        arr = np.ascontiguousarray(tensors[name])
        header = json.dumps([name, arr.dtype.str, list(arr.shape)]).encode("utf-8")
        h.update(len(header).to_bytes(8, "little"))
        h.update(header)
        h.update(arr.nbytes.to_bytes(8, "little"))
        h.update(arr.tobytes())
    return h.hexdigest()


def _hash_weights_file_v1(tensors: Mapping[str, np.ndarray]) -> str:
    """The learners' weights-file hash: per sorted name, compact JSON [name, dtype, shape], newline, bytes."""
    h = hashlib.sha256()
    for name in sorted(tensors):
        arr = np.ascontiguousarray(tensors[name])
        h.update(json.dumps([name, arr.dtype.str, list(arr.shape)], separators=(",", ":")).encode())
        h.update(b"\n")
        h.update(arr.tobytes())
    return h.hexdigest()


@dataclass(frozen=True)
class PoolMember:
    """A hash-checked pool member as ``deploy/`` sees it: id, role, weights and the rest of its metadata."""

    key: str
    member_id: int
    role: str
    content_hash: str
    hash_scheme: str
    tensors: dict[str, np.ndarray]
    metadata: dict[str, Any]


def read_pool_member(stem: str | Path) -> PoolMember:
    """Read ``<stem>.safetensors`` + ``<stem>.json`` (``stem`` = ``POOL_DIR/<role>-<id>``) and check its hash.

    Tolerant of how the metadata names things: id from ``member_id`` or ``id`` (else the file name), role from
    ``role`` (else the file name), content hash from ``content_hash``, ``sha256`` or ``hash`` (else the
    safetensors metadata). The hash must match one known scheme: the pool's tensor hash, the learners'
    weights-file hash, or sha256 of the safetensors file bytes.
    """
    stem_path = Path(stem)
    if stem_path.suffix in (".json", ".safetensors"):
        stem_path = stem_path.with_suffix("")
    key = stem_path.name
    meta_path = stem_path.with_name(key + ".json")
    weights_path = stem_path.with_name(key + ".safetensors")
    raw_meta = _read_file(meta_path, "pool member metadata")
    try:
        metadata = json.loads(raw_meta.decode("utf-8"))
    except (UnicodeDecodeError, ValueError) as exc:
        raise BundleError(f"pool member metadata {meta_path} is not valid JSON ({exc})") from None
    if not isinstance(metadata, dict):
        raise BundleError(f"pool member metadata {meta_path} must be a JSON object")
    blob = _read_file(weights_path, "pool member weights")
    try:
        tensors = dict(safetensors.numpy.load(blob))
        file_meta = _safetensors_metadata(blob)
    except Exception as exc:  # safetensors raises its own error type for malformed files
        raise BundleError(f"pool member weights {weights_path} are not a readable safetensors file ({exc})") from None

    m = re.fullmatch(r"(initiator|responder)-(\d+)", key)
    role = metadata.get("role", m.group(1) if m else None)
    if role not in ROLES:
        raise BundleError(f"pool member {meta_path} has no valid role (got {role!r}; expected one of {ROLES})")
    member_id = metadata.get("member_id", metadata.get("id", int(m.group(2)) if m else None))
    if isinstance(member_id, bool) or not isinstance(member_id, int) or member_id < 0:
        raise BundleError(f"pool member {meta_path} has no valid id (got {member_id!r})")
    if m and (m.group(1), int(m.group(2))) != (role, member_id):
        raise BundleError(f"pool member {meta_path} describes {role}-{member_id}, not its own file name")
    content_hash = next((metadata[k] for k in ("content_hash", "sha256", "hash") if k in metadata),
                        file_meta.get("content_hash", file_meta.get("sha256")))
    if content_hash is None:
        raise BundleError(f"pool member {meta_path} records no content hash (content_hash / sha256 / hash)")
    if not isinstance(content_hash, str) or not _HEX64.fullmatch(content_hash):
        raise BundleError(f"pool member {meta_path} content hash must be a hex sha256, got {content_hash!r}")
    schemes = {"pool-tensors-v1": lambda: _hash_pool_v1(tensors),
               "weights-file-v1": lambda: _hash_weights_file_v1(tensors),
               "file-sha256": lambda: hashlib.sha256(blob).hexdigest()}
    scheme = next((name for name, fn in schemes.items() if fn() == content_hash), None)
    if scheme is None:
        raise BundleError(f"pool member {weights_path} does not match its recorded content hash "
                          f"{content_hash[:12]}… (corrupt or modified)")
    return PoolMember(key=key, member_id=member_id, role=role, content_hash=content_hash, hash_scheme=scheme,
                      tensors=tensors, metadata=metadata)


def _safetensors_metadata(blob: bytes) -> dict[str, str]:
    n = int.from_bytes(blob[:8], "little")
    header = json.loads(blob[8:8 + n])
    meta = header.get("__metadata__") or {}
    return dict(meta) if isinstance(meta, dict) else {}


def infer_layers(tensor_names: Sequence[str], activation: str,
                 actor_prefix: str | None = None) -> tuple[str, list[tuple[str, str | None]]]:
    """Find the actor MLP among ``tensor_names``: ``<p>actor.<i>.weight`` by index, then ``<p>actor_head.weight``.

    Returns the name root ``<p>`` (stripped in the bundle) and (weight, bias-or-None) pairs in order. With
    several candidate actors (e.g. an estimator beside a policy) ``actor_prefix`` must name one.
    """
    if activation not in ACTIVATIONS:
        raise BundleError(f"activation must be one of {ACTIVATIONS}, got {activation!r}")
    names = set(tensor_names)
    pattern = re.compile(r"^(?P<root>(?:.*\.)?)(?P<actor>actor)\.(?P<idx>\d+)\.weight$")
    found: dict[str, list[tuple[int, str]]] = {}
    for name in names:
        mm = pattern.match(name)
        if mm:
            found.setdefault(mm.group("root") + "actor", []).append((int(mm.group("idx")), name))
    for name in names:
        if name.endswith("actor_head.weight"):
            found.setdefault(name[: -len("_head.weight")], [])
    if actor_prefix is not None:
        if actor_prefix not in found:
            raise BundleError(f"no actor tensors under prefix {actor_prefix!r} (found {sorted(found) or 'none'})")
        prefix = actor_prefix
    elif len(found) == 1:
        prefix = next(iter(found))
    elif not found:
        raise BundleError("no actor layers found (expected tensors named like actor.0.weight or actor_head.weight)")
    else:
        raise BundleError(f"several actors found ({', '.join(sorted(found))}); choose one with --actor-prefix")
    weights = [w for _, w in sorted(found[prefix])]
    if prefix + "_head.weight" in names:
        weights.append(prefix + "_head.weight")
    pairs: list[tuple[str, str | None]] = []
    for w in weights:
        b = w[: -len("weight")] + "bias"
        pairs.append((w, b if b in names else None))
    root = prefix[: -len("actor")]
    return root, pairs


def _norm_tensor(tensors: Mapping[str, np.ndarray], root: str, kind: str) -> np.ndarray | None:
    for name in (f"{root}obs_norm.{kind}", f"obs_norm.{kind}", f"{root}obs_{kind}", f"obs_{kind}"):
        if name in tensors:
            return np.asarray(tensors[name])
    return None


def build_bundle_contents(member: PoolMember, *, robot: str | None = None, activation: str | None = None,
                          actor_prefix: str | None = None, history_len: int | None = None,
                          frame_dim: int | None = None, fields: Sequence[str] | None = None,
                          norm_eps: float | None = None, norm_clip: float | None = None,
                          created_time: float | None = None) -> tuple[Manifest, dict[str, np.ndarray]]:
    """The manifest (without a valid ``weights_sha256`` yet) and float32 tensors of a bundle for ``member``.

    Unstated facts come from the member: the obs shape from its metadata ``obs_shape`` (2-D) or from the
    normaliser's length; the action count from the last layer; the robot from the role.
    """
    meta = member.metadata
    act = activation or meta.get("activation") or "tanh"
    root, pairs = infer_layers(list(member.tensors), act, actor_prefix)
    out: dict[str, np.ndarray] = {}
    layers: list[Layer] = []
    for i, (w, b) in enumerate(pairs):
        last = i == len(pairs) - 1
        wn = w[len(root):]
        bn = b[len(root):] if b is not None else None
        out[wn] = _float32(member.tensors[w], w)
        if b is not None and bn is not None:
            out[bn] = _float32(member.tensors[b], b)
        layers.append(Layer(weight=wn, bias=bn, activation="identity" if last else act))
    first = out[layers[0].weight]
    if first.ndim != 2:
        raise BundleError(f"tensor {pairs[0][0]} must be 2-D, got shape {first.shape}")
    in_dim = first.shape[1]
    hidden = tuple(int(out[lay.weight].shape[0]) for lay in layers[:-1])
    n_actions = int(out[layers[-1].weight].shape[0])

    mean = _norm_tensor(member.tensors, root, "mean")
    var = _norm_tensor(member.tensors, root, "var")
    if (mean is None) != (var is None):
        raise BundleError(f"pool member {member.key} carries only one of the normaliser's mean and var")
    obs_shape = meta.get("obs_shape")
    if frame_dim is None:
        if isinstance(obs_shape, list) and len(obs_shape) == 2:
            frame_dim = int(obs_shape[1])
        elif mean is not None and mean.ndim == 1 and in_dim % mean.shape[0] == 0:
            frame_dim = int(mean.shape[0])
        elif history_len is not None and in_dim % history_len == 0:
            frame_dim = in_dim // history_len
        else:
            raise BundleError(f"cannot tell the frame size of {member.key} (input {in_dim}); give --frame-dim")
    if history_len is None:
        if isinstance(obs_shape, list) and len(obs_shape) == 2:
            history_len = int(obs_shape[0])
        elif in_dim % frame_dim == 0:
            history_len = in_dim // frame_dim
        else:
            raise BundleError(f"input size {in_dim} of {member.key} is not a multiple of frame size {frame_dim}")
    if history_len * frame_dim != in_dim:
        raise BundleError(f"obs layout {history_len}x{frame_dim} does not match the network input {in_dim}")
    if mean is not None and var is not None:
        out[NORM_MEAN] = _float32(mean, "normaliser mean")
        out[NORM_VAR] = _float32(var, "normaliser var")

    role = member.role
    num_regions = n_actions if role == "initiator" else n_actions - 1
    manifest = Manifest(
        role=role, robot=robot or ROLE_ROBOT[role],
        obs=ObsLayout(history_len=history_len, frame_dim=frame_dim,
                      fields=tuple(fields) if fields else tuple(meta.get("obs_fields") or
                                                                 default_fields(role, frame_dim, num_regions)),
                      norm_eps=norm_eps if norm_eps is not None else float(meta.get("norm_eps", 1e-8)),
                      norm_clip=norm_clip if norm_clip is not None else float(meta.get("norm_clip", 10.0))),
        actions=tuple(meta.get("action_names") or action_names(role, n_actions)),
        network=Network(hidden=hidden, activation=act, layers=tuple(layers)),
        source=Source(member=member.key, member_id=member.member_id, content_hash=member.content_hash,
                      hash_scheme=member.hash_scheme),
        weights_sha256="0" * 64,
        created_time=time.time() if created_time is None else created_time,
    )
    check_tensors(manifest, out)
    return manifest, out


def _float32(arr: np.ndarray, name: str) -> np.ndarray:
    a = np.asarray(arr)
    if a.dtype.kind not in "biuf":
        raise BundleError(f"tensor {name} has non-numeric dtype {a.dtype}")
    out = np.ascontiguousarray(a, dtype=np.float32)
    if not np.all(np.isfinite(out)):
        raise BundleError(f"tensor {name} has non-finite values (after conversion to float32)")
    return out


def check_tensors(manifest: Manifest, tensors: Mapping[str, np.ndarray]) -> None:
    """Check that ``tensors`` fit ``manifest``: each layer's weight/bias present, float32, finite, chained."""
    dim = manifest.obs.flat_dim
    for i, lay in enumerate(manifest.network.layers):
        if lay.weight not in tensors:
            raise BundleError(f"bundle weights lack layer {i} tensor {lay.weight!r}")
        w = tensors[lay.weight]
        if w.dtype != np.float32 or w.ndim != 2 or w.shape[1] != dim:
            raise BundleError(f"bundle tensor {lay.weight!r} must be float32 [out, {dim}], got {w.dtype} {w.shape}")
        if lay.bias is not None:
            if lay.bias not in tensors:
                raise BundleError(f"bundle weights lack layer {i} tensor {lay.bias!r}")
            b = tensors[lay.bias]
            if b.dtype != np.float32 or b.shape != (w.shape[0],):
                raise BundleError(f"bundle tensor {lay.bias!r} must be float32 [{w.shape[0]}], got {b.dtype} {b.shape}")
        if i < len(manifest.network.hidden) and w.shape[0] != manifest.network.hidden[i]:
            raise BundleError(f"bundle layer {i} has {w.shape[0]} outputs, manifest hidden says "
                              f"{manifest.network.hidden[i]}")
        dim = w.shape[0]
    if dim != len(manifest.actions):
        raise BundleError(f"bundle network gives {dim} logits for {len(manifest.actions)} actions")
    has_mean, has_var = NORM_MEAN in tensors, NORM_VAR in tensors
    if has_mean != has_var:
        raise BundleError(f"bundle weights carry only one of {NORM_MEAN!r} and {NORM_VAR!r}")
    if has_mean:
        ok = {(manifest.obs.frame_dim,), (manifest.obs.history_len, manifest.obs.frame_dim),
              (manifest.obs.flat_dim,)}
        for name in (NORM_MEAN, NORM_VAR):
            t = tensors[name]
            if t.dtype != np.float32 or t.shape not in ok:
                raise BundleError(f"bundle tensor {name!r} must be float32 of shape [frame_dim], "
                                  f"[history_len, frame_dim] or [history_len*frame_dim], got {t.dtype} {t.shape}")
        if np.any(tensors[NORM_VAR] < 0):
            raise BundleError(f"bundle tensor {NORM_VAR!r} has negative variances")
    for name, t in tensors.items():
        if not np.all(np.isfinite(t)):
            raise BundleError(f"bundle tensor {name!r} has non-finite values")


# ------------------------------------------------------------------------------------------- bundles
@dataclass(frozen=True)
class Bundle:
    """A verified bundle: its manifest, its float32 tensors and the id of the key that signed it."""

    manifest: Manifest
    tensors: dict[str, np.ndarray]
    key_id: str
    path: Path


def sign_bundle(manifest: Manifest, tensors: Mapping[str, np.ndarray],
                key: Ed25519PrivateKey) -> tuple[Manifest, dict[str, bytes]]:
    """Serialise ``tensors``, fill ``manifest.weights_sha256`` and sign; return the manifest and file bytes."""
    check_tensors(manifest, tensors)
    blob = safetensors.numpy.save({k: np.ascontiguousarray(v) for k, v in sorted(tensors.items())},
                                  metadata={"format": BUNDLE_FORMAT})
    data = manifest.to_dict()
    data["weights_sha256"] = hashlib.sha256(blob).hexdigest()
    final = Manifest.from_dict(data)
    signature = {"format": SIGNATURE_FORMAT, "algorithm": "ed25519", "key_id": key_id(key.public_key()),
                 "signature": base64.b64encode(key.sign(signed_message(final))).decode("ascii")}
    files = {WEIGHTS_FILE: blob,
             MANIFEST_FILE: (json.dumps(final.to_dict(), indent=2, sort_keys=True) + "\n").encode("utf-8"),
             SIGNATURE_FILE: (json.dumps(signature, indent=2, sort_keys=True) + "\n").encode("utf-8")}
    return final, files


def write_bundle(files: Mapping[str, bytes], out: str | Path, *, force: bool = False) -> Path:
    """Write bundle files to ``out`` (a directory, or a ``.tar`` file) atomically; refuse to overwrite unless ``force``."""
    out_path = Path(out)
    if (out_path.exists() or out_path.is_symlink()) and not force:
        raise BundleError(f"refusing to overwrite existing {out_path} (use --force)")
    out_path.parent.mkdir(parents=True, exist_ok=True)
    if out_path.suffix == ".tar":
        if out_path.is_dir():
            raise BundleError(f"{out_path} is a directory; cannot replace it with a .tar bundle")
        buf = io.BytesIO()
        with tarfile.open(fileobj=buf, mode="w", format=tarfile.PAX_FORMAT) as tar:
            for name in BUNDLE_FILES:
                info = tarfile.TarInfo(name)
                info.size = len(files[name])
                info.mode = 0o644
                info.mtime = int(time.time())
                tar.addfile(info, io.BytesIO(files[name]))
        _atomic_write(out_path, buf.getvalue(), mode=0o644)
        return out_path
    if out_path.exists() and not out_path.is_dir():
        raise BundleError(f"{out_path} exists and is not a directory; cannot replace it with a bundle directory")
    tmp = Path(tempfile.mkdtemp(prefix=f".{out_path.name}.", suffix=".tmp", dir=out_path.parent))
    try:
        for name in BUNDLE_FILES:
            _write_synced(tmp / name, files[name], 0o644)
        _fsync_dir(tmp)
        if out_path.exists():
            old = out_path.with_name(f".{out_path.name}.old-{os.getpid()}-{time.monotonic_ns()}")
            os.replace(out_path, old)
            os.replace(tmp, out_path)
            shutil.rmtree(old, ignore_errors=True)
        else:
            os.replace(tmp, out_path)
        _fsync_dir(out_path.parent)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return out_path


def export_bundle(member: PoolMember, key: Ed25519PrivateKey, out: str | Path, *, force: bool = False,
                  **options: Any) -> Manifest:
    """Build, sign and write the bundle of ``member`` (``options``: see :func:`build_bundle_contents`)."""
    out_path = Path(out)
    if (out_path.exists() or out_path.is_symlink()) and not force:
        raise BundleError(f"refusing to overwrite existing {out_path} (use --force)")
    manifest, tensors = build_bundle_contents(member, **options)
    final, files = sign_bundle(manifest, tensors, key)
    write_bundle(files, out_path, force=force)
    return final


def read_bundle_files(path: str | Path) -> dict[str, bytes]:
    """The three files of a bundle directory or ``.tar`` (read in memory; nothing is extracted to disk)."""
    p = Path(path)
    if not p.exists():
        raise BundleError(f"bundle {p} does not exist")
    files: dict[str, bytes] = {}
    if p.is_dir():
        for name in BUNDLE_FILES:
            fp = p / name
            if not fp.is_file():
                raise BundleError(f"bundle {p} is missing {name}")
            files[name] = _read_file(fp, f"bundle {name}")
        return files
    try:
        with tarfile.open(p, mode="r:") as tar:
            for member in tar.getmembers():
                name = member.name[2:] if member.name.startswith("./") else member.name
                if name not in BUNDLE_FILES:
                    continue
                if not member.isfile():
                    raise BundleError(f"bundle {p}: {name} is not a regular file")
                if name in files:
                    raise BundleError(f"bundle {p}: {name} appears twice")
                if member.size > MAX_FILE_BYTES:
                    raise BundleError(f"bundle {p}: {name} is larger than {MAX_FILE_BYTES} bytes")
                fh = tar.extractfile(member)
                if fh is None:
                    raise BundleError(f"bundle {p}: {name} cannot be read")
                files[name] = fh.read()
    except (tarfile.TarError, OSError) as exc:
        raise BundleError(f"bundle {p} is neither a directory nor a readable tar ({exc})") from None
    for name in BUNDLE_FILES:
        if name not in files:
            raise BundleError(f"bundle {p} is missing {name}")
    return files


def parse_manifest(data: bytes, where: str) -> Manifest:
    """Parse ``manifest.json`` bytes strictly."""
    try:
        obj = json.loads(data.decode("utf-8"))
    except (UnicodeDecodeError, ValueError) as exc:
        raise BundleError(f"{where}: manifest.json is not valid JSON ({exc})") from None
    try:
        return Manifest.from_dict(obj)
    except BundleError as exc:
        raise BundleError(f"{where}: {exc}") from None
    except (TypeError, ValueError) as exc:
        raise BundleError(f"{where}: malformed manifest ({exc})") from None


def _parse_signature(data: bytes, where: str) -> tuple[str, bytes]:
    try:
        obj = json.loads(data.decode("utf-8"))
        sig = _object(obj, "signature", required=("format", "algorithm", "key_id", "signature"))
        if sig["format"] != SIGNATURE_FORMAT or sig["algorithm"] != "ed25519":
            raise BundleError(f"signature must be {SIGNATURE_FORMAT!r} ed25519, got {sig['format']!r} "
                              f"{sig['algorithm']!r}")
        if not isinstance(sig["key_id"], str) or not isinstance(sig["signature"], str):
            raise BundleError("signature key_id and signature must be strings")
        raw = base64.b64decode(sig["signature"], validate=True)
    except BundleError as exc:
        raise BundleError(f"{where}: {exc}") from None
    except (UnicodeDecodeError, ValueError) as exc:
        raise BundleError(f"{where}: signature file is malformed ({exc})") from None
    if len(raw) != 64:
        raise BundleError(f"{where}: signature must be 64 bytes, got {len(raw)}")
    return sig["key_id"], raw


def load_bundle(path: str | Path, public_key: Ed25519PublicKey) -> Bundle:
    """Verify and load a bundle (see the module docstring for the checks); :class:`BundleError` if any fails."""
    where = f"bundle {path}"
    files = read_bundle_files(path)
    manifest = parse_manifest(files[MANIFEST_FILE], where)
    signer, raw = _parse_signature(files[SIGNATURE_FILE], where)
    expected = key_id(public_key)
    if signer != expected:
        raise BundleError(f"{where} was signed by key {signer}, not by the given public key {expected}")
    try:
        public_key.verify(raw, signed_message(manifest))
    except InvalidSignature:
        raise BundleError(f"{where}: signature does not match the manifest (tampered manifest or wrong key)") from None
    actual = hashlib.sha256(files[WEIGHTS_FILE]).hexdigest()
    if actual != manifest.weights_sha256:
        raise BundleError(f"{where}: {WEIGHTS_FILE} does not match the signed hash "
                          f"(sha256 {actual[:12]}… vs {manifest.weights_sha256[:12]}…): tampered or corrupt")
    return Bundle(manifest=manifest, tensors=_load_tensors(files[WEIGHTS_FILE], manifest, where),
                  key_id=signer, path=Path(path))


def inspect_bundle(path: str | Path) -> tuple[Manifest, str, bool]:
    """(manifest, signer key id, weights match the manifest hash) without checking the signature."""
    where = f"bundle {path}"
    files = read_bundle_files(path)
    manifest = parse_manifest(files[MANIFEST_FILE], where)
    signer, _ = _parse_signature(files[SIGNATURE_FILE], where)
    intact = hashlib.sha256(files[WEIGHTS_FILE]).hexdigest() == manifest.weights_sha256
    return manifest, signer, intact


def _load_tensors(blob: bytes, manifest: Manifest, where: str) -> dict[str, np.ndarray]:
    try:
        tensors = {k: np.array(v, copy=True) for k, v in safetensors.numpy.load(blob).items()}
    except Exception as exc:  # safetensors raises its own error type for malformed files
        raise BundleError(f"{where}: {WEIGHTS_FILE} is not a readable safetensors file ({exc})") from None
    try:
        check_tensors(manifest, tensors)
    except BundleError as exc:
        raise BundleError(f"{where}: {exc}") from None
    return tensors


# ------------------------------------------------------------------------------------------- files
def _read_file(path: Path, what: str) -> bytes:
    try:
        if path.stat().st_size > MAX_FILE_BYTES:
            raise BundleError(f"{what} {path} is larger than {MAX_FILE_BYTES} bytes")
        return path.read_bytes()
    except FileNotFoundError:
        raise BundleError(f"{what} {path} does not exist") from None
    except IsADirectoryError:
        raise BundleError(f"{what} {path} is a directory, not a file") from None
    except OSError as exc:
        raise BundleError(f"{what} {path} cannot be read ({exc.strerror})") from None


def _write_synced(path: Path, data: bytes, mode: int) -> None:
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, mode)
    with os.fdopen(fd, "wb") as fh:
        fh.write(data)
        fh.flush()
        os.fsync(fh.fileno())


def _fsync_dir(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _atomic_write(path: Path, data: bytes, mode: int) -> None:
    tmp = path.with_name(f".{path.name}.{os.getpid()}-{time.monotonic_ns()}.tmp")
    try:
        _write_synced(tmp, data, mode)
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    _fsync_dir(path.parent)


# ------------------------------------------------------------------------------------------- CLI
class _Parser(argparse.ArgumentParser):
    """argparse that reports usage errors as one line (exit 2)."""

    def error(self, message: str) -> None:  # type: ignore[override]
        raise BundleError(f"{self.prog}: {message}")


def _fields_arg(text: str) -> list[str]:
    if text.startswith("@"):
        try:
            text = Path(text[1:]).read_text(encoding="utf-8")
        except OSError as exc:
            raise argparse.ArgumentTypeError(f"cannot read field list {text[1:]}: {exc.strerror}") from None
    return [f.strip() for f in re.split(r"[,\s]+", text) if f.strip()]


def _parser() -> argparse.ArgumentParser:
    p = _Parser(prog="python -m deploy.bundle", description="Export, sign, verify and inspect policy bundles.")
    sub = p.add_subparsers(dest="cmd", required=True, parser_class=_Parser)
    k = sub.add_parser("keygen", help="create an Ed25519 signing key pair")
    k.add_argument("--out", required=True, help="key directory (signing_key.pem, signing_key.pub.pem)")
    k.add_argument("--force", action="store_true", help="replace existing key files")
    e = sub.add_parser("export", help="bundle a finished pool member")
    e.add_argument("--member", required=True, help="POOL_DIR/<role>-<id> (without extension)")
    e.add_argument("--key", required=True, help="private key PEM (or key directory)")
    e.add_argument("--out", required=True, help="bundle directory, or a path ending in .tar")
    e.add_argument("--force", action="store_true", help="replace an existing --out")
    e.add_argument("--robot", choices=ROBOTS, help="robot (default: g1 for the initiator, go2 for the responder)")
    e.add_argument("--activation", choices=ACTIVATIONS, help="hidden activation (default: metadata or tanh)")
    e.add_argument("--actor-prefix", help="tensor prefix of the actor, e.g. model.actor")
    e.add_argument("--history-len", type=int, help="observation history length (default: from the member)")
    e.add_argument("--frame-dim", type=int, help="values per observation frame (default: from the member)")
    e.add_argument("--obs-fields", type=_fields_arg, help="comma-separated frame column names, or @FILE")
    e.add_argument("--norm-eps", type=float, help="normaliser epsilon (default 1e-8)")
    e.add_argument("--norm-clip", type=float, help="normaliser clip (default 10)")
    v = sub.add_parser("verify", help="verify a bundle's signature and weights")
    v.add_argument("--bundle", required=True)
    v.add_argument("--pubkey", required=True, help="public key PEM (or key directory)")
    i = sub.add_parser("info", help="print a bundle's manifest (signature not checked)")
    i.add_argument("--bundle", required=True)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """CLI entry point; returns the exit status (0 ok, 2 bad input)."""
    try:
        args = _parser().parse_args(argv)
        if args.cmd == "keygen":
            pair = generate_keypair(args.out, force=args.force)
            pub = load_public_key(pair.public)
            print(f"wrote {pair.private} and {pair.public} (key id {key_id(pub)})")
        elif args.cmd == "export":
            member = read_pool_member(args.member)
            manifest = export_bundle(
                member, load_private_key(args.key), args.out, force=args.force, robot=args.robot,
                activation=args.activation, actor_prefix=args.actor_prefix, history_len=args.history_len,
                frame_dim=args.frame_dim, fields=args.obs_fields, norm_eps=args.norm_eps, norm_clip=args.norm_clip)
            print(f"exported {member.key} -> {args.out} ({manifest.role}/{manifest.robot}, "
                  f"{len(manifest.actions)} actions, weights sha256 {manifest.weights_sha256[:12]}…)")
        elif args.cmd == "verify":
            bundle = load_bundle(args.bundle, load_public_key(args.pubkey))
            m = bundle.manifest
            print(f"OK {args.bundle}: {m.role}/{m.robot} from {m.source.member}, signed by {bundle.key_id}")
        else:
            manifest, signer, intact = inspect_bundle(args.bundle)
            print(json.dumps({"manifest": manifest.to_dict(), "signed_by": signer, "weights_intact": intact,
                              "signature_checked": False}, indent=2, sort_keys=True))
    except BundleError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:
        print(f"error: {exc.filename or ''} {exc.strerror or exc}".strip(), file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
