"""Table II from the league's own traces: coverage cells and concentration pooled over a run's evaluation
episodes, fed to the Jeffreys posterior of :func:`analysis.reduced_game.posterior` (no typed-in counts).

A league run (``league.run``) writes, per iteration, ``metrics.jsonl`` rows with ``coverage_cells`` — the
observational p̃1, p̃2, p̃C as save counts ``k`` of ``n`` trace episodes, classified by where the keeper's body
was at first contact (:mod:`league.metrics`) — ``concentration_m`` and, from this commit on, ``side_counts``
(episodes per realized region). :func:`pooled_cells` sums the cells over the last ``last`` iterations with a
trace; the concentration is the pooled side counts' ``max / sum`` when every pooled row has them, else the
episode-weighted mean of the per-iteration ``m`` (older runs; said in ``m_from``). :func:`table_ii` pools
``p1, p2`` over the runs (the paper shares them across runs) and keeps ``pC`` and ``m`` per run.

Calling loop (``python -m analysis.reduced_game from-runs RUN_A [RUN_B] [--last N] [--json]``)::

    runs = [pooled_cells(read_trace_rows(d), last=None, name=str(d)) for d in run_dirs]
    analysis = table_ii(runs, k=2, draws=100_000, seed=0)     # a reduced_game.PosteriorAnalysis
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from analysis.reduced_game import PosteriorAnalysis, check_concentration, posterior
from analysis.stats import Count

CELL_MEANING = {"p1": "committed to the ball's side at contact", "p2": "committed to the other side",
                "pC": "still in its ready stance at contact"}


@dataclass(frozen=True)
class RunCells:
    """One run's pooled trace: the three cells as ``(k, n)``, the concentration and where it came from."""

    name: str
    p1: tuple[int, int]
    p2: tuple[int, int]
    pc: tuple[int, int]
    m: float
    m_from: str
    iterations: int
    episodes: int


def read_trace_rows(run_dir: str | Path) -> list[dict[str, Any]]:
    """The ``metrics.jsonl`` rows of ``run_dir`` that carry a trace (ValueError, one line, if there are none)."""
    path = Path(run_dir) / "metrics.jsonl"
    if not path.is_file():
        raise ValueError(f"{run_dir}: no metrics.jsonl (not a league run directory)")
    rows = []
    for i, line in enumerate(path.read_text().splitlines(), 1):
        if not line.strip():
            continue
        try:
            row = json.loads(line)
        except json.JSONDecodeError as err:
            raise ValueError(f"{path}:{i}: not JSON ({err.msg})") from None
        if isinstance(row, dict) and isinstance(row.get("coverage_cells"), dict):
            rows.append(row)
    if not rows:
        raise ValueError(f"{path}: no iteration with a trace (coverage_cells); run with league.trace_episodes > 0")
    return rows


def _cell(row: Mapping[str, Any], name: str) -> tuple[int, int]:
    c = row["coverage_cells"].get(name) or {}
    k, n = c.get("k", 0), c.get("n", 0)
    if not (isinstance(k, int) and isinstance(n, int) and 0 <= k <= n):
        raise ValueError(f"iteration {row.get('iteration')}: cell {name} is not a count ({c!r})")
    return k, n


def pooled_cells(rows: Sequence[Mapping[str, Any]], last: int | None = None, name: str = "run") -> RunCells:
    """Sum the cells of the last ``last`` trace rows (all when None); the concentration as described above."""
    if last is not None and last < 1:
        raise ValueError(f"last must be >= 1, got {last}")
    use = list(rows)[-last:] if last else list(rows)
    if not use:
        raise ValueError(f"{name}: no trace rows to pool")
    cells = {c: tuple(int(v) for v in np.sum([_cell(r, c) for r in use], axis=0)) for c in ("p1", "p2", "pC")}
    sides = [r.get("side_counts") for r in use]
    if all(isinstance(s, list) and s for s in sides):
        total = np.sum(np.array(sides, dtype=int), axis=0)
        if total.sum() == 0:
            raise ValueError(f"{name}: no trace episode ended in a region")
        m, m_from = float(total.max() / total.sum()), "pooled side counts"
    else:
        pairs = [(float(r["concentration_m"]), max(1, _episodes(r))) for r in use
                 if r.get("concentration_m") is not None]
        if not pairs:
            raise ValueError(f"{name}: no iteration reports concentration_m")
        m = float(np.average([v for v, _ in pairs], weights=[w for _, w in pairs]))
        m_from = "episode-weighted mean of per-iteration m (the run has no side counts)"
    return RunCells(name, cells["p1"], cells["p2"], cells["pC"], m, m_from, len(use), sum(_episodes(r) for r in use))


def _episodes(row: Mapping[str, Any]) -> int:
    """Trace episodes of one iteration (the sum of its trace outcome counts)."""
    return int(sum((row.get("trace_outcomes") or {}).values()))


def _count(cells: Sequence[tuple[int, int]], label: str) -> Count:
    k, n = (int(v) for v in np.sum(np.array(cells, dtype=int), axis=0))
    if n == 0:
        raise ValueError(f"no trace episode falls in cell {label} (keeper {CELL_MEANING[label]}): "
                         "Table II needs at least one; run more trace episodes (league.trace_episodes)")
    return Count(k, n)


def table_ii(runs: Sequence[RunCells], k: int = 2, draws: int = 100_000, seed: int = 0) -> PosteriorAnalysis:
    """The posterior analysis of one or two runs: ``p1, p2`` pooled over the runs, ``pC`` and ``m`` per run."""
    if not 1 <= len(runs) <= 2:
        raise ValueError(f"Table II compares one or two runs, got {len(runs)}")
    p1 = _count([r.p1 for r in runs], "p1")
    p2 = _count([r.p2 for r in runs], "p2")
    pcs = [_count([r.pc], "pC") for r in runs]
    ms = [check_concentration(r.m, k, f"{r.name} m") for r in runs]
    b = len(runs) == 2
    return posterior(p1, pcs[0], p2, ms[0], k=k, draws=draws, seed=seed, pc_b=pcs[1] if b else None,
                     m_b=ms[1] if b else None)


__all__ = ["CELL_MEANING", "RunCells", "pooled_cells", "read_trace_rows", "table_ii"]
