"""The paper's Section IV on this system, end to end, with a side-by-side report.

    python -m analysis.reproduce --budget tiny|small|paper --out DIR [--force] [--config FILE]
        [--estimator DIR] [--workers N] [--backend serial|process|ray] [--ray-address ADDR] [key=value ...]
    python -m analysis.reproduce --rerender DIR      # report.md and figures again from DIR/results.json
    python -m analysis.reproduce --league-table DIR RUN_V1 [RUN_V2]   # Table II from league runs' traces
    python -m analysis.reproduce --league-protocols DIR RUN [EPISODES]  # a league run's policies in the protocols

A thin entry point: the rollouts run on the workers of the game layer (:class:`actors.probe.ProbePool`
through :func:`analysis.dicmap.run_dicmap`, :class:`actors.matches.MatchWorker` on
:class:`actors.workers.WorkerGroup`); the numbers, checks and ``report.md`` are the pure functions of
:mod:`analysis.repro_report`; the figures are :mod:`analysis.repro_figures`. Steps:

1. **estimator** — the frozen intent estimator named by ``--estimator`` (default ``env.estimator`` of the
   config); if there is none, a base estimator is trained here on ``estimator_episodes`` nominal rollouts
   (``DIR/estimator``) and the report says so;
2. **continuation probe** — DIC-Map at β = 0.8 (Ĉ with Jeffreys intervals vs lead and separation, τ̂^c,
   η-sensitivity, DIC-Map's readout, τ^d, M_G, Δ̂, interventional p1/p2/pC);
3. **β timing** — DIC-Map's deferral rollouts at every other β (M_G, τ^d; Δ̂ with the β = 0.8 τ̂^c);
4. **DAgger** — readability of the estimator vs lead (nominal initiator, deferring keeper), and responder F's
   estimator: DAgger rounds on the reactive initiator's trajectories (round 1 against A, later rounds
   against F), each retrained on the aggregate;
5. **matches** — responders A and D against the nominal, the scripted-feint and the reactive initiator, and E
   (deferral + decoy) and F against the reactive one, at β = 0.8 (the reactive cells also give the extras of
   :mod:`analysis.repro_reactive`: cumulative save rate, Q / σ / g_y, terminal position, read lock); the fixed pair (nominal, D) at every other β for the deferral
   coverage;
6. **report** — ``DIR/results.json`` (every number), ``DIR/report.md``, ``DIR/figures/*.png``.

Budgets: ``tiny`` (plumbing, for the tests: about a minute), ``small`` (≤ 45 min on 2 cores), ``paper`` (the
paper's counts, ≈ 1000 episodes per responder cell, on Ray: it needs a reachable cluster, or
``--backend process``). A non-empty ``DIR`` is refused unless ``--force``; bad arguments are one line on
stderr and exit code 2.
"""

from __future__ import annotations

import argparse
import json
import math
import platform
import shlex
import subprocess
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from analysis import repro_reactive as rx
from analysis import repro_report as rr
from common.cli import run_cli
from common.files import atomic_write
from common.host import host
from configs.loader import ConfigError, dump, load
from configs.schema import RunConfig

DEFAULT_CONFIG = "configs/default.yaml"


@dataclass(frozen=True)
class Budget:
    """How much of everything one run plays."""

    name: str
    estimator_episodes: int
    estimator_epochs: int
    probe_nominal: int                   # DIC-Map nominal episodes at beta 0.8 (full probe)
    beta_nominal: int                    # DIC-Map nominal episodes at every other beta (deferral timing)
    readability_episodes: int
    match_episodes: int                  # per (responder, initiator) cell at beta 0.8
    replay_episodes: int                 # (nominal, D) per beta other than 0.8 (beta 0.8 reuses its cell)
    betas: tuple[float, ...]
    branch_leads: tuple[float, ...] | None   # None: the config's
    defer_leads: tuple[float, ...] | None
    beta_branch_leads: tuple[float, ...]
    workers: int
    backend: str
    dagger_episodes: int = 2             # reactive-initiator episodes per DAgger round
    dagger_rounds: int = 1
    posterior_draws: int = 20000
    readability_folds: int = 5


