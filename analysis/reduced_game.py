"""The reduced endgame Γ after commitment: Theorem 1's concentration ceiling and its Jeffreys posterior.

Paper, Sec. III-C and Algorithm 1, line 7. Under symmetric coverage (Assumption 4) a matched commitment saves
with ``p1``, deferral with ``pC``, a mismatched commitment with ``p2`` (``p2 ≤ pC ≤ p1``, ``p2 < p1``), over
``K = |A|`` terminal alternatives. Theorem 1:

* value ``V* = max{pC, p2 + (p1 − p2)/K}``;
* normalised deferral value ``r = (pC − p2)/(p1 − p2)``, ceiling ``μ̄ = clip(r, 1/K, 1)``; the initiator's
  optimal set is ``{μ : m(μ) = max_y μ(y) ≤ μ̄}``; regimes: uniform (``r ≤ 1/K``), partial
  (``1/K < r < 1``), pure (``r = 1``);
* an allocation with concentration ``m`` concedes ``Expl(m) = max{pC, p2 + (p1 − p2) m} − V*``.

Γ itself is the zero-sum matrix game on ``Δ(A ∪ {defer}) × Δ(A)`` with the responder's save probability
``σ(b, y)`` as payoff; :func:`solve_matrix_game` solves any such game by linear programming, which the tests use
to cross-check Theorem 1.

Sparse coverage cells are handled by propagating Jeffreys posteriors ``Beta(k + 1/2, n − k + 1/2)`` of
``p1, pC, p2`` by Monte Carlo through ``μ̄`` and ``Expl`` (Table II): draws with ``p2 ≥ p1`` are rejected and
``r`` is clipped to ``[0, 1]``. Two runs are compared with shared ``p1, p2`` draws.

CLI::

    python -m analysis.reduced_game solve --p1 0.762 --p2 0.667 --pc 0.741 --k 2 [--m 0.85] [--json]
    python -m analysis.reduced_game posterior --p1 16/21 --pc 43/58 --p2 2/3 --m 0.85 \\
        [--pc-b 24/36 --m-b 0.917] [--k 2] [--draws 100000] [--seed 0] [--json]
    python -m analysis.reduced_game from-runs RUN_A [RUN_B] [--last N] [--json]   # cells from league traces
                                                                                  # (analysis.league_traces)

Bad input is one ``error: ...`` line on stderr and exit code 2.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np

from analysis.stats import Count
from common.cli import OneLineParser

__all__ = [
    "Ceiling",
    "Comparison",
    "MatrixGameSolution",
    "PosteriorAnalysis",
    "RunPosterior",
    "Summary",
    "SymmetricCoverage",
    "ceiling",
    "ceiling_draws",
    "check_concentration",
    "coverage_matrix",
    "exploitability",
    "gain_draws",
    "main",
    "posterior",
    "solve",
    "solve_matrix_game",
]

Regime = Literal["uniform", "partial", "pure"]
_TOL = 1e-12


def _check_probability(value: float, name: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ValueError(f"{name}: must be a finite number, got {value!r}")
    if not 0.0 <= value <= 1.0:
        raise ValueError(f"{name}: probability must lie in [0, 1], got {value!r}")
    return float(value)


def _check_k(k: int, name: str = "K") -> int:
    if isinstance(k, bool) or not isinstance(k, (int, np.integer)):
        raise ValueError(f"{name}: must be an integer, got {k!r}")
    if k < 2:
        raise ValueError(f"{name}: need K >= 2 terminal alternatives, got {k}")
    return int(k)


def check_concentration(m: float, k: int, name: str = "m") -> float:
    """Validate a concentration ``m = max_y μ(y) ∈ [1/K, 1]`` (rounding slack 1e-12) and return it."""
    k = _check_k(k)
    if isinstance(m, bool) or not isinstance(m, (int, float)) or not math.isfinite(m):
        raise ValueError(f"{name}: must be a finite number, got {m!r}")
    if not (1.0 / k - _TOL <= m <= 1.0 + _TOL):
        raise ValueError(f"{name}: concentration must lie in [1/K, 1] = [{1.0 / k:.4g}, 1], got {m!r}")
    return float(min(1.0, max(1.0 / k, m)))


# ------------------------------------------------------------------------------------------ Theorem 1
@dataclass(frozen=True)
class SymmetricCoverage:
    """Assumption 4: ``σ(y, y) = p1``, ``σ(defer, y) = pC``, ``σ(b, y) = p2`` for ``b ≠ y``, over ``K``
    alternatives; requires probabilities in [0, 1], ``p2 ≤ pC ≤ p1``, ``p2 < p1`` and ``K ≥ 2``."""

    p1: float
    p2: float
    pc: float
    k: int = 2

    def __post_init__(self) -> None:
        p1 = _check_probability(self.p1, "p1")
        p2 = _check_probability(self.p2, "p2")
        pc = _check_probability(self.pc, "pc")
        _check_k(self.k)
        if not p2 < p1:
            raise ValueError(f"need p2 < p1 (mismatched below matched coverage), got p2={p2:g}, p1={p1:g}")
        if not p2 <= pc <= p1:
            raise ValueError(f"need p2 <= pc <= p1, got p2={p2:g}, pc={pc:g}, p1={p1:g}")

    @property
    def r(self) -> float:
        """``r = (pC − p2)/(p1 − p2) ∈ [0, 1]``."""
        return min(1.0, max(0.0, (self.pc - self.p2) / (self.p1 - self.p2)))


@dataclass(frozen=True)
class Ceiling:
    """Theorem 1's solution: ``value = V*``, ``r``, ``mu_bar = μ̄`` and the regime."""

    value: float
    r: float
    mu_bar: float
    regime: Regime


