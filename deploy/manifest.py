"""A bundle's manifest: what a robot needs to know about the policy it runs, parsed strictly.

``manifest.json`` (format :data:`BUNDLE_FORMAT`) holds: role and robot, a monotonic ``version`` (a robot
installs only bundles newer than the one it has), the observation layout with a valid range per column, the
action names, the network as an explicit layer list, the pool member it came from, the sha256 of
``policy.safetensors``, the creation time, the joint count of the robot it was made for, and ``env``: the
game and body configuration (:class:`configs.schema.EnvConfig`) whose skills the robot runs at 50 Hz.

The signature (:mod:`deploy.keys`) covers :func:`signed_message`: a domain tag, the canonical manifest bytes
(:func:`canonical_json`) and the weights sha256. Any malformed field raises :class:`BundleError` (one line).

Calling loop (export writes it, verification reads it)::

    manifest = Manifest(role=..., robot=..., version=7, obs=ObsLayout(...), ..., env=cfg.env)
    text = json.dumps(manifest.to_dict())                 # export
    manifest = parse_manifest(data, where="bundle b.tar") # verify: strict, every key known and typed
"""

from __future__ import annotations

import json
import math
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from configs.loader import ConfigError, from_dict, to_dict
from configs.schema import EnvConfig

BUNDLE_FORMAT = "penalty-league/bundle/2"
ROLES = ("initiator", "responder")
ROBOTS = ("g1", "go2")
#: The robot each role plays in the paper: the G1 humanoid shoots, the Go2 quadruped keeps.
ROLE_ROBOT = {"initiator": "g1", "responder": "go2"}
ACTIVATIONS = ("identity", "tanh", "relu", "elu", "sigmoid")
HEADS = ("categorical", "hazard")
#: The one content-hash scheme of pool members (:func:`common.files.tensor_hash`).
HASH_SCHEME = "tensor-hash-v1"
NORM_MEAN = "obs_mean"
NORM_VAR = "obs_var"
#: Skill kinds a bundle may name: model-based skills built from the robot model alone. A ``policy`` skill
#: needs its network file, which bundle format 2 does not carry.
BUNDLE_SKILLS = ("hold", "reference")

_HEX64 = re.compile(r"[0-9a-f]{64}")
_SIGNING_DOMAIN = b"penalty-league/bundle-signature/2\n"


class BundleError(ValueError):
    """A bundle, key, store or pool member is missing, malformed, tampered, revoked or not newer (one line)."""


# ------------------------------------------------------------------------------------------- column ranges
#: (pattern, low, high) by column name, first match wins: the valid range of an observation column. A frame
#: with any value outside its column's range is refused by the runner (a finite 1e30 is not an observation).
_RANGES: tuple[tuple[str, float, float], ...] = (
    (r"t_norm", -0.01, 2.0),
    (r"(shooter_)?yaw_(cos|sin)", -1.001, 1.001),
    (r"keeper_mode", 0.0, 1.0),
    (r"can_act", 0.0, 1.0),
    (r"keeper_up_z", -1.001, 1.001),
    (r"y_hat_\d+", 0.0, 1.0),
    (r".*target_y", -10.0, 10.0),
    (r".*_v[xyz]", -50.0, 50.0),
    (r".*_[xyz]", -50.0, 50.0),
)
_UNKNOWN_RANGE = (-1.0e4, 1.0e4)


def default_range(field_name: str) -> tuple[float, float]:
    """The valid (low, high) of an observation column, from its name (``frame_<i>``: ±1e4)."""
    for pattern, lo, hi in _RANGES:
        if re.fullmatch(pattern, field_name):
            return lo, hi
    return _UNKNOWN_RANGE