BUDGETS: dict[str, Budget] = {
    "tiny": Budget("tiny", 3, 3, 2, 2, 1, 1, 1, (0.8, 1.0), (0.3, 0.1), (0.0, -0.1), (0.3, 0.1), 1, "serial",
                   dagger_episodes=2, dagger_rounds=1, posterior_draws=500, readability_folds=2),
    "small": Budget("small", 120, 30, 24, 16, 30, 40, 40, (0.8, 0.9, 1.0), None, None, (0.6, 0.05), 2,
                    "process", dagger_episodes=40, dagger_rounds=2),
    "paper": Budget("paper", 1000, 30, 200, 120, 200, 1000, 60, (0.8, 0.9, 1.0), None, None, (0.6, 0.05), 32,
                    "ray", dagger_episodes=1000, dagger_rounds=3),
}
#: (responder, initiator) cells at beta 0.8; F plays with the DAgger estimator.
CELLS = (("A", "nominal"), ("A", "feint"), ("D", "nominal"), ("D", "feint"), ("early", "feint"),
         ("A", "reactive"), ("D", "reactive"), ("E", "reactive"), ("F", "reactive"))


#: The responders of the reactive protocol (Table I), in the paper's order.
REACTIVE = tuple(resp for resp, init in CELLS if init == "reactive")


class UsageError(Exception):
    """Bad arguments: one line, exit 2."""


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # one clear line, exit 2 (argparse prints usage too)
        raise UsageError(message)


def _parse(argv: Sequence[str] | None) -> argparse.Namespace:
    ap = _Parser(prog="python -m analysis.reproduce", description=__doc__.splitlines()[0])
    ap.add_argument("--budget", required=True, choices=sorted(BUDGETS), help="how many episodes (module docstring)")
    ap.add_argument("--out", required=True, help="output directory (must be empty or new, unless --force)")
    ap.add_argument("--force", action="store_true", help="write into a non-empty DIR")
    ap.add_argument("--config", default=DEFAULT_CONFIG, help=f"run config YAML (default {DEFAULT_CONFIG})")
    ap.add_argument("--estimator", default=None, help="frozen estimator directory (default: env.estimator)")
    ap.add_argument("--workers", type=int, default=None, help="worker count (default: the budget's)")
    ap.add_argument("--backend", choices=("serial", "process", "ray"), default=None,
                    help="worker backend (default: the budget's; paper: ray)")
    ap.add_argument("--ray-address", default="auto", help="Ray cluster address for --backend ray (default auto)")
    ap.add_argument("overrides", nargs="*", help="dotted.key=value config overrides")
    ns = ap.parse_args(argv)
    if ns.workers is not None and ns.workers < 1:
        raise UsageError("--workers must be >= 1")
    return ns


def _status(text: str, t0: float) -> None:
    print(f"[reproduce {time.perf_counter() - t0:7.1f}s] {text}", file=sys.stderr, flush=True)


def _commit() -> str:
    root = Path(__file__).resolve().parents[1]
    try:
        head = subprocess.run(["git", "rev-parse", "HEAD"], cwd=root, capture_output=True, text=True,
                              check=True).stdout.strip()
        # code, not the reports: a docs/ folder being refreshed from an earlier run does not make it dirty
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no", "--", ".", ":!docs"],
                               cwd=root, capture_output=True, text=True, check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"
    return head + (" (with uncommitted changes)" if dirty else "")


# ====================================================================================== the steps
def _estimator(cfg: RunConfig, b: Budget, path: str, out: Path, t0: float) -> dict[str, Any]:
    from learners.estimator import EstimatorLoadError, EstimatorModel

    if path:
        try:
            model = EstimatorModel.load(path)
            rep = model.report
            return {"path": path, "trained_here": False, **({} if rep is None else vars(rep))}
        except EstimatorLoadError as err:
            _status(f"estimator {path!r} not usable ({err}); training a base estimator here", t0)
    from actors.estimator_data import collect_estimator_data
    from learners.estimator import data_provenance, train_estimator

    start = time.perf_counter()
    data = collect_estimator_data(cfg, cfg.seed, b.estimator_episodes, progress=lambda s: _status(s, t0))
    lc = replace(cfg.learner, estimator_epochs=b.estimator_epochs)
    model = train_estimator(data.histories, data.labels, lc, num_sides=cfg.env.pitch.num_regions,
                            seed=cfg.seed, groups=data.groups, crossings=data.crossings)
    where = out / "estimator"
    model.save(where, data={**data_provenance(cfg.learner), "episodes": b.estimator_episodes})
    rep = model.report
    return {"path": str(where), "trained_here": True, "episodes": b.estimator_episodes,
            "wall_s": time.perf_counter() - start, **({} if rep is None else vars(rep))}


