"""Learning curve of a fresh PPO responder (neutral start) against a fixed initiator: the league's training
path (:func:`league.trainer.train_iteration`) with one role learning.

    python benchmarks/responder_best_response.py [--iterations N] [--opponent nominal|random] [key=value ...]

Prints one JSON line per iteration (save rate of its training episodes, the share of its decisions before
contact that deferred, the share of covers of the ball's side in the 0.3 s after contact, the coverage cells
by the keeper's body at contact, policy entropy) and a last line with the first and last five iterations'
means. ``nominal`` is the scripted shooter (one aim per episode); ``random`` a fresh, untrained initiator.
The config is ``configs/default.yaml`` with the overrides; it runs on a local Ray with the config's workers.
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))       # this checkout, not another install

from actors.rollout import Mixture, PolicyRef  # noqa: E402
from common.cli import OneLineParser  # noqa: E402
from configs.loader import load  # noqa: E402
from configs.schema import RunConfig  # noqa: E402
from league.learner_host import make_learner  # noqa: E402
from league.metrics import episode_metrics  # noqa: E402
from league.run import check_estimator, policy_specs  # noqa: E402
from league.trainer import derive_seed, train_iteration  # noqa: E402
from league.workers import connect_ray, make_rollout_group  # noqa: E402
from learners.ppo import scheduled_exploration  # noqa: E402


def main() -> None:
    ap = OneLineParser(prog="python benchmarks/responder_best_response.py")
    ap.add_argument("--iterations", type=int, default=30)
    ap.add_argument("--opponent", choices=["nominal", "random"], default="nominal")
    ap.add_argument("overrides", nargs="*")
    args = ap.parse_args()
    cfg = load(RunConfig, "configs/default.yaml", args.overrides)
    check_estimator(cfg)
    connect_ray(cfg)
    group = make_rollout_group(cfg, local=False)
    specs = policy_specs(cfg)
    learner = make_learner(specs["responder"], cfg.learner.for_role("responder"), args.iterations, derive_seed(cfg.seed, 9), False)
    if args.opponent == "nominal":
        shooter = Mixture.of(PolicyRef("initiator", scripted="nominal"))
    else:
        fresh = make_learner(specs["initiator"], cfg.learner, 1, derive_seed(cfg.seed, 10), False)
        shooter = Mixture.of(PolicyRef("initiator", -1, 0, fresh.call("weights"), learner="fresh"))
    t0, rows = time.perf_counter(), []
    try:
        for it in range(args.iterations):
            res, _ = train_iteration(group, {"responder": learner}, {"responder": shooter},
                                     cfg.league.episodes_per_iter, (cfg.seed, 2, it),
                                     explore_std=scheduled_exploration(cfg.learner, it, args.iterations))
            eps = [e for h in res["responder"].heads for e in h.episodes]
            m = episode_metrics(eps, cfg.env.pitch.num_regions)
            row = {"iteration": it + 1, "wall_s": round(time.perf_counter() - t0, 1),
                   "save_rate": m["save_rate"]["value"], "responder_wait": m["responder_wait"],
                   "responder_read": m["responder_read"], "entropy": res["responder"].metrics.get("entropy"),
                   "coverage_cells": {k: [v["k"], v["n"]] for k, v in m["coverage_cells"].items()}}
            rows.append(row)
            print(json.dumps(row), flush=True)
    finally:
        group.close()
    first, last = rows[:5], rows[-5:]

    def mean(rs: list[dict], key: str) -> float:
        return round(float(np.mean([r[key] for r in rs if r[key] is not None])), 3)

    print(json.dumps({"benchmark": "responder_best_response", "opponent": args.opponent,
                      "iterations": args.iterations, "episodes_per_iteration": cfg.league.episodes_per_iter,
                      "overrides": args.overrides,
                      "first5": {k: mean(first, k) for k in ("save_rate", "responder_wait", "responder_read")},
                      "last5": {k: mean(last, k) for k in ("save_rate", "responder_wait", "responder_read")}}))


if __name__ == "__main__":
    main()
