"""DIC-Map end to end (paper, Algorithm 1) on the configured physics.

    python -m analysis.dicmap [--config FILE] --out DIR [--force] [key=value ...]

Steps (every rollout runs on :class:`actors.probe.ProbePool` workers; outcomes are scored from physics):

1. **Nominal episodes** — episode ``i`` commands region ``i mod K``'s centre throughout (seed
   ``100000·seed + i``) against the responder probe policy; states are stored at the configured leads
   before (and delays after) each episode's first foot–ball contact.
2. **Continuation probe** — from every stored state at ``branch_leads_s`` the initiator switches to each
   region centre (and, with ``feint_delays_s``, first to another centre) and runs to the end against the
   probe policy: ``Ĉ_t(y)`` per lead with Jeffreys intervals, ``t̂^c`` by persistent loss, the interpolated
   commitment lead ``τ̂^c`` with its interval, the foot–ball separation there, and the η-sensitivity.
   Capability belongs to a state, so states are pooled only within the same nominal region ``i``: the
   columns are ``i->y`` (``y ≠ i``: a commanded revision) and ``A`` is every such pair.
3. **Readability** — held-out accuracy (cross-validated logistic regression on the responder's observation
   frame) of the final side per lead.
4. **Responder timing** — a deferring keeper switches to cover the true side at ``defer_leads_s``:
   ``τ^d`` = the last lead that still saves with rate ``≥ η``, ``M_G = t_flight − t_G^cover`` with
   ``t_G^cover`` the shortest cover-to-arrival time that still saves, ``Δ̂ = τ̂^c − τ^d + ℓ``. If ``Δ̂ ≤ 0``
   (or ``τ^d`` is undefined) the run stops here: "timing not certified".
5. **Reduced game** — interventional keeper rollouts: ``p1`` (cover the true side at ``commit_lead_s``),
   ``p2`` (cover another side then), ``pC`` (defer, cover the true side ``react_delay_s`` after contact);
   ``r``, ``μ̄``, ``Expl(m)`` with ``m`` from the nominal allocation, and their Jeffreys posterior.
6. **Channel** — an estimator-following keeper covers its held-out read ``Ŷ`` at ``follow_lead_s``:
   ``Q`` and ``g_y`` from ``(Ŷ, Y)``, Fisher's test of equal ``g_y``, the channel label.

Writes ``DIR/dicmap.json``, ``DIR/config.yaml`` and PNG figures (capability vs lead and vs separation,
readability vs lead, deferral coverage vs lead and, when certified, the posterior panels of Fig. 6). An
existing ``DIR/dicmap.json`` is kept unless ``--force``. Progress lines go to stderr. Bad input is one line
on stderr and exit code 2.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from collections.abc import Callable, Hashable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TextIO

import numpy as np

from actors.probe import (
    BranchJob,
    BranchOutcome,
    EnvFactory,
    NominalEpisode,
    NominalJob,
    Plan,
    ProbePool,
    StoredState,
    probe_plan,
)
from analysis.channel import ChannelResult, Episode, channel_analysis
from analysis.commitment import (
    BranchCell,
    CapabilityTable,
    CommitmentTime,
    EtaCrossing,
    EtaSensitivity,
    Read,
    Readability,
    TimingMargin,
    capability_table,
    commitment_time,
    deferral_lead,
    eta_crossing,
    eta_sensitivity,
    readability,
    separation_at,
    spare_time_margin,
    timing_margin,
)
from analysis.readout import cross_validated_predictions
from analysis.reduced_game import (
    Ceiling,
    PosteriorAnalysis,
    SymmetricCoverage,
    ceiling,
    ceiling_draws,
    exploitability,
    gain_draws,
    posterior,
)
from analysis.stats import Count
from common.cli import OneLineParser, run_cli
from configs.loader import ConfigError, dump, exit_on_config_error, load
from configs.schema import DicMapConfig, RunConfig
from swbc.core import KeeperCommand, ShooterCommand

__all__ = [
    "CapabilityData",
    "CoverageAnalysis",
    "CoverageInputs",
    "DeferralData",
    "DicMapError",
    "DicMapResult",
    "LeadBin",
    "TimingAnalysis",
    "TimingInputs",
    "algorithm_1",
    "analyse_coverage",
    "analyse_timing",
    "main",
    "outcome_label",
    "report_json",
    "run_dicmap",
]

NOT_CERTIFIED = "timing not certified"
LEVEL = 0.95


class DicMapError(RuntimeError):
    """The rollouts cannot support the analysis (e.g. no usable nominal episode)."""


# ================================================================================== data of the analysis
@dataclass(frozen=True)
class LeadBin:
    """One configured lead realised over episodes: ``requested`` (s), the mean realised ``lead`` (s), the mean
    kick-foot–ball separation (m) and the number ``n`` of episodes with a state there."""

    requested: float
    lead: float
    separation: float
    n: int


@dataclass(frozen=True)
class CapabilityData:
    """Branch cells of the continuation probe on lead ``bins`` (descending lead; cell time ``t = −lead``,
    contact at ``t = 0``) for the alternatives ``A`` (column labels, see :func:`outcome_label`)."""

    bins: tuple[LeadBin, ...]
    cells: tuple[BranchCell, ...]
    alternatives: tuple[str, ...]


@dataclass(frozen=True)
class DeferralData:
    """Deferring-keeper rollouts: per lead bin, saves of a cover of the true side and the mean time from the
    cover command to the nominal ball arrival (s)."""

    bins: tuple[LeadBin, ...]
    saves: tuple[Count, ...]
    available_s: tuple[float, ...]


@dataclass(frozen=True)
class TimingInputs:
    """Everything Algorithm 1 lines 1–3 need: capability data, reads, deferral data, the mean flight time
    ``t_flight`` (contact to goal plane, s), the latency ``ℓ``, ``η`` and the η-sensitivity range."""

    capability: CapabilityData
    reads: tuple[Read, ...]
    deferral: DeferralData
    t_flight: float
    latency: float
    eta: float
    eta_range: tuple[float, float]


@dataclass(frozen=True)
class TimingAnalysis:
    """Lines 1–5: ``Ĉ_t``, ``t̂^c`` (grid) and the interpolated lead ``τ̂^c``, separation at ``t̂^c``, the
    η-sensitivity, readability, ``τ^d``, ``t_G^cover``, ``M_G`` and ``Δ̂``. ``reason`` says why the timing is
    not certified (empty when certified); ``tau_d_censored``: the keeper still saved at the latest lead tried,
    so the true ``τ^d`` may be later (and ``Δ̂``, ``M_G`` larger)."""

    table: CapabilityTable
    commitment: CommitmentTime
    crossing: EtaCrossing
    sensitivity: EtaSensitivity
    sep_at_tc: float | None
    readability: Readability | None
    tau_d: float | None
    t_cover: float | None
    m_g: float | None
    margin: TimingMargin | None
    reason: str
    tau_d_censored: bool = False

    @property
    def certified(self) -> bool:
        """Algorithm 1 continues past line 4 iff ``Δ̂ > 0``."""
        return self.margin is not None and self.margin.certified


@dataclass(frozen=True)
class CoverageInputs:
    """Interventional coverage cells, the nominal allocation ``μ`` over ``A`` and the estimator-following
    episodes, with the posterior and channel settings."""

    p1: Count
    p2: Count
    pc: Count
    allocation: tuple[float, ...]
    follow: tuple[Episode, ...]
    draws: int
    seed: int
    resolution: float


@dataclass(frozen=True, eq=False)
class PosteriorDraws:
    """Accepted Jeffreys draws (``p2 < p1``) and the derived ``r``, ``μ̄`` and deviation gain (Fig. 6)."""

    p1: np.ndarray
    p2: np.ndarray
    pc: np.ndarray
    r: np.ndarray
    mu_bar: np.ndarray
    gain: np.ndarray


@dataclass(frozen=True)
class CoverageAnalysis:
    """Lines 7–12: coverage cells, ``m``, Theorem 1 (``ceiling``, ``expl``; None with ``reduced_reason`` when
    ``p2 ≥ p1``), the posterior, and the channel result (None with ``channel_reason``)."""

    p1: Count
    p2: Count
    pc: Count
    m: float
    allocation: tuple[float, ...]
    ceiling: Ceiling | None
    expl: float | None
    pc_clipped: bool
    reduced_reason: str
    posterior: PosteriorAnalysis | None
    draws: PosteriorDraws | None
    posterior_reason: str
    channel: ChannelResult | None
    channel_reason: str


@dataclass(frozen=True)
class RunCounts:
    """Bookkeeping of a run: nominal episodes (all, with contact, ending in ``A``), rollouts and wall time."""

    nominal: int
    contacted: int
    usable: int
    rollouts: int
    wall_s: float


@dataclass(frozen=True)
class DicMapResult:
    """Algorithm 1's output: ``status`` is ``"certified"`` or ``"timing not certified"``."""

    status: str
    timing: TimingAnalysis
    coverage: CoverageAnalysis | None
    deferral: DeferralData
    capability: CapabilityData
    k: int
    counts: RunCounts | None = None