# ------------------------------------------------------------------------------------------- parts
@dataclass(frozen=True)
class ObsLayout:
    """Observation histories ``[history_len, frame_dim]``, oldest frame first; ``fields`` names the columns,
    ``low`` / ``high`` bound each column.

    ``norm_eps`` / ``norm_clip`` apply when the bundle carries ``obs_mean`` / ``obs_var``:
    ``clip((x - mean) / sqrt(var + eps), -clip, clip)``.
    """

    history_len: int
    frame_dim: int
    fields: tuple[str, ...]
    low: tuple[float, ...]
    high: tuple[float, ...]
    norm_eps: float = 1e-8
    norm_clip: float = 10.0

    def __post_init__(self) -> None:
        check_int(self.history_len, "obs.history_len", 1)
        check_int(self.frame_dim, "obs.frame_dim", 1)
        fields = str_tuple(self.fields, "obs.fields")
        if len(fields) != self.frame_dim:
            raise BundleError(f"manifest obs.fields has {len(fields)} names but obs.frame_dim is {self.frame_dim}")
        object.__setattr__(self, "fields", fields)
        for name in ("low", "high"):
            v = getattr(self, name)
            if not isinstance(v, (list, tuple)) or len(v) != self.frame_dim or not all(_finite(x) for x in v):
                raise BundleError(f"manifest obs.{name} must be {self.frame_dim} finite numbers")
            object.__setattr__(self, name, tuple(float(x) for x in v))
        if any(lo >= hi for lo, hi in zip(self.low, self.high, strict=True)):
            raise BundleError("manifest obs.low must be below obs.high in every column")
        for name in ("norm_eps", "norm_clip"):
            v = getattr(self, name)
            if not _finite(v) or v <= 0:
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
    """An MLP actor with a Categorical head: ``layers`` in evaluation order, the last one giving the head's
    inputs. ``head`` ``categorical``: those are the logits; ``hazard`` (a responder's wait / commit head,
    :mod:`learners.model`): a commitment rate and side logits, turned into probabilities with ``hazard_step``
    = Δt / T."""

    hidden: tuple[int, ...]
    activation: str
    layers: tuple[Layer, ...]
    head: str = "categorical"
    hazard_step: float = 0.0

    def __post_init__(self) -> None:
        hidden = tuple(self.hidden) if isinstance(self.hidden, (list, tuple)) else None
        if hidden is None or not all(isinstance(h, int) and not isinstance(h, bool) and h >= 1 for h in hidden):
            raise BundleError(f"manifest network.hidden must be a list of positive ints, got {self.hidden!r}")
        object.__setattr__(self, "hidden", hidden)
        if self.activation not in ACTIVATIONS:
            raise BundleError(f"manifest network.activation must be one of {ACTIVATIONS}, got {self.activation!r}")
        if self.head not in HEADS:
            raise BundleError(f"manifest network.head must be one of {HEADS}, got {self.head!r}")
        if self.head == "hazard" and not (_finite(self.hazard_step) and 0 < self.hazard_step <= 1):
            raise BundleError(f"manifest network.hazard_step must be in (0, 1] for a hazard head, "
                              f"got {self.hazard_step!r}")
        if self.head == "categorical" and self.hazard_step != 0:
            raise BundleError(f"manifest network.hazard_step is only for a hazard head, got {self.hazard_step!r}")
        if not isinstance(self.layers, (list, tuple)) or not self.layers \
                or not all(isinstance(layer, Layer) for layer in self.layers):
            raise BundleError("manifest network.layers must be a non-empty list of layers")
        if len(self.layers) != len(hidden) + 1:
            raise BundleError(f"manifest network has {len(self.layers)} layers for {len(hidden)} hidden sizes "
                              f"(expected {len(hidden) + 1})")
        object.__setattr__(self, "layers", tuple(self.layers))


