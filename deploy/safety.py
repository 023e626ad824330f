"""The runner's safety layer: watchdog, command validation, change-rate limit, e-stop, joint-target clamps.

:class:`SafetyGate` turns what the policy proposes into what is sent, in this order of precedence:

1. e-stop engaged → the safe command, flagged ``FLAG_SAFE | FLAG_ESTOP`` (latched);
2. no observation frame for more than ``watchdog_ms`` (or none yet) → the safe command, ``FLAG_WATCHDOG``;
3. a proposal that is not an action index in range → the safe command, ``FLAG_INVALID``;
4. a change of action sooner than ``min_change_interval_s`` after the last change → the previous action,
   ``FLAG_HELD``;
5. otherwise the policy's action.

The safe command is the bundle's ``defer`` action where it has one (the Go2 keeper), else ``STAND`` (−1: the
G1 shooter has no defer; its skill holds the standing pose).

For skills that output joint targets, :class:`JointLimits` clamps them to the robot's joint ranges and, given
the previous targets and a time step, to its velocity limits. The facts come from the robot constants modules
(``swbc.robots.g1`` / ``swbc.robots.go2``), imported only when asked for, so the strategic runner does not
need them.

Calling loop (inside :class:`deploy.runner.PolicyRunner`, 10 Hz)::

    gate = SafetyGate(n_actions, safe_action=manifest.safe_action, config=SafetyConfig(watchdog_ms=300))
    while running:
        for frame in frames: gate.observe(frame.received)
        command = gate.decide(now, proposal, confidence, estop=bridge.estop_engaged)
"""

from __future__ import annotations

import importlib
import math
from collections.abc import Sequence
from dataclasses import dataclass
from types import ModuleType
from typing import Any

import numpy as np

from deploy.bridge import FLAG_ESTOP, FLAG_HELD, FLAG_INVALID, FLAG_SAFE, FLAG_WATCHDOG, STAND, Command


@dataclass(frozen=True)
class SafetyConfig:
    """Safety-layer settings."""

    watchdog_ms: float = 300.0
    """No observation frame for longer than this (ms) → safe command."""
    min_change_interval_s: float = 0.0
    """Least time between two changes of the commanded action (0: no limit); safe commands are never held."""

    def __post_init__(self) -> None:
        if not math.isfinite(self.watchdog_ms) or self.watchdog_ms <= 0:
            raise ValueError(f"watchdog_ms must be > 0, got {self.watchdog_ms}")
        if not math.isfinite(self.min_change_interval_s) or self.min_change_interval_s < 0:
            raise ValueError(f"min_change_interval_s must be >= 0, got {self.min_change_interval_s}")


class Watchdog:
    """Expires when :meth:`feed` has not been called for more than ``timeout_s`` (monotonic seconds)."""

    def __init__(self, timeout_s: float) -> None:
        if not timeout_s > 0:
            raise ValueError(f"watchdog timeout must be > 0, got {timeout_s}")
        self.timeout_s = float(timeout_s)
        self.last_feed: float | None = None
        self.trips = 0
        self._tripped = True   # nothing seen yet counts as expired, but is not a trip

    def feed(self, now: float) -> None:
        """Record a sign of life at ``now``."""
        if self.last_feed is None or now > self.last_feed:
            self.last_feed = now

    def expired(self, now: float) -> bool:
        """True if nothing was fed yet or the last feed is older than the timeout; counts rising edges."""
        expired = self.last_feed is None or now - self.last_feed > self.timeout_s
        if expired and not self._tripped and self.last_feed is not None:
            self.trips += 1
        self._tripped = expired
        return expired


class ChangeRateLimiter:
    """Holds the previous action when a new one comes sooner than ``min_interval_s`` after the last change."""

    def __init__(self, min_interval_s: float) -> None:
        self.min_interval_s = float(min_interval_s)
        self.current: int | None = None
        self.changed_at = -math.inf

    def filter(self, now: float, action: int, *, force: bool = False) -> tuple[int, bool]:
        """(action to send, held?). ``force`` (safe commands) always passes and counts as a change."""
        if self.current is None or action == self.current or force or self.min_interval_s <= 0 \
                or now - self.changed_at >= self.min_interval_s:
            if action != self.current:
                self.current, self.changed_at = action, now
            return action, False
        return self.current, True


def validate_action(action: Any, n_actions: int) -> int:
    """``action`` as an index in ``[0, n_actions)``; ``ValueError`` for anything else (bool, float, NaN …)."""
    if isinstance(action, bool) or not isinstance(action, (int, np.integer)):
        raise ValueError(f"action must be an integer index, got {action!r}")
    if not 0 <= int(action) < n_actions:
        raise ValueError(f"action {int(action)} is outside [0, {n_actions})")
    return int(action)