# ===================================================================================== pure analysis
def analyse_timing(inp: TimingInputs) -> TimingAnalysis:
    """Algorithm 1, lines 1–3 (and the gate of line 4) from probe and deferral data."""
    cap = inp.capability
    table = capability_table(cap.cells, LEVEL)
    times = table.times
    commit = commitment_time(table, cap.alternatives, inp.eta, horizon=0.0, t_contact=0.0)
    cross = eta_crossing(table, cap.alternatives, inp.eta, t_contact=0.0)
    etas = tuple(np.linspace(inp.eta_range[0], inp.eta_range[1], 9))
    sens = eta_sensitivity(table, cap.alternatives, 0.0, etas)
    seps = [b.separation for b in sorted(cap.bins, key=lambda b: -b.lead)]
    sep = None
    if cross.censored == "none" and all(math.isfinite(s) for s in seps):
        sep = separation_at(cross.t, times, seps)
    read = readability(inp.reads, LEVEL) if inp.reads else None
    tau_d, t_cover, reason = _deferral(inp.deferral, inp.eta)
    m_g = None
    if t_cover is not None and math.isfinite(inp.t_flight):
        m_g = spare_time_margin(inp.t_flight, t_cover)
    margin = None
    if tau_d is not None:
        margin = timing_margin(cross.lead, tau_d, inp.latency)
        if not margin.certified:
            reason = (f"delta_hat = {margin.delta:.3f} s <= 0 (tau_c {cross.lead:.3f} s, tau_d {tau_d:.3f} s, "
                      f"latency {inp.latency:.3f} s): the initiator can react to a responder commitment")
    censored = tau_d is not None and tau_d <= min(b.lead for b in inp.deferral.bins) + 1e-12
    return TimingAnalysis(table, commit, cross, sens, sep, read, tau_d, t_cover, m_g, margin, reason, censored)


