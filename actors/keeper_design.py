"""Design the reference keeper's dive (:data:`swbc.saving.DIVE_POSES`, :data:`~swbc.saving.DIVE_DURATIONS`)
by optimisation in the game's own simulation.

    python -m actors.keeper_design [--generations 12] [--population 16] [--minutes 10] [--seed 0] [--json OUT]
                                   [--init JSON] [--sigma 0.2] [--repeats 1]

A cross-entropy search (numpy only) over the 39 numbers of a dive to the robot's right: three poses of
12 joint targets (load, push, reach) and the three segments' design durations. Each candidate is scored in
:class:`actors.env.PenaltyEnv` on 15 shots into the right region at β 0.8 (lateral 0.55 / 0.85 / 1.0 / 1.1 /
1.2 m, rolled and lifted with 1.5 and 3 m/s vertical speed, after 0–2 decisions of deferring; ``cover``
issued at the launch decision), with the env's realized-physics outcome:

* +1 per save (the touched ball stays out of the mouth);
* for a shot that goes in, up to +0.5 for how close the keeper's collision geoms came to the ball
  (``exp(-d / 0.15 m)``, MuJoCo's geom distances at every control tick near the keeper), a smooth signal
  for the search;
* +0.5 if the keeper did not fall before the outcome (base up-axis z ≥ 0.3, the env's ``keeper_fell``), and up to
  +0.25 for the lowest up-axis z seen at the decisions (a smooth signal toward staying upright);
* −2 per unit of joint speed above the limits.

The speed limits hold by construction of the trajectories (:func:`swbc.saving.feasible_duration`); the search
only picks poses and how much longer than that minimum each segment takes. It prints the best candidate as
Python constants for ``swbc/saving.py`` (and writes them to ``--json``, which must not exist yet: an existing
file is refused before the search starts). It is bounded by ``--minutes``.
The acceptance check (``python -m actors.check_keeper``) uses other seeds and shots.
"""

from __future__ import annotations

import dataclasses
import json
import math
import sys
import time
from pathlib import Path

import mujoco
import numpy as np

from actors.check_keeper import launch_shot, shot_velocity
from common.cli import OneLineParser
from configs.schema import EnvConfig, LaunchConfig
from swbc.core import KeeperCommand, ShooterCommand
from swbc.hold import HoldSWBC
from swbc.robots import go2
from swbc.saving import DIVE_DURATIONS, DIVE_POSES, SavingSWBC

#: (lateral target on the goal plane (m), vertical launch speed (m/s), wait) of the design shots, right side.
#: The keeper defers for ``wait`` decisions before the launch (it settles from its jittered start).
DESIGN_SHOTS: tuple[tuple[float, float, int], ...] = tuple(
    (y, lift, (i + j) % 3) for i, lift in enumerate((0.0, 1.5, 3.0)) for j, y in enumerate((0.55, 0.85, 1.0, 1.1, 1.2)))
BETA = 0.8
NEAR_SCALE = 0.15
MIN_DURATION = 0.02
FALL_UP = 0.3

_LO = np.array([r[0] for r in go2.JOINT_RANGES] * 3)
_HI = np.array([r[1] for r in go2.JOINT_RANGES] * 3)


def make_design_env(cfg: EnvConfig):
    """A PenaltyEnv at β 0.8 with the reference keeper and the G1 held by a PD (it only stands there)."""
    from actors.env import PenaltyEnv

    cfg = dataclasses.replace(cfg, skills=dataclasses.replace(cfg.skills, shooter="hold", keeper="reference"),
                              launch=LaunchConfig(mode=cfg.launch.mode, beta=BETA,
                                                  nominal_speed=cfg.launch.nominal_speed))
    env = PenaltyEnv(cfg)
    env.shooter = HoldSWBC(env.scene.g1, ShooterCommand)
    return env, cfg


def unpack(x: np.ndarray) -> tuple[tuple[tuple[float, ...], ...], tuple[float, ...]]:
    poses = np.clip(x[:36], _LO, _HI).reshape(3, 12)
    durations = np.maximum(x[36:], MIN_DURATION)
    return tuple(tuple(float(round(v, 3)) for v in p) for p in poses), tuple(float(round(v, 3)) for v in durations)


def pack(poses, durations) -> np.ndarray:
    return np.concatenate([np.asarray(poses, dtype=float).ravel(), np.asarray(durations, dtype=float)])


def _min_distance(env, ball_geom: int, geoms: np.ndarray) -> float:
    m, d = env.model, env.data
    best = NEAR_SCALE * 10
    for g in geoms:
        best = min(best, mujoco.mj_geomDistance(m, d, int(g), ball_geom, best, None))
    return best


