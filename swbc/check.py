"""Acceptance check of both S-WBCs on seeded episodes with start-pose jitter.

    python -m swbc.check --episodes N [--seed S] [--shooter reference|quasistatic] [--config FILE] [--json]

Prints ``shooter`` (:func:`swbc.check_shooter.shooter_metrics`), ``keeper``
(:func:`swbc.check_keeper.keeper_metrics`) and ``max_torque_ratio`` (the largest |actuator force| / limit
seen by either robot). Progress goes to stderr.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
import time

from configs.loader import exit_on_config_error, load
from configs.schema import RunConfig


def _clean(v):
    if isinstance(v, float) and not math.isfinite(v):
        return None
    if isinstance(v, dict):
        return {k: _clean(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_clean(x) for x in v]
    return v


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m swbc.check", description=__doc__.splitlines()[0])
    ap.add_argument("--episodes", type=int, default=100, help="episodes per cell")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--shooter", default=None, choices=["reference", "quasistatic", "policy"],
                    help="shooter design (default: the config's)")
    ap.add_argument("--config", default=None)
    ap.add_argument("--json", action="store_true")
    ap.add_argument("overrides", nargs="*")
    args = ap.parse_args(argv)
    if args.episodes < 1:
        print("error: --episodes must be >= 1", file=sys.stderr)
        return 2
    with exit_on_config_error():
        cfg = load(RunConfig, args.config, args.overrides).env
    if args.shooter:
        cfg = dataclasses.replace(cfg, skills=dataclasses.replace(cfg.skills, shooter=args.shooter))
    from swbc.check_keeper import keeper_metrics
    from swbc.check_shooter import shooter_metrics

    t0 = time.perf_counter()
    print(f"[check] shooter ({cfg.skills.shooter}), {args.episodes} episodes per cell ...", file=sys.stderr)
    shooter = shooter_metrics(args.episodes, args.seed, cfg)
    print(f"[check] keeper, {args.episodes} episodes per cell ... ({time.perf_counter() - t0:.0f} s)",
          file=sys.stderr)
    keeper = keeper_metrics(args.episodes, args.seed, cfg)
    out = {"episodes": args.episodes, "seed": args.seed, "shooter": shooter, "keeper": keeper,
           "max_torque_ratio": max(float(shooter["max_torque_ratio"]), float(keeper["max_torque_ratio"])),
           "wall_s": round(time.perf_counter() - t0, 1)}
    out = _clean(out)
    if args.json:
        print(json.dumps(out))
    else:
        print(json.dumps(out, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
