"""The responder's learning landscape from a neutral start: save rates of memoryless keepers that defer with
probability p at every decision (and otherwise cover a uniformly drawn region), against the nominal shooter.

    python benchmarks/deferral_landscape.py [--episodes N] [--p 0.333 0.6 0.8 0.9 0.97]

Prints one JSON object: for each p, the save rate (with counts) of the keeper as is (``random``) and of the
same keeper when it covers the ball's side at every decision after the first foot–ball contact (``read``),
and the share of episodes whose keeper is still in its ready stance at contact. A uniform first policy is
p = 1/3. If the ``random`` save rate falls as p rises from 1/3 while ``read`` only pays near p = 1, a
per-decision policy gradient from the neutral start points away from deferring (the valley the league's
responder has to cross without a prior); the numbers change with the bodies, so re-measure them after
skill changes.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))       # this checkout, not another install

from actors.env import PenaltyEnv  # noqa: E402
from actors.rollout import KEEPER_READY_VY, KEEPER_READY_Y  # noqa: E402
from common.cli import OneLineParser  # noqa: E402
from configs.loader import load  # noqa: E402
from configs.schema import RunConfig  # noqa: E402


def play(env: PenaltyEnv, p: float, read: bool, episodes: int, k: int) -> dict[str, float | int]:
    saves = ready = 0
    for e in range(episodes):
        rng = np.random.default_rng(10_000 + e)
        side = e % k
        env.reset(seed=e)
        while env.agents:
            if read and env.state.launched:
                a = 1 + side
            else:
                a = 0 if rng.random() < p else 1 + int(rng.integers(k))
            env.step({"initiator": side, "responder": a})
        r = env.result()
        saves += r.outcome != "goal"
        ready += bool(abs(r.keeper_contact_y) < KEEPER_READY_Y and abs(r.keeper_contact_vy) < KEEPER_READY_VY)
    return {"save_rate": saves / episodes, "saves": saves, "n": episodes, "ready_at_contact": ready / episodes}


def main() -> None:
    ap = OneLineParser(prog="python benchmarks/deferral_landscape.py")
    ap.add_argument("--episodes", type=int, default=40)
    ap.add_argument("--p", type=float, nargs="+", default=[1 / 3, 0.6, 0.8, 0.9, 0.97])
    ap.add_argument("--config", default="configs/default.yaml")
    args = ap.parse_args()
    cfg = load(RunConfig, args.config, ["env.estimator="])
    env = PenaltyEnv(cfg.env)
    k = cfg.env.pitch.num_regions
    rows = {f"{p:.3f}": {mode: play(env, p, mode == "read", args.episodes, k) for mode in ("random", "read")}
            for p in args.p}
    print(json.dumps({"benchmark": "deferral_landscape", "episodes_per_cell": args.episodes, "p_defer": rows}))


if __name__ == "__main__":
    main()