def ceiling(cov: SymmetricCoverage) -> Ceiling:
    """``V* = max{pC, p2 + (p1−p2)/K}``, ``μ̄ = clip(r, 1/K, 1)``; regime uniform if ``r ≤ 1/K``, pure if
    ``r = 1``, else partial (boundaries within 1e-12)."""
    k = cov.k
    r = cov.r
    value = max(cov.pc, cov.p2 + (cov.p1 - cov.p2) / k)
    mu_bar = min(1.0, max(1.0 / k, r))
    regime: Regime
    if r <= 1.0 / k + _TOL:
        regime = "uniform"
    elif r >= 1.0 - _TOL:
        regime = "pure"
    else:
        regime = "partial"
    return Ceiling(float(value), float(r), float(mu_bar), regime)


def solve(p1: float, p2: float, pc: float, k: int = 2) -> Ceiling:
    """:func:`ceiling` of :class:`SymmetricCoverage` ``(p1, p2, pc, k)`` (validated)."""
    return ceiling(SymmetricCoverage(p1, p2, pc, k))


def exploitability(cov: SymmetricCoverage, m: float) -> float:
    """``Expl(m) = max{pC, p2 + (p1 − p2) m} − V*`` for a concentration ``m ∈ [1/K, 1]`` (Eq. expl); zero
    exactly on the optimal set ``m ≤ μ̄``."""
    m = check_concentration(m, cov.k)
    value = ceiling(cov).value
    return float(max(0.0, max(cov.pc, cov.p2 + (cov.p1 - cov.p2) * m) - value))


def coverage_matrix(cov: SymmetricCoverage) -> np.ndarray:
    """The payoff matrix of Γ: rows ``b = 0..K−1`` (commit to alternative ``b``) then ``defer`` (row ``K``),
    columns ``y = 0..K−1``; entry ``σ(b, y)`` is the responder's save probability."""
    k = cov.k
    sigma = np.full((k + 1, k), cov.p2, dtype=float)
    sigma[np.arange(k), np.arange(k)] = cov.p1
    sigma[k, :] = cov.pc
    return sigma


@dataclass(frozen=True, eq=False)
class MatrixGameSolution:
    """A zero-sum matrix game solved by LP: ``value`` for the row player (maximiser), an optimal row mixed
    strategy ``row`` and column (minimiser) strategy ``col``."""

    value: float
    row: np.ndarray
    col: np.ndarray