def _deferral(data: DeferralData, eta: float) -> tuple[float | None, float | None, str]:
    """``τ^d`` and ``t_G^cover`` from the deferral bins, or Nones with the reason."""
    if not data.bins:
        return None, None, "tau_d undefined: no deferral rollouts"
    leads = [b.lead for b in data.bins]
    try:
        tau_d = deferral_lead(leads, data.saves, eta)
    except ValueError as err:
        return None, None, f"tau_d undefined: {err}"
    ok = [a for a, c in zip(data.available_s, data.saves, strict=True) if c.rate >= eta and math.isfinite(a)]
    return tau_d, (min(ok) if ok else None), ""


def algorithm_1(timing: TimingAnalysis, coverage_step: Callable[[], CoverageAnalysis],
                capability: CapabilityData, deferral: DeferralData, k: int) -> DicMapResult:
    """Lines 4–12: return early with "timing not certified" when ``Δ̂ ≤ 0`` (``coverage_step`` is then never
    called), else run the coverage and channel step."""
    if not timing.certified:
        return DicMapResult(NOT_CERTIFIED, timing, None, deferral, capability, k)
    return DicMapResult("certified", timing, coverage_step(), deferral, capability, k)


def analyse_coverage(inp: CoverageInputs, k: int) -> CoverageAnalysis:
    """Lines 7–12 from interventional coverage counts, the allocation and estimator-following episodes."""
    m = float(max(inp.allocation))
    ceil = expl = None
    clipped = False
    reason = ""
    if inp.p2.rate < inp.p1.rate:
        pc = min(max(inp.pc.rate, inp.p2.rate), inp.p1.rate)
        clipped = pc != inp.pc.rate
        cov = SymmetricCoverage(inp.p1.rate, inp.p2.rate, pc, k)
        ceil, expl = ceiling(cov), exploitability(cov, m)
    else:
        reason = f"coverage not separable: p2 = {inp.p2.rate:.3f} >= p1 = {inp.p1.rate:.3f}"
    post = draws = None
    post_reason = ""
    try:
        post = posterior(inp.p1, inp.pc, inp.p2, m, k=k, draws=inp.draws, seed=inp.seed)
        draws = posterior_draws(inp.p1, inp.p2, inp.pc, m, k, inp.draws, inp.seed)
    except ValueError as err:
        post_reason = str(err)
    chan = None
    chan_reason = ""
    try:
        chan = channel_analysis(inp.follow, k, inp.resolution)
    except ValueError as err:
        chan_reason = str(err)
    return CoverageAnalysis(inp.p1, inp.p2, inp.pc, m, inp.allocation, ceil, expl, clipped, reason, post,
                            draws, post_reason, chan, chan_reason)


def posterior_draws(p1: Count, p2: Count, pc: Count, m: float, k: int, draws: int, seed: int) -> PosteriorDraws:
    """Jeffreys draws ``Beta(k + 1/2, n − k + 1/2)`` of the three cells, ``(p1, p2)`` kept where ``p2 < p1``,
    pushed through :func:`ceiling_draws` and :func:`gain_draws` (for the figure panels)."""
    rng = np.random.default_rng(seed + 1)
    kept1: list[np.ndarray] = []
    kept2: list[np.ndarray] = []
    have = 0
    for _ in range(200):
        a = rng.beta(p1.k + 0.5, p1.n - p1.k + 0.5, 2 * draws)
        b = rng.beta(p2.k + 0.5, p2.n - p2.k + 0.5, 2 * draws)
        ok = b < a
        kept1.append(a[ok])
        kept2.append(b[ok])
        have += int(ok.sum())
        if have >= draws:
            break
    if have < draws:
        raise ValueError(f"p2 < p1 is nearly impossible under the posteriors of p1={p1} and p2={p2}")
    d1, d2 = np.concatenate(kept1)[:draws], np.concatenate(kept2)[:draws]
    dc = rng.beta(pc.k + 0.5, pc.n - pc.k + 0.5, draws)
    r, mu = ceiling_draws(d1, d2, dc, k)
    return PosteriorDraws(d1, d2, dc, r, mu, gain_draws(d1, d2, dc, m, k))