def _dicmap_cfg(cfg: RunConfig, b: Budget, beta: float, nominal: int, leads: tuple[float, ...] | None,
                workers: int, backend: str) -> RunConfig:
    d = cfg.dicmap
    d = replace(d, nominal_episodes=nominal, num_probe_workers=workers, probe_backend=backend,
                posterior_draws=b.posterior_draws, readability_folds=b.readability_folds,
                branch_leads_s=leads if leads is not None else d.branch_leads_s,
                defer_leads_s=b.defer_leads if b.defer_leads is not None else d.defer_leads_s)
    env = replace(cfg.env, launch=replace(cfg.env.launch, beta=float(beta)))
    return replace(cfg, dicmap=d, env=env)


def _run_dicmap(cfg: RunConfig, fig_dir: Path | None, t0: float) -> dict[str, Any]:
    from analysis.dicmap import Status, report_json, run_dicmap

    status = Status(cfg.logging.progress_every_s)
    result = run_dicmap(cfg, status=status)
    data = report_json(result)
    if fig_dir is not None:
        from analysis.dicmap_figures import write_figures

        fig_dir.mkdir(parents=True, exist_ok=True)
        data["figures"] = [str(p.name) for p in write_figures(result, cfg.dicmap.eta, fig_dir)]
    _status(f"DIC-Map at beta {cfg.env.launch.beta:g}: {data['run']['rollouts']} rollouts in "
            f"{data['run']['wall_s']:.0f} s, status {data['status']}", t0)
    return data


#: Seed blocks of the protocols (episode i of a protocol plays seed 1e6 (seed + 1) + 1e4 block + i).
_BLOCKS = {"readability": 0, "A/nominal": 1, "A/feint": 2, "D/nominal": 3, "D/feint": 4, "A/reactive": 5,
           "D/reactive": 6, "F/reactive": 7, "replay/0.9": 8, "replay/1": 9, "early/feint": 10,
           "E/reactive": 11}


def _jobs(protocol: str, n: int, initiator: str, responder: str, beta: float, seed: int,
          estimator: str = "base", keep: bool = False) -> list:
    from actors.matches import MatchJob

    block = _BLOCKS.get(protocol, 20 + sum(map(ord, protocol)) % 80)
    base = 1_000_000 * (seed + 1) + 10_000 * block
    return [MatchJob(protocol, i, base + i, initiator, responder, beta, estimator=estimator, keep_histories=keep)
            for i in range(n)]


def _match_jobs(b: Budget, seed: int) -> list:
    jobs = []
    for resp, init in CELLS:
        jobs += _jobs(f"{resp}/{init}", b.match_episodes, init, resp, 0.8, seed, "dagger" if resp == "F" else "base")
    for beta in b.betas:
        if abs(beta - 0.8) > 1e-9:
            jobs += _jobs(f"replay/{beta:g}", b.replay_episodes, "nominal", "D", beta, seed)
    return jobs


