"""PolicySWBC: a frozen network behind the :class:`swbc.core.SkillController` interface.

A skill trained elsewhere (Isaac Lab, mjlab, or later by this project) replaces a reference controller by
config: ``env.skills.shooter: policy`` with ``env.skills.shooter_policy: path/to/manifest.json`` (likewise
``keeper``). The network runs in numpy only; its weights are a safetensors file (loaded without pickle) or an
ONNX file of an MLP.

Manifest (JSON, parsed strictly: an unknown, missing or ill-typed key raises :class:`ManifestError`, one
line naming the manifest file and the dotted key)::

    {
      "format_version": 1,
      "robot": "go2",                       # "g1" (shooter) or "go2" (keeper); must match the robot driven
      "control_hz": 50,                     # the policy's own rate; must divide the S-WBC rate (50 Hz)
      "weights": {"file": "policy.safetensors",          # relative to the manifest's folder
                  "sha256": "<64 hex digits of the file>"},  # verified before loading
      "network": {"layers": [["l0.weight", "l0.bias", "elu"],   # tensor names in the weights file;
                             ["l1.weight", "l1.bias", "identity"]]},  # bias may be null
                 # or, for an ONNX file (weights.file: policy.onnx): {"format": "onnx"}
      "observation": {
        "terms": [{"name": "base_ang_vel", "scale": 0.25},      # scale: a number or one per entry
                  {"name": "projected_gravity"},
                  {"name": "command"},
                  {"name": "joint_pos_rel"},
                  {"name": "joint_vel", "scale": 0.05},
                  {"name": "last_action"},
                  {"name": "phase", "frequency_hz": 1.5}],     # frequency_hz: phase only, required
        "normalizer": {"mean": "obs.mean", "var": "obs.var", "epsilon": 1e-8},   # optional (or null)
        "clip": 100.0                                            # optional (or null)
      },
      "action": {
        "joints": ["FL_hip_joint", ...],    # the network's joint order: joint or actuator names, any subset
        "default_joint_pos": [0.0, ...],    # rad, one per joint, inside the joint ranges
        "scale": 0.25,                      # a number or one per joint
        "clip": null                        # optional: |action| <= clip before scaling
      },
      "metadata": {...}                     # optional, free-form, not interpreted
    }

An ONNX network (``"network": {"format": "onnx"}``) is read by :mod:`swbc.onnx_mlp`: a chain of ``Gemm`` /
``MatMul``(+``Add``) and ``Relu`` / ``Tanh`` / ``Elu`` nodes, such as ``torch.onnx.export`` writes for an
``nn.Sequential`` MLP (Isaac Lab, rsl_rl), with any constant ``Sub``/``Div``/``Mul``/``Add`` (a baked-in
normaliser) folded into its neighbouring layer; any other graph is refused when the manifest loads. The
normalizer's tensor names, if the manifest gives one, then name the graph's initializers.

Layers are dense, ``y = act(W x + b)`` with ``W`` of shape (out, in) (the ``torch.nn.Linear`` layout);
activations ``tanh``, ``elu`` (α = 1), ``relu``, ``identity``. The first layer's input size must equal the
observation size, each layer's input the previous output, the last output the number of action joints.

Observation terms (computed from ``MjData`` for the driven robot; ``n`` = the number of action joints, in
the manifest's joint order):

==================== ==== ==============================================================================
``base_lin_vel``      3   linear velocity of the base origin, in the base frame (m/s)
``base_ang_vel``      3   angular velocity of the base, in the base frame (rad/s)
``projected_gravity`` 3   the unit gravity direction (0, 0, −1) in the base frame
``joint_pos_rel``     n   joint positions minus ``action.default_joint_pos`` (rad)
``joint_vel``         n   joint velocities (rad/s)
``last_action``       n   the previous network output (after ``action.clip``, before scaling)
``command``          1|2  shooter: [target_y]; keeper: [is_cover, target_y]  (m)
``phase``             2   [sin, cos] of 2π · ``frequency_hz`` · (time since :meth:`PolicySWBC.reset`)
``ball_pos_b``        3   ball centre minus base origin, in the base frame (m); needs a body ``ball``
``ball_lin_vel_b``    3   the ball's world linear velocity expressed in the base frame (m/s)
==================== ==== ==============================================================================

Each term is multiplied by its ``scale``; the concatenation is then normalised,
``(obs − mean) / sqrt(var + epsilon)``, and clipped to ``±clip`` when those are given. (A normaliser of the
form ``(obs − mean) / (std + eps)``, as rsl_rl writes it, is exported as ``var = (std + eps)²``,
``epsilon = 0``.)

Action: ``targets = default_joint_pos + scale · clip(network(obs))`` for the manifest's joints, the robot's
stand pose (``STAND_QPOS``) for any joint it leaves out, all clamped to the model's joint ranges and
sent to the robot's motors as position setpoints (``RobotHandle.write_command``). When
``control_hz`` is below the S-WBC rate, the network runs on every ``rate / control_hz``-th tick and the
targets are held in between. The S-WBC rate is assumed, not read from the config (the skill factory passes
no config); :meth:`PolicySWBC.act` raises if the simulated time between ticks says otherwise.

:func:`export_policy_manifest` writes a manifest plus safetensors for a numpy MLP (and checks it loads);
``python -m swbc.policy make-demo --robot go2 --out DIR`` writes a small random one, and
``python -m swbc.policy check MANIFEST`` parses one and prints its summary.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import sys
import tempfile
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import mujoco
import numpy as np
from safetensors import SafetensorError
from safetensors.numpy import load_file, save_file

from common.cli import OneLineParser
from swbc.core import (
    KeeperCommand,
    RobotHandle,
    ShooterCommand,
    SkillController,
    StateBlob,
    expect_command,
)
from swbc.onnx_mlp import OnnxGraphError, read_onnx_mlp
from swbc.robots import ROBOTS

#: The manifest format this module reads and writes.
FORMAT_VERSION = 1
#: The S-WBC rate the env ticks skills at (``TimingConfig.control_hz``'s default).
DEFAULT_CONTROL_HZ = 50.0
#: Which role each robot plays.
ROLE_OF_ROBOT: dict[str, str] = {"g1": "shooter", "go2": "keeper"}
#: The strategic command type each role accepts.
COMMAND_TYPES: dict[str, type] = {"shooter": ShooterCommand, "keeper": KeeperCommand}
#: Name of the ball body in the penalty scene (for the ball terms).
BALL_BODY = "ball"

_HEX = set("0123456789abcdef")
_GRAVITY_DIR = np.array([0.0, 0.0, -1.0])


def _elu(x: np.ndarray) -> np.ndarray:
    return np.where(x > 0.0, x, np.expm1(np.minimum(x, 0.0)))


def _relu(x: np.ndarray) -> np.ndarray:
    return np.maximum(x, 0.0)


def _identity(x: np.ndarray) -> np.ndarray:
    return x


#: Activation functions by manifest name.
ACTIVATIONS: dict[str, Callable[[np.ndarray], np.ndarray]] = {
    "tanh": np.tanh, "elu": _elu, "relu": _relu, "identity": _identity}

#: Observation terms whose size is fixed (the others depend on the joints or the role).
_FIXED_TERM_SIZES = {"base_lin_vel": 3, "base_ang_vel": 3, "projected_gravity": 3, "phase": 2,
                     "ball_pos_b": 3, "ball_lin_vel_b": 3}
_JOINT_TERMS = ("joint_pos_rel", "joint_vel", "last_action")
#: Every observation term name, in the order of the module docstring's table.
OBS_TERMS: tuple[str, ...] = ("base_lin_vel", "base_ang_vel", "projected_gravity", *_JOINT_TERMS, "command",
                              "phase", "ball_pos_b", "ball_lin_vel_b")


def term_size(name: str, robot: str, num_joints: int) -> int:
    """Number of entries the observation term ``name`` contributes for ``robot`` with ``num_joints`` joints."""
    if name in _FIXED_TERM_SIZES:
        return _FIXED_TERM_SIZES[name]
    if name in _JOINT_TERMS:
        return num_joints
    if name == "command":
        return 1 if ROLE_OF_ROBOT[robot] == "shooter" else 2
    raise KeyError(name)


class ManifestError(ValueError):
    """A policy manifest (or the weights it names) that cannot be used; the message names file and key."""

    def __init__(self, path: str | Path, key: str, message: str) -> None:
        self.path = str(path)
        self.key = key
        super().__init__(f"{self.path}: {key}: {message}")


# ----------------------------------------------------------------------------------------------- spec
@dataclass(frozen=True)
class ObsTerm:
    """One observation term: its name, per-entry scale and (``phase`` only) frequency in Hz."""

    name: str
    scale: np.ndarray
    frequency_hz: float = 0.0


@dataclass(frozen=True)
class DenseLayer:
    """``y = activation(weight @ x + bias)``; weight (out, in), bias (out,)."""

    weight: np.ndarray
    bias: np.ndarray
    activation: str


@dataclass(frozen=True)
class PolicySpec:
    """A parsed, verified manifest with its tensors loaded (float64)."""

    path: Path
    robot: str
    control_hz: float
    terms: tuple[ObsTerm, ...]
    obs_mean: np.ndarray | None
    obs_var: np.ndarray | None
    obs_epsilon: float
    obs_clip: float | None
    layers: tuple[DenseLayer, ...]
    joints: tuple[str, ...]
    joint_index: np.ndarray          # position of each action joint in the robot's actuator order
    default_joint_pos: np.ndarray
    action_scale: np.ndarray
    action_clip: float | None

    @property
    def obs_size(self) -> int:
        return int(sum(t.scale.size for t in self.terms))

    @property
    def num_joints(self) -> int:
        return len(self.joints)


class _Parser:
    """Strict readers for JSON values; every failure is a :class:`ManifestError` naming the dotted key."""

    def __init__(self, path: Path) -> None:
        self.path = path

    def fail(self, key: str, message: str) -> ManifestError:
        return ManifestError(self.path, key, message)

    def mapping(self, value: Any, key: str, required: Sequence[str], optional: Sequence[str] = ()
                ) -> dict[str, Any]:
        if not isinstance(value, dict):
            raise self.fail(key, f"expected an object, got {type(value).__name__}")
        for k in value:
            if k not in required and k not in optional:
                allowed = ", ".join([*required, *optional])
                raise self.fail(f"{key}.{k}" if key else k, f"unknown key (allowed: {allowed})")
        for k in required:
            if k not in value:
                raise self.fail(f"{key}.{k}" if key else k, "missing")
        return value

    def string(self, value: Any, key: str, choices: Sequence[str] | None = None) -> str:
        if not isinstance(value, str) or not value:
            raise self.fail(key, f"expected a non-empty string, got {value!r}")
        if choices is not None and value not in choices:
            raise self.fail(key, f"must be one of {list(choices)}, got {value!r}")
        return value

    def number(self, value: Any, key: str, *, positive: bool = False, nonnegative: bool = False) -> float:
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            raise self.fail(key, f"expected a finite number, got {value!r}")
        if positive and value <= 0:
            raise self.fail(key, f"must be > 0, got {value!r}")
        if nonnegative and value < 0:
            raise self.fail(key, f"must be >= 0, got {value!r}")
        return float(value)

    def optional_positive(self, value: Any, key: str) -> float | None:
        return None if value is None else self.number(value, key, positive=True)

    def array(self, value: Any, key: str, size: int) -> np.ndarray:
        """A number (broadcast) or a list of exactly ``size`` numbers."""
        if isinstance(value, list):
            if len(value) != size:
                raise self.fail(key, f"expected {size} entries, got {len(value)}")
            return np.array([self.number(v, f"{key}[{i}]") for i, v in enumerate(value)])
        return np.full(size, self.number(value, key))

    def items(self, value: Any, key: str) -> list[Any]:
        if not isinstance(value, list) or not value:
            raise self.fail(key, f"expected a non-empty list, got {value!r}")
        return value


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with path.open("rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def _tensor(p: _Parser, tensors: Mapping[str, np.ndarray], name: Any, key: str, ndim: int) -> np.ndarray:
    name = p.string(name, key)
    if name not in tensors:
        raise p.fail(key, f"tensor {name!r} is not in the weights file (it has {sorted(tensors)})")
    t = tensors[name]
    if not np.issubdtype(t.dtype, np.floating):
        raise p.fail(key, f"tensor {name!r} has dtype {t.dtype}, expected a float type")
    if t.ndim != ndim:
        raise p.fail(key, f"tensor {name!r} has shape {t.shape}, expected {ndim} dimension(s)")
    out = t.astype(np.float64)
    if not np.all(np.isfinite(out)):
        raise p.fail(key, f"tensor {name!r} has non-finite entries")
    return out


def load_manifest(path: str | Path) -> PolicySpec:
    """Parse and verify a policy manifest (see the module docstring) and load its tensors."""
    path = Path(path)
    p = _Parser(path)
    if not str(path) or not path.is_file():
        raise ManifestError(path, "manifest", "file not found")
    try:
        raw = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
        raise ManifestError(path, "manifest", f"not readable JSON: {err}") from None
    top = p.mapping(raw, "", ("format_version", "robot", "control_hz", "weights", "network", "observation",
                              "action"), ("metadata",))
    version = top["format_version"]
    if isinstance(version, bool) or version != FORMAT_VERSION:
        raise p.fail("format_version", f"must be {FORMAT_VERSION}, got {version!r}")
    robot = p.string(top["robot"], "robot", tuple(ROBOTS))
    module = ROBOTS[robot]
    control_hz = p.number(top["control_hz"], "control_hz", positive=True)
    if "metadata" in top and not isinstance(top["metadata"], dict):
        raise p.fail("metadata", "expected an object")

    # Action first: the joint count sizes the joint observation terms.
    act = p.mapping(top["action"], "action", ("joints", "default_joint_pos", "scale"), ("clip",))
    names = p.items(act["joints"], "action.joints")
    index: list[int] = []
    for i, n in enumerate(names):
        n = p.string(n, f"action.joints[{i}]")
        if n in module.JOINTS:
            k = module.JOINTS.index(n)
        elif n in module.ACTUATORS:
            k = module.ACTUATORS.index(n)
        else:
            raise p.fail(f"action.joints[{i}]", f"{n!r} is neither a joint nor an actuator of {robot}")
        if k in index:
            raise p.fail(f"action.joints[{i}]", f"{n!r} names joint {module.JOINTS[k]} twice")
        index.append(k)
    joints = tuple(module.JOINTS[k] for k in index)
    nj = len(joints)
    if not isinstance(act["default_joint_pos"], list):
        raise p.fail("action.default_joint_pos", f"expected a list of {nj} numbers")
    default = p.array(act["default_joint_pos"], "action.default_joint_pos", nj)
    for i, (k, q) in enumerate(zip(index, default, strict=True)):
        lo, hi = module.JOINT_RANGES[k]
        if not lo <= q <= hi:
            raise p.fail(f"action.default_joint_pos[{i}]", f"{q} is outside the range [{lo}, {hi}] of {joints[i]}")
    scale = p.array(act["scale"], "action.scale", nj)
    action_clip = p.optional_positive(act.get("clip"), "action.clip")

    obs = p.mapping(top["observation"], "observation", ("terms",), ("normalizer", "clip"))
    terms: list[ObsTerm] = []
    for i, t in enumerate(p.items(obs["terms"], "observation.terms")):
        key = f"observation.terms[{i}]"
        name = p.string(p.mapping(t, key, ("name",), ("scale", "frequency_hz"))["name"], f"{key}.name")
        if name not in OBS_TERMS:
            raise p.fail(f"{key}.name", f"unknown observation term {name!r} (known: {', '.join(OBS_TERMS)})")
        size = term_size(name, robot, nj)
        term_scale = p.array(t.get("scale", 1.0), f"{key}.scale", size)
        freq = 0.0
        if name == "phase":
            if "frequency_hz" not in t:
                raise p.fail(f"{key}.frequency_hz", "missing (required by the phase term)")
            freq = p.number(t["frequency_hz"], f"{key}.frequency_hz", positive=True)
        elif "frequency_hz" in t:
            raise p.fail(f"{key}.frequency_hz", f"only the phase term takes a frequency, not {name!r}")
        terms.append(ObsTerm(name, term_scale, freq))
    obs_size = int(sum(t.scale.size for t in terms))
    obs_clip = p.optional_positive(obs.get("clip"), "observation.clip")
    norm = obs.get("normalizer")
    if norm is not None:
        norm = p.mapping(norm, "observation.normalizer", ("mean", "var"), ("epsilon",))

    weights = p.mapping(top["weights"], "weights", ("file", "sha256"))
    wfile = Path(p.string(weights["file"], "weights.file"))
    wpath = wfile if wfile.is_absolute() else path.parent / wfile
    digest = p.string(weights["sha256"], "weights.sha256").lower()
    if len(digest) != 64 or not set(digest) <= _HEX:
        raise p.fail("weights.sha256", f"expected 64 hex digits, got {weights['sha256']!r}")
    if not wpath.is_file():
        raise p.fail("weights.file", f"{wpath} not found")
    actual = _sha256(wpath)
    if actual != digest:
        raise p.fail("weights.sha256", f"{wpath.name} has sha256 {actual}, the manifest says {digest}")
    net = p.mapping(top["network"], "network", (), ("layers", "format"))
    fmt = p.string(net.get("format", "safetensors"), "network.format", ("safetensors", "onnx"))
    onnx_layers: list[tuple[np.ndarray, np.ndarray, str]] = []
    if fmt == "onnx":
        if "layers" in net:
            raise p.fail("network.layers", "an ONNX network takes its layers from the graph; remove this key")
        try:
            onnx_layers, tensors = read_onnx_mlp(wpath)
        except OnnxGraphError as err:
            raise p.fail("weights.file", f"{wpath.name}: {err}") from None
    else:
        if "layers" not in net:
            hint = " (for an ONNX file set network.format: onnx)" if wpath.suffix.lower() == ".onnx" else ""
            raise p.fail("network.layers", f"missing (required for safetensors weights){hint}")
        try:
            tensors = load_file(str(wpath))
        except (SafetensorError, OSError, ValueError, TypeError) as err:
            raise p.fail("weights.file", f"{wpath.name} is not a readable safetensors file: {err}") from None

    obs_mean = obs_var = None
    eps = 1e-8
    if norm is not None:
        obs_mean = _tensor(p, tensors, norm["mean"], "observation.normalizer.mean", 1)
        obs_var = _tensor(p, tensors, norm["var"], "observation.normalizer.var", 1)
        for k, v in (("mean", obs_mean), ("var", obs_var)):
            if v.shape != (obs_size,):
                raise p.fail(f"observation.normalizer.{k}", f"shape {v.shape} does not match the observation "
                                                            f"size {obs_size} of observation.terms")
        if np.any(obs_var < 0):
            raise p.fail("observation.normalizer.var", "has negative entries")
        eps = p.number(norm.get("epsilon", eps), "observation.normalizer.epsilon", nonnegative=True)
        if np.any(obs_var + eps <= 0):
            raise p.fail("observation.normalizer.var", "var + epsilon must be > 0 everywhere")

    layers: list[DenseLayer] = []
    width = obs_size
    for i, (w, b, activation) in enumerate(onnx_layers):
        if w.shape[1] != width:
            source = "the observation size of observation.terms" if i == 0 else f"the output of layer {i - 1}"
            raise p.fail("weights.file", f"{wpath.name}: ONNX layer {i} takes {w.shape[1]} inputs, which does "
                                         f"not match {source} ({width})")
        layers.append(DenseLayer(w, b, activation))
        width = w.shape[0]
    for i, entry in enumerate(p.items(net["layers"], "network.layers") if fmt == "safetensors" else ()):
        key = f"network.layers[{i}]"
        if not isinstance(entry, list) or len(entry) != 3:
            raise p.fail(key, f"expected [weight, bias, activation], got {entry!r}")
        w = _tensor(p, tensors, entry[0], f"{key}[0]", 2)
        if w.shape[1] != width:
            source = "the observation size of observation.terms" if i == 0 else f"the output of layer {i - 1}"
            raise p.fail(f"{key}[0]", f"weight {entry[0]!r} has shape {w.shape}: input {w.shape[1]} does not "
                                      f"match {source} ({width})")
        if entry[1] is None:
            b = np.zeros(w.shape[0])
        else:
            b = _tensor(p, tensors, entry[1], f"{key}[1]", 1)
            if b.shape != (w.shape[0],):
                raise p.fail(f"{key}[1]", f"bias {entry[1]!r} has shape {b.shape}, expected ({w.shape[0]},)")
        activation = p.string(entry[2], f"{key}[2]", tuple(ACTIVATIONS))
        layers.append(DenseLayer(w, b, activation))
        width = w.shape[0]
    if width != nj:
        raise p.fail(f"network.layers[{len(layers) - 1}][0]" if fmt == "safetensors" else "weights.file",
                     f"the network outputs {width} values but action.joints has {nj}")

    return PolicySpec(path=path, robot=robot, control_hz=control_hz, terms=tuple(terms), obs_mean=obs_mean,
                      obs_var=obs_var, obs_epsilon=eps, obs_clip=obs_clip, layers=tuple(layers), joints=joints,
                      joint_index=np.array(index, dtype=int), default_joint_pos=default, action_scale=scale,
                      action_clip=action_clip)


def mlp_forward(layers: Sequence[DenseLayer], x: np.ndarray) -> np.ndarray:
    """Evaluate the dense layers on one input vector (numpy, float64)."""
    for layer in layers:
        x = ACTIVATIONS[layer.activation](layer.weight @ x + layer.bias)
    return x


# ----------------------------------------------------------------------------------------------- skill
def _encode_command(command: ShooterCommand | KeeperCommand) -> dict[str, Any]:
    if isinstance(command, KeeperCommand):
        return {"mode": command.mode, "target_y": float(command.target_y)}
    return {"target_y": float(command.target_y)}


class PolicySWBC(SkillController):
    """An S-WBC whose joint targets come from a frozen MLP described by a manifest (module docstring)."""

    def __init__(self, handle: RobotHandle, spec: PolicySpec, role: str,
                 control_hz: float = DEFAULT_CONTROL_HZ) -> None:
        """Drive ``handle``'s robot with ``spec`` in ``role``, ticked by the env at ``control_hz``."""
        if role not in COMMAND_TYPES:
            raise ValueError(f"role must be one of {list(COMMAND_TYPES)}, got {role!r}")
        if handle.name not in ROLE_OF_ROBOT:
            raise ValueError(f"no policy support for robot {handle.name!r}")
        if ROLE_OF_ROBOT[handle.name] != role:
            raise ValueError(f"robot {handle.name} plays {ROLE_OF_ROBOT[handle.name]}, not {role}")
        if spec.robot != handle.name:
            raise ManifestError(spec.path, "robot", f"is {spec.robot!r} but this skill drives {handle.name!r}")
        if not control_hz > 0:
            raise ValueError(f"control_hz must be > 0, got {control_hz}")
        ratio = control_hz / spec.control_hz
        if ratio < 1.0 - 1e-9 or abs(ratio - round(ratio)) > 1e-6:
            raise ManifestError(spec.path, "control_hz", f"the policy rate {spec.control_hz:g} Hz does not divide "
                                                         f"the S-WBC rate {control_hz:g} Hz")
        self.handle = handle
        self.spec = spec
        self.role = role
        self.control_hz = float(control_hz)
        self.decimation = int(round(ratio))
        self._command_type = COMMAND_TYPES[role]
        module = ROBOTS[handle.name]
        if len(handle.actuator_ids) != len(module.ACTUATORS):
            raise ValueError(f"{handle.name}: handle has {len(handle.actuator_ids)} actuators, "
                             f"expected {len(module.ACTUATORS)}")
        self._stand = np.asarray(module.STAND_QPOS, dtype=float).copy()
        self._stand[spec.joint_index] = spec.default_joint_pos
        self._bound: tuple[mujoco.MjModel, np.ndarray, np.ndarray, int, int] | None = None
        self._clear()

    @classmethod
    def from_manifest(cls, handle: RobotHandle, manifest_path: str | Path, role: str,
                      control_hz: float = DEFAULT_CONTROL_HZ) -> PolicySWBC:
        """Load ``manifest_path`` (see :func:`load_manifest`) and build the skill for ``handle``."""
        return cls(handle, load_manifest(manifest_path), role, control_hz)

    # ------------------------------------------------------------------ state
    def _default_command(self) -> ShooterCommand | KeeperCommand:
        return ShooterCommand(0.0) if self.role == "shooter" else KeeperCommand("defer")

    def _clear(self) -> None:
        self._last_action = np.zeros(self.spec.num_joints)
        self._targets = self._stand.copy()
        self._command: ShooterCommand | KeeperCommand = self._default_command()
        self._reset_time = 0.0
        self._ticks = 0
        self._last_act_time: float | None = None

    def _bind(self, model: mujoco.MjModel) -> tuple[mujoco.MjModel, np.ndarray, np.ndarray, int, int]:
        """Cache what this skill reads from ``model``: joint ranges and the ball's addresses."""
        if self._bound is not None and self._bound[0] is model:
            return self._bound
        ids = self.handle.joint_ids
        lo, hi = model.jnt_range[ids, 0].copy(), model.jnt_range[ids, 1].copy()
        ball_q = ball_v = -1
        if any(t.name.startswith("ball_") for t in self.spec.terms):
            bid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, BALL_BODY)
            jnt = int(model.body_jntadr[bid]) if bid >= 0 else -1
            if jnt < 0 or model.jnt_type[jnt] != mujoco.mjtJoint.mjJNT_FREE:
                raise ValueError(f"{self.spec.path}: the ball observation terms need a free body named "
                                 f"{BALL_BODY!r} in the model")
            ball_q, ball_v = int(model.jnt_qposadr[jnt]), int(model.jnt_dofadr[jnt])
        self._bound = (model, lo, hi, ball_q, ball_v)
        return self._bound

    def reset(self, model: mujoco.MjModel, data: mujoco.MjData, rng: np.random.Generator) -> None:
        """Start an episode: zero last action, the role's default command, time since reset 0."""
        self._bound = None
        self._bind(model)
        self._clear()
        self._reset_time = float(data.time)

    def set_command(self, command: Any) -> None:
        self._command = expect_command(command, self._command_type, f"{self.handle.name} policy")

    def get_state(self) -> StateBlob:
        return {"last_action": self._last_action.copy(), "targets": self._targets.copy(),
                "command": _encode_command(self._command), "reset_time": self._reset_time,
                "ticks": self._ticks, "last_act_time": self._last_act_time}

    def set_state(self, state: StateBlob) -> None:
        last = np.array(state["last_action"], dtype=float)
        targets = np.array(state["targets"], dtype=float)
        if last.shape != self._last_action.shape or targets.shape != self._targets.shape:
            raise ValueError(f"{self.handle.name} policy: state shapes {last.shape}, {targets.shape} do not "
                             f"match this skill's {self._last_action.shape}, {self._targets.shape}")
        cmd = state["command"]
        self._command = (KeeperCommand(cmd["mode"], cmd["target_y"]) if self.role == "keeper"
                         else ShooterCommand(cmd["target_y"]))
        self._last_action = last
        self._targets = targets
        self._reset_time = float(state["reset_time"])
        self._ticks = int(state["ticks"])
        t = state["last_act_time"]
        self._last_act_time = None if t is None else float(t)

    # ------------------------------------------------------------------ observation and action
    def time_since_reset(self, data: mujoco.MjData) -> float:
        """Simulated seconds since :meth:`reset`."""
        return float(data.time) - self._reset_time

    def command_vector(self) -> np.ndarray:
        """The current strategic command encoded as the ``command`` term."""
        c = self._command
        if isinstance(c, KeeperCommand):
            return np.array([1.0 if c.mode == "cover" else 0.0, float(c.target_y)])
        return np.array([float(c.target_y)])

    def observation_terms(self, model: mujoco.MjModel, data: mujoco.MjData) -> list[tuple[str, np.ndarray]]:
        """Every manifest term as (name, unscaled value), in manifest order, from the current ``data``."""
        _, _, _, ball_q, ball_v = self._bind(model)
        h = self.handle
        rot = np.empty(9)
        mujoco.mju_quat2Mat(rot, data.qpos[h.qpos_adr[3:7]])
        rot_t = rot.reshape(3, 3).T                      # world -> base frame
        base_pos = data.qpos[h.qpos_adr[:3]]
        base_vel = data.qvel[h.dof_adr[:6]]
        idx = self.spec.joint_index
        out: list[tuple[str, np.ndarray]] = []
        for term in self.spec.terms:
            n = term.name
            if n == "base_lin_vel":
                v = rot_t @ base_vel[:3]
            elif n == "base_ang_vel":
                v = base_vel[3:6].copy()
            elif n == "projected_gravity":
                v = rot_t @ _GRAVITY_DIR
            elif n == "joint_pos_rel":
                v = data.qpos[h.qpos_adr[7:][idx]] - self.spec.default_joint_pos
            elif n == "joint_vel":
                v = data.qvel[h.dof_adr[6:][idx]].copy()
            elif n == "last_action":
                v = self._last_action.copy()
            elif n == "command":
                v = self.command_vector()
            elif n == "phase":
                a = 2.0 * math.pi * term.frequency_hz * self.time_since_reset(data)
                v = np.array([math.sin(a), math.cos(a)])
            elif n == "ball_pos_b":
                v = rot_t @ (data.qpos[ball_q:ball_q + 3] - base_pos)
            elif n == "ball_lin_vel_b":
                v = rot_t @ data.qvel[ball_v:ball_v + 3]
            else:                                         # load_manifest admits only OBS_TERMS
                raise AssertionError(n)
            out.append((n, v))
        return out

    def observation(self, model: mujoco.MjModel, data: mujoco.MjData) -> np.ndarray:
        """The network input: scaled terms, then the normaliser and clip of the manifest."""
        parts = [v * t.scale for t, (_, v) in zip(self.spec.terms, self.observation_terms(model, data), strict=True)]
        obs = np.concatenate(parts)
        s = self.spec
        if s.obs_mean is not None and s.obs_var is not None:
            obs = (obs - s.obs_mean) / np.sqrt(s.obs_var + s.obs_epsilon)
        if s.obs_clip is not None:
            obs = np.clip(obs, -s.obs_clip, s.obs_clip)
        return obs

    def policy_action(self, obs: np.ndarray) -> np.ndarray:
        """The network output for ``obs``, clipped to ``±action.clip`` when the manifest sets one."""
        a = mlp_forward(self.spec.layers, obs)
        if self.spec.action_clip is not None:
            a = np.clip(a, -self.spec.action_clip, self.spec.action_clip)
        return a

    def _check_rate(self, model: mujoco.MjModel, t: float) -> None:
        last = self._last_act_time
        if last is None or t <= last:
            return
        period = 1.0 / self.control_hz
        if abs((t - last) - period) > 0.5 * model.opt.timestep:
            raise RuntimeError(f"{self.spec.path}: ticked {t - last:.6g} s after the previous tick, but this "
                               f"policy skill was built for an S-WBC rate of {self.control_hz:g} Hz")

    def act(self, model: mujoco.MjModel, data: mujoco.MjData) -> None:
        """Run the network on every ``decimation``-th tick (hold its targets in between) and write them."""
        _, lo, hi, _, _ = self._bind(model)
        t = float(data.time)
        self._check_rate(model, t)
        if self._ticks % self.decimation == 0:
            action = self.policy_action(self.observation(model, data))
            targets = self._stand.copy()
            targets[self.spec.joint_index] = self.spec.default_joint_pos + self.spec.action_scale * action
            self._targets = np.clip(targets, lo, hi)
            self._last_action = action
        self.handle.write_command(data, self._targets)
        self._ticks += 1
        self._last_act_time = t

    def targets(self) -> np.ndarray:
        """The joint targets written at the last tick, in the robot's actuator order (a copy)."""
        return self._targets.copy()

    def info(self) -> dict[str, float]:
        return {"policy_ticks": float(self._ticks),
                "action_abs_max": float(np.max(np.abs(self._last_action))) if self._last_action.size else 0.0}