# ===================================================================================== rollouts
@dataclass(frozen=True, eq=False)
class _Request:
    """A logical rollout: from ``state`` of ``episode`` with the two plans; ``key`` names it."""

    key: Hashable
    episode: NominalEpisode
    state: StoredState
    shooter: Plan
    keeper: Plan
    repeat: int = 0


class Status:
    """Progress lines on a stream: phase starts and ends, and throttled ``done/total`` updates."""

    def __init__(self, every_s: float, stream: TextIO | None = None) -> None:
        self.every_s = every_s
        self.stream = stream if stream is not None else sys.stderr
        self.t0 = time.perf_counter()
        self._last = -math.inf

    def line(self, text: str) -> None:
        """Print one status line with the elapsed time."""
        print(f"[dicmap {time.perf_counter() - self.t0:7.1f}s] {text}", file=self.stream, flush=True)

    def progress(self, phase: str) -> Callable[[int, int], None]:
        """A ``progress(done, total)`` callback for :meth:`ProbePool.map`."""
        start = time.perf_counter()

        def report(done: int, total: int) -> None:
            now = time.perf_counter()
            if done == total or now - self._last >= self.every_s:
                self._last = now
                rate = done / max(now - start, 1e-9)
                self.line(f"{phase}: {done}/{total} rollouts ({rate:.1f}/s)")

        return report


class _Runner:
    """Runs requests on the pool, once per physically distinct rollout (also across phases), and counts them."""

    def __init__(self, pool: ProbePool, status: Status, seed: int) -> None:
        self.pool, self.status, self.seed = pool, status, seed
        self.rollouts = 0
        self._done: dict[tuple, BranchOutcome] = {}

    def nominal(self, jobs: list[NominalJob]) -> list[NominalEpisode]:
        self.status.line(f"nominal: {len(jobs)} episodes")
        out = self.pool.map(jobs, self.status.progress("nominal"))
        self.rollouts += len(jobs)
        return out

    def run(self, requests: list[_Request], phase: str) -> dict[Hashable, BranchOutcome]:
        todo: dict[tuple, BranchJob] = {}
        alias: dict[Hashable, tuple] = {}
        for r in requests:
            phys = (r.episode.episode, r.state.decision, r.shooter, r.keeper, r.repeat)
            alias[r.key] = phys
            if phys not in todo and phys not in self._done:
                noise = self.seed * 1_000_003 + r.episode.episode * 10_007 + r.state.decision * 101 + r.repeat
                todo[phys] = BranchJob(phys, r.state.snapshot, r.shooter, r.keeper, r.repeat, noise)
        self.status.line(f"{phase}: {len(requests)} rollouts ({len(todo)} new and distinct)")
        for out in self.pool.map(list(todo.values()), self.status.progress(phase)):
            self._done[out.key] = out
        self.rollouts += len(todo)
        return {k: self._done[p] for k, p in alias.items()}


# ---------------------------------------------------------------------------------------- the plan
@dataclass(frozen=True)
class _Setup:
    """Derived constants of a run."""

    cfg: RunConfig
    centers: tuple[float, ...]
    probe: Plan

    @property
    def d(self) -> DicMapConfig:
        return self.cfg.dicmap

    @property
    def k(self) -> int:
        return len(self.centers)

    def shooter(self, region: int) -> Plan:
        return Plan.constant(ShooterCommand(self.centers[region]), f"switch-{region}")

    def cover(self, region: int) -> Plan:
        return Plan.constant(KeeperCommand("cover", self.centers[region]), f"cover-{region}")


def _nominal_jobs(s: _Setup) -> list[NominalJob]:
    d = s.d
    before = set(d.branch_leads_s) | {v for v in d.defer_leads_s if v >= 0} | {d.commit_lead_s, d.follow_lead_s}
    after = {-v for v in d.defer_leads_s if v < 0} | {d.react_delay_s}
    return [NominalJob(i, 100_000 * s.cfg.seed + i, i % s.k, tuple(sorted(before)), tuple(sorted(after)))
            for i in range(d.nominal_episodes)]


def _state(ep: NominalEpisode, lead: float) -> StoredState | None:
    """The stored state at a signed lead (``>= 0`` before contact, ``< 0`` after)."""
    return ep.before(lead) if lead >= 0 else ep.after(-lead)


