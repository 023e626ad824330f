"""Pure functions of the reactive-protocol extras of the reproduction report (paper Fig. 5 (b)–(d), Fig. 8 and
Sec. V-B): cumulative save rate, the class-conditional channel Q, σ and g_y at responder commitment, the
keeper's terminal position against the ball's crossing point, and the Policy-F state recording (read-lock
time against the time the ball's side is fixed, both as leads before contact, as in the paper: a read that
locks after the side is fixed has the smaller lead).

Matches are any objects with the attributes of :class:`actors.matches.MatchRecord` that these read:
``index``, ``outcome``, ``side`` (the true final side Y), ``read`` (the responder's committed region Ŷ, the
estimator's argmax at commitment; -1: none), ``t_commit``, ``t_contact``, ``crossing_y``, ``keeper_y_end``,
``estimator_reads`` (``(lead_s, argmax ŷ, max ŷ)`` per decision before contact), ``aim_changes`` (env times
of the initiator's effective aim changes), ``ball_path`` and ``lateral_reads`` (``(lead_s, predicted
crossing y)`` per decision before contact, from the estimator's lateral head). Nothing here runs a simulation.

Notation (paper Eq. 6): ``Q[y][ŷ] = P(Ŷ = ŷ | Y = y)`` (stored by true side, row ``y``), ``σ(ŷ, y)`` the save
rate of the episodes with read ``ŷ`` and true side ``y``, and ``g_y = Σ_ŷ Q[y][ŷ] σ(ŷ, y)``. With empirical
Q and σ from the same episodes, ``g_y`` is the save rate of the committed episodes whose true side is ``y``,
so its interval is that count's Jeffreys interval and g_0 vs g_1 is Fisher's exact test on those two counts.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from analysis.stats import Count, fisher_exact_2x2

LEVEL = 0.95
#: Ball paths kept per terminal event for the state-recording figure.
PATHS_PER_EVENT = 40
#: The paper's numbers for these extras.
PAPER_EXTRAS: dict[str, Any] = {"g": (0.591, 0.455), "g_fisher_p": 0.41, "Q_diag": (0.864, 0.909),
                                "read_lock_lead_s": (0.659, 0.130), "side_fixed_lead_s": (0.751, 0.126)}


def _cj(k: int, n: int) -> dict[str, Any] | None:
    if n <= 0:
        return None
    ci = Count(int(k), int(n)).jeffreys(LEVEL)
    return {"value": k / n, "k": int(k), "n": int(n), "lo": ci.lo, "hi": ci.hi}


def _check_k(k: int) -> None:
    if not isinstance(k, int) or k < 2:
        raise ValueError(f"k (the number of aim regions) must be an integer >= 2, got {k!r}")


# ============================================================================ cumulative save rate
def cumulative_save(matches: Sequence[Any]) -> list[float]:
    """Running save rate after each episode, in episode-index order (paper Fig. 5 (b))."""
    saves = np.array([m.outcome == "save" for m in sorted(matches, key=lambda m: m.index)], float)
    return (np.cumsum(saves) / np.arange(1, len(saves) + 1)).tolist() if len(saves) else []


# ================================================================================ class-conditional
def class_conditional(matches: Sequence[Any], k: int) -> dict[str, Any]:
    """Q, σ(ŷ, y) and g_y (module docstring) over the episodes with a read and a true side in a region.

    Returns ``Q[y][ŷ]`` and ``sigma[y][ŷ]`` as counts (None for an empty cell), ``sigma_diag[y] = σ(y, y)``,
    ``g[y]`` (value from the definition, interval from the pooled count), and for ``k == 2`` Fisher's exact
    p of g_0 vs g_1; ``used`` / ``left_out`` count the episodes in and out (no read or no region)."""
    _check_k(k)
    rows = [m for m in matches if 0 <= m.side < k and 0 <= m.read < k]
    n = np.zeros((k, k), int)
    s = np.zeros((k, k), int)
    for m in rows:
        n[m.side, m.read] += 1
        s[m.side, m.read] += int(m.outcome == "save")
    ny, sy = n.sum(1), s.sum(1)
    g = []
    for y in range(k):
        value = sum((n[y, j] / ny[y]) * (s[y, j] / n[y, j]) for j in range(k) if n[y, j]) if ny[y] else None
        c = _cj(int(sy[y]), int(ny[y]))
        g.append(None if c is None else {**c, "value": float(value)})
    out: dict[str, Any] = {
        "used": len(rows), "left_out": len(matches) - len(rows),
        "Q": [[_cj(int(n[y, j]), int(ny[y])) for j in range(k)] for y in range(k)],
        "sigma": [[_cj(int(s[y, j]), int(n[y, j])) for j in range(k)] for y in range(k)],
        "sigma_diag": [_cj(int(s[y, y]), int(n[y, y])) for y in range(k)], "g": g, "fisher_p": None}
    if k == 2 and ny.min() > 0:
        out["fisher_p"] = fisher_exact_2x2(Count(int(sy[0]), int(ny[0])), Count(int(sy[1]), int(ny[1]))).p_value
    return out


# ============================================================================ terminal body state
def terminal_position(matches: Sequence[Any]) -> dict[str, Any]:
    """The keeper base's terminal lateral position against the ball's goal-plane crossing point, over the
    episodes with both: the points ``(crossing_y, keeper_y_end, outcome)`` and the mean |difference| (m)."""
    pts = [(float(m.crossing_y), float(m.keeper_y_end), str(m.outcome)) for m in matches
           if math.isfinite(m.crossing_y) and math.isfinite(m.keeper_y_end)]
    diff = [abs(c - y) for c, y, _ in pts]
    return {"points": [list(p) for p in pts], "n": len(pts),
            "mean_abs_diff_m": float(np.mean(diff)) if diff else None}


# ============================================================================== state recording
def read_lock_lead(m: Any) -> float:
    """Lead before contact (s) from which the estimator's argmax no longer changes: the decision of its last
    change (the first decision when it never changes); NaN without estimator reads or contact."""
    reads = sorted(m.estimator_reads, key=lambda r: -r[0])          # by decision time: largest lead first
    if not reads or not math.isfinite(m.t_contact):
        return math.nan
    lock = reads[0][0]
    for (_, prev, _), (lead, cur, _) in zip(reads, reads[1:], strict=False):
        if cur != prev:
            lock = lead
    return float(lock)


def side_fixed_lead(m: Any) -> float:
    """Lead before contact (s) at which the initiator fixes the ball's side: its last effective aim change
    before contact (the episode start, env time 0, when it never changed its aim); NaN without contact."""
    if not math.isfinite(m.t_contact):
        return math.nan
    before = [t for t in m.aim_changes if t < m.t_contact]
    return float(m.t_contact - (max(before) if before else 0.0))


def _mean_sd(v: Sequence[float]) -> dict[str, Any] | None:
    a = np.asarray([x for x in v if math.isfinite(x)], float)
    if not len(a):
        return None
    return {"mean": float(a.mean()), "sd": float(a.std(ddof=1)) if len(a) > 1 else 0.0, "n": int(len(a))}


#: Lead bins (s before contact) of the lateral prediction error: [0, 0.1), [0.1, 0.2), ... [0.9, 1.0).
LEAD_BIN_S, LEAD_BINS = 0.1, 10


def lateral_prediction_error(matches: Sequence[Any]) -> dict[str, Any] | None:
    """|predicted − realized| lateral crossing point (m) of the estimator's lateral head, over the episodes
    with a crossing and lateral reads: per lead bin (:data:`LEAD_BINS` of :data:`LEAD_BIN_S`; mean, sd, n),
    at the read-lock decision (:func:`read_lock_lead`), at the last decision before contact, and pooled over
    every decision before contact. None when no episode has lateral reads."""
    ep = [m for m in matches if math.isfinite(m.crossing_y) and getattr(m, "lateral_reads", ())]
    if not ep:
        return None
    bins: list[list[float]] = [[] for _ in range(LEAD_BINS)]
    at_lock, last, pooled = [], [], []
    for m in ep:
        errs = [(lead, abs(y - m.crossing_y)) for lead, y in m.lateral_reads]
        pooled += [e for _, e in errs]
        for lead, e in errs:
            b = int(lead // LEAD_BIN_S)
            if 0 <= b < LEAD_BINS:
                bins[b].append(e)
        last.append(min(errs)[1])                                    # the smallest lead: the last decision
        lock = read_lock_lead(m)
        if math.isfinite(lock):
            at_lock.append(min(errs, key=lambda le: abs(le[0] - lock))[1])
    return {"episodes": len(ep), "mean_abs_error_m": _mean_sd(pooled), "at_read_lock_m": _mean_sd(at_lock),
            "last_before_contact_m": _mean_sd(last),
            "by_lead": [{"lead_lo_s": round(b * LEAD_BIN_S, 3), "lead_hi_s": round((b + 1) * LEAD_BIN_S, 3),
                         **(_mean_sd(v) or {"mean": None, "sd": None, "n": 0})} for b, v in enumerate(bins)]}


def state_recording(matches: Sequence[Any]) -> dict[str, Any]:
    """Read-lock lead (:func:`read_lock_lead`), the responder's commit lead, and the side-fixed lead
    (:func:`side_fixed_lead`), per episode with a contact and as mean ± sd; the share of episodes whose
    read locks at or after the side is fixed (lock lead <= side-fixed lead); ball paths by terminal event (at most
    :data:`PATHS_PER_EVENT` each); the estimator's lateral prediction error (:func:`lateral_prediction_error`;
    None, with the reason, for an estimator without a lateral head)."""
    ep = [m for m in matches if math.isfinite(m.t_contact)]
    lock = [read_lock_lead(m) for m in ep]
    fixed = [side_fixed_lead(m) for m in ep]
    commit = [float(m.t_contact - m.t_commit) if m.read >= 0 else math.nan for m in ep]
    pairs = [(a, b) for a, b in zip(lock, fixed, strict=True) if math.isfinite(a) and math.isfinite(b)]
    paths: dict[str, list] = {}
    for m in matches:
        if m.ball_path and len(paths.setdefault(m.outcome, [])) < PATHS_PER_EVENT:
            paths[m.outcome].append([list(p) for p in m.ball_path])
    return {"episodes": [{"read_lock_lead_s": a, "side_fixed_lead_s": b, "commit_lead_s": c}
                         for a, b, c in zip(lock, fixed, commit, strict=True)],
            "read_lock_lead_s": _mean_sd(lock), "side_fixed_lead_s": _mean_sd(fixed), "commit_lead_s": _mean_sd(commit),
            "locked_after_fixed": _cj(sum(a <= b for a, b in pairs), len(pairs)),
            "revised": _cj(sum(any(t < m.t_contact for t in m.aim_changes) for m in ep), len(ep)),
            "ball_paths": paths, **_prediction_error(matches)}


def _prediction_error(matches: Sequence[Any]) -> dict[str, Any]:
    err = lateral_prediction_error(matches)
    if err is None:
        return {"prediction_error": None,
                "prediction_error_why": "the estimator has no lateral head (it predicts no crossing point)"}
    return {"prediction_error": err}


def decoy_breakdown(matches: Sequence[Any], k: int) -> dict[str, Any] | None:
    """For a decoy responder (E), per side it leaned toward: episodes, the ball ending on the *other* side
    (the initiator drawn away), the responder reading the side it leaned to, and reading correctly.
    None when no match has a decoy."""
    _check_k(k)
    ep = [m for m in matches if getattr(m, "decoy_side", -1) >= 0]
    if not ep:
        return None
    out: dict[str, Any] = {}
    for b in range(k):
        g = [m for m in ep if m.decoy_side == b]
        ended = [m for m in g if 0 <= m.side < k]
        out[str(b)] = {"episodes": len(g),
                       "ball_away_from_lean": _cj(sum(m.side != b for m in ended), len(ended)),
                       "read_lean_side": _cj(sum(m.read == b for m in g), len(g)),
                       "read_correct": _cj(sum(m.read == m.side for m in ended), len(ended))}
    return out


def reactive_extras(matches: Sequence[Any], k: int) -> dict[str, Any]:
    """Every extra of one responder's reactive-protocol cell (the functions above)."""
    return {"cumulative_save": cumulative_save(matches), "class_conditional": class_conditional(matches, k),
            "terminal": terminal_position(matches), "state_recording": state_recording(matches),
            "decoy": decoy_breakdown(matches, k)}


__all__ = ["LEVEL", "PAPER_EXTRAS", "PATHS_PER_EVENT", "class_conditional", "cumulative_save", "decoy_breakdown",
           "reactive_extras", "read_lock_lead", "side_fixed_lead", "state_recording", "terminal_position"]