# ----------------------------------------------------------------------------------------------- export
def _atomic_write(path: Path, write: Callable[[Path], None]) -> None:
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.")
    os.close(fd)
    try:
        write(Path(tmp))
        with open(tmp, "rb") as f:
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def _term_entry(term: str | Mapping[str, Any]) -> dict[str, Any]:
    if isinstance(term, str):
        return {"name": term}
    out = dict(term)
    for k, v in out.items():
        if isinstance(v, np.ndarray):
            out[k] = v.tolist()
    return out


def export_policy_manifest(
    out_dir: str | Path,
    *,
    robot: str,
    layers: Sequence[tuple[np.ndarray, np.ndarray | None, str]],
    observation: Sequence[str | Mapping[str, Any]],
    joints: Sequence[str] | None = None,
    default_joint_pos: Sequence[float] | None = None,
    action_scale: float | Sequence[float] = 0.25,
    action_clip: float | None = None,
    control_hz: float = DEFAULT_CONTROL_HZ,
    obs_mean: np.ndarray | None = None,
    obs_var: np.ndarray | None = None,
    obs_epsilon: float = 1e-8,
    obs_clip: float | None = None,
    name: str = "policy",
    metadata: Mapping[str, Any] | None = None,
) -> Path:
    """Write ``<out_dir>/<name>.json`` and ``<name>.safetensors`` for a numpy MLP; return the manifest path.

    ``layers`` are ``(weight (out, in), bias (out,) or None, activation)``; ``observation`` lists term names
    or term objects as in the manifest (``{"name": "phase", "frequency_hz": 1.5, "scale": 1.0}``).
    ``joints`` default to all of the robot's joints, ``default_joint_pos`` to its stand pose for them. The
    manifest is loaded back with :func:`load_manifest` before returning, so an inconsistent network (say,
    a first layer that does not match the observation size) raises :class:`ManifestError` here.
    """
    if robot not in ROBOTS:
        raise ValueError(f"robot must be one of {list(ROBOTS)}, got {robot!r}")
    module = ROBOTS[robot]
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    joint_names = list(joints) if joints is not None else list(module.JOINTS)
    if default_joint_pos is None:
        order = [module.JOINTS.index(j) if j in module.JOINTS else module.ACTUATORS.index(j) for j in joint_names]
        default_joint_pos = [module.STAND_QPOS[k] for k in order]
    tensors: dict[str, np.ndarray] = {}
    layer_entries: list[list[Any]] = []
    for i, (w, b, activation) in enumerate(layers):
        wk, bk = f"layers.{i}.weight", f"layers.{i}.bias"
        tensors[wk] = np.ascontiguousarray(w)
        if b is not None:
            tensors[bk] = np.ascontiguousarray(b)
        layer_entries.append([wk, bk if b is not None else None, activation])
    obs_section: dict[str, Any] = {"terms": [_term_entry(t) for t in observation]}
    if (obs_mean is None) != (obs_var is None):
        raise ValueError("give both obs_mean and obs_var, or neither")
    if obs_mean is not None and obs_var is not None:
        tensors["obs.mean"] = np.ascontiguousarray(obs_mean)
        tensors["obs.var"] = np.ascontiguousarray(obs_var)
        obs_section["normalizer"] = {"mean": "obs.mean", "var": "obs.var", "epsilon": float(obs_epsilon)}
    if obs_clip is not None:
        obs_section["clip"] = float(obs_clip)
    scale: float | list[float] = (float(action_scale) if isinstance(action_scale, (int, float))
                                  else [float(s) for s in action_scale])
    action: dict[str, Any] = {"joints": joint_names, "default_joint_pos": [float(q) for q in default_joint_pos],
                              "scale": scale}
    if action_clip is not None:
        action["clip"] = float(action_clip)
    weights_path = out / f"{name}.safetensors"
    _atomic_write(weights_path, lambda tmp: save_file(tensors, str(tmp)))
    manifest: dict[str, Any] = {
        "format_version": FORMAT_VERSION, "robot": robot, "control_hz": float(control_hz),
        "weights": {"file": weights_path.name, "sha256": _sha256(weights_path)},
        "network": {"layers": layer_entries}, "observation": obs_section, "action": action}
    if metadata is not None:
        manifest["metadata"] = dict(metadata)
    manifest_path = out / f"{name}.json"
    _atomic_write(manifest_path, lambda tmp: tmp.write_text(json.dumps(manifest, indent=2) + "\n"))
    load_manifest(manifest_path)
    return manifest_path


