"""The runner's strategic safety layer: frame checks, a watchdog on robot time, rate limits, the gate.

Everything here is judged on the robot's clock (the ``stamp`` of observation frames and robot states), never
on arrival times, so a stream of frozen or replayed frames cannot keep the policy fed.

:func:`check_frame` refuses a frame with the wrong size, a non-finite value or a value outside its column's
range (``manifest.obs.low/high``). :class:`FrameWatchdog` expires when the robot's time has run more than
``timeout`` past the last accepted frame. :class:`SafetyGate` turns the policy's proposal into the command
that is sent, in this order of precedence:

1. e-stop engaged → the safe command, ``SAFE | ESTOP`` (latched);
2. frames stale (watchdog) or none yet → the safe command, ``SAFE | WATCHDOG``;
3. a proposal that is not an action index in range → the safe command, ``SAFE | INVALID``;
4. a change of action sooner than ``min_change_interval_s`` (robot time) after the last change → the
   previous action, ``HELD`` (the rate limit is on by default);
5. otherwise the policy's action.

The safe command is the bundle's ``defer`` action where it has one (the Go2 keeper), else ``STAND`` (−1).

Calling loop (inside :class:`deploy.runner.Runner`, on every frame)::

    reason = check_frame(values, manifest.obs)              # None, or why it is refused
    if reason is None and limiter.admit(frame.stamp):       # frame rate limit
        watchdog.feed(frame.stamp)
        command = gate.decide(frame.stamp, proposal, confidence, estop=estop)
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from deploy.manifest import ObsLayout
from deploy.messages import STAND, Command, CommandFlag


@dataclass(frozen=True)
class SafetyConfig:
    """Runner safety settings (robot-time seconds)."""

    decision_period_s: float = 0.1
    """The strategic period (1 / ``timing.decision_hz`` of the bundle's env)."""
    watchdog_periods: float = 2.0
    """No accepted frame for more than this many decision periods → safe command."""
    min_change_interval_s: float = 0.2
    """Least robot time between two changes of the commanded action (0 turns the limit off)."""
    min_frame_interval_periods: float = 0.5
    """Frames closer than this many decision periods after the last accepted one are dropped (0: off)."""

    def __post_init__(self) -> None:
        for name in ("decision_period_s", "watchdog_periods"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be > 0, got {v}")
        for name in ("min_change_interval_s", "min_frame_interval_periods"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise ValueError(f"{name} must be >= 0, got {v}")

    @property
    def watchdog_s(self) -> float:
        return self.watchdog_periods * self.decision_period_s


class FrameCheck:
    """None if a frame is valid for ``obs``, else a short reason (``wrong_dim``, ``nan``, ``range``)."""

    def __init__(self, obs: ObsLayout, dim: int | None = None) -> None:
        """``dim``: check only the first ``dim`` columns (the frames a robot sends when the runner appends ŷ)."""
        self.dim = obs.frame_dim if dim is None else int(dim)
        self.low = np.asarray(obs.low, dtype=np.float64)[:self.dim]
        self.high = np.asarray(obs.high, dtype=np.float64)[:self.dim]

    def __call__(self, values: np.ndarray) -> str | None:
        v = np.asarray(values)
        if v.shape != (self.dim,):
            return "wrong_dim"
        if not np.isfinite(v).all():
            return "nan"
        if (v < self.low).any() or (v > self.high).any():
            return "range"
        return None


def check_frame(values: np.ndarray, obs: ObsLayout) -> str | None:
    """None if ``values`` is a valid frame for ``obs``, else a short reason (``wrong_dim``, ``nan``, ``range``)."""
    return FrameCheck(obs)(values)


class FrameWatchdog:
    """Expires when robot time runs more than ``timeout_s`` past the last fed frame stamp (or none was fed)."""

    def __init__(self, timeout_s: float) -> None:
        if not timeout_s > 0:
            raise ValueError(f"watchdog timeout must be > 0, got {timeout_s}")
        self.timeout_s = float(timeout_s)
        self.last: float | None = None
        self.trips = 0
        self._expired = True

    def feed(self, stamp: float) -> None:
        """An accepted frame stamped ``stamp`` (robot time); older stamps do not move it back."""
        if self.last is None or stamp > self.last:
            self.last = stamp

    def reset(self) -> None:
        """Forget the last frame (a new episode)."""
        self.last, self._expired = None, True

    def expired(self, robot_time: float) -> bool:
        """True if no frame was fed or the last is older than the timeout at ``robot_time``; counts trips."""
        expired = self.last is None or robot_time - self.last > self.timeout_s
        if expired and not self._expired and self.last is not None:
            self.trips += 1
        self._expired = expired
        return expired


class FrameRateLimiter:
    """Admits a frame only if its stamp is at least ``min_interval_s`` after the last admitted one."""

    def __init__(self, min_interval_s: float) -> None:
        self.min_interval_s = float(min_interval_s)
        self.last: float | None = None
        self.dropped = 0

    def admit(self, stamp: float) -> bool:
        if self.last is not None and stamp - self.last < self.min_interval_s - 1e-9:
            self.dropped += 1
            return False
        self.last = stamp
        return True

    def reset(self) -> None:
        self.last = None


class ChangeRateLimiter:
    """Holds the previous action when a new one comes sooner than ``min_interval_s`` after the last change."""

    def __init__(self, min_interval_s: float) -> None:
        self.min_interval_s = float(min_interval_s)
        self.current: int | None = None
        self.changed_at = -math.inf

    def filter(self, now: float, action: int, *, force: bool = False) -> tuple[int, bool]:
        """(action to send, held?). ``force`` (safe commands) always passes and counts as a change."""
        if self.current is None or action == self.current or force or self.min_interval_s <= 0 \
                or now - self.changed_at >= self.min_interval_s - 1e-9:
            if action != self.current:
                self.current, self.changed_at = action, now
            return action, False
        return self.current, True

    def reset(self) -> None:
        self.current, self.changed_at = None, -math.inf


def validate_action(action: Any, n_actions: int) -> int:
    """``action`` as an index in ``[0, n_actions)``; ``ValueError`` for anything else (bool, float, NaN …)."""
    if isinstance(action, bool) or not isinstance(action, (int, np.integer)):
        raise ValueError(f"action must be an integer index, got {action!r}")
    if not 0 <= int(action) < n_actions:
        raise ValueError(f"action {int(action)} is outside [0, {n_actions})")
    return int(action)


class SafetyGate:
    """Decides the strategic command to send from the policy's proposal (see the module docstring)."""

    def __init__(self, n_actions: int, *, safe_action: int | None, config: SafetyConfig | None = None) -> None:
        if n_actions < 1:
            raise ValueError(f"n_actions must be >= 1, got {n_actions}")
        if safe_action is not None:
            validate_action(safe_action, n_actions)
        self.n_actions = n_actions
        self.safe_action = STAND if safe_action is None else int(safe_action)
        self.config = config or SafetyConfig()
        self.watchdog = FrameWatchdog(self.config.watchdog_s)
        self.frames = FrameRateLimiter(self.config.min_frame_interval_periods * self.config.decision_period_s)
        self.limiter = ChangeRateLimiter(self.config.min_change_interval_s)
        self.invalid = 0
        self.held = 0

    def reset(self) -> None:
        """A new episode: forget frames, the rate limits' history and the watchdog's last frame."""
        self.watchdog.reset()
        self.frames.reset()
        self.limiter.reset()

    def safe_command(self, flags: CommandFlag) -> Command:
        return Command(action=self.safe_action, flags=CommandFlag.SAFE | flags, confidence=1.0)

    def decide(self, now: float, proposal: Any, confidence: float = 1.0, *, estop: bool = False) -> Command:
        """The command to send at robot time ``now`` for ``proposal`` (None: the policy did not act)."""
        if estop:
            return self._forced(now, CommandFlag.ESTOP)
        if self.watchdog.expired(now):
            return self._forced(now, CommandFlag.WATCHDOG)
        try:
            action = validate_action(proposal, self.n_actions)
            if not (math.isfinite(confidence) and 0.0 <= confidence <= 1.0):
                raise ValueError(f"confidence {confidence} is outside [0, 1]")
        except ValueError:
            self.invalid += 1
            return self._forced(now, CommandFlag.INVALID)
        sent, held = self.limiter.filter(now, action)
        if held:
            self.held += 1
            return Command(action=sent, flags=CommandFlag.HELD, confidence=0.0)
        return Command(action=sent, flags=CommandFlag(0), confidence=float(confidence))

    def _forced(self, now: float, flag: CommandFlag) -> Command:
        self.limiter.filter(now, self.safe_action, force=True)
        return self.safe_command(flag)


__all__ = ["ChangeRateLimiter", "FrameCheck", "FrameRateLimiter", "FrameWatchdog", "SafetyConfig", "SafetyGate", "check_frame",
           "validate_action"]