def _dagger(cfg: RunConfig, b: Budget, base: str, out: Path, workers: int, backend: str, t0: float
            ) -> tuple[dict[str, Any], list]:
    """The readability episodes (nominal vs deferring keeper) and the DAgger rounds of responder F's estimator:
    round 1 plays the reactive initiator against A (base estimator), round r > 1 against F with the estimator
    of round r − 1; each round retrains on the aggregate of the readability histories and every round so far.
    Returns the DAgger summary (``dir`` None when too few episodes ended in a region) and the readability
    records."""
    from actors.matches import dagger_data
    from learners.estimator import train_estimator

    jobs = _jobs("readability", b.readability_episodes, "nominal", "defer", 0.8, cfg.seed, keep=True)
    jobs += _jobs("dagger/1", b.dagger_episodes, "reactive", "A", 0.8, cfg.seed, keep=True)
    records = _run_matches(cfg, {"base": base}, jobs, workers, backend, t0)
    readability = [r for r in records if r.protocol == "readability"]
    pool = list(records)
    info: dict[str, Any] = {"dir": None, "rounds": []}
    current = None
    lc = replace(cfg.learner, estimator_epochs=b.estimator_epochs)
    k = cfg.env.pitch.num_regions
    for rnd in range(1, b.dagger_rounds + 1):
        if rnd > 1:
            assert current is not None
            more = _jobs(f"dagger/{rnd}", b.dagger_episodes, "reactive", "F", 0.8, cfg.seed, "dagger", keep=True)
            pool += _run_matches(cfg, {"base": base, "dagger": current}, more, workers, backend, t0)
        data = dagger_data(pool, k)
        if data is None:
            info["why"] = f"round {rnd}: fewer than two episodes ended in an aim region"
            break
        model = train_estimator(data.histories, data.labels, lc, num_sides=k, seed=cfg.seed + rnd,
                                groups=data.groups, crossings=data.crossings)
        current = str(model.save(out / f"estimator_dagger_{rnd}", data={"source": "dagger", "round": rnd}))
        rep = model.report
        info["rounds"].append({"round": rnd, "dir": current, "samples": int(len(data.labels)),
                               "episodes": int(len(np.unique(data.groups))),
                               "val_accuracy": None if rep is None else rep.val_accuracy,
                               "lateral_val_mae": None if rep is None else rep.lateral_val_mae,
                               "train_accuracy": None if rep is None else rep.train_accuracy})
        _status(f"DAgger round {rnd}: {len(data.labels)} histories, validation accuracy "
                f"{rep.val_accuracy if rep else float('nan'):.3f}", t0)
    info["dir"] = current
    info["records"] = {p: [_record_json(r) for r in pool if r.protocol == p]
                       for p in sorted({r.protocol for r in pool} - {"readability"})}
    return info, readability


def _run_matches(cfg: RunConfig, estimators: dict[str, str], jobs: list, workers: int, backend: str,
                 t0: float, initiators: dict[str, Any] | None = None) -> list:
    from actors.matches import MatchWorker
    from actors.workers import WorkerGroup, WorkerSpec

    if not jobs:
        return []
    size = max(1, min(4, math.ceil(len(jobs) / (3 * workers))))
    batches = [jobs[i:i + size] for i in range(0, len(jobs), size)]
    group = WorkerGroup(WorkerSpec(MatchWorker, (cfg.env, estimators, initiators)), min(workers, len(batches)),
                        backend)
    last = [0.0]

    def progress(done: int, total: int) -> None:
        now = time.perf_counter()
        if done == total or now - last[0] >= cfg.logging.progress_every_s:
            last[0] = now
            _status(f"matches: {done}/{total} batches", t0)

    try:
        out = group.map("run_batch", batches, progress=progress)
    finally:
        group.close()
    records = [r for batch in out for r in batch]
    if len(records) != len(jobs):
        raise RuntimeError(f"{len(jobs) - len(records)} matches were lost")
    return records


