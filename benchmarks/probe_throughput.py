"""Branch-rollout throughput of the DIC-Map probe: one vs two workers, and against a naive stepping loop.

    python benchmarks/probe_throughput.py [--episodes N] [--skills hold|reference] [--backend process|ray]
                                          [--repeats R]

Prints one JSON object. Everything is measured in this run, interleaved, on the same branch jobs (every
stored lead of ``--episodes`` nominal episodes × every region centre):

* ``naive_per_s`` — a plain Python loop per branch: build a fresh ``PenaltyEnv``, reset with the episode's
  seed, replay the nominal commands up to the branch decision, then continue with the branch command;
* ``serial_per_s`` — one in-process :class:`actors.probe.ProbeWorker` restoring snapshots on a reused env;
* ``one_worker_per_s`` / ``two_workers_per_s`` — :class:`actors.probe.ProbePool` with 1 and 2 workers of
  ``--backend`` (spawned processes or Ray actors), started before timing;
* ratios ``two_vs_one`` (goal >= 1.8) and ``serial_vs_naive``; ``naive_matches`` checks that the naive
  replay ends in the same physical state (digest) as the snapshot branch, ``pools_match`` that the pools
  return exactly the in-process outcomes.

With ``--skills hold`` the shooter holds its stance and the kick is scripted (``dicmap.kick: scripted``).
"""

from __future__ import annotations

import argparse
import json
import os
import time

import numpy as np

from actors.env import PenaltyEnv
from actors.probe import (
    BranchJob,
    BranchOutcome,
    NominalJob,
    Plan,
    ProbePool,
    ProbeWorker,
    ScriptedKick,
    probe_plan,
    state_digest,
    step_decision,
)
from common.cli import OneLineParser
from configs.loader import load
from configs.schema import RunConfig
from swbc.core import ShooterCommand

LEADS = (0.6, 0.5, 0.4, 0.3, 0.2, 0.1)


def _config(skills: str) -> RunConfig:
    over = [f"env.skills.shooter={skills}", f"env.skills.keeper={skills}"]
    if skills == "hold":
        over += ["dicmap.kick=scripted", "env.timing.max_episode_s=2.5"]
    return load(RunConfig, overrides=over)


def _jobs(cfg: RunConfig, worker: ProbeWorker, episodes: int) -> tuple[list[BranchJob], list[tuple]]:
    """Branch jobs and, per job, what the naive loop needs: (seed, region, decision, target)."""
    centers = cfg.env.pitch.region_centers
    jobs, naive = [], []
    probe = probe_plan(cfg.dicmap)
    for e in range(episodes):
        ep = worker.run(NominalJob(e, 1000 + e, e % len(centers), before_leads=LEADS))
        for lead in LEADS:
            st = ep.before(lead)
            if st is None:
                continue
            for y in centers:
                jobs.append(BranchJob(len(jobs), st.snapshot, Plan.constant(ShooterCommand(y)), probe))
                naive.append((ep.seed, ep.region, st.decision, y))
    return jobs, naive


def naive_branch(cfg: RunConfig, seed: int, region: int, decision: int, target: float) -> str:
    """Plain loop: fresh env, reset, replay the nominal commands to ``decision``, continue with ``target``."""
    env = PenaltyEnv(cfg.env)
    kick = ScriptedKick.from_config(cfg.env, cfg.dicmap)
    env.reset(seed=seed)
    nominal = ShooterCommand(cfg.env.pitch.region_centers[region])
    branch = ShooterCommand(target)
    keeper = probe_plan(cfg.dicmap).at(0.0)
    while env.agents:
        step_decision(env, nominal if env.state.decision < decision else branch, keeper, kick)  # type: ignore[arg-type]
    return state_digest(env)


def _rate(n: int, seconds: float) -> float:
    return n / max(seconds, 1e-9)


def measure(episodes: int = 4, skills: str = "hold", backend: str = "process", repeats: int = 3) -> dict[str, object]:
    """Everything this script reports, as a dict (``python -m benchmarks`` calls this)."""
    args = argparse.Namespace(episodes=episodes, skills=skills, backend=backend, repeats=repeats)
    cfg = _config(args.skills)
    worker = ProbeWorker(cfg.env, cfg.dicmap)
    jobs, naive = _jobs(cfg, worker, args.episodes)
    if args.backend == "ray":
        import ray

        ray.init(address="local", num_cpus=3, include_dashboard=False, log_to_driver=False,
                 _node_ip_address="127.0.0.1", configure_logging=False)    # room for both pools' actors
    pools = {n: ProbePool(cfg.env, cfg.dicmap, workers=n, backend=args.backend) for n in (1, 2)}
    rates: dict[str, list[float]] = {"naive": [], "serial": [], "one": [], "two": []}
    naive_ok = pools_ok = True
    try:
        for _ in range(args.repeats):
            t0 = time.perf_counter()
            digests = [naive_branch(cfg, *spec) for spec in naive]
            rates["naive"].append(_rate(len(naive), time.perf_counter() - t0))
            t0 = time.perf_counter()
            ref: list[BranchOutcome] = [worker.run(j) for j in jobs]
            rates["serial"].append(_rate(len(jobs), time.perf_counter() - t0))
            naive_ok &= digests == [o.digest for o in ref]
            for n, key in ((1, "one"), (2, "two")):
                t0 = time.perf_counter()
                out = pools[n].map(jobs)
                rates[key].append(_rate(len(jobs), time.perf_counter() - t0))
                pools_ok &= out == ref
    finally:
        for p in pools.values():
            p.close()
        if args.backend == "ray":
            import ray

            ray.shutdown()
    med = {k: float(np.median(v)) for k, v in rates.items()}
    return {
        "benchmark": "probe_throughput", "skills": args.skills, "backend": args.backend, "cpus": os.cpu_count(),
        "branches": len(jobs), "repeats": args.repeats,
        "naive_per_s": round(med["naive"], 2), "serial_per_s": round(med["serial"], 2),
        "one_worker_per_s": round(med["one"], 2), "two_workers_per_s": round(med["two"], 2),
        "two_vs_one": round(med["two"] / med["one"], 3), "serial_vs_naive": round(med["serial"] / med["naive"], 3),
        "naive_matches": bool(naive_ok), "pools_match": bool(pools_ok), "goal_two_vs_one": 1.8,
        "load_avg_1m": round(os.getloadavg()[0], 2),
    }


def main() -> None:
    ap = OneLineParser(prog="python benchmarks/probe_throughput.py")
    ap.add_argument("--episodes", type=int, default=4, help="nominal episodes to branch from")
    ap.add_argument("--skills", default="hold", choices=["hold", "reference"])
    ap.add_argument("--backend", default="process", choices=["process", "ray"])
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    print(json.dumps(measure(args.episodes, args.skills, args.backend, args.repeats)))


if __name__ == "__main__":
    main()
