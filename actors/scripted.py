"""Scripted initiators for evaluation: ``nominal`` (one fixed aim per episode) and ``feint`` (one late switch).

They are :class:`learners.core.GamePolicy` objects with per-episode state, so a worker keeps one per env
slot and calls :meth:`ScriptedInitiator.begin_episode` at every reset. The aim region of an episode is drawn
from the slot's random stream, uniformly over the K regions.

- ``nominal``: aims at the drawn region at every decision (DIC-Map's nominal shooter).
- ``feint``: aims at the drawn region, then at the next region (``(k + 1) mod K``) from decision
  ``switch_decision`` on. :func:`feint_decision` places the switch ``lead_s`` before a nominal contact time;
  a lead above the body's commitment lead (≈ 0.3 s) is still carried out, so the ball goes where the
  second aim says, and a keeper that commits to what it read before the switch is beaten.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from learners.core import GamePolicy

SCRIPTED = ("nominal", "feint")
#: Every scripted initiator a :class:`actors.rollout.PolicyRef` can name (``reactive``: :class:`ReactiveInitiator`).
INITIATORS = (*SCRIPTED, "reactive")
#: Default feint lead (s before the nominal contact): above the commitment lead, below the readable lead.
FEINT_LEAD_S = 0.45


class ScriptedInitiator(GamePolicy):
    """A scripted shooter over K aim regions (see the module docstring)."""

    def __init__(self, kind: str, num_regions: int, switch_decision: int | None = None) -> None:
        if kind not in SCRIPTED:
            raise ValueError(f"unknown scripted initiator {kind!r}; choose one of {list(SCRIPTED)}")
        if kind == "feint" and (switch_decision is None or switch_decision < 1):
            raise ValueError("a feint needs switch_decision >= 1")
        self.kind, self.k, self.switch = kind, int(num_regions), switch_decision
        self.region = 0
        self.decision = 0

    def begin_episode(self, rng: np.random.Generator) -> None:
        self.region = int(rng.integers(self.k))
        self.decision = 0

    def act(self, obs_history: np.ndarray, rng: np.random.Generator | Sequence[np.random.Generator]
            ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        n = len(obs_history)
        if n != 1:
            raise ValueError(f"a scripted initiator plays one episode at a time, got a batch of {n}")
        region = self.region
        if self.kind == "feint" and self.switch is not None and self.decision >= self.switch:
            region = (self.region + 1) % self.k
        self.decision += 1
        return np.array([region], np.int64), np.zeros(1, np.float32), np.zeros(1, np.float32)


#: Initiator-frame columns (actors.env._append_frames): keeper lateral offset from the goal centre, can-act flag.
_KEEPER_Y = 16
_CAN_ACT = 20
#: Keeper lateral displacement (m) that the reactive initiator reads as the keeper's early motion.
REACT_M = 0.1


class ReactiveInitiator(GamePolicy):
    """The reactive initiator of the paper's responder protocol: it aims at a region drawn per episode and,
    while its body can still act (the frame's can-act flag), revises away from the keeper's observed early
    motion — when its (delayed, ``ℓ``) observation shows the keeper displaced by at least ``react_m``
    toward the aimed region, it aims at the region farthest from the keeper. Whether the revision still moves
    the ball is up to the body (the env drops commands once the shooter is committed)."""

    def __init__(self, num_regions: int, centers: Sequence[float], react_m: float = REACT_M) -> None:
        if len(centers) != num_regions:
            raise ValueError(f"{num_regions} regions need {num_regions} centres, got {len(centers)}")
        self.k, self.centers, self.react_m = int(num_regions), np.asarray(centers, float), float(react_m)
        self.region = 0
        self.revisions = 0

    def begin_episode(self, rng: np.random.Generator) -> None:
        self.region = int(rng.integers(self.k))
        self.revisions = 0

    def act(self, obs_history: np.ndarray, rng: np.random.Generator | Sequence[np.random.Generator]
            ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        if len(obs_history) != 1:
            raise ValueError(f"a scripted initiator plays one episode at a time, got a batch of {len(obs_history)}")
        frame = np.asarray(obs_history[0][-1], float)
        ky = float(frame[_KEEPER_Y])
        toward = abs(ky) >= self.react_m and np.sign(ky) == np.sign(self.centers[self.region])
        if frame[_CAN_ACT] > 0.5 and toward:
            away = int(np.argmax(np.abs(self.centers - ky)))
            if away != self.region:
                self.region = away
                self.revisions += 1
        return np.array([self.region], np.int64), np.zeros(1, np.float32), np.zeros(1, np.float32)


def feint_decision(t_contact: float, decision_hz: float, lead_s: float = FEINT_LEAD_S) -> int:
    """The decision index nearest ``lead_s`` before the contact time ``t_contact`` (at least 1)."""
    if not math.isfinite(t_contact):
        raise ValueError("a feint needs a nominal contact time (the nominal episode had no contact)")
    return max(1, int(round((t_contact - lead_s) * decision_hz)))


__all__ = ["FEINT_LEAD_S", "INITIATORS", "REACT_M", "SCRIPTED", "ReactiveInitiator", "ScriptedInitiator", "feint_decision"]