def _bins(episodes: Sequence[NominalEpisode], leads: Sequence[float]) -> list[tuple[LeadBin, list]]:
    """Lead bins (descending realised lead, duplicates merged) with their (episode, state) members."""
    out: list[tuple[LeadBin, list]] = []
    seen: set[tuple[tuple[int, int], ...]] = set()
    for lead in sorted(leads, reverse=True):
        members = [(ep, st) for ep in episodes if (st := _state(ep, lead)) is not None]
        sig = tuple((ep.episode, st.decision) for ep, st in members)
        if not members or sig in seen:
            continue
        mean_lead = float(np.mean([st.lead for _, st in members]))
        if any(abs(b.lead - mean_lead) < 1e-9 for b, _ in out):
            continue
        seen.add(sig)
        sep = float(np.mean([st.separation for _, st in members])) if lead >= 0 else math.nan
        out.append((LeadBin(float(lead), mean_lead, sep, len(members)), members))
    return out


def _continuations(s: _Setup) -> list[tuple[str, Plan]]:
    """The finite class Π̂: switch to each region centre now; with feints, first to another centre."""
    plans = [(f"switch-{j}", s.shooter(j)) for j in range(s.k)]
    for delay in s.d.feint_delays_s:
        for j in range(s.k):
            for i in range(s.k):
                if i != j:
                    pieces = ((0.0, ShooterCommand(s.centers[i])), (float(delay), ShooterCommand(s.centers[j])))
                    plans.append((f"feint-{i}-{j}-{delay:g}", Plan(pieces, f"feint-{i}-{j}-{delay:g}")))
    return plans


def _usable(ep: NominalEpisode, k: int) -> bool:
    return ep.contacted and 0 <= ep.result.side < k


# ---------------------------------------------------------------------------------------- phases
def outcome_label(nominal: int, y: int) -> str:
    """Capability column of outcome ``y`` from states whose nominal command is region ``nominal``."""
    return f"{nominal}->{y}"


def _probe_phase(s: _Setup, run: _Runner, episodes: list[NominalEpisode]) -> CapabilityData:
    """Branch every stored state with every continuation. Capability is a property of the state, so states
    are grouped by their nominal region ``i`` and the columns are the pairs ``i->y`` (``i->y`` with
    ``y != i`` is a commanded revision); ``A`` is every pair, so a lost revision is a lost alternative."""
    bins = [(b, m) for b, m in _bins([ep for ep in episodes if ep.contacted], s.d.branch_leads_s)
            if {ep.region for ep, _ in m} == set(range(s.k))]
    if not bins:
        raise DicMapError("no branch lead has stored states of every region's nominal episodes")
    conts = _continuations(s)
    reps = range(s.d.branches_per_target)
    reqs = [_Request(("cap", b.requested, name, ep.episode, r), ep, st, plan, s.probe, r)
            for b, members in bins for ep, st in members for name, plan in conts for r in reps]
    outs = run.run(reqs, "continuation probe")
    cells = []
    for b, members in bins:
        for i in range(s.k):
            group = [ep for ep, _ in members if ep.region == i]
            for name, _ in conts:
                sides = [outs[("cap", b.requested, name, ep.episode, r)].side for ep in group for r in reps]
                for y in range(s.k):
                    count = Count(sum(v == y for v in sides), len(sides))
                    cells.append(BranchCell(-b.lead, outcome_label(i, y), count, name))
    alts = tuple(outcome_label(i, y) for i in range(s.k) for y in range(s.k))
    return CapabilityData(tuple(b for b, _ in bins), tuple(cells), alts)


def _deferral_phase(s: _Setup, run: _Runner, usable: list[NominalEpisode]) -> DeferralData:
    bins = _bins(usable, s.d.defer_leads_s)
    reqs = [_Request(("defer", b.requested, ep.episode), ep, st, s.shooter(ep.region), s.cover(ep.result.side))
            for b, members in bins for ep, st in members]
    outs = run.run(reqs, "deferral")
    saves, avail = [], []
    for b, members in bins:
        res = [outs[("defer", b.requested, ep.episode)] for ep, _ in members]
        saves.append(Count(sum(o.saved for o in res), len(res)))
        arrive = [ep.result.t_cross - st.t for ep, st in members if math.isfinite(ep.result.t_cross)]
        avail.append(float(np.mean(arrive)) if arrive else math.nan)
    return DeferralData(tuple(b for b, _ in bins), tuple(saves), tuple(avail))


def _reads(s: _Setup, usable: list[NominalEpisode], leads: Sequence[float]) -> tuple[Read, ...]:
    reads: list[Read] = []
    for b, members in _bins(usable, leads):
        pred = _held_out(s, members)
        reads += [Read(b.lead, int(p), int(ep.result.side)) for p, (ep, _) in zip(pred, members, strict=True)]
    return tuple(reads)


