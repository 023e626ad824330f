"""League throughput: env steps/s local vs Ray (one worker), two Ray workers vs one, learner samples/s,
and the share of an iteration's wall time the learner waits for data.

    python benchmarks/league_throughput.py [--episodes N] [--skills reference|hold]

Prints one JSON object. All rates are measured in this one process, side by side, on the same requests:
``local_steps_per_s`` (LocalWorkerGroup, 1 worker), ``ray1_steps_per_s`` (RayWorkerGroup, 1 actor),
``ray2_steps_per_s`` (2 actors, one request each; every mode runs the same two requests), ``ratio_ray1_local`` (goal ≥ 0.95),
``ratio_ray2_ray1`` (goal ≥ 1.8 on 2 cores), ``learner_samples_per_s`` (PPO update on the collected batch),
``learner_wait_share`` = collect time / (collect + update) of one synchronous iteration.
"""

from __future__ import annotations

import argparse
import json
import os
import time

os.environ.setdefault("RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER", "0")     # keep Ray on loopback

from actors.rollout import CollectRequest, Opponent  # noqa: E402
from configs.loader import load  # noqa: E402
from configs.schema import RunConfig  # noqa: E402
from league.run import policy_specs  # noqa: E402
from league.workers import LocalWorkerGroup, RayWorkerGroup  # noqa: E402
from learners.ppo import PPOLearner  # noqa: E402
from learners.storage import TrajectoryBatch  # noqa: E402


def requests(cfg: RunConfig, episodes: int, n: int, seed0: int) -> list[CollectRequest]:
    specs = policy_specs(cfg)
    learners = {r: PPOLearner(specs[r], cfg.learner, total_updates=10, seed=i) for i, r in enumerate(specs)}
    opp = Opponent(0, 1.0, learners["responder"].weights())
    return [CollectRequest("initiator", episodes, seed0 + i, learners["initiator"].weights(), (opp,))
            for i in range(n)]


def rate(group, reqs) -> tuple[float, list]:
    t0 = time.perf_counter()
    chunks = group.collect(reqs)
    wall = time.perf_counter() - t0
    return sum(c.sim_steps for c in chunks) / wall, chunks


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--episodes", type=int, default=6)
    ap.add_argument("--skills", default="reference", choices=["reference", "hold"])
    args = ap.parse_args()
    over = [f"env.skills.shooter={args.skills}", f"env.skills.keeper={args.skills}", "workers.envs_per_worker=1",
            "env.estimator="]
    cfg1 = load(RunConfig, overrides=[*over, "workers.num_workers=1"])
    cfg2 = load(RunConfig, overrides=[*over, "workers.num_workers=2"])
    import ray

    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False, _node_ip_address="127.0.0.1")
    try:
        local = LocalWorkerGroup(cfg1)
        reqs = requests(cfg1, args.episodes, 2, 0)
        local.collect(requests(cfg1, 1, 1, 999))                        # warm-up (imports, first env)
        r_local, chunks = rate(local, reqs)                             # the same two requests everywhere
        ray1 = RayWorkerGroup(cfg1)                                     # 1 actor, 1 CPU
        ray1.collect(requests(cfg1, 1, 1, 999))
        r_ray1, _ = rate(ray1, reqs)                                    # one after the other on one actor
        ray1.close()
        ray2 = RayWorkerGroup(cfg2)                                     # 2 actors, 1 CPU each
        ray2.collect(requests(cfg1, 1, 2, 999))
        r_ray2, _ = rate(ray2, reqs)
        ray2.close()
        r_local_b, _ = rate(local, reqs)                            # local again: bracket the Ray runs
        r_local = (r_local + r_local_b) / 2
        learner = PPOLearner(policy_specs(cfg1)["initiator"], cfg1.learner, total_updates=10, seed=0)
        batch = TrajectoryBatch.concatenate([c.batch for c in chunks])
        t0 = time.perf_counter()
        learner.update(batch)
        update_s = time.perf_counter() - t0
        collect_s = chunks[0].wall_s
    finally:
        ray.shutdown()
    print(json.dumps({
        "benchmark": "league_throughput", "skills": args.skills, "episodes_per_request": args.episodes,
        "local_steps_per_s": round(r_local, 1), "ray1_steps_per_s": round(r_ray1, 1),
        "ray2_steps_per_s": round(r_ray2, 1), "ratio_ray1_local": round(r_ray1 / r_local, 3),
        "ratio_ray2_ray1": round(r_ray2 / r_ray1, 3),
        "learner_samples_per_s": round(len(batch) * cfg1.learner.epochs / update_s, 1),
        "learner_batch": len(batch), "learner_wait_share": round(collect_s / (collect_s + update_s), 3),
        "goals": {"ratio_ray1_local": 0.95, "ratio_ray2_ray1": 1.8},
    }))


if __name__ == "__main__":
    main()