#: The observation layout of the demo networks (legged-gym style scales).
DEMO_OBSERVATION: tuple[dict[str, Any], ...] = (
    {"name": "base_lin_vel", "scale": 2.0}, {"name": "base_ang_vel", "scale": 0.25},
    {"name": "projected_gravity"}, {"name": "command"}, {"name": "joint_pos_rel"},
    {"name": "joint_vel", "scale": 0.05}, {"name": "last_action"}, {"name": "phase", "frequency_hz": 1.0},
    {"name": "ball_pos_b"}, {"name": "ball_lin_vel_b"})


def random_mlp(sizes: Sequence[int], rng: np.random.Generator, activation: str = "elu",
               weight_std: float = 1.0, zero: bool = False) -> list[tuple[np.ndarray, np.ndarray, str]]:
    """Dense layers ``sizes[0] -> ... -> sizes[-1]``: Gaussian weights of std ``weight_std / sqrt(in)``
    (all zero with ``zero``), small biases, ``activation`` on hidden layers, identity on the output."""
    out: list[tuple[np.ndarray, np.ndarray, str]] = []
    for i, (n_in, n_out) in enumerate(zip(sizes[:-1], sizes[1:], strict=True)):
        w = np.zeros((n_out, n_in)) if zero else rng.normal(0.0, weight_std / math.sqrt(n_in), (n_out, n_in))
        b = np.zeros(n_out) if zero else rng.normal(0.0, 0.01, n_out)
        out.append((w, b, activation if i < len(sizes) - 2 else "identity"))
    return out


