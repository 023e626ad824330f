"""Scripted estimator responders of the paper's protocols (Sec. IV): A (commit-on-read) and D (deferral).

A responder sees only its own observation frame: the frozen estimator's ŷ (the frame's last K columns, which
:class:`actors.env.PenaltyEnv` fills when it carries an estimator), the shooter's pelvis and the ball's observed
position and velocity. It never sees the true side. Per episode it commits once (its *read*) and covers that
region's centre from then on. ``how`` records what triggered the read:

- ``confidence`` — before any deadline, ``max ŷ >= threshold``: commit to ``argmax ŷ``;
- ``deadline`` — the shooter's pelvis has come within ``deadline_m`` (horizontal) of the ball: commit to
  ``argmax ŷ`` now (a physical deadline the responder can see; 0 disables it);
- ``flight`` — the ball is seen in flight (observed speed above :data:`FLIGHT_SPEED`) before either: commit to
  the ``late_read``, ``estimator`` (``argmax ŷ``) or ``ball`` (the region nearest the goal-plane crossing
  extrapolated from the observed ball position and velocity); ``none`` never commits.

The shipped specs: ``A`` (commit-on-read) commits at confidence 0.8; ``D`` (deferral) never commits on
confidence and waits for the deadline 0.24 m, which the nominal run-up reaches 0.15–0.25 s before contact
(pelvis–ball distance 0.38 m at 0.77 s, 0.28 m at 0.37 s, 0.23 m at 0.17 s, 0.22 m at 0.07 s on seeds
500–504), then follows its estimator; ``early`` follows the early read: the same with the deadline 0.34 m,
about 0.5 s before contact (before a feint's switch 0.45 s before contact); ``F`` is A's protocol (its match gives it the DAgger estimator);
``defer`` never moves (readability of ŷ against a still keeper); ``E`` (deferral + decoy) is D with a decoy:
until its read it commands ``decoy`` toward a side drawn per episode (``begin(decoy_side=...)``), a visible lean
of the keeper body that keeps every foot on the ground (:class:`swbc.saving.SavingSWBC`), so it never commits
before its deadline.
Calling loop::

    r = Responder(SPECS["A"], centers=(-0.85, 0.85), goal_x=7.5)
    r.begin()
    while env.agents:
        keeper_cmd = r.decide(obs["responder"][-1], t=env.data.time)
        obs, *_ = env.step_commands(shooter_cmd, keeper_cmd)
    r.read, r.t_commit, r.how   # the committed region (-1: none), when, and what triggered it
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np

from actors.env import RESP_FRAME_BASE_DIM
from swbc.core import KeeperCommand

#: Observed ball speed (m/s) above which the responder treats the ball as struck.
FLIGHT_SPEED = 0.5
# responder-frame columns (actors.env._append_frames): ball position 1:4, ball velocity 4:7
_BALL_P = slice(1, 4)
_BALL_V = slice(4, 7)
_PELVIS = slice(7, 10)


@dataclass(frozen=True)
class ResponderSpec:
    """One responder protocol (module docstring)."""

    name: str
    threshold: float
    late_read: Literal["estimator", "ball", "none"]
    deadline_m: float = 0.0
    decoy: bool = False

    def __post_init__(self) -> None:
        if self.late_read not in ("estimator", "ball", "none"):
            raise ValueError(f"late_read must be estimator, ball or none, got {self.late_read!r}")
        if not self.threshold > 0 or self.deadline_m < 0:
            raise ValueError(f"responder {self.name}: threshold must be > 0 and deadline_m >= 0")


SPECS: dict[str, ResponderSpec] = {
    "A": ResponderSpec("A", 0.8, "estimator"),
    "D": ResponderSpec("D", math.inf, "estimator", deadline_m=0.24),
    "E": ResponderSpec("E", math.inf, "estimator", deadline_m=0.24, decoy=True),   # D plus a decoy lean
    "F": ResponderSpec("F", 0.8, "estimator"),          # A's protocol; the match gives it the DAgger estimator
    "early": ResponderSpec("early", math.inf, "estimator", deadline_m=0.34),
    "defer": ResponderSpec("defer", math.inf, "none"),
}


def ball_side(frame: np.ndarray, centers: Sequence[float], goal_x: float) -> int:
    """The region nearest where the observed ball's straight-line flight crosses the goal plane."""
    p, v = np.asarray(frame[_BALL_P], float), np.asarray(frame[_BALL_V], float)
    y = p[1] + v[1] * (goal_x - p[0]) / v[0] if v[0] > 1e-3 else p[1]
    return int(np.argmin(np.abs(np.asarray(centers, float) - y)))


class Responder:
    """A scripted responder over the observation frame (module docstring); per-episode state in ``begin``."""

    def __init__(self, spec: ResponderSpec, centers: Sequence[float], goal_x: float) -> None:
        self.spec = spec
        self.centers = tuple(float(c) for c in centers)
        self.k = len(self.centers)
        self.goal_x = float(goal_x)
        self.begin()

    def begin(self, decoy_side: int = 0) -> None:
        """Forget the last episode; ``decoy_side`` is the region a decoy responder leans toward until its read."""
        if not 0 <= decoy_side < self.k:
            raise ValueError(f"decoy_side must be a region index in [0, {self.k}), got {decoy_side!r}")
        self.decoy_side = int(decoy_side) if self.spec.decoy else -1
        self.read = -1
        self.t_commit = math.nan
        self.how = ""

    def decide(self, frame: np.ndarray, t: float) -> KeeperCommand:
        """The keeper command for the latest responder frame at time ``t``."""
        if self.read >= 0:
            return KeeperCommand("cover", self.centers[self.read])
        frame = np.asarray(frame, float)
        y_hat = frame[RESP_FRAME_BASE_DIM:RESP_FRAME_BASE_DIM + self.k]
        side, how = -1, ""
        if float(np.linalg.norm(frame[_BALL_V])) > FLIGHT_SPEED:
            if self.spec.late_read == "ball":
                side, how = ball_side(frame, self.centers, self.goal_x), "flight"
            elif self.spec.late_read == "estimator":
                side, how = _argmax(y_hat), "flight"
        elif self.spec.deadline_m > 0 and _pelvis_ball(frame) <= self.spec.deadline_m:
            side, how = _argmax(y_hat), "deadline"
        elif y_hat.size == self.k and float(np.max(y_hat)) >= self.spec.threshold:
            side, how = _argmax(y_hat), "confidence"
        if side < 0:
            return KeeperCommand("decoy", self.centers[self.decoy_side]) if self.spec.decoy else KeeperCommand("defer")
        self.read, self.t_commit, self.how = side, float(t), how
        return KeeperCommand("cover", self.centers[side])


def _pelvis_ball(frame: np.ndarray) -> float:
    """Horizontal distance (m) from the shooter's pelvis to the ball in a responder frame."""
    return float(np.linalg.norm((frame[_PELVIS] - frame[_BALL_P])[:2]))


def _argmax(y_hat: np.ndarray) -> int:
    if y_hat.size == 0:
        raise ValueError("the responder needs the estimator's ŷ in its frame (PenaltyEnv(..., estimator=...))")
    return int(np.argmax(y_hat))


__all__ = ["FLIGHT_SPEED", "SPECS", "Responder", "ResponderSpec", "ball_side"]