# ===================================================================================== assembling
def _results(ns: argparse.Namespace, argv: Sequence[str], b: Budget, cfg: RunConfig, est: dict[str, Any],
             probe: dict[str, Any], beta_maps: dict[float, dict[str, Any]], records: list,
             phases: dict[str, dict[str, float]], workers: int, backend: str, wall_s: float) -> dict[str, Any]:
    k = cfg.env.pitch.num_regions
    by: dict[str, list] = {}
    for r in records:
        by.setdefault(r.protocol, []).append(r)
    curve = rr.accuracy_vs_lead(by.get("readability", []), k)
    tau_c = probe.get("t_c_lead_s", {}).get("value")
    latency = cfg.env.timing.initiator_delay_s
    probe_sum = rr.probe_summary(probe, curve)
    replay = {0.8: by.get("D/nominal", [])}
    for beta in b.betas:
        if abs(beta - 0.8) > 1e-9:
            replay[beta] = by.get(f"replay/{beta:g}", [])
    beta_rows = rr.beta_table(b.betas, beta_maps, replay, tau_c, latency)
    responders = {f"{resp}/{init}": rr.responder_summary(by.get(f"{resp}/{init}", []), k) for resp, init in CELLS}
    for key, row in responders.items():
        row["mean_commit_lead_s"] = rr.mean_commit_lead(by.get(key, []))
    feint = rr.feint_comparison(by.get("D/feint", []), by.get("early/feint", []))
    coverage_counts = [rr.deferral_coverage(replay[beta]) for beta in b.betas]
    checks = {"a_readable_before_commitment": rr.check_readable(curve, tau_c),
              "b_beta_lowers_coverage": rr.check_beta(b.betas, coverage_counts),
              "c_estimator_vs_deferral": rr.check_estimator_vs_deferral(responders)}
    paper = BUDGETS["paper"]
    paper_units = {"estimator": paper.estimator_episodes, "probe": paper.probe_nominal,
                   "beta_timing": paper.beta_nominal * (len(paper.betas) - 1),
                   "dagger": paper.readability_episodes + paper.dagger_episodes * paper.dagger_rounds,
                   "matches": len(CELLS) * paper.match_episodes + paper.replay_episodes * (len(paper.betas) - 1)}
    cmd = "python -m analysis.reproduce " + " ".join(shlex.quote(a) for a in argv)
    machine = host()                        # the same record league.run's summary.json and the benchmarks carry
    results = {
        "run": {"budget": b.name, "command": cmd, "commit": ns.commit, "wall_s": wall_s, "workers": workers,
                "backend": backend, "machine": f"{platform.node()}: {machine['machine']} ({machine['cpu_count']} CPUs)",
                "host": machine, "config": ns.config,
                "seed": cfg.seed, "phases": phases},
        "estimator": est, "probe": probe_sum,
        "readability": {"bins": [{"lo": x.lo, "hi": x.hi, "lead_s": x.lead, "accuracy": rr.count_json(x.count),
                                  "confidence": x.confidence} for x in curve], "readable_lead_s": rr.readable_lead(curve),
                        "episodes": len(by.get("readability", []))},
        "beta_replay": beta_rows, "responders": responders, "feint": feint, "checks": checks,
        "cost": rr.core_hours(phases, paper_units, workers), "paper": rr.PAPER,
        "not_built": list(rr.NOT_BUILT),
        "dicmap": {f"{beta:g}": m for beta, m in sorted(beta_maps.items())},
    }
    results["reactive"] = {name: rx.reactive_extras(by[f"{name}/reactive"], k) for name in REACTIVE
                           if by.get(f"{name}/reactive")}
    results["sentences"] = rr.differences(results)
    return results


# ========================================================================================== main
def _write(path: Path, text: str) -> None:
    """Replace ``path`` with ``text`` atomically: a write cut short (a full disk, a kill) leaves the finished
    run's results.json and report.md as they were, not half-written."""
    atomic_write(path, text.encode("utf-8"))


def _check_out(out: Path, force: bool) -> str | None:
    if out.exists() and not out.is_dir():
        return f"--out {out} exists and is not a directory"
    if out.is_dir() and any(out.iterdir()) and not force:
        return f"--out {out} is not empty; pass --force to write into it"
    return None


def _connect_ray(address: str, workers: int) -> str | None:
    try:
        import ray
    except ImportError:
        return "--backend ray needs the ray package"
    from actors.workers import ray_runtime_env

    if ray.is_initialized():
        return None
    try:
        ray.init(address=address, runtime_env=ray_runtime_env(), log_to_driver=False, configure_logging=False)
    except (ConnectionError, RuntimeError, ValueError) as err:
        return (f"no Ray cluster reachable at {address!r} ({type(err).__name__}); start one "
                "(configs/cluster/ray-cluster.yaml) or pass --backend process")
    free = ray.available_resources().get("CPU", 0.0)
    if free < workers:
        ray.shutdown()
        return (f"the Ray cluster at {address!r} has {free:g} free CPUs and this run wants {workers} workers; "
                "pass --workers N or use a larger cluster")
    return None


def rerender(directory: Path) -> int:
    """Re-render ``report.md`` and the figures of a finished run from its ``results.json`` (no simulation;
    the numbers are unchanged, the report names the commit that rendered it)."""
    path = directory / "results.json"
    try:
        results = json.loads(path.read_text())
    except (OSError, ValueError) as err:
        print(f"error: cannot read {path} ({err})", file=sys.stderr)
        return 2
    from analysis.repro_figures import write_figures

    results["run"]["rendered_by"] = _commit()
    results["sentences"] = rr.differences(results)
    results["figures"] = [str(p.relative_to(directory)) for p in write_figures(results, directory / "figures")]
    _write(path, json.dumps(results, indent=2) + "\n")
    _write(directory / "report.md", rr.render_markdown(results))
    print(f"rendered {directory / 'report.md'}")
    return 0