def make_demo(robot: str, out_dir: str | Path, hidden: Sequence[int] = (64, 64), seed: int = 0,
              zero: bool = False, weight_std: float = 0.5, action_scale: float = 0.1,
              control_hz: float = DEFAULT_CONTROL_HZ) -> Path:
    """A small random (or all-zero) policy for ``robot`` over :data:`DEMO_OBSERVATION`; returns its manifest."""
    module = ROBOTS[robot]
    nj = len(module.JOINTS)
    obs_size = sum(term_size(t["name"], robot, nj) for t in DEMO_OBSERVATION)
    layers = random_mlp([obs_size, *hidden, nj], np.random.default_rng(seed), weight_std=weight_std, zero=zero)
    meta = {"source": "swbc.policy make-demo", "seed": seed, "zero": zero}
    return export_policy_manifest(out_dir, robot=robot, layers=layers, observation=DEMO_OBSERVATION,
                                  action_scale=action_scale, action_clip=5.0, control_hz=control_hz,
                                  name=f"{robot}_demo", metadata=meta)


def _summary(spec: PolicySpec) -> dict[str, Any]:
    return {"manifest": str(spec.path), "robot": spec.robot, "role": ROLE_OF_ROBOT[spec.robot],
            "control_hz": spec.control_hz, "obs_size": spec.obs_size,
            "terms": [t.name for t in spec.terms], "num_joints": spec.num_joints,
            "layers": [[list(l.weight.shape), l.activation] for l in spec.layers],  # noqa: E741
            "normalizer": spec.obs_mean is not None}


