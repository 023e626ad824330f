"""The strategic loop of one robot: observation frames in, gated strategic commands out (no transport).

:class:`Decider` keeps the last ``history_len`` frames (padded with the oldest, as the training env pads),
asks the bundle's policy on every accepted frame, and passes the proposal through the
:class:`~deploy.safety.SafetyGate`. A new episode or a gap in the frames (by their robot-time stamps) starts
the history again from empty, so the policy never sees a history that spans a gap. The runner
(:mod:`deploy.runner`) and the in-process reference episode (:mod:`deploy.reference`) both use it, so the
match over Zenoh and its reference differ only by the transport.

Calling loop::

    decider = Decider(MlpPolicy(bundle), SafetyConfig(decision_period_s=0.1))
    result = decider.on_frame(values, stamp=t, episode=e, estop=False)   # None if the frame is refused
    if result is not None: host.decide(result.command.action)
    decider.on_robot_time(t, estop=False)                                # every robot state: the watchdog
"""

from __future__ import annotations

from collections import Counter, deque
from dataclasses import dataclass

import numpy as np

from deploy.messages import Command
from deploy.policy_runtime import MlpPolicy
from deploy.safety import FrameCheck, SafetyConfig, SafetyGate


class HistoryWindow:
    """The last ``history_len`` observation frames, oldest first, padded with the oldest until full."""

    def __init__(self, history_len: int, frame_dim: int) -> None:
        if history_len < 1 or frame_dim < 1:
            raise ValueError(f"history window needs history_len, frame_dim >= 1, got {history_len}, {frame_dim}")
        self.history_len = history_len
        self.frame_dim = frame_dim
        self._frames: deque[np.ndarray] = deque(maxlen=history_len)

    def __len__(self) -> int:
        return len(self._frames)

    def push(self, values: np.ndarray) -> None:
        v = np.asarray(values, dtype=np.float64).reshape(-1)
        if v.size != self.frame_dim or not np.all(np.isfinite(v)):
            raise ValueError(f"frame must be {self.frame_dim} finite values")
        self._frames.append(v.copy())

    def clear(self) -> None:
        self._frames.clear()

    def array(self) -> np.ndarray:
        """The history ``[history_len, frame_dim]`` (``ValueError`` while empty)."""
        if not self._frames:
            raise ValueError("history window is empty")
        pad = [self._frames[0]] * (self.history_len - len(self._frames))
        return np.stack([*pad, *self._frames])


@dataclass(frozen=True)
class Decision:
    """A gated command and what the policy proposed (None if it could not act)."""

    command: Command
    proposal: int | None


class Decider:
    """Frames → gated strategic commands for one robot (see the module docstring)."""

    def __init__(self, policy: MlpPolicy, safety: SafetyConfig, *, greedy: bool = True,
                 rng: np.random.Generator | None = None) -> None:
        self.policy = policy
        self.obs = policy.manifest.obs
        self.check = FrameCheck(self.obs, policy.wire_dim)
        self.gate = SafetyGate(policy.n_actions, safe_action=policy.manifest.safe_action, config=safety)
        self.window = HistoryWindow(policy.history_len, policy.frame_dim)
        # a bundle with an intent estimator: the robot sends frames without ŷ, the runner appends it
        self.wire = HistoryWindow(policy.history_len, policy.wire_dim) if policy.manifest.estimator else None
        self.greedy = greedy
        self.rng = rng if rng is not None else np.random.default_rng(0)
        self.episode: int | None = None
        self.last_stamp: float | None = None
        self.refused: Counter[str] = Counter()
        self.accepted = 0
        self.history_resets = 0
        self.watchdog_safe_sent = False

    def _restart(self) -> None:
        self._clear()
        self.history_resets += 1

    def _clear(self) -> None:
        self.window.clear()
        if self.wire is not None:
            self.wire.clear()

    def _push(self, values: np.ndarray) -> None:
        if self.wire is None:
            self.window.push(values)
            return
        self.wire.push(values)
        self.window.push(np.concatenate([np.asarray(values, np.float64), self.policy.y_hat(self.wire.array())]))

    def on_frame(self, values: np.ndarray, *, stamp: float, episode: int, estop: bool) -> Decision | None:
        """Check, admit and decide on one frame; None if it is refused (the reason is counted)."""
        if episode != self.episode:
            self.episode, self.last_stamp = episode, None
            self.gate.reset()
            self._clear()
        reason = self.check(values)
        if reason is None and self.last_stamp is not None and not stamp > self.last_stamp:
            reason = "stale"
        if reason is None and not self.gate.frames.admit(stamp):
            reason = "rate"
        if reason is not None:
            self.refused[reason] += 1
            return None
        if self.last_stamp is not None and stamp - self.last_stamp > self.gate.config.watchdog_s:
            self._restart()                               # a gap: never a history across it
        self.last_stamp = stamp
        self._push(values)
        self.gate.watchdog.feed(stamp)
        self.accepted += 1
        self.watchdog_safe_sent = False
        proposal: int | None = None
        confidence = 1.0
        if not estop:
            try:
                d = self.policy.act(self.window.array(), greedy=self.greedy, rng=self.rng)
                proposal, confidence = d.action, float(d.probs[d.action])
            except ValueError:
                proposal = None
        return Decision(self.gate.decide(stamp, proposal, confidence, estop=estop), proposal)

    def on_robot_time(self, robot_time: float, *, estop: bool) -> Command | None:
        """Between frames: the safe command once when the frames go stale or the e-stop engages, else None."""
        stale = self.gate.watchdog.expired(robot_time)
        if (stale and self.gate.watchdog.last is not None) or estop:
            if self.watchdog_safe_sent:
                return None
            self.watchdog_safe_sent = True
            if stale:
                self._restart()
            return self.gate.decide(robot_time, None, estop=estop)
        return None


__all__ = ["Decider", "Decision", "HistoryWindow"]
