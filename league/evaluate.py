"""Play any policy of a run against any other, or against a scripted shooter.

``python -m league.evaluate RUN_DIR --responder latest|ID|meta|all --initiator latest|ID|meta|all|nominal|feint|reactive
--episodes N --seed S [--local] [--json] [--figure PNG]``

- ``latest``: the newest pool member of the role; ``ID``: pool member ``ID``; ``meta``: the run's meta-strategy
  over the pool (the configured solver on the pool's payoffs; one member drawn per episode);
- ``nominal``: a scripted initiator that aims at one region, drawn per episode, at every decision;
  ``feint``: the same with one late switch to the next region, :data:`actors.scripted.FEINT_LEAD_S` before
  the contact time of a nominal episode played first; ``reactive``: the paper's reactive initiator
  (:class:`actors.scripted.ReactiveInitiator`: revises away from the keeper's observed early motion while its
  body can act), so a learned keeper plays the same protocol as the scripted responders A/D/E/F;
- ``all`` (one role at a time): every pool member of the role in turn, the same episodes for each — a
  capability curve over the run's snapshots (``curve`` in the JSON, one row per member with its learner
  iteration); ``--figure PNG`` draws it (save rate with its interval, and the share of episodes in which the
  keeper was still ready at contact). An existing PNG is not overwritten.

Prints ``save_rate`` with its Jeffreys 95 % interval, the outcomes, the concentration ``m``, revisions per
episode and the coverage cells (:func:`league.metrics.episode_metrics`). A role's choice that names no
member, a missing run directory or bad numbers are one line on stderr and exit code 2.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from actors.rollout import Mixture, PolicyRef
from actors.scripted import INITIATORS
from common.cli import OneLineParser, run_cli
from configs.loader import exit_on_config_error
from configs.schema import RunConfig
from league.metrics import episode_metrics
from league.pool import LocalPolicyPool, PoolError
from league.trainer import Counters, LeagueEvaluator, Policies, derive_seed, feint_switch


def check_choice(role: str, choice: str, pool: LocalPolicyPool) -> str | None:
    """Why ``choice`` names no policy of ``role`` in ``pool`` (None when it does)."""
    scripted = role == "initiator" and choice in INITIATORS
    if choice in ("latest", "meta", "all") or scripted or (choice.isdigit() and int(choice) < pool.size(role)):
        return None
    extra = ", " + ", ".join(INITIATORS) if role == "initiator" else ""
    return f"--{role} {choice!r}: not latest, meta, all{extra} or a member id below {pool.size(role)}"


def choose(role: str, choice: str, pool: LocalPolicyPool, policies: Policies, meta: Any,
           switch_decision: int | None) -> Mixture:
    """The policy mixture ``choice`` names for ``role`` (module docstring; checked by :func:`check_choice`)."""
    problem = check_choice(role, choice, pool)
    if problem:
        raise ValueError(problem)
    if choice == "latest":
        return Mixture.of(policies.member(role, pool.latest(role).member_id))
    if choice == "meta":
        return policies.mixture(role, getattr(meta, role))
    if choice in INITIATORS:
        return Mixture.of(PolicyRef("initiator", scripted=choice, switch_decision=switch_decision))
    return Mixture.of(policies.member(role, int(choice)))


def _parse(argv: list[str] | None) -> argparse.Namespace:
    ap = OneLineParser(prog="python -m league.evaluate", description=__doc__.splitlines()[0])
    ap.add_argument("run_dir", help="a league run directory")
    ap.add_argument("--responder", default="latest", help="latest | ID | meta | all")
    ap.add_argument("--initiator", default="latest", help="latest | ID | meta | all | nominal | feint | reactive")
    ap.add_argument("--episodes", type=int, default=40, help="evaluation episodes")
    ap.add_argument("--seed", type=int, default=0, help="seed of the episodes")
    ap.add_argument("--local", action="store_true", help="run in this process (no Ray)")
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    ap.add_argument("--figure", default=None, help="with all: write the capability curve to this PNG")
    args = ap.parse_args(argv)
    if args.episodes < 1:
        ap.error("--episodes must be >= 1")
    if args.responder == "all" and args.initiator == "all":
        ap.error("--responder all and --initiator all: sweep one role at a time")
    if args.figure and "all" not in (args.responder, args.initiator):
        ap.error("--figure draws a capability curve: give --responder all or --initiator all")
    if args.figure and Path(args.figure).exists():
        ap.error(f"--figure {args.figure} exists (not overwritten)")
    return args


def main(argv: list[str] | None = None) -> int:
    from league.run import RunError, open_run
    from league.workers import connect_ray, make_rollout_group

    args = _parse(argv)
    with exit_on_config_error():
        try:
            cfg, pool = open_run(Path(args.run_dir))
        except (RunError, PoolError) as err:
            print(f"error: {err}", file=sys.stderr)
            return 2
        for role in ("responder", "initiator"):
            problem = check_choice(role, getattr(args, role), pool)
            if problem:
                print(f"error: {problem}", file=sys.stderr)
                return 2
        if not args.local:
            connect_ray(cfg)
        group = make_rollout_group(cfg, local=args.local)
        try:
            out = curve(cfg, pool, group, args) if "all" in (args.responder, args.initiator) else \
                evaluate(cfg, pool, group, args)
        except (ValueError, PoolError) as err:    # a feint against skills that never kick; a corrupt member
            print(f"error: {err}", file=sys.stderr)
            return 2
        finally:
            group.close()
            if not args.local:
                import ray

                ray.shutdown()
    if args.figure:
        from league.figures import capability_figure

        capability_figure(out, args.figure)
    if args.json:
        print(json.dumps(out))
    elif "curve" in out:
        for row in out["curve"]:
            s = row["save_rate"]
            print(f"{out['swept']} {row['member']} (iteration {row['learner_iteration']}): save rate "
                  f"{s['value']:.3f} [{s['lo']:.3f}, {s['hi']:.3f}] ({s['k']}/{s['n']})")
    else:
        s = out["save_rate"]
        print(f"save rate {s['value']:.3f} [{s['lo']:.3f}, {s['hi']:.3f}] ({s['k']}/{s['n']})  outcomes "
              f"{out['outcomes']}  m {out['concentration_m']}  revisions/episode {out['revisions_per_episode']:.2f}")
    return 0


def evaluate(cfg: RunConfig, pool: LocalPolicyPool, group: Any, args: argparse.Namespace) -> dict[str, Any]:
    """Play the chosen pair for ``args.episodes`` episodes and return the metrics (JSON-able)."""
    from league.exploit import final_meta_strategy

    policies = Policies(pool, group)
    meta = final_meta_strategy(cfg, pool)
    switch = None
    if args.initiator == "feint":
        switch = feint_switch(group, cfg.env.timing.decision_hz, args.seed)
    pair = {role: choose(role, getattr(args, role), pool, policies, meta, switch)
            for role in ("initiator", "responder")}
    evaluator = LeagueEvaluator(cfg, group, policies, Counters())
    eps = evaluator.play_split(pair["initiator"], pair["responder"], args.episodes, derive_seed(args.seed, 8), "eval")
    out = episode_metrics(eps, cfg.env.pitch.num_regions)
    return {"run_dir": str(args.run_dir), "responder": args.responder, "initiator": args.initiator,
            "seed": args.seed, "feint_switch_decision": switch, **out}


def curve(cfg: RunConfig, pool: LocalPolicyPool, group: Any, args: argparse.Namespace) -> dict[str, Any]:
    """:func:`evaluate` for every member of the role given as ``all`` (same seed, so the same episode seeds
    for each): ``{"swept": role, ..., "curve": [{member, learner_iteration, **metrics}]}``."""
    role = "responder" if args.responder == "all" else "initiator"
    rows = []
    for info in pool.members(role):
        one = argparse.Namespace(**{**vars(args), role: str(info.member_id)})
        out = evaluate(cfg, pool, group, one)
        rows.append({"member": info.member_id, "learner_iteration": info.learner_iteration,
                     **{k: v for k, v in out.items() if k not in ("run_dir", "responder", "initiator", "seed")}})
    return {"run_dir": str(args.run_dir), "swept": role, "responder": args.responder, "initiator": args.initiator,
            "seed": args.seed, "episodes": args.episodes, "curve": rows}


if __name__ == "__main__":
    raise SystemExit(run_cli("python -m league.evaluate", main))
