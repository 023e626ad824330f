"""One-off diagnosis behind docs/RESULTS.md ("The keeper's waiting at seed 5 erodes over two updates"); not a
tested tool. Usage, from the repository root:

    python docs/diagnostics/keeper_checkpoints.py RUN_DIR [ITERATIONS] [EPISODES]

RUN_DIR must still hold the learner checkpoints of ITERATIONS (comma-separated, default 11,12,13; a run keeps
its newest three, so stop a replay with SIGTERM after the last one). (a) The keepers after those updates,
each against the same frozen shooters (the pool members of the meta-strategy logged at the first of
ITERATIONS) and against the nominal shooter, EPISODES episodes each (default 40): saves, the still-ready
share of pre-contact decisions and how many were still ready at contact. (b) On a batch the first keeper
collects against those shooters, the commit probability of each actionable decision under the first and the
second keeper, their ratio, and the exact KL between the two policies. Prints JSON.
"""
import json
import sys

import numpy as np
from ckpt import responder_learner

from actors.rollout import CollectRequest, EvalRequest, Mixture, PolicyRef, RolloutWorker
from actors.workers import WorkerGroup, WorkerSpec
from configs.loader import load
from configs.schema import RunConfig
from league.metrics import episode_metrics
from league.pool import LocalPolicyPool
from league.trainer import Policies
from learners.ppo import TorchPolicy

run = sys.argv[1] if len(sys.argv) > 1 else "runs/diag-s5"
ITS = tuple(int(x) for x in sys.argv[2].split(",")) if len(sys.argv) > 2 else (11, 12, 13)
EP = int(sys.argv[3]) if len(sys.argv) > 3 else 40
cfg = load(RunConfig, path=f"{run}/config.yaml")
group = WorkerGroup(WorkerSpec(RolloutWorker, (cfg.env, cfg.learner)), 1, "serial")
k = cfg.env.pitch.num_regions


with open(f"{run}/metrics.jsonl") as f:
    meta_init = next(row for row in map(json.loads, f) if row.get("iteration") == ITS[0])["meta_initiator"]
shooters = Policies(LocalPolicyPool(f"{run}/pool"), group).mixture("initiator", meta_init)
nominal = Mixture.of(PolicyRef("initiator", scripted="nominal"))
out = {"a": {}, "b": {}}
learners = {it: responder_learner(run, cfg, it) for it in ITS}
for it, lrn in learners.items():  # (a)
    keeper = Mixture.of(PolicyRef("responder", member=1000 + it, weights=group.put(lrn.weights())))
    for name, opp in (("meta", shooters), ("nominal", nominal)):
        res = group.map("evaluate", [EvalRequest(initiator=opp, responder=keeper, episodes=EP, seed=0)])[0]
        m = episode_metrics(res.episodes, k)
        out["a"][f"{it}/{name}"] = {"save": m["save_rate"]["k"], "wait": round(m["responder_wait"], 3),
                                    "ready_at_contact": m["coverage_cells"]["pC"]["n"]}
        print(it, name, out["a"][f"{it}/{name}"], flush=True)

first, second = learners[ITS[0]], learners[ITS[1]]     # (b)
live = PolicyRef("responder", learner="responder", version=first.version, weights=group.put(first.weights()))
req = CollectRequest(role="responder", episodes=min(32, EP), seed=12345, live=live, opponents=shooters)
_, batch = group.map("collect", [req])[0]
obs = batch.obs[batch.mask]
pa, pb = (TorchPolicy(lrn.spec, lrn.weights()).probs(obs) for lrn in (first, second))
ca, cb = 1 - pa[:, 0], 1 - pb[:, 0]                    # commit probability (action 0 waits)
kl = np.sum(pa * (np.log(pa + 1e-12) - np.log(pb + 1e-12)), axis=1)
q = [0.1, 0.5, 0.9]
out["b"] = {"states": int(len(obs)), f"commit_prob_{ITS[0]}": np.quantile(ca, q).round(4).tolist(),
            f"commit_prob_{ITS[1]}": np.quantile(cb, q).round(4).tolist(),
            f"ratio_{ITS[1]}_over_{ITS[0]}": np.quantile(cb / ca, q).round(2).tolist(),
            "exact_kl_mean": float(kl.mean()), "exact_kl_max": float(kl.max())}
print(json.dumps(out))