def _held_out(s: _Setup, members: list) -> np.ndarray:
    x = np.stack([st.features for _, st in members])
    y = np.array([ep.result.side for ep, _ in members])
    if len(y) < 2:
        return y.copy()
    return cross_validated_predictions(x, y, s.k, s.d.readability_folds, s.d.readability_l2, s.cfg.seed)


def _coverage_phase(s: _Setup, run: _Runner, usable: list[NominalEpisode]) -> CoverageInputs:
    d = s.d
    reqs: list[_Request] = []
    follow_members = [(ep, st) for ep in usable if (st := ep.before(d.follow_lead_s)) is not None]
    reads = _held_out(s, follow_members) if follow_members else np.array([], int)
    read_of = {ep.episode: int(p) for p, (ep, _) in zip(reads, follow_members, strict=True)}
    for ep in usable:
        y = ep.result.side
        if (st := ep.before(d.commit_lead_s)) is not None:
            reqs.append(_Request(("p1", ep.episode), ep, st, s.shooter(ep.region), s.cover(y)))
            reqs += [_Request(("p2", ep.episode, b), ep, st, s.shooter(ep.region), s.cover(b))
                     for b in range(s.k) if b != y]
        if (st := ep.after(d.react_delay_s)) is not None:
            reqs.append(_Request(("pc", ep.episode), ep, st, s.shooter(ep.region), s.cover(y)))
    for ep, st in follow_members:
        reqs.append(_Request(("follow", ep.episode), ep, st, s.shooter(ep.region), s.cover(read_of[ep.episode])))
    outs = run.run(reqs, "coverage")

    def cell(kind: str) -> Count:
        res = [o for key, o in outs.items() if key[0] == kind]  # type: ignore[index]
        if not res:
            raise DicMapError(f"no {kind} rollouts: no nominal episode has a state at that lead")
        return Count(sum(o.saved for o in res), len(res))

    follow = tuple(Episode(read_of[ep.episode], int(ep.result.side), outs[("follow", ep.episode)].saved)
                   for ep, _ in follow_members)
    alloc = np.bincount([ep.result.side for ep in usable], minlength=s.k) / len(usable)
    return CoverageInputs(cell("p1"), cell("p2"), cell("pc"), tuple(float(a) for a in alloc), follow,
                          d.posterior_draws, s.cfg.seed, d.channel_resolution)


def _t_flight(usable: list[NominalEpisode]) -> float:
    flights = [ep.result.t_cross - ep.result.t_contact for ep in usable if math.isfinite(ep.result.t_cross)]
    return float(np.mean(flights)) if flights else math.nan


def run_dicmap(cfg: RunConfig, status: Status | None = None, env_factory: EnvFactory | None = None,
               pool: ProbePool | None = None) -> DicMapResult:
    """Algorithm 1 on the configured physics (see the module docstring). ``pool`` (else one built from
    ``cfg.dicmap``) runs the rollouts; ``env_factory`` replaces ``PenaltyEnv`` in a pool built here."""
    status = status or Status(cfg.logging.progress_every_s)
    t0 = time.perf_counter()
    s = _Setup(cfg, tuple(float(c) for c in cfg.env.pitch.region_centers), probe_plan(cfg.dicmap))
    own = pool is None
    pool = pool or ProbePool(cfg.env, cfg.dicmap, env_factory=env_factory)
    try:
        status.line(f"probe pool: {pool.workers} {pool.backend} worker(s)")
        run = _Runner(pool, status, cfg.seed)
        episodes = run.nominal(_nominal_jobs(s))
        usable = [ep for ep in episodes if _usable(ep, s.k)]
        contacted = sum(ep.contacted for ep in episodes)
        status.line(f"nominal: {contacted}/{len(episodes)} with contact, {len(usable)} ending in a region")
        if len(usable) < 2:
            raise DicMapError(f"only {len(usable)} of {len(episodes)} nominal episodes reached an aim region "
                              "after a contact; the probe needs at least 2")
        capability = _probe_phase(s, run, episodes)
        deferral = _deferral_phase(s, run, usable)
        timing = analyse_timing(TimingInputs(
            capability, _reads(s, usable, cfg.dicmap.branch_leads_s), deferral, _t_flight(usable),
            cfg.env.timing.initiator_delay_s, cfg.dicmap.eta, cfg.dicmap.eta_range))
        status.line(_timing_line(timing))
        result = algorithm_1(timing, lambda: analyse_coverage(_coverage_phase(s, run, usable), s.k),
                             capability, deferral, s.k)
    finally:
        if own:
            pool.close()
    counts = RunCounts(len(episodes), contacted, len(usable), run.rollouts, time.perf_counter() - t0)
    return DicMapResult(result.status, result.timing, result.coverage, result.deferral, result.capability,
                        result.k, counts)