def solve_matrix_game(payoff: np.ndarray) -> MatrixGameSolution:
    """Solve ``max_x min_y xᵀ A y`` over mixed strategies by two linear programs (HiGHS).

    Row LP: maximise ``v`` s.t. ``(Aᵀ x)_j ≥ v`` for all ``j``, ``Σ x = 1``, ``x ≥ 0``. Column LP: minimise
    ``w`` s.t. ``(A y)_i ≤ w`` for all ``i``, ``Σ y = 1``, ``y ≥ 0``. By the minimax theorem ``v = w``.
    """
    from scipy.optimize import linprog

    a = np.asarray(payoff, dtype=float)
    if a.ndim != 2 or a.size == 0 or not np.all(np.isfinite(a)):
        raise ValueError("payoff must be a non-empty finite 2-D array")
    n_rows, n_cols = a.shape
    # row player: variables (x_1..x_R, v), minimise -v
    c = np.zeros(n_rows + 1)
    c[-1] = -1.0
    a_ub = np.hstack([-a.T, np.ones((n_cols, 1))])
    a_eq = np.hstack([np.ones((1, n_rows)), np.zeros((1, 1))])
    bounds = [(0.0, None)] * n_rows + [(None, None)]
    row = linprog(c, A_ub=a_ub, b_ub=np.zeros(n_cols), A_eq=a_eq, b_eq=[1.0], bounds=bounds, method="highs")
    # column player: variables (y_1..y_C, w), minimise w
    c2 = np.zeros(n_cols + 1)
    c2[-1] = 1.0
    a_ub2 = np.hstack([a, -np.ones((n_rows, 1))])
    a_eq2 = np.hstack([np.ones((1, n_cols)), np.zeros((1, 1))])
    bounds2 = [(0.0, None)] * n_cols + [(None, None)]
    col = linprog(
        c2, A_ub=a_ub2, b_ub=np.zeros(n_rows), A_eq=a_eq2, b_eq=[1.0], bounds=bounds2, method="highs"
    )
    if not (row.success and col.success):
        raise RuntimeError(f"matrix-game LP failed: {row.message} / {col.message}")
    x = np.clip(row.x[:n_rows], 0.0, None)
    y = np.clip(col.x[:n_cols], 0.0, None)
    return MatrixGameSolution(float(row.x[-1]), x / x.sum(), y / y.sum())