class SafetyGate:
    """Decides the command to send from the policy's proposal; see the module docstring for the rules."""

    def __init__(self, n_actions: int, *, safe_action: int | None, config: SafetyConfig | None = None) -> None:
        if n_actions < 1:
            raise ValueError(f"n_actions must be >= 1, got {n_actions}")
        if safe_action is not None:
            validate_action(safe_action, n_actions)
        self.n_actions = n_actions
        self.safe_action = STAND if safe_action is None else int(safe_action)
        self.config = config or SafetyConfig()
        self.watchdog = Watchdog(self.config.watchdog_ms / 1000.0)
        self.limiter = ChangeRateLimiter(self.config.min_change_interval_s)
        self.invalid = 0
        self.held = 0

    def observe(self, received: float) -> None:
        """A valid observation frame arrived at ``received`` (monotonic)."""
        self.watchdog.feed(received)

    def safe_command(self, flags: int) -> Command:
        """The robot's safe command with ``flags`` (``FLAG_SAFE`` added)."""
        return Command(action=self.safe_action, flags=FLAG_SAFE | flags, confidence=1.0)

    def decide(self, now: float, proposal: Any, confidence: float = 1.0, *, estop: bool = False) -> Command:
        """The command to send at ``now`` for the policy's ``proposal`` (None: the policy did not act)."""
        if estop:
            return self._forced(now, FLAG_ESTOP)
        if self.watchdog.expired(now):
            return self._forced(now, FLAG_WATCHDOG)
        try:
            action = validate_action(proposal, self.n_actions)
            if not (math.isfinite(confidence) and 0.0 <= confidence <= 1.0):
                raise ValueError(f"confidence {confidence} is outside [0, 1]")
        except ValueError:
            self.invalid += 1
            return self._forced(now, FLAG_INVALID)
        sent, held = self.limiter.filter(now, action)
        if held:
            self.held += 1
            return Command(action=sent, flags=FLAG_HELD, confidence=0.0)
        return Command(action=sent, flags=0, confidence=float(confidence))

    def _forced(self, now: float, flag: int) -> Command:
        self.limiter.filter(now, self.safe_action, force=True)
        return self.safe_command(flag)


# ------------------------------------------------------------------------------------------- joint limits
class RobotFactsError(RuntimeError):
    """The robot constants module is missing, or lacks a fact the caller needs."""


def _first(module: ModuleType, names: Sequence[str]) -> Any:
    for name in names:
        if hasattr(module, name):
            return getattr(module, name)
    return None