def not_built(results: dict[str, Any]) -> list[str]:
    """What this code does not build, less what the results already hold (the stored list may be older than
    the code that re-renders it)."""
    done = set()
    if "v2" in (results.get("league_table_ii") or {}).get("runs", {}):
        done.add(rr.V2_NOT_RUN)
    if results.get("league_protocols"):
        done.add(rr.LEAGUE_NOT_RUN)
    return [x for x in rr.NOT_BUILT if x not in done]


def league_table(directory: Path, runs: Sequence[str], draws: int = 100_000, seed: int = 0) -> int:
    """Add Table II from league runs' own traces (``v1`` = the first run, ``v2`` = the second) to a finished
    report's ``results.json``, draw its posterior panels, and re-render (no simulation)."""
    from analysis.dicmap import posterior_draws
    from analysis.dicmap_figures import _posterior_figure
    from analysis.league_traces import pooled_cells, read_trace_rows, table_ii
    from analysis.reduced_game import run_json
    from analysis.stats import Count

    path = directory / "results.json"
    if not path.is_file():
        print(f"error: {path} not found (run the reproduction first)", file=sys.stderr)
        return 2
    try:
        cells = [pooled_cells(read_trace_rows(d), name=str(d)) for d in runs]
        res = table_ii(cells, draws=draws, seed=seed)
    except ValueError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    results = json.loads(path.read_text())
    table: dict[str, Any] = {"p1": f"{res.p1.k}/{res.p1.n}", "p2": f"{res.p2.k}/{res.p2.n}", "draws": draws,
                             "seed": seed, "runs": {}}
    for label, c, run in zip(("v1", "v2"), cells, (res.run_a, res.run_b), strict=False):
        table["runs"][label] = {"dir": c.name, "iterations": c.iterations, "episodes": c.episodes,
                                "pC": f"{c.pc[0]}/{c.pc[1]}", "m": c.m, "m_from": c.m_from, **run_json(run)}
    if res.compare is not None:
        table["compare"] = {"p_pc_lower": res.compare.p_pc_lower, "p_mu_lower": res.compare.p_mu_lower,
                            "p_gain_higher": res.compare.p_gain_higher}
    table["sentence"] = rr.league_table_sentence(table)
    fig_dir = directory / "figures" / "league"
    fig_dir.mkdir(parents=True, exist_ok=True)
    draws_a = posterior_draws(res.p1, res.p2, Count(*cells[0].pc), cells[0].m, res.k, min(draws, 20_000), seed)
    table["figure"] = str(_posterior_figure(draws_a, cells[0].m, res.k, fig_dir).relative_to(directory))
    results["league_table_ii"] = table
    # what this code does not build (the stored list may be older than the code that re-renders it)
    results["not_built"] = not_built(results)
    _write(path, json.dumps(results, indent=2) + "\n")
    return rerender(directory)


#: Scripted responders the league shooter plays in ``--league-protocols`` (F reads the report's DAgger estimator,
#: the others the run's frozen one).
LEAGUE_SHOOTER_VS = ("A", "D", "E", "F")


