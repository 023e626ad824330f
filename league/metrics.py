"""What a set of played episodes says: save rate with its Jeffreys interval, outcomes, and the physical traces.

Pure functions of :class:`actors.rollout.EpisodeStats` (the league run, ``league.evaluate`` and
``league.exploit`` all report through :func:`episode_metrics`):

- ``save_rate`` {value, lo, hi, k, n}: every outcome but a goal counts for the responder (Jeffreys 95 %);
- ``outcomes``: counts of goal / save / miss / fall / timeout;
- ``concentration_m``: the share of the more frequent realized side among episodes that ended in a region,
  and ``side_counts``: those episodes per region;
- ``revisions_per_episode``: aim changes the shooter's body could still act on (before contact);
- ``coverage_cells``: the observational p̃1, p̃2, p̃C — save counts of the episodes whose keeper was, at the
  first foot–ball contact, committed to the ball's side (``p1``), to the other side (``p2``) or still in its
  ready stance (``pC``), classified from the Go2 base's realized motion (:func:`actors.rollout.keeper_class`);
- ``centre_balls``: the save count of the episodes whose ball crossed the goal mouth outside every aim region
  (``actors.scoring.CENTRE``: between the regions or beside a post). They fall in no coverage cell, and
  against shooters that revise late they can be most of the episodes;
- ``responder_wait``: the share of the keeper's acting decisions before contact after which its command in
  force was still the ready stance, and ``responder_read``: the share of its acting decisions in the first
  ``READ_WINDOW_S`` after contact after which the command in force covered the ball's realized side (a keeper
  that learned to wait and read has both near 1). The command in force is
  :meth:`actors.rollout.EpisodeStats.responder_in_force`: under ``env.wait_action: keep`` a wait after a
  cover keeps the cover.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Sequence
from typing import Any

import numpy as np

from actors.rollout import EpisodeStats
from actors.scoring import CENTRE, OUTCOMES
from analysis.stats import Count, jeffreys_interval

CELLS = {"p1": "matched", "p2": "other", "pC": "ready"}
READ_WINDOW_S = 0.3


def _phase_shares(episodes: Sequence[EpisodeStats], num_regions: int) -> tuple[float | None, float | None]:
    wait, read = [], []
    for e in episodes:
        if not np.isfinite(e.t_contact):
            continue
        for d, (a, ok) in enumerate(zip(e.responder_in_force(), e.responder_acting, strict=True)):
            t = d / e.decision_hz
            if not ok:
                continue
            if t < e.t_contact:
                wait.append(a == 0)
            elif t < e.t_contact + READ_WINDOW_S and 0 <= e.side < num_regions:
                read.append(a == 1 + e.side)
    return (float(np.mean(wait)) if wait else None), (float(np.mean(read)) if read else None)


def rate(k: int, n: int) -> dict[str, Any]:
    """{value, lo, hi, k, n} of k successes in n (Jeffreys 95 %); value and bounds None when n = 0."""
    if n == 0:
        return {"value": None, "lo": None, "hi": None, "k": 0, "n": 0}
    ci = jeffreys_interval(Count(int(k), int(n)))
    return {"value": ci.value, "lo": ci.lo, "hi": ci.hi, "k": int(k), "n": int(n)}


def outcome_counts(episodes: Sequence[EpisodeStats]) -> dict[str, int]:
    c = Counter(e.outcome for e in episodes)
    return {o: int(c.get(o, 0)) for o in OUTCOMES}


def concentration(episodes: Sequence[EpisodeStats], num_regions: int) -> float | None:
    """Share of the more frequent realized side among episodes that ended in a region (None: none did)."""
    sides = [e.side for e in episodes if 0 <= e.side < num_regions]
    if not sides:
        return None
    return float(np.bincount(sides, minlength=num_regions).max() / len(sides))


def side_counts(episodes: Sequence[EpisodeStats], num_regions: int) -> list[int]:
    """Episodes per realized region (those that ended in one), so runs can pool the concentration exactly."""
    sides = [e.side for e in episodes if 0 <= e.side < num_regions]
    return [int(c) for c in np.bincount(np.array(sides, dtype=int), minlength=num_regions)]


def episode_metrics(episodes: Sequence[EpisodeStats], num_regions: int) -> dict[str, Any]:
    """The module docstring's metrics for ``episodes`` (JSON-able)."""
    n = len(episodes)
    cells = {}
    for name, cls in CELLS.items():
        group = [e for e in episodes if e.keeper == cls]
        cells[name] = rate(sum(e.saved for e in group), len(group))
    wait, read = _phase_shares(episodes, num_regions)
    centre = [e for e in episodes if e.side == CENTRE]
    return {
        "episodes": n,
        "save_rate": rate(sum(e.saved for e in episodes), n),
        "outcomes": outcome_counts(episodes),
        "concentration_m": concentration(episodes, num_regions),
        "side_counts": side_counts(episodes, num_regions),
        "revisions_per_episode": float(np.mean([e.switches for e in episodes])) if n else None,
        "coverage_cells": cells,
        "centre_balls": rate(sum(e.saved for e in centre), len(centre)),
        "responder_wait": wait,
        "responder_read": read,
    }


__all__ = ["CELLS", "concentration", "episode_metrics", "outcome_counts", "rate", "side_counts"]