@dataclass(frozen=True)
class Estimator:
    """The frozen intent estimator f_ω a keeper policy reads: ``layers`` (tanh hidden, identity last) map the
    history of the ``frame_dim`` columns the robot side sends to K side logits; ŷ = softmax is appended to each
    frame, so the policy's frames are ``frame_dim + num_sides`` wide. Its normaliser (tensors
    :data:`EST_NORM_MEAN` / :data:`EST_NORM_VAR`, optional) is ``clip((x - mean) / sqrt(var + eps), -clip, clip)``."""

    history_len: int
    frame_dim: int
    num_sides: int
    layers: tuple[Layer, ...]
    norm_eps: float = 1e-8
    norm_clip: float = 10.0

    def __post_init__(self) -> None:
        check_int(self.history_len, "estimator.history_len", 1)
        check_int(self.frame_dim, "estimator.frame_dim", 1)
        check_int(self.num_sides, "estimator.num_sides", 2)
        if not isinstance(self.layers, (list, tuple)) or not self.layers \
                or not all(isinstance(layer, Layer) for layer in self.layers):
            raise BundleError("manifest estimator.layers must be a non-empty list of layers")
        object.__setattr__(self, "layers", tuple(self.layers))
        if not (_finite(self.norm_eps) and self.norm_eps > 0 and _finite(self.norm_clip) and self.norm_clip > 0):
            raise BundleError("manifest estimator norm_eps and norm_clip must be positive numbers")


EST_NORM_MEAN = "estimator.obs_norm.mean"
EST_NORM_VAR = "estimator.obs_norm.var"


@dataclass(frozen=True)
class Source:
    """The pool member a bundle was exported from (its content hash is :data:`HASH_SCHEME`)."""

    member: str
    member_id: int
    content_hash: str

    def __post_init__(self) -> None:
        if not isinstance(self.member, str) or not self.member:
            raise BundleError(f"manifest source.member must be a non-empty string, got {self.member!r}")
        check_int(self.member_id, "source.member_id", 0)
        if not isinstance(self.content_hash, str) or not _HEX64.fullmatch(self.content_hash):
            raise BundleError(f"manifest source.content_hash must be a hex sha256, got {self.content_hash!r}")


