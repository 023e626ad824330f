"""Acceptance check of both S-WBCs on seeded episodes with start-pose jitter.

    python -m actors.check --episodes N [--seed S] [--shooter reference|policy] [--config FILE] [--json]
                           [--figure revision.png] [--body-sweep N --body-figure commitment_vs_body.png]

Prints ``shooter`` (:func:`actors.check_shooter.shooter_metrics`), ``keeper``
(:func:`actors.check_keeper.keeper_metrics`) and ``max_speed_ratio`` (the largest |joint speed| / speed
limit either robot reached). ``--figure`` draws the shooter's revision-success curve. ``--body-sweep N``
also measures the commitment lead for the body variants of :data:`actors.check_shooter.BODY_SCALES`
(N episodes each; ``body_sweep`` in the output) and ``--body-figure`` draws it. An existing ``--figure`` or
``--body-figure`` file is refused (one line, exit 2) before any episode runs. Progress goes to stderr.
"""

from __future__ import annotations

import dataclasses
import json
import math
import sys
import time
from pathlib import Path

from common.cli import OneLineParser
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


def revision_figure(shooter: dict, path: str, episodes: int | None = None) -> None:
    """Revision success vs lead (s before the nominal contact), with the acceptance bounds."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    curve = sorted((float(k), v) for k, v in shooter["revision_success"].items() if v is not None)
    fig, ax = plt.subplots(figsize=(6.0, 3.6), dpi=120)
    ax.plot([c[0] for c in curve], [c[1] for c in curve], "o-", color="tab:blue", label="revision success")
    ax.plot([0.6], [0.8], "v", color="tab:green", label="≥ 0.8 at 0.6 s")
    ax.plot([0.05], [0.2], "^", color="tab:red", label="≤ 0.2 at 0.05 s")
    lead = shooter.get("commitment_lead_s")
    if lead is not None:
        ax.axvline(lead, color="k", ls="--", lw=1, label=f"commitment lead {lead:.2f} s")
    ax.axvspan(0.15, 0.45, color="0.5", alpha=0.12, label="asked: 0.15–0.45 s")
    ax.set_xlim(1.05, 0.0)
    ax.set_ylim(-0.03, 1.05)
    ax.set_xlabel("lead of the switch before nominal contact (s)")
    ax.set_ylabel("lands in the new region")
    ax.set_title("G1 ShootingSWBC: revising the aim" + (f" (N = {episodes} per lead)" if episodes else ""))
    ax.legend(loc="lower left", fontsize=7)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def body_figure(sweep: list[dict], path: str, episodes: int | None = None) -> None:
    """Commitment lead per body variant (bars) and each variant's revision curve."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax0, ax1) = plt.subplots(1, 2, figsize=(10.0, 3.8), dpi=120)
    labels = [v["label"] for v in sweep]
    leads = [v["commitment_lead_s"] if v["commitment_lead_s"] is not None else float("nan") for v in sweep]
    colors = {"torque": "tab:blue", "mass": "tab:orange", "friction": "tab:green"}
    ax0.bar(range(len(sweep)), leads, color=[next((c for k, c in colors.items() if k in lb), "0.4") for lb in labels])
    ax0.set_xticks(range(len(sweep)), labels, rotation=20, fontsize=8)
    ax0.set_ylabel("commitment lead (s)")
    ax0.set_title("commitment lead vs the body" + (f" (N = {episodes})" if episodes else ""))
    for v in sweep:
        curve = sorted((float(k), r) for k, r in v["revision_success"].items() if r is not None)
        ax1.plot([c[0] for c in curve], [c[1] for c in curve], "-", label=v["label"], lw=1.2)
    ax1.set_xlim(0.62, 0.0)
    ax1.set_ylim(-0.03, 1.05)
    ax1.set_xlabel("lead of the switch before contact (s)")
    ax1.set_ylabel("lands in the new region")
    ax1.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    ap = OneLineParser(prog="python -m actors.check", description=__doc__.splitlines()[0])
    ap.add_argument("--episodes", type=int, default=100, help="episodes per cell")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--shooter", default=None, choices=["reference", "policy"],
                    help="shooter design (default: the config's)")
    ap.add_argument("--config", default=None)
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--figure", default=None, help="PNG path for the revision-success curve")
    ap.add_argument("--body-sweep", type=int, default=0, metavar="N",
                    help="also measure the commitment lead for the torque/mass variants, N episodes each")
    ap.add_argument("--body-seed", type=int, default=None,
                    help="first seed of the body sweep (default: --seed)")
    ap.add_argument("--body-figure", default=None, help="PNG path for the commitment lead of the body variants")
    ap.add_argument("overrides", nargs="*")
    args = ap.parse_args(argv)
    if args.episodes < 1:
        print("error: --episodes must be >= 1", file=sys.stderr)
        return 2
    if args.body_sweep < 0 or (args.body_figure and not args.body_sweep):
        print("error: --body-figure needs --body-sweep N with N >= 1", file=sys.stderr)
        return 2
    for flag, figure in (("--figure", args.figure), ("--body-figure", args.body_figure)):
        if figure and Path(figure).exists():      # drawn from minutes of episodes: refused before they run
            print(f"error: {flag} {figure} exists (not overwritten)", file=sys.stderr)
            return 2
    with exit_on_config_error():
        cfg = load(RunConfig, args.config, args.overrides).env
    if args.shooter:
        cfg = dataclasses.replace(cfg, skills=dataclasses.replace(cfg.skills, shooter=args.shooter))
    from actors.check_keeper import keeper_metrics
    from actors.check_shooter import body_sweep, shooter_metrics

    t0 = time.perf_counter()
    print(f"[check] shooter ({cfg.skills.shooter}), {args.episodes} episodes per cell ...", file=sys.stderr)
    shooter = shooter_metrics(args.episodes, args.seed, cfg)
    print(f"[check] keeper, {args.episodes} episodes per cell ... ({time.perf_counter() - t0:.0f} s)",
          file=sys.stderr)
    keeper = keeper_metrics(args.episodes, args.seed, cfg)
    speeds = [float(m["max_speed_ratio"]) for m in (shooter, keeper) if "max_speed_ratio" in m]
    out = {"episodes": args.episodes, "seed": args.seed, "shooter": shooter, "keeper": keeper,
           "max_speed_ratio": max(speeds) if speeds else math.nan}
    if args.body_sweep:
        print(f"[check] body sweep, {args.body_sweep} episodes per variant ... ({time.perf_counter() - t0:.0f} s)",
              file=sys.stderr)
        out["body_sweep"] = body_sweep(args.body_sweep, args.seed if args.body_seed is None else args.body_seed, cfg)
    out["wall_s"] = round(time.perf_counter() - t0, 1)
    out = _clean(out)
    if args.figure:
        revision_figure(out["shooter"], args.figure, args.episodes)
    if args.body_figure:
        body_figure(out["body_sweep"], args.body_figure, args.body_sweep)
    if args.json:
        print(json.dumps(out))
    else:
        print(json.dumps(out, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