def _timing_line(t: TimingAnalysis) -> str:
    c = t.crossing
    text = f"tau_c = {c.lead:.3f} s [{c.lead_lo:.3f}, {c.lead_hi:.3f}] ({c.censored})"
    if t.tau_d is not None:
        text += f", tau_d = {t.tau_d:.3f} s"
    if t.margin is not None:
        text += f", delta_hat = {t.margin.delta:.3f} s"
    return text + (f": {NOT_CERTIFIED} ({t.reason})" if not t.certified else ": certified")


# ===================================================================================== JSON report
def _num(v: float | None) -> float | None:
    if v is None:
        return None
    v = float(v)
    return v if math.isfinite(v) else None


def _count(c: Count | None) -> dict[str, Any] | None:
    if c is None:
        return None
    ci = c.jeffreys(LEVEL)
    return {"value": c.rate, "k": c.k, "n": c.n, "lo": ci.lo, "hi": ci.hi}


def _capability_json(data: CapabilityData, t: TimingAnalysis) -> dict[str, Any]:
    tab = t.table
    order = np.argsort([-b.lead for b in data.bins])      # table rows ascend in t = -lead
    bins = [data.bins[i] for i in order]
    return {
        "leads_s": [b.lead for b in bins], "requested_leads_s": [b.requested for b in bins],
        "separation_m": [_num(b.separation) for b in bins], "episodes": [b.n for b in bins],
        "outcomes": list(tab.outcomes), "estimate": tab.estimate.tolist(), "lo": tab.lo.tolist(),
        "hi": tab.hi.tolist(), "counts": [[str(c) for c in row] for row in tab.counts],
    }


def _timing_json(r: DicMapResult) -> dict[str, Any]:
    t = r.timing
    c = t.crossing
    read = t.readability
    return {
        "t_c_lead_s": {"value": _num(c.lead), "lo": _num(c.lead_lo), "hi": _num(c.lead_hi),
                       "censored": c.censored, "eta": c.eta, "grid_lead_s": _num(t.commitment.lead),
                       "grid_committed": t.commitment.committed,
                       "lost": sorted(t.commitment.lost)},  # type: ignore[type-var]
        "sep_at_tc_m": _num(t.sep_at_tc),
        "eta_sensitivity": {"etas": list(t.sensitivity.etas), "leads_s": list(t.sensitivity.leads),
                            "span_s": t.sensitivity.span},
        "capability": _capability_json(r.capability, t),
        "readability": None if read is None else {
            "leads_s": list(read.leads), "accuracy": [a.value for a in read.accuracy],
            "lo": [a.lo for a in read.accuracy], "hi": [a.hi for a in read.accuracy],
            "counts": [str(c) for c in read.counts], "method": "cross-validated logistic regression"},
        "tau_d": _num(t.tau_d), "tau_d_censored": t.tau_d_censored,
        "deferral": {"leads_s": [b.lead for b in r.deferral.bins],
                     "requested_leads_s": [b.requested for b in r.deferral.bins],
                     "saves": [_count(c) for c in r.deferral.saves],
                     "available_s": [_num(a) for a in r.deferral.available_s]},
        "t_cover_s": _num(t.t_cover), "M_G": _num(t.m_g),
        "delta_hat": None if t.margin is None else t.margin.delta,
        "timing_classification": None if t.margin is None else t.margin.classification,
        "timing_certified": t.certified, "timing_reason": t.reason,
    }


def _coverage_json(cov: CoverageAnalysis | None, k: int) -> dict[str, Any]:
    empty: dict[str, Any] = {key: None for key in (
        "p1", "p2", "pc", "m", "allocation", "r", "mu_bar", "value", "regime", "expl", "posterior", "Q",
        "Q_counts", "g", "g_counts", "fisher_p", "channel")}
    if cov is None:
        return empty
    out = dict(empty)
    out.update({"p1": _count(cov.p1), "p2": _count(cov.p2), "pc": _count(cov.pc), "m": cov.m,
                "allocation": list(cov.allocation), "pc_clipped": cov.pc_clipped,
                "reduced_reason": cov.reduced_reason, "posterior_reason": cov.posterior_reason,
                "channel_reason": cov.channel_reason})
    if cov.ceiling is not None:
        out.update({"r": cov.ceiling.r, "mu_bar": cov.ceiling.mu_bar, "value": cov.ceiling.value,
                    "regime": cov.ceiling.regime, "expl": cov.expl})
    if cov.posterior is not None:
        run = cov.posterior.run_a
        out["posterior"] = {
            "draws": cov.posterior.draws, "acceptance": cov.posterior.acceptance, "p_m_gt_mu": run.p_m_gt_mu,
            **{name: {"median": v.median, "lo": v.lo, "hi": v.hi}
               for name, v in (("r", run.r), ("mu_bar", run.mu_bar), ("gain", run.gain))}}
    if cov.channel is not None:
        ch = cov.channel
        out.update({"Q": ch.confusion.q.tolist(), "Q_counts": ch.confusion.counts.tolist(),
                    "g": ch.response.values.tolist(), "g_counts": [str(c) for c in ch.response.counts],
                    "fisher_p": ch.test.p_value, "test": ch.test.method, "channel": ch.label})
    return out