@dataclass(frozen=True)
class Manifest:
    """Everything a robot needs to know about a bundle's policy (``manifest.json``)."""

    role: str
    robot: str
    version: int
    num_joints: int
    obs: ObsLayout
    actions: tuple[str, ...]
    network: Network
    source: Source
    weights_sha256: str
    created_time: float
    env: EnvConfig
    format: str = BUNDLE_FORMAT
    estimator: Estimator | None = None

    def __post_init__(self) -> None:
        if self.format != BUNDLE_FORMAT:
            raise BundleError(f"manifest format must be {BUNDLE_FORMAT!r}, got {self.format!r}")
        if self.role not in ROLES:
            raise BundleError(f"manifest role must be one of {ROLES}, got {self.role!r}")
        if self.robot not in ROBOTS:
            raise BundleError(f"manifest robot must be one of {ROBOTS}, got {self.robot!r}")
        check_int(self.version, "version", 1)
        check_int(self.num_joints, "num_joints", 1)
        actions = str_tuple(self.actions, "actions")
        if len(actions) < 2:
            raise BundleError(f"manifest actions needs at least 2 names, got {list(actions)}")
        object.__setattr__(self, "actions", actions)
        if not isinstance(self.weights_sha256, str) or not _HEX64.fullmatch(self.weights_sha256):
            raise BundleError(f"manifest weights_sha256 must be a hex sha256, got {self.weights_sha256!r}")
        if not _finite(self.created_time) or self.created_time < 0:
            raise BundleError(f"manifest created_time must be a finite unix time, got {self.created_time!r}")
        est = self.estimator
        if est is not None and (self.role != "responder" or est.history_len != self.obs.history_len
                                or est.frame_dim + est.num_sides != self.obs.frame_dim):
            raise BundleError(f"manifest estimator reads {est.history_len}x{est.frame_dim} histories with "
                              f"{est.num_sides} sides; a responder's {self.obs.history_len}x{self.obs.frame_dim} "
                              f"frames must be those plus ŷ")
        object.__setattr__(self, "created_time", float(self.created_time))
        if not isinstance(self.env, EnvConfig):
            raise BundleError("manifest env must be an EnvConfig")
        skill = self.env.skills.shooter if self.robot == "g1" else self.env.skills.keeper
        if skill not in BUNDLE_SKILLS:
            raise BundleError(f"manifest env names skill {skill!r} for {self.robot}; a bundle carries only "
                              f"model-based skills {BUNDLE_SKILLS}")

    @property
    def safe_action(self) -> int | None:
        """Index of ``defer`` (the responder's safe choice), or None (stand: the shooter's safe act, and the
        keeper's when its action 0 is ``wait``, which keeps whatever is in force)."""
        return self.actions.index("defer") if "defer" in self.actions else None

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON form (the inverse of :meth:`from_dict`)."""
        return {
            "format": self.format, "role": self.role, "robot": self.robot, "version": self.version,
            "num_joints": self.num_joints,
            "obs": {"history_len": self.obs.history_len, "frame_dim": self.obs.frame_dim,
                    "fields": list(self.obs.fields), "low": list(self.obs.low), "high": list(self.obs.high),
                    "norm_eps": self.obs.norm_eps, "norm_clip": self.obs.norm_clip},
            "actions": list(self.actions),
            "network": {"head": self.network.head, **({"hazard_step": self.network.hazard_step}
                                                      if self.network.head == "hazard" else {}),
                        "hidden": list(self.network.hidden),
                        "activation": self.network.activation,
                        "layers": [[lay.weight, lay.bias, lay.activation] for lay in self.network.layers]},
            "source": {"member": self.source.member, "member_id": self.source.member_id,
                       "content_hash": self.source.content_hash},
            "weights_sha256": self.weights_sha256,
            "created_time": self.created_time,
            "env": to_dict(self.env),
            **({} if self.estimator is None else {"estimator": {
                "history_len": self.estimator.history_len, "frame_dim": self.estimator.frame_dim,
                "num_sides": self.estimator.num_sides, "norm_eps": self.estimator.norm_eps,
                "norm_clip": self.estimator.norm_clip,
                "layers": [[lay.weight, lay.bias, lay.activation] for lay in self.estimator.layers]}}),
        }

    @classmethod
    def from_dict(cls, data: Any) -> Manifest:
        """Strictly parse a manifest object: every key known, every value typed (:class:`BundleError` if not)."""
        top = json_object(data, "manifest", required=("format", "role", "robot", "version", "num_joints", "obs",
                                                      "actions", "network", "source", "weights_sha256",
                                                      "created_time", "env"), optional=("estimator",))
        obs = json_object(top["obs"], "manifest obs", required=("history_len", "frame_dim", "fields", "low", "high"),
                          optional=("norm_eps", "norm_clip"))
        net = json_object(top["network"], "manifest network", required=("hidden", "activation", "layers"),
                          optional=("head", "hazard_step"))
        src = json_object(top["source"], "manifest source", required=("member", "member_id", "content_hash"))
        layers = _layers(net["layers"], "network")
        estimator = None
        if "estimator" in top:
            est = json_object(top["estimator"], "manifest estimator",
                              required=("history_len", "frame_dim", "num_sides", "layers"),
                              optional=("norm_eps", "norm_clip"))
            estimator = Estimator(history_len=est["history_len"], frame_dim=est["frame_dim"],
                                  num_sides=est["num_sides"], layers=tuple(_layers(est["layers"], "estimator")),
                                  norm_eps=est.get("norm_eps", 1e-8), norm_clip=est.get("norm_clip", 10.0))
        if not isinstance(top["env"], dict):
            raise BundleError("manifest env must be a JSON object")
        try:
            env = from_dict(EnvConfig, top["env"], source="manifest", prefix="env")
        except ConfigError as exc:
            raise BundleError(str(exc)) from None
        return cls(
            format=top["format"], role=top["role"], robot=top["robot"], version=top["version"],
            num_joints=top["num_joints"],
            obs=ObsLayout(history_len=obs["history_len"], frame_dim=obs["frame_dim"], fields=obs["fields"],
                          low=obs["low"], high=obs["high"], norm_eps=obs.get("norm_eps", 1e-8),
                          norm_clip=obs.get("norm_clip", 10.0)),
            actions=top["actions"],
            network=Network(hidden=net["hidden"], activation=net["activation"], layers=tuple(layers),
                            head=net.get("head", "categorical"), hazard_step=net.get("hazard_step", 0.0)),
            source=Source(member=src["member"], member_id=src["member_id"], content_hash=src["content_hash"]),
            weights_sha256=top["weights_sha256"], created_time=top["created_time"], env=env, estimator=estimator,
        )


# ------------------------------------------------------------------------------------------- helpers
def _layers(entries: Any, what: str) -> list[Layer]:
    if not isinstance(entries, list):
        raise BundleError(f"manifest {what}.layers must be a list of [weight, bias, activation]")
    layers = []
    for i, entry in enumerate(entries):
        if not isinstance(entry, list) or len(entry) != 3:
            raise BundleError(f"manifest {what}.layers[{i}] must be [weight, bias, activation], got {entry!r}")
        layers.append(Layer(weight=entry[0], bias=entry[1], activation=entry[2]))
    return layers


def _finite(v: Any) -> bool:
    return not isinstance(v, bool) and isinstance(v, (int, float)) and math.isfinite(v)


def json_object(value: Any, what: str, required: Sequence[str], optional: Sequence[str] = ()) -> dict[str, Any]:
    """``value`` as a JSON object with exactly the ``required`` keys and some of the ``optional`` ones."""
    if not isinstance(value, dict):
        raise BundleError(f"{what} must be a JSON object, got {type(value).__name__}")
    missing = [k for k in required if k not in value]
    if missing:
        raise BundleError(f"{what} is missing {', '.join(missing)}")
    unknown = sorted(set(value) - set(required) - set(optional))
    if unknown:
        raise BundleError(f"{what} has unknown keys {', '.join(unknown)}")
    return value


def check_int(value: Any, name: str, minimum: int) -> None:
    """``BundleError`` unless ``value`` is an int (not a bool) ≥ ``minimum``."""
    if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
        raise BundleError(f"manifest {name} must be an int >= {minimum}, got {value!r}")


def str_tuple(value: Any, name: str) -> tuple[str, ...]:
    """``value`` as a tuple of distinct non-empty strings."""
    if not isinstance(value, (list, tuple)) or not all(isinstance(v, str) and v for v in value):
        raise BundleError(f"manifest {name} must be a list of non-empty strings")
    if len(set(value)) != len(value):
        raise BundleError(f"manifest {name} has duplicate names")
    return tuple(value)


def canonical_json(data: Mapping[str, Any]) -> bytes:
    """The signed byte form of a manifest: sorted keys, no spaces, ASCII only, no NaN."""
    try:
        return json.dumps(data, sort_keys=True, separators=(",", ":"), ensure_ascii=True,
                          allow_nan=False).encode("ascii")
    except ValueError as exc:
        raise BundleError(f"manifest is not canonical JSON: {exc}") from None


def signed_message(manifest: Manifest) -> bytes:
    """What the Ed25519 signature covers: domain tag, canonical manifest, newline, weights sha256."""
    return _SIGNING_DOMAIN + canonical_json(manifest.to_dict()) + b"\n" + manifest.weights_sha256.encode("ascii")


def parse_manifest(data: bytes, where: str) -> Manifest:
    """Parse ``manifest.json`` bytes strictly; errors name ``where``."""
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


__all__ = [
    "ACTIVATIONS", "BUNDLE_FORMAT", "BUNDLE_SKILLS", "BundleError", "HASH_SCHEME", "Layer", "Manifest", "NORM_MEAN",
    "NORM_VAR", "Network", "ObsLayout", "ROBOTS", "ROLES", "ROLE_ROBOT", "Source", "canonical_json",
    "check_int", "default_range", "json_object", "parse_manifest", "signed_message", "str_tuple",
]