def _league_cells(cfg: RunConfig, pool: Any, shooter: Any, run: str, episodes: int, workers: int,
                  lp: dict[str, Any], t0: float, dagger: str | None = None) -> None:
    """Play the cells of :func:`league_protocols` into ``lp["keeper"]`` and ``lp["shooter"]``."""
    from actors.env import CRITIC_STATE_DIM
    from league.evaluate import evaluate
    from league.workers import make_rollout_group
    from learners.model import policy_spec

    group = make_rollout_group(cfg, local=True)
    try:
        for ini in ("nominal", "feint", "reactive"):
            ns = argparse.Namespace(run_dir=run, responder="latest", initiator=ini, episodes=episodes, seed=0)
            lp["keeper"][ini] = evaluate(cfg, pool, group, ns)
            _status(f"league keeper vs {ini}: save rate {lp['keeper'][ini]['save_rate']['value']:.3f}", t0)
    finally:
        group.close()
    spec = policy_spec("initiator", tuple(shooter.info.obs_shape), cfg.env, cfg.learner, CRITIC_STATE_DIM)
    learned = {"league": (spec.to_json(), dict(shooter.weights))}
    played = [resp for resp in LEAGUE_SHOOTER_VS if resp != "F" or dagger]
    jobs = [j for resp in played
            for j in _jobs(f"league/{resp}", episodes, "league", resp, cfg.env.launch.beta, cfg.seed,
                           "dagger" if resp == "F" else "base")]
    estimators = {"base": cfg.env.estimator, **({"dagger": dagger} if dagger else {})}
    records = _run_matches(cfg, estimators, jobs, workers, "process", t0, learned)
    k = cfg.env.pitch.num_regions
    for resp in played:
        lp["shooter"][resp] = rr.responder_summary([m for m in records if m.responder == resp], k)
        _status(f"league shooter vs {resp}: keeper save rate {lp['shooter'][resp]['save']['value']:.3f}", t0)