def report_json(r: DicMapResult) -> dict[str, Any]:
    """The plain-data ``dicmap.json`` of a result (NaN and absent values are ``null``)."""
    out: dict[str, Any] = {"status": r.status, "K": r.k}
    out.update(_timing_json(r))
    out.update(_coverage_json(r.coverage, r.k))
    if r.counts is not None:
        c = r.counts
        out["run"] = {"nominal_episodes": c.nominal, "with_contact": c.contacted, "ending_in_region": c.usable,
                      "rollouts": c.rollouts, "wall_s": round(c.wall_s, 2),
                      "rollouts_per_s": round(c.rollouts / max(c.wall_s, 1e-9), 2)}
    return out


# ===================================================================================== CLI
def check_run(cfg: RunConfig, source: str = "<config>") -> None:
    """Cross-section checks of a DIC-Map run; raises :class:`ConfigError` naming the key and ``source``."""
    d, env = cfg.dicmap, cfg.env
    k = env.pitch.num_regions
    if d.nominal_episodes < k:
        raise ConfigError("dicmap.nominal_episodes", f"needs at least K = {k} episodes (one per region)", source)
    if d.kick == "scripted":
        if env.skills.shooter != "hold":
            raise ConfigError("dicmap.kick", "scripted kicks need env.skills.shooter: hold", source)
        steps = d.scripted_contact_s * env.timing.decision_hz
        if abs(steps - round(steps)) > 1e-6:
            raise ConfigError("dicmap.scripted_contact_s", "must be a whole number of decision periods", source)
        if d.scripted_contact_s >= env.timing.max_episode_s:
            raise ConfigError("dicmap.scripted_contact_s", "must come before env.timing.max_episode_s", source)


def _parse(argv: Sequence[str] | None) -> argparse.Namespace:
    ap = OneLineParser(prog="python -m analysis.dicmap", description=__doc__.splitlines()[0])
    ap.add_argument("--config", default=None, help="run config YAML (default: built-in RunConfig defaults)")
    ap.add_argument("--out", required=True, help="output directory (dicmap.json, config.yaml, figures)")
    ap.add_argument("--force", action="store_true", help="overwrite an existing DIR/dicmap.json")
    ap.add_argument("overrides", nargs="*", help="dotted.key=value config overrides")
    return ap.parse_args(argv)


def _check_out(out: Path, force: bool) -> str | None:
    if out.exists() and not out.is_dir():
        return f"--out {out} exists and is not a directory"
    if (out / "dicmap.json").exists() and not force:
        return f"{out / 'dicmap.json'} exists; pass --force to overwrite it"
    return None


def _write_json(path: Path, data: dict[str, Any]) -> None:
    tmp = path.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(data, indent=2) + "\n")
    os.replace(tmp, path)


def _summary(r: DicMapResult) -> str:
    t = r.timing
    lines = [f"status: {r.status}", _timing_line(t)]
    if t.m_g is not None:
        lines.append(f"M_G = {t.m_g:.3f} s")
    cov = r.coverage
    if cov is not None:
        lines.append(f"p1 = {cov.p1} p2 = {cov.p2} pC = {cov.pc}  m = {cov.m:.3f}")
        if cov.ceiling is not None:
            lines.append(f"r = {cov.ceiling.r:.3f} mu_bar = {cov.ceiling.mu_bar:.3f} Expl(m) = {cov.expl:.4f}")
        if cov.channel is not None:
            g = ", ".join(f"{v:.3f}" for v in cov.channel.response.values)
            lines.append(f"g = [{g}] Fisher p = {cov.channel.test.p_value:.3f} channel: {cov.channel.label}")
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None, env_factory: EnvFactory | None = None) -> int:
    """CLI entry point (see the module docstring); returns the exit code."""
    ns = _parse(argv)
    with exit_on_config_error():
        cfg = load(RunConfig, ns.config, list(ns.overrides))
        check_run(cfg, ns.config or "<defaults>")
    out = Path(ns.out)
    problem = _check_out(out, ns.force)
    if problem:
        print(f"error: {problem}", file=sys.stderr)
        return 2
    out.mkdir(parents=True, exist_ok=True)
    dump(cfg, out / "config.yaml")
    try:
        result = run_dicmap(cfg, env_factory=env_factory)
    except DicMapError as err:
        print(f"error: {err}", file=sys.stderr)
        return 1
    from analysis.dicmap_figures import write_figures

    figures = write_figures(result, cfg.dicmap.eta, out)
    data = report_json(result)
    data["figures"] = sorted(p.name for p in figures)
    _write_json(out / "dicmap.json", data)
    print(_summary(result))
    print(f"wrote {out / 'dicmap.json'} and {len(figures)} figures")
    return 0


if __name__ == "__main__":
    raise SystemExit(run_cli("python -m analysis.dicmap", main))