def main(argv: Sequence[str] | None = None) -> int:
    """CLI: ``make-demo --robot {g1,go2} --out DIR`` or ``check MANIFEST``; prints JSON."""
    ap = OneLineParser(prog="python -m swbc.policy", description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    demo = sub.add_parser("make-demo", help="write a small random policy manifest + safetensors")
    demo.add_argument("--robot", choices=sorted(ROBOTS), required=True)
    demo.add_argument("--out", required=True, help="output folder")
    demo.add_argument("--hidden", default="64,64", help="hidden layer widths, comma-separated")
    demo.add_argument("--seed", type=int, default=0)
    demo.add_argument("--zero", action="store_true", help="all-zero weights: the policy holds its default pose")
    demo.add_argument("--control-hz", type=float, default=DEFAULT_CONTROL_HZ)
    chk = sub.add_parser("check", help="parse and verify a manifest; print its summary")
    chk.add_argument("manifest")
    args = ap.parse_args(argv)
    try:
        if args.cmd == "make-demo":
            hidden = [int(h) for h in args.hidden.split(",") if h.strip()]
            path = make_demo(args.robot, args.out, hidden=hidden, seed=args.seed, zero=args.zero,
                             control_hz=args.control_hz)
            spec = load_manifest(path)
        else:
            spec = load_manifest(args.manifest)
    except ManifestError as err:
        print(f"manifest error: {err}", file=sys.stderr)
        return 2
    print(json.dumps(_summary(spec)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
