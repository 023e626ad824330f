"""One-off diagnosis behind docs/RESULTS.md ("What waiting is worth to the keepers"); not a tested tool.
Usage, from the repository root:

    python docs/diagnostics/forced_wait.py EPISODES [--modes=own,held,yhat,ball] RUN_DIR[@ITERATION|#MEMBER]
        [--estimator=DIR] ... [OPPONENTS]

For each run: the keeper (the run's newest pool member; with ``@ITERATION`` the learner checkpoint after
that update, which the run directory must still hold; with ``#MEMBER`` that pool member) against the run's final meta-strategy of shooters (with
``@ITERATION``: the meta-strategy logged at that iteration), the nominal and the reactive shooter, played twice
on the same episode seeds: as it is, and held ready until it sees the ball struck (observed ball speed above
``actors.responders.FLIGHT_SPEED``; from then on its own policy acts). The difference is what the keeper's
pre-contact commitments win or lose against each opponent. OPPONENTS (comma-separated, default
meta,nominal,reactive) picks which. ``--modes`` adds two scripted keepers in place of the run's (a
baseline of what reading after the strike saves): they wait until they see the ball struck, then cover the
argmax of ŷ (``yhat``) or the region the ball's observed flight extrapolates to (``ball``). Prints one JSON
line per run.
"""
import json
import math
import sys
from dataclasses import replace

import numpy as np
from ckpt import responder_learner

from actors import rollout
from actors.responders import FLIGHT_SPEED, Responder, ResponderSpec
from actors.rollout import Mixture, PolicyRef
from configs.loader import load
from configs.schema import RunConfig
from league.exploit import final_meta_strategy
from league.metrics import episode_metrics
from league.pool import LocalPolicyPool
from league.trainer import Counters, LeagueEvaluator, Policies, derive_seed
from league.workers import make_rollout_group
from learners.core import GamePolicy

_BALL_V = slice(4, 7)   # responder-frame columns of the observed ball velocity (actors.env._append_frames)
MODES = (False, True)   # the keeper as it is, held until struck; "yhat" / "ball": the scripted readers below
ESTIMATOR = ""          # --estimator=DIR: the keepers read this frozen estimator's ŷ instead of the run's
LABEL = {False: "own", True: "held", "yhat": "read_yhat", "ball": "read_ball"}


class HeldUntilStruck(GamePolicy):
    """The wrapped keeper policy, forced to wait (action 0) while the newest frame shows the ball at rest."""

    def __init__(self, inner: GamePolicy) -> None:
        self.inner = inner

    def begin_episode(self, rng: np.random.Generator) -> None:
        self.inner.begin_episode(rng)

    def act(self, obs_history, rng):
        a, logp, v = self.inner.act(obs_history, rng)     # drawn always, so the rng streams stay aligned
        struck = np.linalg.norm(obs_history[:, -1, _BALL_V], axis=1) > FLIGHT_SPEED
        return np.where(struck, a, 0), logp, v


class ReadAfterStrike(GamePolicy):
    """A scripted keeper that waits until it sees the ball struck, then covers one region for good: the argmax
    of the frozen estimator's ŷ (``how="yhat"``) or :func:`actors.responders.ball_side`, the region nearest the
    goal-plane crossing extrapolated from the observed ball (``how="ball"``). It is an
    :class:`actors.responders.Responder` that never reads on confidence or a deadline, as a discrete action."""

    def __init__(self, how, centers, goal_x):
        spec = ResponderSpec(how, math.inf, "estimator" if how == "yhat" else "ball")
        self.responder = Responder(spec, centers, goal_x)

    def begin_episode(self, rng):
        self.responder.begin()

    def act(self, obs_history, rng):
        self.responder.decide(obs_history[0, -1], t=0.0)
        read = self.responder.read
        return np.array([0 if read < 0 else 1 + read]), np.zeros(1, np.float32), np.zeros(1, np.float32)


HOLD = {"on": False}
_plain = rollout.RolloutWorker._policy


def _policy(self, ref):
    if ref.role == "responder" and HOLD["on"] in ("yhat", "ball"):
        p = self.cfg.pitch
        return ReadAfterStrike(HOLD["on"], p.region_centers, p.goal_distance)
    pol = _plain(self, ref)
    return HeldUntilStruck(pol) if HOLD["on"] and ref.role == "responder" else pol


rollout.RolloutWorker._policy = _policy


def keeper_at(run, cfg, group, it):
    lrn = responder_learner(run, cfg, it)
    return Mixture.of(PolicyRef("responder", member=1000 + it, weights=group.put(lrn.weights())))


def main(episodes, arg, which):
    run, _, member = arg.partition("#")
    run, _, it = run.partition("@")
    cfg = load(RunConfig, path=f"{run}/config.yaml")
    if ESTIMATOR:
        cfg = replace(cfg, env=replace(cfg.env, estimator=ESTIMATOR))
    group = make_rollout_group(cfg, local=True)
    pool = LocalPolicyPool(f"{run}/pool")
    policies = Policies(pool, group)
    if it:
        with open(f"{run}/metrics.jsonl") as f:
            meta_init = next(r for r in map(json.loads, f) if r.get("iteration") == int(it))["meta_initiator"]
        keeper = keeper_at(run, cfg, group, int(it))
    else:
        meta_init = final_meta_strategy(cfg, pool).initiator
        mid = int(member) if member else pool.latest("responder").member_id
        keeper = Mixture.of(policies.member("responder", mid))
        out_it = next(m.learner_iteration for m in pool.members("responder") if m.member_id == mid)
    opponents = {"meta": policies.mixture("initiator", meta_init),
                 "nominal": Mixture.of(PolicyRef("initiator", scripted="nominal")),
                 "reactive": Mixture.of(PolicyRef("initiator", scripted="reactive"))}
    ev = LeagueEvaluator(cfg, group, policies, Counters())
    out = {"run": arg, "learner_iteration": int(it) if it else out_it}
    for name, opp in ((n, opponents[n]) for n in which):
        for hold in MODES:
            HOLD["on"] = hold
            eps = ev.play_split(opp, keeper, episodes, derive_seed(0, 8), "eval")
            m = episode_metrics(eps, cfg.env.pitch.num_regions)
            c = m["coverage_cells"]
            out[f"{name}/{LABEL[hold]}"] = {
                "save": m["save_rate"]["k"], "n": m["save_rate"]["n"], "wait": round(m["responder_wait"], 3),
                "p1": [c["p1"]["k"], c["p1"]["n"]], "p2": [c["p2"]["k"], c["p2"]["n"]],
                "pC": [c["pC"]["k"], c["pC"]["n"]], "centre": [m["centre_balls"]["k"], m["centre_balls"]["n"]]}
            print(name, LABEL[hold], out[f"{name}/{LABEL[hold]}"], flush=True)
    group.close()
    print(json.dumps(out), flush=True)


if __name__ == "__main__":
    args = sys.argv[2:]
    which = ("meta", "nominal", "reactive")
    if args and args[0].startswith("--modes="):
        MODES = tuple({"own": False, "held": True}.get(x, x) for x in args.pop(0)[8:].split(","))
    if args and args[0].startswith("--estimator="):
        ESTIMATOR = args.pop(0)[12:]
    if args and not args[-1].startswith("runs") and "/" not in args[-1]:
        which = tuple(args.pop().split(","))
    for a in args:
        main(int(sys.argv[1]), a, which)