def league_protocols(directory: Path, run: str, episodes: int = 40, workers: int = 2) -> int:
    """Add a league run's newest keeper and shooter under the report's protocols to a finished report's
    ``results.json`` and re-render: the keeper against the nominal, feint and reactive initiators (the
    league's own evaluation, :func:`league.evaluate.evaluate`), the shooter against responders
    :data:`LEAGUE_SHOOTER_VS` reading the run's frozen estimator (:class:`actors.matches.MatchWorker`), at the
    run's β."""
    from league.pool import PoolError
    from league.run import RunError, open_run

    path = directory / "results.json"
    if not path.is_file():
        print(f"error: {path} not found (run the reproduction first)", file=sys.stderr)
        return 2
    if episodes < 1:
        print("error: --league-protocols EPISODES must be >= 1", file=sys.stderr)
        return 2
    try:
        cfg, pool = open_run(Path(run))
        shooter = pool.get("initiator", pool.latest("initiator").member_id)
    except (RunError, PoolError, ConfigError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    if not cfg.env.estimator:
        print(f"error: {run}: the run has no frozen estimator (env.estimator) for the scripted responders",
              file=sys.stderr)
        return 2
    t0 = time.perf_counter()
    results = json.loads(path.read_text())
    lp: dict[str, Any] = {"run": str(run), "episodes": episodes, "beta": cfg.env.launch.beta,
                          "responder_member": pool.latest("responder").member_id,
                          "initiator_member": shooter.info.member_id, "keeper": {}, "shooter": {}}
    dagger = (results.get("dagger") or {}).get("dir")
    if not (dagger and Path(dagger).is_dir()):
        lp["not_played"] = {"F": f"the report's DAgger estimator ({dagger or 'none trained'}) is not on this machine"}
        _status(f"league shooter vs F not played: {lp['not_played']['F']}", t0)
        dagger = None
    try:
        _league_cells(cfg, pool, shooter, run, episodes, workers, lp, t0, dagger)
    except (ValueError, PoolError) as err:       # a feint against skills that never kick, a layout mismatch
        print(f"error: {err}", file=sys.stderr)
        return 2
    lp["wall_s"] = time.perf_counter() - t0
    results["league_protocols"] = lp
    results["not_built"] = not_built(results)
    _write(path, json.dumps(results, indent=2, default=_json_default) + "\n")
    return rerender(directory)


def main(argv: Sequence[str] | None = None) -> int:
    """CLI entry point (module docstring); returns the exit code."""
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv[:1] == ["--league-protocols"]:
        if not 3 <= len(argv) <= 4 or (len(argv) == 4 and not argv[3].isdigit()):
            print("error: --league-protocols takes a report directory, a league run directory and optionally "
                  "a number of episodes per cell", file=sys.stderr)
            return 2
        return league_protocols(Path(argv[1]), argv[2], int(argv[3]) if len(argv) == 4 else 40)
    if argv[:1] == ["--league-table"]:
        if not 3 <= len(argv) <= 4:
            print("error: --league-table takes a report directory and one or two league run directories",
                  file=sys.stderr)
            return 2
        return league_table(Path(argv[1]), argv[2:])
    if argv[:1] == ["--rerender"]:
        if len(argv) != 2:
            print("error: --rerender takes one run directory", file=sys.stderr)
            return 2
        return rerender(Path(argv[1]))
    t0 = time.perf_counter()
    try:
        ns = _parse(argv)
        cfg = load(RunConfig, ns.config, list(ns.overrides))
    except UsageError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    except ConfigError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    b = BUDGETS[ns.budget]
    ns.commit = _commit()                 # the code this run starts from
    workers, backend = ns.workers or b.workers, ns.backend or b.backend
    out = Path(ns.out)
    problem = _check_out(out, ns.force)
    if problem is None and backend == "ray":
        problem = _connect_ray(ns.ray_address, workers)
    if problem:
        print(f"error: {problem}", file=sys.stderr)
        return 2
    (out / "figures").mkdir(parents=True, exist_ok=True)
    dump(cfg, out / "config.yaml")
    phases: dict[str, dict[str, float]] = {}

    def timed(name: str, units: float, fn, *args):
        start = time.perf_counter()
        value = fn(*args)
        phases[name] = {"wall_s": time.perf_counter() - start, "units": float(units)}
        return value

    _status(f"budget {b.name}: {workers} {backend} worker(s)", t0)
    est_path = ns.estimator if ns.estimator is not None else cfg.env.estimator
    est = _estimator(cfg, b, est_path, out, t0)
    if est.get("trained_here"):
        phases["estimator"] = {"wall_s": est["wall_s"], "units": float(b.estimator_episodes)}
    _status(f"estimator {est['path']} (validation accuracy {est.get('val_accuracy', float('nan')):.3f})", t0)
    probe = timed("probe", b.probe_nominal, _run_dicmap,
                  _dicmap_cfg(cfg, b, 0.8, b.probe_nominal, b.branch_leads, workers, backend),
                  out / "figures" / "dicmap", t0)
    beta_maps = {0.8: probe}
    start = time.perf_counter()
    for beta in b.betas:
        if abs(beta - 0.8) > 1e-9:
            beta_maps[beta] = _run_dicmap(_dicmap_cfg(cfg, b, beta, b.beta_nominal, b.beta_branch_leads, workers,
                                                      backend), None, t0)
    phases["beta_timing"] = {"wall_s": time.perf_counter() - start,
                             "units": float(b.beta_nominal * (len(b.betas) - 1))}
    n_dagger = b.readability_episodes + b.dagger_episodes * b.dagger_rounds
    dagger, readability = timed("dagger", n_dagger, _dagger, cfg, b, est["path"], out, workers, backend, t0)
    jobs = _match_jobs(b, cfg.seed)
    if dagger["dir"] is None:
        jobs = [j for j in jobs if j.estimator != "dagger"]
    estimators = {"base": est["path"], **({"dagger": dagger["dir"]} if dagger["dir"] else {})}
    _status(f"matches: {len(jobs)} episodes", t0)
    records = readability + timed("matches", len(jobs), _run_matches, cfg, estimators, jobs, workers, backend, t0)
    results = _results(ns, argv, b, cfg, est, probe, beta_maps, records, phases, workers, backend,
                       time.perf_counter() - t0)
    results["dagger"] = dagger
    from analysis.repro_figures import write_figures

    results["figures"] = [str(p.relative_to(out)) for p in write_figures(results, out / "figures")]
    _write(out / "results.json", json.dumps(results, indent=2, default=_json_default) + "\n")
    _write(out / "matches.jsonl", "".join(json.dumps(_record_json(r)) + "\n" for r in records))
    _write(out / "report.md", rr.render_markdown(results))
    _status(f"wrote {out / 'report.md'}, {out / 'results.json'} and {len(results['figures'])} figures", t0)
    for name, c in results["checks"].items():
        print(f"{name}: {c['status']}")
    return 0


def _json_default(v: Any) -> Any:
    if hasattr(v, "item"):
        return v.item()
    raise TypeError(f"not JSON serialisable: {type(v).__name__}")


def _record_json(r: Any) -> dict[str, Any]:
    d = {k: getattr(r, k) for k in r.__dataclass_fields__ if k != "histories"}
    return {k: (None if isinstance(v, float) and not math.isfinite(v) else v) for k, v in d.items()}


if __name__ == "__main__":
    raise SystemExit(run_cli("python -m analysis.reproduce", main))
