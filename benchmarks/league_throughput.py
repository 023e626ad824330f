"""League throughput: env steps/s in-process vs Ray (one worker), two Ray workers vs one, learner samples/s,
and one whole training iteration (both roles) with the learners in the driver vs as Ray actors.

    python benchmarks/league_throughput.py [--episodes N] [--skills reference|hold]

Prints one JSON object. All rates are measured in this one process, side by side, on the same requests:
``local_steps_per_s`` (serial WorkerGroup, 1 worker), ``ray1_steps_per_s`` (Ray, 1 actor), ``ray2_steps_per_s``
(2 actors; every mode runs the same two requests), ``ratio_ray1_local`` (goal ≥ 0.95), ``ratio_ray2_ray1``
(goal ≥ 1.8 on 2 cores), ``learner_samples_per_s`` (PPO update on the collected batch), and for
:func:`league.trainer.train_iteration` with 2 Ray workers: ``iteration_s`` and ``update_s`` per placement
(``driver``: both updates in this process, one after the other, on batches fetched here; ``actor``: one
learner actor per role, batches fetched by the learners from the object store, both updates at once),
``learner_wait_share`` = collect / (collect + update) and ``ratio_update_driver_actor``.
"""

from __future__ import annotations

import json
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER", "0")     # keep Ray on loopback
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))       # this checkout, not another install

from actors.rollout import CollectRequest, Mixture, PolicyRef  # noqa: E402
from actors.workers import Stored  # noqa: E402
from common.cli import OneLineParser  # noqa: E402
from configs.loader import load  # noqa: E402
from configs.schema import RunConfig  # noqa: E402
from league.learner_host import make_learner  # noqa: E402
from league.run import policy_specs  # noqa: E402
from league.trainer import train_iteration  # noqa: E402
from league.workers import make_rollout_group  # noqa: E402
from learners.ppo import PPOLearner  # noqa: E402
from learners.storage import TrajectoryBatch  # noqa: E402


def requests(cfg: RunConfig, episodes: int, n: int, seed0: int) -> list[CollectRequest]:
    specs = policy_specs(cfg)
    learners = {r: PPOLearner(specs[r], cfg.learner, total_updates=10, seed=i) for i, r in enumerate(specs)}
    live = PolicyRef("initiator", -1, 0, Stored(value=learners["initiator"].weights()), learner="bench")
    opp = Mixture.of(PolicyRef("responder", 0, 0, Stored(value=learners["responder"].weights())))
    return [CollectRequest("initiator", episodes, seed0 + i, live, opp) for i in range(n)]


def rate(group, reqs) -> tuple[float, list]:
    t0 = time.perf_counter()
    out = group.map("collect", reqs)
    wall = time.perf_counter() - t0
    return sum(head.sim_steps for head, _ in out) / wall, out


def iteration(cfg: RunConfig, group, remote: bool, episodes: int) -> dict[str, float]:
    """One train_iteration of both roles (after a warm-up one); seconds of collection and of the updates."""
    specs = policy_specs(cfg)
    learners = {r: make_learner(specs[r], cfg.learner.for_role(r), 10, i, remote) for i, r in enumerate(specs)}
    opp = {r: Mixture.of(PolicyRef(o, 0, 0, learners[o].call("weights"), learner="frozen"))
           for r, o in (("initiator", "responder"), ("responder", "initiator"))}
    try:
        train_iteration(group, learners, opp, 2, (0, 0))                    # warm-up
        t0 = time.perf_counter()
        _, collect_s = train_iteration(group, learners, opp, episodes, (0, 1))
        wall = time.perf_counter() - t0
    finally:
        for h in learners.values():
            h.close()
    return {"iteration_s": wall, "collect_s": collect_s, "update_s": wall - collect_s}


