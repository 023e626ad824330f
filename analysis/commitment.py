"""DIC-Map timing: continuation capability, persistent commitment, readability and the no-reaction margin.

Paper, Sec. III-B and Algorithm 1, lines 1–5. With a finite continuation class Π̂ and a fixed responder
probe policy, branch rollouts from stored states at time ``t`` give

* the measured capability ``Ĉ_t(y) = max_{π ∈ Π̂} P̂(Y = y | s_t, π)`` (Eq. capability), each cell with a
  Jeffreys interval;
* the η-reachable set ``R_t^η = {y : Ĉ_t(y) ≥ η}``;
* the commitment time by persistent loss (Definition 1)
  ``t^c(A) = inf{t < T : A ⊄ R_u^η for all u ∈ [t, T]}``, ``t^c = T`` if no such instant exists;
* the commitment lead ``τ^c = t_contact − t^c`` (leads are measured before foot–ball contact);
* the no-reaction margin ``Δ = τ^c − τ^d + ℓ`` (Eq. timing margin) and Proposition 1: the initiator can
  react to a realised responder commitment while keeping all of ``A`` iff ``Δ < 0``; ``Δ > 0`` certifies the
  initiator side of the no-reaction condition; Algorithm 1 stops with "timing not certified" if ``Δ̂ ≤ 0``.

Times are absolute episode times (s) on an ascending grid; leads are ``t_contact − t`` and may be negative
(after contact, e.g. a responder that can still defer while the ball is in flight).
"""

from __future__ import annotations

from collections.abc import Hashable, Iterable, Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np

from analysis.stats import Count, Interval

__all__ = [
    "BranchCell",
    "CapabilityTable",
    "CommitmentTime",
    "EtaCrossing",
    "EtaSensitivity",
    "Read",
    "Readability",
    "TimingMargin",
    "capability_table",
    "commitment_time",
    "deferral_lead",
    "eta_crossing",
    "eta_sensitivity",
    "readability",
    "reachable_sets",
    "separation_at",
    "spare_time_margin",
    "timing_margin",
]

Outcome = Hashable
"""A terminal outcome label (e.g. ``"left"``, ``"right"``, ``"centre"``, ``"miss"``, or an int index)."""


# ----------------------------------------------------------------------------------------------- helpers
def _readonly(a: np.ndarray) -> np.ndarray:
    a = np.array(a, dtype=float)
    a.setflags(write=False)
    return a


def _check_eta(eta: float) -> float:
    if not (isinstance(eta, (int, float)) and 0.0 < eta <= 1.0):
        raise ValueError(f"eta must lie in (0, 1], got {eta!r}")
    return float(eta)


def _check_ascending(times: Sequence[float], what: str = "times") -> np.ndarray:
    t = np.asarray(times, dtype=float)
    if t.ndim != 1 or t.size == 0:
        raise ValueError(f"{what} must be a non-empty 1-D sequence")
    if not np.all(np.isfinite(t)):
        raise ValueError(f"{what} must be finite")
    if t.size > 1 and not np.all(np.diff(t) > 0):
        raise ValueError(f"{what} must be strictly ascending")
    return t


# ---------------------------------------------------------------------------------------- capability
@dataclass(frozen=True)
class BranchCell:
    """Branch rollouts from the stored states at time ``t`` under one continuation ``π ∈ Π̂``: ``count.k``
    of ``count.n`` branches realised terminal outcome ``outcome`` (scored from physics)."""

    t: float
    outcome: Outcome
    count: Count
    continuation: str = ""