@dataclass(frozen=True)
class JointLimits:
    """Per-joint position ranges, speed limits and standing pose, in the robot's joint (= actuator) order.

    ``hw_index[k]`` is the joint index driven by hardware motor ``k`` (None when the robot's motor order is
    the joint order).
    """

    robot: str
    names: tuple[str, ...]
    lower: np.ndarray
    upper: np.ndarray
    velocity: np.ndarray
    stand: np.ndarray | None = None
    hw_index: tuple[int, ...] | None = None

    def __post_init__(self) -> None:
        n = len(self.names)
        for name in ("lower", "upper", "velocity"):
            arr = np.asarray(getattr(self, name), dtype=np.float64)
            if arr.shape != (n,):
                raise RobotFactsError(f"{self.robot}: {name} has shape {arr.shape}, expected ({n},)")
            object.__setattr__(self, name, arr)
        if np.any(self.lower > self.upper) or np.any(np.isnan(self.lower)) or np.any(np.isnan(self.upper)):
            raise RobotFactsError(f"{self.robot}: joint ranges must have lower <= upper")
        if np.any(~(self.velocity > 0)):
            raise RobotFactsError(f"{self.robot}: velocity limits must be > 0")
        if self.stand is not None:
            stand = np.asarray(self.stand, dtype=np.float64)
            if stand.shape != (n,):
                raise RobotFactsError(f"{self.robot}: stand pose has shape {stand.shape}, expected ({n},)")
            object.__setattr__(self, "stand", stand)
        if self.hw_index is not None and sorted(self.hw_index) != list(range(n)):
            raise RobotFactsError(f"{self.robot}: hardware motor order is not a permutation of the {n} joints")

    @classmethod
    def from_module(cls, robot: str, module: ModuleType) -> JointLimits:
        """Read the facts from a robot constants module, adapting to the names it uses.

        Needs ``JOINTS`` and joint ranges (``JOINT_RANGES`` as (lo, hi) pairs, or ``JOINT_LOWER`` /
        ``JOINT_UPPER``); reads ``VELOCITY_LIMITS`` (unlimited if absent), ``STAND_QPOS`` and the hardware
        order (``HW_MOTOR_INDEX``, or ``HW_MOTOR_ORDER`` as names of actuators or joints) when present.
        """
        joints = _first(module, ("JOINTS", "JOINT_NAMES"))
        if joints is None:
            raise RobotFactsError(f"{module.__name__} defines no JOINTS")
        names = tuple(joints)
        n = len(names)
        ranges = _first(module, ("JOINT_RANGES", "JOINT_LIMITS", "RANGES"))
        if ranges is not None:
            r = np.asarray(ranges, dtype=np.float64)
            if r.shape != (n, 2):
                raise RobotFactsError(f"{module.__name__} joint ranges have shape {r.shape}, expected ({n}, 2)")
            lower, upper = r[:, 0], r[:, 1]
        else:
            lo, hi = _first(module, ("JOINT_LOWER", "LOWER")), _first(module, ("JOINT_UPPER", "UPPER"))
            if lo is None or hi is None:
                raise RobotFactsError(f"{module.__name__} defines no joint ranges (JOINT_RANGES)")
            lower, upper = np.asarray(lo, dtype=np.float64), np.asarray(hi, dtype=np.float64)
        vel = _first(module, ("VELOCITY_LIMITS", "JOINT_VELOCITY_LIMITS"))
        velocity = np.full(n, np.inf) if vel is None else np.asarray(vel, dtype=np.float64)
        stand = _first(module, ("STAND_QPOS", "STAND_POSE"))
        hw: tuple[int, ...] | None = None
        index = _first(module, ("HW_MOTOR_INDEX",))
        order = _first(module, ("HW_MOTOR_ORDER",))
        if index is not None:
            hw = tuple(int(i) for i in index)
        elif order is not None:
            actuators = tuple(_first(module, ("ACTUATORS",)) or names)
            try:
                hw = tuple(actuators.index(o) if o in actuators else names.index(o) for o in order)
            except ValueError:
                raise RobotFactsError(f"{module.__name__} HW_MOTOR_ORDER names unknown motors") from None
        return cls(robot=robot, names=names, lower=lower, upper=upper, velocity=velocity,
                   stand=None if stand is None else np.asarray(stand, dtype=np.float64), hw_index=hw)

    @classmethod
    def for_robot(cls, robot: str) -> JointLimits:
        """Import ``swbc.robots.<robot>`` now and read its facts (:class:`RobotFactsError` if unavailable)."""
        if robot not in ("g1", "go2"):
            raise RobotFactsError(f"unknown robot {robot!r}")
        try:
            module = importlib.import_module(f"swbc.robots.{robot}")
        except ImportError as exc:
            raise RobotFactsError(f"robot constants for {robot} are unavailable ({exc})") from None
        return cls.from_module(robot, module)

    @property
    def num_joints(self) -> int:
        """Number of actuated joints."""
        return len(self.names)

    def clamp(self, targets: np.ndarray, previous: np.ndarray | None = None,
              dt: float | None = None) -> tuple[np.ndarray, int]:
        """Joint targets made safe, and how many entries were changed.

        Non-finite entries become the previous target (or the standing pose, or the range midpoint); then,
        with ``previous`` and ``dt``, each step is limited to ``velocity * dt``; finally every target is
        clamped into its joint range.
        """
        t = np.asarray(targets, dtype=np.float64)
        if t.shape != (self.num_joints,):
            raise ValueError(f"{self.robot}: expected {self.num_joints} joint targets, got shape {t.shape}")
        prev = None if previous is None else np.asarray(previous, dtype=np.float64)
        if prev is not None and prev.shape != t.shape:
            raise ValueError(f"{self.robot}: previous targets have shape {prev.shape}, expected {t.shape}")
        fallback = prev if prev is not None and np.all(np.isfinite(prev)) else (
            self.stand if self.stand is not None else 0.5 * (self.lower + self.upper))
        out = np.where(np.isfinite(t), t, fallback)
        if prev is not None and dt is not None:
            if not dt > 0:
                raise ValueError(f"dt must be > 0, got {dt}")
            step = self.velocity * dt
            out = np.clip(out, prev - step, prev + step)
        out = np.clip(out, self.lower, self.upper)
        changed = int(np.count_nonzero(~np.isfinite(t) | (out != t)))
        return out, changed

    def to_hardware(self, values: np.ndarray) -> np.ndarray:
        """Reorder per-joint ``values`` into the robot's motor order."""
        v = np.asarray(values)
        if v.shape[-1] != self.num_joints:
            raise ValueError(f"{self.robot}: expected {self.num_joints} values, got {v.shape[-1]}")
        return v[..., list(self.hw_index)] if self.hw_index is not None else v.copy()

    def from_hardware(self, values: np.ndarray) -> np.ndarray:
        """Inverse of :meth:`to_hardware`."""
        v = np.asarray(values)
        if v.shape[-1] != self.num_joints:
            raise ValueError(f"{self.robot}: expected {self.num_joints} values, got {v.shape[-1]}")
        if self.hw_index is None:
            return v.copy()
        out = np.empty_like(v)
        out[..., list(self.hw_index)] = v
        return out


__all__ = [
    "ChangeRateLimiter", "JointLimits", "RobotFactsError", "SafetyConfig", "SafetyGate", "Watchdog",
    "validate_action",
]