# ------------------------------------------------------------------------------------------ posterior
def ceiling_draws(p1: np.ndarray, p2: np.ndarray, pc: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
    """Vectorised ``r = clip((pC − p2)/(p1 − p2), 0, 1)`` and ``μ̄ = clip(r, 1/K, 1)``; needs ``p2 < p1``."""
    k = _check_k(k)
    if np.any(p2 >= p1):
        raise ValueError("every draw needs p2 < p1")
    r = np.clip((pc - p2) / (p1 - p2), 0.0, 1.0)
    return r, np.clip(r, 1.0 / k, 1.0)


def gain_draws(p1: np.ndarray, p2: np.ndarray, pc: np.ndarray, m: float, k: int) -> np.ndarray:
    """Vectorised deviation gain ``Expl(m) = max{pC, p2 + (p1−p2) m} − max{pC, p2 + (p1−p2)/K}``."""
    m = check_concentration(m, k)
    spread = p1 - p2
    return np.maximum(pc, p2 + spread * m) - np.maximum(pc, p2 + spread / k)


@dataclass(frozen=True)
class Summary:
    """Posterior median and central credible interval ``[lo, hi]``."""

    median: float
    lo: float
    hi: float

    @classmethod
    def of(cls, x: np.ndarray, level: float = 0.95) -> Summary:
        """Summarise draws ``x`` by their median and ``(1 ∓ level)/2`` quantiles."""
        tail = 0.5 * (1.0 - level)
        med, lo, hi = np.quantile(x, [0.5, tail, 1.0 - tail])
        return cls(float(med), float(lo), float(hi))


@dataclass(frozen=True)
class RunPosterior:
    """One run's posterior: the observed ``pc`` cell and concentration ``m``; ``r``, ``mu_bar`` and
    ``gain = Expl(m)`` summaries; ``p_m_gt_mu = P(m > μ̄)``."""

    pc: Count
    m: float
    r: Summary
    mu_bar: Summary
    gain: Summary
    p_m_gt_mu: float


@dataclass(frozen=True)
class Comparison:
    """Run b against run a on shared ``p1, p2`` draws: ``P(pC_b < pC_a)``, ``P(μ̄_b < μ̄_a)``,
    ``P(μ̄_b ≤ μ̄_a)`` (ties are common where both ceilings sit at a clip bound), ``P(gain_b > gain_a)``."""

    p_pc_lower: float
    p_mu_lower: float
    p_mu_not_higher: float
    p_gain_higher: float


@dataclass(frozen=True)
class PosteriorAnalysis:
    """The Table II analysis: ``run_a`` (and ``run_b`` with ``compare`` when a second run is given);
    ``draws`` accepted Monte Carlo draws, ``acceptance`` the fraction of ``(p1, p2)`` draws with
    ``p2 < p1``."""

    p1: Count
    p2: Count
    k: int
    draws: int
    acceptance: float
    run_a: RunPosterior
    run_b: RunPosterior | None
    compare: Comparison | None


def _jeffreys_draws(c: Count, rng: np.random.Generator, size: int) -> np.ndarray:
    return rng.beta(c.k + 0.5, c.n - c.k + 0.5, size)


def _shared_p1_p2(
    p1: Count, p2: Count, draws: int, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray, float]:
    """``draws`` Jeffreys draws of ``(p1, p2)`` conditioned on ``p2 < p1`` by rejection."""
    kept1: list[np.ndarray] = []
    kept2: list[np.ndarray] = []
    have = tried = 0
    while have < draws:
        rate = have / tried if tried else 1.0
        if tried >= 100_000 and rate < 1e-3:
            raise ValueError(
                f"p2 < p1 is nearly impossible under the posteriors of p1={p1} and p2={p2} "
                f"(acceptance {rate:.1e})"
            )
        batch = min(max(1024, int(1.1 * (draws - have) / max(rate, 1e-3))), 4 * draws + 1024)
        a = _jeffreys_draws(p1, rng, batch)
        b = _jeffreys_draws(p2, rng, batch)
        ok = b < a
        kept1.append(a[ok])
        kept2.append(b[ok])
        have += int(ok.sum())
        tried += batch
    return np.concatenate(kept1)[:draws], np.concatenate(kept2)[:draws], have / tried


def _run(
    p1: np.ndarray, p2: np.ndarray, pc_cell: Count, m: float, k: int, rng: np.random.Generator, level: float
) -> tuple[RunPosterior, np.ndarray, np.ndarray, np.ndarray]:
    pc = _jeffreys_draws(pc_cell, rng, p1.size)
    r, mu = ceiling_draws(p1, p2, pc, k)
    gain = gain_draws(p1, p2, pc, m, k)
    run = RunPosterior(
        pc_cell,
        m,
        Summary.of(r, level),
        Summary.of(mu, level),
        Summary.of(gain, level),
        float(np.mean(m > mu)),
    )
    return run, pc, mu, gain


def posterior(
    p1: Count,
    pc: Count,
    p2: Count,
    m: float,
    k: int = 2,
    draws: int = 100_000,
    seed: int = 0,
    pc_b: Count | None = None,
    m_b: float | None = None,
    level: float = 0.95,
) -> PosteriorAnalysis:
    """Propagate Jeffreys posteriors ``p ~ Beta(k + 1/2, n − k + 1/2)`` through ``μ̄`` and ``Expl(m)``.

    ``draws`` pairs ``(p1, p2)`` with ``p2 < p1`` are drawn by rejection from a ``numpy`` Generator seeded
    with ``seed``; ``pC`` (and ``pC_b``) draws are independent. Medians and central ``level`` intervals are
    reported, with ``P(m > μ̄)``; a second run (``pc_b`` and ``m_b`` together) shares the ``(p1, p2)`` draws.
    """
    for name, c in (("p1", p1), ("pc", pc), ("p2", p2)):
        if not isinstance(c, Count):
            raise ValueError(f"{name}: expected a Count, got {c!r}")
    k = _check_k(k)
    m = check_concentration(m, k, "m")
    if (pc_b is None) != (m_b is None):
        raise ValueError("a second run needs both pc_b and m_b")
    if isinstance(draws, bool) or not isinstance(draws, int) or draws < 2:
        raise ValueError(f"draws: need an integer >= 2, got {draws!r}")
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ValueError(f"seed: need a non-negative integer, got {seed!r}")
    if not 0.0 < level < 1.0:
        raise ValueError(f"level must lie in (0, 1), got {level!r}")
    rng = np.random.default_rng(seed)
    d1, d2, acceptance = _shared_p1_p2(p1, p2, draws, rng)
    run_a, pc_a, mu_a, gain_a = _run(d1, d2, pc, m, k, rng, level)
    run_b = compare = None
    if pc_b is not None and m_b is not None:
        if not isinstance(pc_b, Count):
            raise ValueError(f"pc_b: expected a Count, got {pc_b!r}")
        m_b = check_concentration(m_b, k, "m_b")
        run_b, pc_bd, mu_b, gain_b = _run(d1, d2, pc_b, m_b, k, rng, level)
        compare = Comparison(
            float(np.mean(pc_bd < pc_a)),
            float(np.mean(mu_b < mu_a)),
            float(np.mean(mu_b <= mu_a)),
            float(np.mean(gain_b > gain_a)),
        )
    return PosteriorAnalysis(p1, p2, k, draws, acceptance, run_a, run_b, compare)


# ------------------------------------------------------------------------------------------------ CLI
def _build_parser() -> argparse.ArgumentParser:
    p = OneLineParser(
        prog="python -m analysis.reduced_game", description="Theorem 1 concentration ceiling."
    )
    sub = p.add_subparsers(dest="cmd", required=True)
    s = sub.add_parser("solve", help="closed-form V*, r, mu_bar, regime (and Expl(m))")
    s.add_argument("--p1", type=float, required=True, help="matched-commitment coverage")
    s.add_argument("--p2", type=float, required=True, help="mismatched-commitment coverage")
    s.add_argument("--pc", type=float, required=True, help="deferral coverage")
    s.add_argument("--k", type=int, default=2, help="number of terminal alternatives K (default 2)")
    s.add_argument("--m", type=float, default=None, help="concentration of an allocation, for Expl(m)")
    s.add_argument("--json", action="store_true", help="print JSON")
    q = sub.add_parser("posterior", help="Jeffreys posterior of mu_bar and deviation gain")
    q.add_argument("--p1", required=True, help="matched-commitment cell k/n")
    q.add_argument("--pc", required=True, help="deferral cell k/n (run a)")
    q.add_argument("--p2", required=True, help="mismatched-commitment cell k/n")
    q.add_argument("--m", type=float, required=True, help="observed concentration (run a)")
    q.add_argument("--pc-b", default=None, help="deferral cell k/n of a second run b")
    q.add_argument("--m-b", type=float, default=None, help="observed concentration of run b")
    q.add_argument("--k", type=int, default=2, help="number of terminal alternatives K (default 2)")
    q.add_argument("--draws", type=int, default=100_000, help="accepted Monte Carlo draws (default 100000)")
    q.add_argument("--seed", type=int, default=0, help="numpy Generator seed (default 0)")
    q.add_argument("--json", action="store_true", help="print JSON")
    f = sub.add_parser("from-runs", help="Table II from league runs' own traces (cells pooled over iterations)")
    f.add_argument("runs", nargs="+", help="one or two league run directories (run a, run b)")
    f.add_argument("--last", type=int, default=None, help="pool only the last N traced iterations (default all)")
    f.add_argument("--k", type=int, default=2, help="number of terminal alternatives K (default 2)")
    f.add_argument("--draws", type=int, default=100_000, help="accepted Monte Carlo draws (default 100000)")
    f.add_argument("--seed", type=int, default=0, help="numpy Generator seed (default 0)")
    f.add_argument("--json", action="store_true", help="print JSON")
    return p


def _flag_count(flag: str, text: str) -> Count:
    try:
        return Count.parse(text)
    except ValueError as e:
        raise ValueError(f"{flag}: {e}") from None


def _summary_json(s: Summary) -> dict[str, float]:
    return {"median": s.median, "lo": s.lo, "hi": s.hi}


def run_json(run: RunPosterior) -> dict[str, object]:
    """``mu_bar`` and ``gain`` (median, lo, hi) and ``p_m_gt_mu`` of one run."""
    return {"mu_bar": _summary_json(run.mu_bar), "gain": _summary_json(run.gain), "p_m_gt_mu": run.p_m_gt_mu}


def _cmd_solve(ns: argparse.Namespace) -> str:
    p1 = _check_probability(ns.p1, "--p1")
    p2 = _check_probability(ns.p2, "--p2")
    pc = _check_probability(ns.pc, "--pc")
    k = _check_k(ns.k, "--k")
    cov = SymmetricCoverage(p1, p2, pc, k)
    sol = ceiling(cov)
    expl = None if ns.m is None else exploitability(cov, check_concentration(ns.m, k, "--m"))
    if ns.json:
        out: dict[str, object] = {"value": sol.value, "r": sol.r, "mu_bar": sol.mu_bar, "regime": sol.regime}
        if expl is not None:
            out["expl"] = expl
        return json.dumps(out)
    text = f"V* = {sol.value:.4f}   r = {sol.r:.4f}   mu_bar = {sol.mu_bar:.4f}   regime = {sol.regime}"
    if expl is not None:
        text += f"\nExpl(m={ns.m:.3f}) = {expl:.4f}"
    return text


def _cmd_posterior(ns: argparse.Namespace) -> str:
    p1 = _flag_count("--p1", ns.p1)
    pc = _flag_count("--pc", ns.pc)
    p2 = _flag_count("--p2", ns.p2)
    k = _check_k(ns.k, "--k")
    m = check_concentration(ns.m, k, "--m")
    if (ns.pc_b is None) != (ns.m_b is None):
        raise ValueError("--pc-b and --m-b must be given together")
    pc_b = None if ns.pc_b is None else _flag_count("--pc-b", ns.pc_b)
    m_b = None if ns.m_b is None else check_concentration(ns.m_b, k, "--m-b")
    if ns.draws < 2:
        raise ValueError(f"--draws: need at least 2, got {ns.draws}")
    if ns.seed < 0:
        raise ValueError(f"--seed: need a non-negative integer, got {ns.seed}")
    res = posterior(p1, pc, p2, m, k=k, draws=ns.draws, seed=ns.seed, pc_b=pc_b, m_b=m_b)
    return _posterior_text(res, ns.seed, ns.json)


def _cmd_from_runs(ns: argparse.Namespace) -> str:
    from analysis.league_traces import pooled_cells, read_trace_rows, table_ii

    if not 1 <= len(ns.runs) <= 2:
        raise ValueError(f"from-runs takes one or two run directories, got {len(ns.runs)}")
    runs = [pooled_cells(read_trace_rows(d), last=ns.last, name=str(d)) for d in ns.runs]
    res = table_ii(runs, k=_check_k(ns.k, "--k"), draws=ns.draws, seed=ns.seed)
    if ns.json:
        out = posterior_json(res)
        out["cells"] = [{"run": r.name, "p1": list(r.p1), "p2": list(r.p2), "pC": list(r.pc), "m": r.m,
                         "m_from": r.m_from, "iterations": r.iterations, "episodes": r.episodes} for r in runs]
        return json.dumps(out)
    head = [f"{r.name}: {r.iterations} traced iterations, {r.episodes} episodes; p1 {r.p1[0]}/{r.p1[1]}, "
            f"p2 {r.p2[0]}/{r.p2[1]}, pC {r.pc[0]}/{r.pc[1]}, m {r.m:.3f} ({r.m_from})" for r in runs]
    return "\n".join([*head, _posterior_text(res, ns.seed, False)])


def posterior_json(res: PosteriorAnalysis) -> dict[str, object]:
    """The CLI's JSON of a posterior analysis: run a's summaries, and ``run_b`` / ``compare`` for a second run."""
    out: dict[str, object] = run_json(res.run_a)
    if res.run_b is not None and res.compare is not None:
        out["run_b"] = run_json(res.run_b)
        out["compare"] = {
            "p_pc_lower": res.compare.p_pc_lower,
            "p_mu_lower": res.compare.p_mu_lower,
            "p_mu_not_higher": res.compare.p_mu_not_higher,
            "p_gain_higher": res.compare.p_gain_higher,
        }
    return out


def _posterior_text(res: PosteriorAnalysis, seed: int, as_json: bool) -> str:
    p1, p2, k = res.p1, res.p2, res.k
    if as_json:
        return json.dumps(posterior_json(res))

    def line(name: str, run: RunPosterior) -> str:
        mu, g = run.mu_bar, run.gain
        return (
            f"{name}: pC={run.pc} m={run.m:.3f}  mu_bar {mu.median:.2f} [{mu.lo:.2f}, {mu.hi:.2f}]  "
            f"gain {g.median:.3f} [{g.lo:.3f}, {g.hi:.3f}]  P(m>mu_bar) = {run.p_m_gt_mu:.2f}"
        )

    lines = [
        f"p1={p1} p2={p2} K={k}  {res.draws} draws (p2<p1 acceptance {res.acceptance:.2f}), seed {seed}",
        line("run a", res.run_a),
    ]
    if res.run_b is not None and res.compare is not None:
        c = res.compare
        lines.append(line("run b", res.run_b))
        lines.append(
            f"b vs a: P(pC_b<pC_a) = {c.p_pc_lower:.2f}  P(mu_b<mu_a) = {c.p_mu_lower:.2f} "
            f"(<=: {c.p_mu_not_higher:.2f})  P(gain_b>gain_a) = {c.p_gain_higher:.2f}"
        )
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    """CLI entry point; returns the exit code (0, or 2 on bad input with one ``error:`` line on stderr)."""
    ns = _build_parser().parse_args(argv)
    try:
        text = {"solve": _cmd_solve, "posterior": _cmd_posterior, "from-runs": _cmd_from_runs}[ns.cmd](ns)
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
