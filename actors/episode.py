"""Run one penalty episode and print its summary.

    python -m actors.episode --seed S [--beta B] [--config FILE] [--region K] [--keeper A] [--json] [key=value ...]

The shooter aims at region ``--region`` (default: the last one) and the keeper takes action ``--keeper``
(0 = defer, k+1 = cover region k) at every decision. The same seed gives the same JSON apart from wall_s.
"""

from __future__ import annotations

import dataclasses
import json
import math
import sys

from common.cli import OneLineParser
from configs.loader import exit_on_config_error, load
from configs.schema import RunConfig


def _clean(v):
    return None if isinstance(v, float) and math.isnan(v) else v


def main(argv: list[str] | None = None) -> int:
    ap = OneLineParser(prog="python -m actors.episode", description=__doc__.splitlines()[0])
    ap.add_argument("--seed", type=int, default=0, help="episode seed")
    ap.add_argument("--beta", type=float, default=None, help="launch-speed scale β (overrides env.launch.beta)")
    ap.add_argument("--config", default=None, help="run config YAML (default: built-in defaults)")
    ap.add_argument("--region", type=int, default=None, help="shooter aim region index (default: K-1)")
    ap.add_argument("--keeper", type=int, default=0, help="keeper action: 0 defer, k+1 cover region k")
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    ap.add_argument("overrides", nargs="*", help="dotted.key=value config overrides")
    args = ap.parse_args(argv)
    overrides = list(args.overrides)
    if args.beta is not None:
        overrides.append(f"env.launch.beta={args.beta}")
    with exit_on_config_error():
        cfg = load(RunConfig, args.config, overrides)
    from actors.env import PenaltyEnv, timed_episode

    env = PenaltyEnv(cfg.env)
    k = cfg.env.pitch.num_regions
    region = k - 1 if args.region is None else args.region
    if not 0 <= region < k:
        print(f"error: --region {region} outside 0..{k - 1}", file=sys.stderr)
        return 2
    if not 0 <= args.keeper <= k:
        print(f"error: --keeper {args.keeper} outside 0..{k}", file=sys.stderr)
        return 2
    res, wall = timed_episode(env, args.seed, shooter_region=region, keeper_action=args.keeper)
    out = {k_: _clean(v) for k_, v in dataclasses.asdict(res).items()}
    out["wall_s"] = round(wall, 4)
    if args.json:
        print(json.dumps(out))
    else:
        print(f"seed {res.seed}  beta {res.beta}  outcome {res.outcome}  side {res.side}  "
              f"ball_speed {res.ball_speed:.2f} m/s  t_contact {res.t_contact:.3f} s  t_cross {res.t_cross:.3f} s  "
              f"sim_steps {res.sim_steps}  wall {wall:.2f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