@dataclass(frozen=True, eq=False)
class CapabilityTable:
    """``Ĉ_t(y)`` on an ascending time grid: row ``i`` is ``times[i]``, column ``j`` is ``outcomes[j]``.

    ``estimate[i, j] = max_{π ∈ Π̂} k_π / n_π``; ``lo``/``hi`` are the Jeffreys bounds of the maximising
    cell, whose count is ``counts[i][j]``. Arrays are read-only.
    """

    times: tuple[float, ...]
    outcomes: tuple[Outcome, ...]
    estimate: np.ndarray
    lo: np.ndarray
    hi: np.ndarray
    counts: tuple[tuple[Count, ...], ...]

    def column(self, outcome: Outcome) -> int:
        """Column index of ``outcome``; ValueError if the table has no such outcome."""
        try:
            return self.outcomes.index(outcome)
        except ValueError:
            raise ValueError(f"outcome {outcome!r} not in capability table {self.outcomes!r}") from None

    def interval(self, i: int, outcome: Outcome) -> Interval:
        """``Ĉ_{t_i}(y)`` with its Jeffreys interval."""
        j = self.column(outcome)
        return Interval(float(self.estimate[i, j]), float(self.lo[i, j]), float(self.hi[i, j]))

    def joint_curves(self, alternatives: Iterable[Outcome]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``min_{y ∈ A} Ĉ_t(y)`` and the same minimum over the lower and upper bounds, per time.

        ``A ⊆ R_t^η`` iff the first curve is ``≥ η`` at ``t``.
        """
        cols = [self.column(y) for y in _alternatives(alternatives)]
        return (
            self.estimate[:, cols].min(axis=1),
            self.lo[:, cols].min(axis=1),
            self.hi[:, cols].min(axis=1),
        )


def _alternatives(alternatives: Iterable[Outcome]) -> tuple[Outcome, ...]:
    alts = tuple(dict.fromkeys(alternatives))
    if not alts:
        raise ValueError("the alternative set A must not be empty")
    return alts


def capability_table(cells: Iterable[BranchCell], level: float = 0.95) -> CapabilityTable:
    """Build ``Ĉ_t(y) = max_{π ∈ Π̂} k_π/n_π`` from branch cells (Eq. capability with a finite class Π̂).

    Cells are grouped by ``(t, outcome)``; the sup over the continuation class is the cell with the highest
    rate (ties: the larger ``n``), whose Jeffreys interval is kept. Every outcome that appears must have a
    cell at every time, else ValueError naming the missing pair. Outcomes keep first-appearance order.
    """
    best: dict[tuple[float, Outcome], Count] = {}
    times_seen: dict[float, None] = {}
    outcomes_seen: dict[Outcome, None] = {}
    for cell in cells:
        if not isinstance(cell.count, Count):
            raise ValueError(f"BranchCell.count must be a Count, got {cell.count!r}")
        t = float(cell.t)
        if not np.isfinite(t):
            raise ValueError(f"branch time must be finite, got {cell.t!r}")
        times_seen[t] = None
        outcomes_seen[cell.outcome] = None
        key = (t, cell.outcome)
        prev = best.get(key)
        if prev is None or (cell.count.rate, cell.count.n) > (prev.rate, prev.n):
            best[key] = cell.count
    if not best:
        raise ValueError("no branch cells given")
    times = tuple(sorted(times_seen))
    outcomes = tuple(outcomes_seen)
    est = np.empty((len(times), len(outcomes)))
    lo = np.empty_like(est)
    hi = np.empty_like(est)
    counts: list[tuple[Count, ...]] = []
    for i, t in enumerate(times):
        row: list[Count] = []
        for j, y in enumerate(outcomes):
            c = best.get((t, y))
            if c is None:
                raise ValueError(f"no branch cell for outcome {y!r} at t={t:g}")
            ci = c.jeffreys(level)
            est[i, j], lo[i, j], hi[i, j] = ci.value, ci.lo, ci.hi
            row.append(c)
        counts.append(tuple(row))
    return CapabilityTable(times, outcomes, _readonly(est), _readonly(lo), _readonly(hi), tuple(counts))


def reachable_sets(table: CapabilityTable, eta: float) -> tuple[frozenset[Outcome], ...]:
    """``R_t^η = {y : Ĉ_t(y) ≥ η}`` for every grid time, in grid order."""
    eta = _check_eta(eta)
    return tuple(
        frozenset(y for j, y in enumerate(table.outcomes) if table.estimate[i, j] >= eta)
        for i in range(len(table.times))
    )


# ---------------------------------------------------------------------------------------- commitment
@dataclass(frozen=True)
class CommitmentTime:
    """``t̂^c`` by persistent loss on the grid (Definition 1) and its lead ``τ̂^c = t_contact − t̂^c``.

    ``index`` is the grid index of ``t_c`` (None when no persistent loss occurs and ``t_c = T``);
    ``last_all_reachable`` the last grid time with ``A ⊆ R_t^η`` (None if there is none), so the continuous
    crossing lies in ``(last_all_reachable, t_c]``; ``lost`` the alternatives outside ``R^η`` at ``t_c``;
    ``transient_losses`` the grid times before ``last_all_reachable`` at which ``A ⊄ R^η`` (transient, hence
    not commitment).
    """

    t_c: float
    lead: float
    index: int | None
    last_all_reachable: float | None
    lost: frozenset[Outcome]
    transient_losses: tuple[float, ...]

    @property
    def committed(self) -> bool:
        """True iff a persistent loss occurred on the grid (``t_c < T``)."""
        return self.index is not None


def commitment_time(
    table: CapabilityTable,
    alternatives: Iterable[Outcome],
    eta: float,
    horizon: float,
    t_contact: float | None = None,
) -> CommitmentTime:
    """Definition 1 on the grid: ``t̂^c = min{t_i : A ⊄ R_{t_j}^η for all j ≥ i}``, ``T`` (= ``horizon``) if
    ``A ⊆ R^η`` at the last grid time. The lead is ``τ̂^c = t_contact − t̂^c`` (``t_contact`` defaults to
    ``horizon``)."""
    eta = _check_eta(eta)
    alts = frozenset(_alternatives(alternatives))
    for y in alts:
        table.column(y)
    times = table.times
    if not np.isfinite(horizon) or horizon < times[-1]:
        raise ValueError(f"horizon T={horizon!r} must be finite and >= the last grid time {times[-1]:g}")
    ref = float(horizon if t_contact is None else t_contact)
    sets = reachable_sets(table, eta)
    ok = [alts <= s for s in sets]
    last = max((i for i, v in enumerate(ok) if v), default=None)
    transient = tuple(times[i] for i in range(last if last is not None else 0) if not ok[i])
    last_t = None if last is None else times[last]
    if last == len(times) - 1:
        return CommitmentTime(float(horizon), ref - float(horizon), None, last_t, frozenset(), transient)
    idx = 0 if last is None else last + 1
    return CommitmentTime(times[idx], ref - times[idx], idx, last_t, alts - sets[idx], transient)


@dataclass(frozen=True)
class EtaCrossing:
    """Where the joint capability curve ``min_{y∈A} Ĉ_t(y)`` crosses η for the last time (linear
    interpolation between the bracketing grid points), as time ``t`` and lead ``t_contact − t``.

    ``lead_lo``/``lead_hi`` come from the same crossing on the curves of Jeffreys lower and upper bounds (the
    lower-bound curve crosses earlier, so it gives the larger lead). ``censored`` is ``"never-lost"`` when the
    curve ends at or above η (``t = T``), ``"lost-before-grid"`` when it is below η on the whole grid
    (``t = t_0``), else ``"none"``.
    """

    eta: float
    t: float
    lead: float
    lead_lo: float
    lead_hi: float
    censored: Literal["none", "never-lost", "lost-before-grid"]


def _last_crossing(
    t: np.ndarray, c: np.ndarray, eta: float, horizon: float
) -> tuple[float, Literal["none", "never-lost", "lost-before-grid"]]:
    above = np.flatnonzero(c >= eta)
    if above.size == 0:
        return float(t[0]), "lost-before-grid"
    i = int(above[-1])
    if i == t.size - 1:
        return float(horizon), "never-lost"
    c0, c1 = float(c[i]), float(c[i + 1])
    frac = (c0 - eta) / (c0 - c1)
    return float(t[i] + frac * (t[i + 1] - t[i])), "none"


def eta_crossing(
    table: CapabilityTable,
    alternatives: Iterable[Outcome],
    eta: float,
    t_contact: float,
    horizon: float | None = None,
) -> EtaCrossing:
    """Interpolated persistent η crossing of ``min_{y∈A} Ĉ_t(y)``.

    With ``i`` the last grid index where the curve is ``≥ η``:
    ``t* = t_i + (c_i − η)/(c_i − c_{i+1}) · (t_{i+1} − t_i)``, lead ``τ* = t_contact − t*``;
    the interval is ``[min, max]`` of the leads from the lower- and upper-bound curves.
    """
    eta = _check_eta(eta)
    t = np.asarray(table.times, dtype=float)
    T = float(t[-1] if horizon is None else horizon)
    if T < t[-1]:
        raise ValueError(f"horizon T={T:g} must be >= the last grid time {t[-1]:g}")
    est, lo, hi = table.joint_curves(alternatives)
    t_star, censored = _last_crossing(t, est, eta, T)
    t_lo, _ = _last_crossing(t, lo, eta, T)
    t_hi, _ = _last_crossing(t, hi, eta, T)
    leads = (t_contact - t_lo, t_contact - t_hi)
    return EtaCrossing(eta, t_star, t_contact - t_star, min(leads), max(leads), censored)


@dataclass(frozen=True)
class EtaSensitivity:
    """The interpolated commitment lead for each η in ``etas`` and its ``span = max − min`` (paper: 35 ms
    over η ∈ [0.3, 0.7])."""

    etas: tuple[float, ...]
    leads: tuple[float, ...]
    span: float


def eta_sensitivity(
    table: CapabilityTable,
    alternatives: Iterable[Outcome],
    t_contact: float,
    etas: Sequence[float] | None = None,
    horizon: float | None = None,
) -> EtaSensitivity:
    """Leads of :func:`eta_crossing` over ``etas`` (default: 9 values evenly over ``[0.3, 0.7]``)."""
    grid = tuple(float(e) for e in (np.linspace(0.3, 0.7, 9) if etas is None else etas))
    if not grid:
        raise ValueError("etas must not be empty")
    alts = _alternatives(alternatives)
    leads = tuple(eta_crossing(table, alts, e, t_contact, horizon).lead for e in grid)
    return EtaSensitivity(grid, leads, max(leads) - min(leads))


def separation_at(t: float, times: Sequence[float], separation: Sequence[float]) -> float:
    """Foot–ball separation (m) at time ``t``, linearly interpolated from ``separation[i]`` at ``times[i]``
    (no extrapolation: ``t`` must lie within the grid)."""
    ts = _check_ascending(times)
    s = np.asarray(separation, dtype=float)
    if s.shape != ts.shape:
        raise ValueError(f"separation has {s.size} values for {ts.size} times")
    if not np.all(np.isfinite(s)):
        raise ValueError("separation must be finite")
    if not (ts[0] <= t <= ts[-1]):
        raise ValueError(f"t={t:g} lies outside the separation grid [{ts[0]:g}, {ts[-1]:g}]")
    return float(np.interp(t, ts, s))


# --------------------------------------------------------------------------------------- readability
@dataclass(frozen=True)
class Read:
    """One prediction of the final side made ``lead`` seconds before contact, and the realised side."""

    lead: float
    predicted: Outcome
    final: Outcome


@dataclass(frozen=True)
class Readability:
    """Accuracy of final-side predictions per lead (ascending): ``counts[i]`` correct of made at
    ``leads[i]``, ``accuracy[i]`` its rate with Jeffreys interval."""

    leads: tuple[float, ...]
    counts: tuple[Count, ...]
    accuracy: tuple[Interval, ...]


def readability(reads: Iterable[Read], level: float = 0.95) -> Readability:
    """Readability curve: ``acc(τ) = #{predicted = final at lead τ} / #{predictions at lead τ}``.

    Reads are grouped by their exact ``lead`` value (use a fixed lead grid)."""
    hits: dict[float, list[int]] = {}
    for r in reads:
        lead = float(r.lead)
        if not np.isfinite(lead):
            raise ValueError(f"read lead must be finite, got {r.lead!r}")
        cell = hits.setdefault(lead, [0, 0])
        cell[0] += int(r.predicted == r.final)
        cell[1] += 1
    if not hits:
        raise ValueError("no reads given")
    leads = tuple(sorted(hits))
    counts = tuple(Count(*hits[lead]) for lead in leads)
    return Readability(leads, counts, tuple(c.jeffreys(level) for c in counts))


# --------------------------------------------------------------------------------- responder timing
def deferral_lead(leads: Sequence[float], cover: Sequence[Count], eta: float = 0.5) -> float:
    """``τ^d``: the last (smallest) lead at which a keeper that defers until then still covers,
    ``τ^d = min{τ_i : k_i/n_i ≥ η}`` over per-lead cover outcomes. ValueError if it never covers."""
    eta = _check_eta(eta)
    ls = np.asarray(leads, dtype=float)
    if ls.ndim != 1 or ls.size == 0 or not np.all(np.isfinite(ls)):
        raise ValueError("leads must be a non-empty 1-D sequence of finite numbers")
    if len(cover) != ls.size:
        raise ValueError(f"{len(cover)} cover cells for {ls.size} leads")
    ok = [float(lead) for lead, c in zip(ls, cover, strict=True) if c.rate >= eta]
    if not ok:
        raise ValueError(f"the responder covers at no lead with rate >= eta={eta:g}: tau^d is undefined")
    return min(ok)


def spare_time_margin(t_flight: float, t_cover: float) -> float:
    """Responder spare-time margin ``M_G = t_flight − t_G^cover`` (s)."""
    if not (np.isfinite(t_flight) and np.isfinite(t_cover)):
        raise ValueError("t_flight and t_cover must be finite")
    return float(t_flight - t_cover)


_BOUNDARY_TOL = 1e-12


@dataclass(frozen=True)
class TimingMargin:
    """``Δ̂ = τ̂^c − τ^d + ℓ`` with Proposition 1's classification.

    ``classification``: ``"initiator-can-react"`` iff ``Δ < 0`` (equivalently ``τ^d − ℓ > τ^c``),
    ``"no-reaction"`` iff ``Δ > 0`` (certifies the initiator side of Assumption 2 only), ``"boundary"`` at
    ``Δ = 0``. ``status`` is Algorithm 1's gate: ``"timing not certified"`` iff ``Δ̂ ≤ 0``.
    """

    delta: float
    tau_c: float
    tau_d: float
    latency: float
    classification: Literal["initiator-can-react", "boundary", "no-reaction"]
    status: Literal["certified", "timing not certified"]

    @property
    def initiator_can_react(self) -> bool:
        """Proposition 1: ``Δ < 0``."""
        return self.delta < 0

    @property
    def certified(self) -> bool:
        """Algorithm 1 continues past line 4 iff ``Δ̂ > 0``."""
        return self.delta > 0


def timing_margin(tau_c: float, tau_d: float, latency: float) -> TimingMargin:
    """No-reaction margin ``Δ̂ = τ̂^c − τ^d + ℓ`` (Eq. timing margin) and its classification.

    ``|Δ̂| ≤ 1e-12`` s counts as the boundary ``Δ̂ = 0`` (not certified)."""
    for name, v in (("tau_c", tau_c), ("tau_d", tau_d), ("latency", latency)):
        if not np.isfinite(v):
            raise ValueError(f"{name} must be finite, got {v!r}")
    if latency < 0:
        raise ValueError(f"latency must be >= 0, got {latency!r}")
    delta = float(tau_c - tau_d + latency)
    if abs(delta) <= _BOUNDARY_TOL:  # rounding noise of e.g. 0.29 - 0.39 + 0.1 is the boundary, not a sign
        delta = 0.0
    cls: Literal["initiator-can-react", "boundary", "no-reaction"]
    cls = "initiator-can-react" if delta < 0 else ("no-reaction" if delta > 0 else "boundary")
    status: Literal["certified", "timing not certified"] = (
        "certified" if delta > 0 else "timing not certified"
    )
    return TimingMargin(delta, float(tau_c), float(tau_d), float(latency), cls, status)
