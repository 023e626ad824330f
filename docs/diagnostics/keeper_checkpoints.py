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

from actors.rollout import CollectRequest, EvalRequest, Mixture, PolicyRef, RolloutWorker
from actors.workers import Stored
from configs.loader import load
from configs.schema import RunConfig
from league.metrics import episode_metrics
from league.pool import LocalPolicyPool
from learners.core import Weights
from learners.io import load_learner_state
from learners.ppo import PPOLearner, TorchPolicy

run = sys.argv[1] if len(sys.argv) > 1 else "runs/diag-s5"
ITS = tuple(int(x) for x in sys.argv[2].split(",")) if len(sys.argv) > 2 else (11, 12, 13)
EP = int(sys.argv[3]) if len(sys.argv) > 3 else 40
cfg = load(RunConfig, path=f"{run}/config.yaml")
w = RolloutWorker(cfg.env, cfg.learner)
spec = w.specs["responder"]
k = cfg.env.pitch.num_regions


def learner_at(it):
    lrn = PPOLearner(spec, cfg.learner.for_role("responder"), total_updates=cfg.league.iterations)
    lrn.load_state_dict(load_learner_state(f"{run}/checkpoints/ckpt-{it:06d}/learner-responder.safetensors"))
    return lrn


pool = LocalPolicyPool(f"{run}/pool")
with open(f"{run}/metrics.jsonl") as f:
    meta_init = next(row for row in map(json.loads, f) if row.get("iteration") == ITS[0])["meta_initiator"]
def member_ref(role, i):
    m = pool.get(role, i)
    return PolicyRef(role, member=i, version=m.info.weights_version,
                     weights=Stored(value=Weights(version=m.info.weights_version, tensors=m.weights)))


shooters = Mixture(tuple((p, member_ref("initiator", i)) for i, p in enumerate(meta_init) if p > 0))
nominal = Mixture.of(PolicyRef("initiator", scripted="nominal"))
out = {"a": {}, "b": {}}
learners = {it: learner_at(it) for it in ITS}
for it, lrn in learners.items():  # (a)
    keeper = Mixture.of(PolicyRef("responder", member=1000 + it, weights=Stored(value=lrn.weights())))
    for name, opp in (("meta", shooters), ("nominal", nominal)):
        res = w.evaluate(EvalRequest(initiator=opp, responder=keeper, episodes=EP, seed=0))
        m = episode_metrics(res.episodes, k)
        out["a"][f"{it}/{name}"] = {"save": m["save_rate"]["k"], "wait": round(m["responder_wait"], 3),
                                    "ready_at_contact": m["coverage_cells"]["pC"]["n"]}
        print(it, name, out["a"][f"{it}/{name}"], flush=True)

live = PolicyRef("responder", learner="responder", version=learners[ITS[0]].version,
                 weights=Stored(value=learners[ITS[0]].weights()))
_, batch = w.collect(CollectRequest(role="responder", episodes=min(32, EP), seed=12345, live=live, opponents=shooters))
obs = batch.obs[batch.mask]
p11 = TorchPolicy(spec, learners[ITS[0]].weights()).probs(obs)
p12 = TorchPolicy(spec, learners[ITS[1]].weights()).probs(obs)
c11, c12 = 1 - p11[:, 0], 1 - p12[:, 0]
kl = np.sum(p11 * (np.log(p11 + 1e-12) - np.log(p12 + 1e-12)), axis=1)
ratio = c12 / c11
out["b"] = {"states": int(len(obs)), "commit_prob_11": np.quantile(c11, [0.1, 0.5, 0.9]).round(4).tolist(),
            "commit_prob_12": np.quantile(c12, [0.1, 0.5, 0.9]).round(4).tolist(),
            "ratio_12_over_11": np.quantile(ratio, [0.1, 0.5, 0.9]).round(2).tolist(),
            "exact_kl_mean": float(kl.mean()), "exact_kl_max": float(kl.max())}
print(json.dumps(out))