def measure(episodes: int, skills: str = "reference", placements_too: bool = True,
            on_group=None) -> dict[str, object]:
    """Everything this script reports, as a dict (``python -m benchmarks`` calls this). ``on_group(group)``
    is called with the two-actor Ray group after its timed run (the benchmark suite reads the workers'
    peak memory there); ``placements_too=False`` skips the two train_iteration placements."""
    over = [f"env.skills.shooter={skills}", f"env.skills.keeper={skills}", "workers.envs_per_worker=1",
            "env.estimator="]
    cfg1 = load(RunConfig, overrides=[*over, "workers.num_workers=1"])
    cfg2 = load(RunConfig, overrides=[*over, "workers.num_workers=2"])
    import ray

    from actors.workers import ray_runtime_env

    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False, _node_ip_address="127.0.0.1",
             runtime_env=ray_runtime_env())
    extra: dict[str, object] = {}
    try:
        local = make_rollout_group(cfg1, local=True)
        reqs = requests(cfg1, episodes, 2, 0)
        local.map("collect", requests(cfg1, 1, 1, 999))                 # warm-up (imports, first env)
        r_local, out = rate(local, reqs)                                # the same two requests everywhere
        ray1 = make_rollout_group(cfg1, local=False)                    # 1 actor, 1 CPU
        ray1.map("collect", requests(cfg1, 1, 1, 999))
        r_ray1, _ = rate(ray1, reqs)                                    # one after the other on one actor
        ray1.close()
        ray2 = make_rollout_group(cfg2, local=False)                    # 2 actors, 1 CPU each
        ray2.map("collect", requests(cfg1, 1, 2, 999))
        r_ray2, _ = rate(ray2, reqs)
        if on_group is not None:
            extra.update(on_group(ray2))
        placements = ({p: iteration(cfg2, ray2, p == "actor", 2 * episodes) for p in ("driver", "actor")}
                      if placements_too else {})
        ray2.close()
        r_local_b, _ = rate(local, reqs)                                # local again: bracket the Ray runs
        r_local = (r_local + r_local_b) / 2
        learner = PPOLearner(policy_specs(cfg1)["initiator"], cfg1.learner, total_updates=10, seed=0)
        batch = TrajectoryBatch.concatenate([b for _, b in out])
        t0 = time.perf_counter()
        learner.update(batch)
        update_s = time.perf_counter() - t0
    finally:
        ray.shutdown()
    result: dict[str, object] = {
        "benchmark": "league_throughput", "skills": skills, "episodes_per_request": episodes,
        "local_steps_per_s": round(r_local, 1), "ray1_steps_per_s": round(r_ray1, 1),
        "ray2_steps_per_s": round(r_ray2, 1), "ratio_ray1_local": round(r_ray1 / r_local, 3),
        "ratio_ray2_ray1": round(r_ray2 / r_ray1, 3),
        "learner_samples_per_s": round(len(batch) * cfg1.learner.epochs / update_s, 1), "learner_batch": len(batch),
        "goals": {"ratio_ray1_local": 0.95, "ratio_ray2_ray1": 1.8},
        **extra, "_batch": batch, "_cfg": cfg1,
    }
    if placements:
        d, a = placements["driver"], placements["actor"]
        result["placement"] = {p: {k: round(v, 3) for k, v in m.items()} for p, m in placements.items()}
        result["learner_wait_share"] = {p: round(m["collect_s"] / m["iteration_s"], 3) for p, m in placements.items()}
        result["ratio_update_driver_actor"] = round(d["update_s"] / a["update_s"], 3)
    return result


def main() -> None:
    ap = OneLineParser(prog="python benchmarks/league_throughput.py")
    ap.add_argument("--episodes", type=int, default=6)
    ap.add_argument("--skills", default="reference", choices=["reference", "hold"])
    args = ap.parse_args()
    result = measure(args.episodes, args.skills)
    print(json.dumps({k: v for k, v in result.items() if not k.startswith("_")}))


if __name__ == "__main__":
    main()