def score(env, x: np.ndarray, seed: int, repeats: int = 1) -> tuple[float, dict]:
    """The design objective of one candidate (module docstring) and its per-shot outcomes."""
    poses, durations = unpack(x)
    env.keeper = SavingSWBC(env.scene.go2, env.cfg, env.scene, poses=poses, durations=durations)
    m = env.model
    geoms = np.array([g for g in env.scene.go2.geom_ids if m.geom_contype[g] or m.geom_conaffinity[g]])
    ball_geom = env.scene.ball_geom
    total, outcomes = 0.0, []
    speed = BETA * env.cfg.launch.nominal_speed
    cover = KeeperCommand("cover", float(env.cfg.pitch.region_centers[-1]))
    base_x = env.scene.go2_start[0]
    shots = [(i + 100 * r, shot) for r in range(repeats) for i, shot in enumerate(DESIGN_SHOTS)]
    for i, (y, lift, wait) in shots:
        env.reset(seed=seed + i)
        for _ in range(wait):
            env.step_commands(None, KeeperCommand("defer"))
        v, w = shot_velocity(env.cfg, y, lift, speed)
        launch_shot(env, v, w)
        near = NEAR_SCALE * 10
        low = 1.0
        while env.agents:
            env.step_commands(None, cover)
            low = min(low, float(env.data.xmat[env.scene.go2.root_body][8]))
            bx = float(env.data.qpos[env.scene.ball_qpos])
            if abs(bx - base_x) < 0.8:
                mujoco.mj_forward(m, env.data)
                near = min(near, _min_distance(env, ball_geom, geoms))
        r = env.result()
        saved = r.outcome == "save"
        s = 1.0 if saved else 0.5 * math.exp(-near / NEAR_SCALE)
        # Upright: full credit while the base's up-axis stays above the fall line, less the further it tipped.
        s += 0.5 * (0.0 if r.keeper_fell else 1.0) + 0.25 * min(max(low / FALL_UP, 0.0), 1.0)
        s -= 2.0 * max(0.0, r.max_speed_ratio_go2 - 1.0)
        total += s
        outcomes.append(r.outcome if not r.keeper_fell else r.outcome + "+fell")
    return total / len(shots), {"outcomes": outcomes}


def search(generations: int, population: int, minutes: float, seed: int, cfg: EnvConfig,
           init: dict | None = None, dump: str = "", sigma0: float = 0.2, repeats: int = 1) -> dict:
    """Cross-entropy search from the current constants; returns the best candidate found."""
    rng = np.random.default_rng(seed)
    env, _ = make_design_env(cfg)
    mean = pack(DIVE_POSES, DIVE_DURATIONS) if init is None else pack(init["poses"], init["durations"])
    sigma = np.r_[np.full(36, sigma0), np.full(3, 0.2 * sigma0)]
    floor = np.r_[np.full(36, 0.03), np.full(3, 0.005)]
    n_elite = max(2, population // 4)
    best_x, (best_s, best_info) = mean.copy(), score(env, mean, seed=1000, repeats=repeats)
    history = [best_s]
    print(f"[design] start: {best_s:.3f} {best_info['outcomes']}", flush=True)
    t0 = time.perf_counter()
    for g in range(generations):
        xs = mean + sigma * rng.standard_normal((population, mean.size))
        xs[:, :36] = np.clip(xs[:, :36], _LO, _HI)
        xs[:, 36:] = np.maximum(xs[:, 36:], MIN_DURATION)
        scores = []
        for x in xs:
            s, info = score(env, x, seed=1000, repeats=repeats)   # common random numbers: the same jitter for all
            scores.append(s)
            if s > best_s:
                best_x, best_s, best_info = x.copy(), s, info
        order = np.argsort(scores)[::-1][:n_elite]
        elite = xs[order]
        mean = elite.mean(axis=0)
        sigma = np.maximum(elite.std(axis=0), floor)
        history.append(float(max(scores)))
        if dump:
            poses, durations = unpack(best_x)
            with open(dump, "w") as f:
                json.dump({"poses": poses, "durations": durations, "score": best_s, "generation": g}, f)
        print(f"[design] gen {g}: best {max(scores):.3f} elite mean {np.mean(np.array(scores)[order]):.3f} "
              f"overall {best_s:.3f} {best_info['outcomes']} ({time.perf_counter() - t0:.0f} s)", flush=True)
        if time.perf_counter() - t0 > 60 * minutes:
            break
    # Re-score the best on fresh jitter seeds, so that a lucky candidate shows.
    check, check_info = score(env, best_x, seed=5000, repeats=repeats)
    poses, durations = unpack(best_x)
    return {"poses": poses, "durations": durations, "score": best_s, "rescore": check,
            "rescore_outcomes": check_info["outcomes"], "history": history,
            "generations": generations, "population": population, "seed": seed}


def main(argv: list[str] | None = None) -> int:
    ap = OneLineParser(prog="python -m actors.keeper_design", description=__doc__.splitlines()[0])
    ap.add_argument("--generations", type=int, default=12)
    ap.add_argument("--population", type=int, default=16)
    ap.add_argument("--minutes", type=float, default=10.0)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", default="", help="write the result here (and the best so far after every generation)")
    ap.add_argument("--repeats", type=int, default=1, help="jitter seeds per design shot")
    ap.add_argument("--sigma", type=float, default=0.2, help="initial search spread of the pose angles (rad)")
    ap.add_argument("--init", default="", help="start from the poses and durations of this JSON (default: the constants)")
    args = ap.parse_args(argv)
    if args.generations < 1 or args.population < 4 or args.minutes <= 0 or args.sigma <= 0 or args.repeats < 1:
        ap.error("needs --generations >= 1, --population >= 4, --minutes > 0, --sigma > 0 and --repeats >= 1")
    if args.json and Path(args.json).exists():     # minutes of search: refused before it starts, not replaced
        print(f"error: --json {args.json} exists (not overwritten)", file=sys.stderr)
        return 2
    init = None
    if args.init:
        with open(args.init) as f:
            init = json.load(f)
    out = search(args.generations, args.population, args.minutes, args.seed, EnvConfig(), init, args.json, args.sigma, args.repeats)
    print("DIVE_POSES = (")
    for p in out["poses"]:
        print(f"    {p},")
    print(")")
    print(f"DIVE_DURATIONS = {out['durations']}")
    print(json.dumps({k: out[k] for k in ("score", "rescore", "rescore_outcomes")}))
    if args.json:
        with open(args.json, "w") as f:
            json.dump(out, f, indent=1)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
