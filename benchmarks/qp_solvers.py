"""Time QP solvers on the whole-body QPs of real episodes; prints JSON (last line).

    python benchmarks/qp_solvers.py [--episodes 1] [--seed 0]

Records every QP the G1's ``ShootingSWBC`` solves in the episodes (``WholeBodyQP.record``), then solves the
same problems with DAQP (what the skill uses, cold and warm-started from the previous tick's active set)
and, where installed, ProxSuite, OSQP and Clarabel (through their own Python APIs, dense or sparse as each
prefers). Reports the median and p99 solve time per solver, the ratio to DAQP-warm, and the largest
deviation of each solution from DAQP's (a solver that returns a different optimum is flagged). Solvers
that are not installed are listed as such, not timed.
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from actors.env import PenaltyEnv, run_episode  # noqa: E402
from common.cli import OneLineParser  # noqa: E402
from configs.schema import EnvConfig  # noqa: E402

BIG = 1e6


def record(episodes: int, seed: int) -> list:
    env = PenaltyEnv(EnvConfig())
    env.shooter.qp.record = []
    for i in range(episodes):
        run_episode(env, seed + i)
    return env.shooter.qp.record


def _daqp(problems: list, warm: bool) -> tuple[list[float], list[np.ndarray]]:
    import daqp

    times, xs, active = [], [], None
    for H, g, A, lo, hi, blo, bhi, neq in problems:
        n = len(g)
        sense = np.zeros(n + len(lo), dtype=np.int32)
        sense[n:n + neq] = 5
        if warm and active is not None and len(active) and active.max() < len(sense):
            sense[active] |= 1
        t0 = time.perf_counter()
        x, _, flag, info = daqp.solve(H, g, A, np.concatenate((bhi, hi)), np.concatenate((blo, lo)), sense)
        times.append(time.perf_counter() - t0)
        active = np.flatnonzero(np.abs(np.asarray(info["lam"])) > 1e-9)
        xs.append(np.asarray(x))
    return times, xs


def _proxsuite(problems: list) -> tuple[list[float], list[np.ndarray]]:
    import proxsuite

    times, xs = [], []
    for H, g, A, lo, hi, blo, bhi, neq in problems:
        n = len(g)
        C = np.vstack([A[neq:], np.eye(n)])
        low = np.concatenate([lo[neq:], blo])
        u = np.concatenate([hi[neq:], bhi])
        t0 = time.perf_counter()
        qp = proxsuite.proxqp.dense.QP(n, neq, len(C))
        qp.init(H, g, A[:neq], hi[:neq], C, low, u)
        qp.solve()
        times.append(time.perf_counter() - t0)
        xs.append(np.asarray(qp.results.x))
    return times, xs


def _osqp(problems: list) -> tuple[list[float], list[np.ndarray]]:
    import osqp
    from scipy import sparse

    times, xs = [], []
    for H, g, A, lo, hi, blo, bhi, _neq in problems:
        n = len(g)
        C = sparse.csc_matrix(np.vstack([A, np.eye(n)]))
        low = np.concatenate([lo, blo])
        u = np.concatenate([hi, bhi])
        t0 = time.perf_counter()
        m = osqp.OSQP()
        m.setup(sparse.csc_matrix(np.triu(H)), g, C, low, u, verbose=False, eps_abs=1e-6, eps_rel=1e-6,
                polish=True)
        r = m.solve()
        times.append(time.perf_counter() - t0)
        xs.append(np.asarray(r.x))
    return times, xs


def _clarabel(problems: list) -> tuple[list[float], list[np.ndarray]]:
    import clarabel
    from scipy import sparse

    times, xs = [], []
    for H, g, A, lo, hi, blo, bhi, neq in problems:
        n = len(g)
        rows_lo = np.concatenate([lo[neq:], blo])
        rows_hi = np.concatenate([hi[neq:], bhi])
        C = np.vstack([A[neq:], np.eye(n)])
        keep_hi = rows_hi < BIG / 2
        keep_lo = rows_lo > -BIG / 2
        Ab = np.vstack([A[:neq], C[keep_hi], -C[keep_lo]])
        b = np.concatenate([hi[:neq], rows_hi[keep_hi], -rows_lo[keep_lo]])
        cones = [clarabel.ZeroConeT(neq), clarabel.NonnegativeConeT(int(keep_hi.sum() + keep_lo.sum()))]
        settings = clarabel.DefaultSettings()
        settings.verbose = False
        t0 = time.perf_counter()
        s = clarabel.DefaultSolver(sparse.csc_matrix(np.triu(H)), g, sparse.csc_matrix(Ab), b, cones, settings)
        r = s.solve()
        times.append(time.perf_counter() - t0)
        xs.append(np.asarray(r.x))
    return times, xs


SOLVERS = {"proxsuite": _proxsuite, "osqp": _osqp, "clarabel": _clarabel}


def main(argv: list[str] | None = None) -> int:
    ap = OneLineParser(prog="python benchmarks/qp_solvers.py", description=__doc__.splitlines()[0])
    ap.add_argument("--episodes", type=int, default=1)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    problems = record(args.episodes, args.seed)
    out: dict = {"problems": len(problems), "variables": sorted({len(p[1]) for p in problems}), "solvers": {}}
    warm_t, ref = _daqp(problems, warm=True)
    cold_t, _ = _daqp(problems, warm=False)
    base = float(np.median(warm_t))
    out["solvers"]["daqp_warm"] = {"median_ms": 1e3 * base, "p99_ms": 1e3 * float(np.percentile(warm_t, 99)),
                                   "ratio_to_daqp_warm": 1.0, "max_dev": 0.0}
    out["solvers"]["daqp_cold"] = {"median_ms": 1e3 * float(np.median(cold_t)),
                                   "p99_ms": 1e3 * float(np.percentile(cold_t, 99)),
                                   "ratio_to_daqp_warm": float(np.median(cold_t)) / base, "max_dev": 0.0}
    for name, fn in SOLVERS.items():
        try:
            times, xs = fn(problems)
        except ImportError:
            out["solvers"][name] = "not installed"
            continue
        dev = max(float(np.max(np.abs(a - b))) for a, b in zip(xs, ref, strict=True))
        out["solvers"][name] = {"median_ms": 1e3 * float(np.median(times)),
                                "p99_ms": 1e3 * float(np.percentile(times, 99)),
                                "ratio_to_daqp_warm": float(np.median(times)) / base, "max_dev": dev}
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
