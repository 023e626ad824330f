"""Keeper acceptance metrics for :class:`swbc.saving.SavingSWBC` (used by ``actors.check``).

Protocol (all in :class:`actors.env.PenaltyEnv`, shooter on ``hold``, keeper ``reference``):

* **committed cover** (``cover_rate``, ``fall_rate``, ``assist_impulse``, ``max_speed_ratio``): per aim region
  k, ``episodes`` episodes. The keeper defers for a random 0–0.5 s wait (the run-up), then at one decision
  the ball is launched by :meth:`PenaltyEnv.launch_ball` and ``cover(centre_k)`` is issued at that same
  decision. The shot goes toward a uniform point of region k on the goal plane at β × nominal speed
  (8 m/s at β = 0.8): half are ground shots, half are lifted with a vertical launch speed U[0, 3] m/s (they
  bounce and pass the keeper at 0.11–0.5 m); every shot starts with rolling spin. A save is the env's
  outcome ``save``: the keeper touched the ball and it stayed out of the mouth (the simulation goes on after
  the touch). ``touch_rate`` counts the touches (a touched ball may still go in), ``airborne_rate`` the
  dives with a flight phase (the keeper reported ``committed()`` at some decision).
* ``defer_cover_rate``: the same shots, but the keeper keeps deferring at the launch decision and covers
  the right region ``reaction_decisions`` decisions later (0.1 s, the paper's ℓ).
* ``cover_rate_by_beta`` / ``defer_cover_rate_by_beta``: both at β = 0.8, 0.9, 1.0.
* ``t_cover`` (s): ball-free runs (``max(10, episodes // 5)`` per region); time from the cover command until a
  keeper collision geom's world bounding box spans ``target_y`` laterally while overlapping ball height
  (z in [0, 0.4] m), checked every physics step.
* ``fall_rate``: the env's ``keeper_fell`` (base up-axis z < 0.3 before the outcome) over the committed
  episodes. ``down_after_rate`` is stricter: the keeper, left running 2 s after the outcome, is not back up
  (up-axis z < 0.7).
* ``defer_stands``: ``episodes`` full-length (4 s) episodes of pure deferral; the keeper must end upright
  (up-axis z > 0.9) and within 0.1 m of the centre line.
* ``max_speed_ratio``: max |joint speed| / speed limit of the Go2 over every episode of the check (the env's
  ``max_speed_ratio_go2``, sampled every control tick); ``envelope_share``: mean share of control ticks
  with some Go2 motor at its torque–speed envelope (``envelope_share_go2``), committed-cover episodes.

CLI: ``python -m actors.check_keeper --episodes 100 --seed 0 [--betas 0.8,0.9,1.0]``.
"""

from __future__ import annotations

import dataclasses
import json
import math
from typing import Any

import mujoco
import numpy as np

from common.cli import OneLineParser
from configs.schema import EnvConfig, LaunchConfig
from swbc.core import KeeperCommand

BETAS = (0.8, 0.9, 1.0)
BALL_BAND = (0.0, 0.4)
MAX_LIFT = 3.0
MAX_WAIT_DECISIONS = 5


def make_env(cfg: EnvConfig, beta: float):
    """A PenaltyEnv for keeper checks: shooter on hold, the reference keeper, at ``beta``."""
    from actors.env import PenaltyEnv

    cfg = dataclasses.replace(cfg, skills=dataclasses.replace(cfg.skills, shooter="hold", keeper="reference"),
                              launch=LaunchConfig(mode=cfg.launch.mode, beta=beta,
                                                  nominal_speed=cfg.launch.nominal_speed))
    return PenaltyEnv(cfg)


def shot_velocity(cfg: EnvConfig, y_goal: float, lift: float, speed: float) -> tuple[np.ndarray, np.ndarray]:
    """Linear and angular (rolling-spin) ball velocity of a shot toward (goal plane, ``y_goal``)."""
    gx = cfg.pitch.goal_distance
    h = np.array([gx, y_goal]) / math.hypot(gx, y_goal)
    vh = math.sqrt(max(speed * speed - lift * lift, 0.0))
    v = np.array([h[0] * vh, h[1] * vh, lift])
    w = np.cross([0.0, 0.0, 1.0], [v[0], v[1], 0.0]) / cfg.pitch.ball_radius
    return v, w


def launch_shot(env, v: np.ndarray, w: np.ndarray) -> None:
    """Launch the ball with linear velocity ``v`` and angular velocity ``w`` (world frame)."""
    env.launch_ball(v)
    d0 = env.scene.ball_dof
    env.data.qvel[d0 + 3:d0 + 6] = w


def _up_z(env) -> float:
    return float(env.data.xmat[env.scene.go2.root_body][8])


def _run_shots(env, region: int, n: int, rng: np.random.Generator, reaction: int | None,
               after_s: float = 0.0) -> dict[str, float]:
    """``n`` shots into ``region``; ``reaction`` None: cover at the launch decision, else defer that many."""
    cfg = env.cfg
    centre = cfg.pitch.region_centers[region]
    hw = cfg.pitch.region_half_width
    speed = cfg.launch.beta * cfg.launch.nominal_speed
    saves = falls = down = touched = airborne = 0
    impulse = angular = speed_ratio = envelope = 0.0
    cover = KeeperCommand("cover", float(centre))
    defer = KeeperCommand("defer")
    for _ in range(n):
        env.reset(seed=int(rng.integers(2**31)))
        y = float(rng.uniform(centre - hw, centre + hw))
        lift = float(rng.uniform(0.0, MAX_LIFT)) if rng.random() < 0.5 else 0.0
        wait = int(rng.integers(0, MAX_WAIT_DECISIONS + 1))
        for _ in range(wait):
            env.step_commands(None, defer)
        v, w = shot_velocity(cfg, y, lift, speed)
        launch_shot(env, v, w)
        k = 0
        flew = False
        while env.agents:
            late = reaction is not None and k < reaction
            env.step_commands(None, defer if late else cover)
            flew = flew or env.keeper.committed()
            k += 1
        res = env.result()
        saves += res.outcome == "save"
        touched += res.keeper_touched
        airborne += flew
        falls += bool(res.keeper_fell)
        impulse += res.assist_impulse_go2
        angular += res.assist_angular_impulse_go2
        speed_ratio = max(speed_ratio, res.max_speed_ratio_go2)
        envelope += res.envelope_share_go2
        if after_s > 0:
            m, d = env.model, env.data
            for _ in range(int(round(after_s / (env._substeps * m.opt.timestep)))):
                env.keeper.act(m, d)
                mujoco.mj_step(m, d, nstep=env._substeps)
            down += _up_z(env) < 0.7
    return {"rate": saves / n, "touched": touched / n, "airborne": airborne / n, "falls": falls / n,
            "down": down / n, "impulse": impulse / n, "angular": angular / n, "speed_ratio": speed_ratio,
            "envelope": envelope / n}


def _geom_spans(env, gids: np.ndarray, y: float) -> bool:
    m, d = env.model, env.data
    aabb = m.geom_aabb[gids]                      # local centre (3) and half sizes (3)
    rot = d.geom_xmat[gids].reshape(-1, 3, 3)
    centre = d.geom_xpos[gids] + np.einsum("gij,gj->gi", rot, aabb[:, :3])
    half = np.einsum("gij,gj->gi", np.abs(rot), aabb[:, 3:])
    lo, hi = centre - half, centre + half
    ok = (lo[:, 1] <= y) & (y <= hi[:, 1]) & (lo[:, 2] <= BALL_BAND[1]) & (hi[:, 2] >= BALL_BAND[0])
    return bool(ok.any())


def _t_cover(env, region: int, n: int, rng: np.random.Generator, horizon_s: float = 1.5) -> float:
    target = float(env.cfg.pitch.region_centers[region])
    m, d = env.model, env.data
    gids = np.array([g for g in env.scene.go2.geom_ids if m.geom_contype[g] or m.geom_conaffinity[g]])
    times = []
    for _ in range(n):
        env.reset(seed=int(rng.integers(2**31)))
        for _ in range(int(rng.integers(0, MAX_WAIT_DECISIONS + 1))):
            env.step_commands(None, KeeperCommand("defer"))
        env.keeper.set_command(KeeperCommand("cover", target))
        t0, found = d.time, math.nan
        while d.time - t0 < horizon_s and math.isnan(found):
            mujoco.mj_kinematics(m, d)
            env.keeper.act(m, d)
            for _ in range(env._substeps):
                mujoco.mj_step(m, d)
                mujoco.mj_kinematics(m, d)
                if _geom_spans(env, gids, target):
                    found = d.time - t0
                    break
        times.append(found)
    arr = np.array(times)
    return float(np.nanmean(arr)) if np.isfinite(arr).any() else math.nan


def _defer_stands(env, n: int, rng: np.random.Generator) -> float:
    ok = 0
    for _ in range(n):
        env.reset(seed=int(rng.integers(2**31)))
        while env.agents:
            env.step_commands(None, KeeperCommand("defer"))
        base = env.data.qpos[env.scene.go2.qpos_adr[:3]]
        ok += _up_z(env) > 0.9 and abs(float(base[1])) < 0.1
    return ok / n


def keeper_metrics(episodes: int, seed: int, cfg: EnvConfig, betas: tuple[float, ...] = BETAS,
                   reaction_decisions: int = 1) -> dict:
    """The keeper's acceptance metrics (see the module docstring); keys as documented there."""
    if episodes < 1:
        raise ValueError("episodes must be >= 1")
    rng = np.random.default_rng(seed)
    k = cfg.pitch.num_regions
    env = make_env(cfg, cfg.launch.beta)
    main = {str(r): _run_shots(env, r, episodes, rng, None, after_s=2.0) for r in range(k)}
    speed_ratio = max(v["speed_ratio"] for v in main.values())
    out: dict[str, Any] = {
        "episodes": episodes, "seed": seed, "beta": cfg.launch.beta,
        "cover_rate": {r: v["rate"] for r, v in main.items()},
        "touch_rate": {r: v["touched"] for r, v in main.items()},
        "airborne_rate": {r: v["airborne"] for r, v in main.items()},
        "t_cover": {str(r): _t_cover(env, r, max(10, episodes // 5), rng) for r in range(k)},
        "fall_rate": float(np.mean([v["falls"] for v in main.values()])),
        "down_after_rate": float(np.mean([v["down"] for v in main.values()])),
        "assist_impulse": float(np.mean([v["impulse"] for v in main.values()])),
        "assist_angular_impulse": float(np.mean([v["angular"] for v in main.values()])),
        "defer_stands": _defer_stands(env, episodes, rng),
    }
    by_beta: dict[str, dict[str, float]] = {}
    defer_by_beta: dict[str, dict[str, float]] = {}
    for beta in betas:
        key = f"{beta:.1f}"
        benv = env if math.isclose(beta, cfg.launch.beta) else make_env(cfg, beta)
        if benv is env:
            by_beta[key] = dict(out["cover_rate"])
        else:
            runs = {str(r): _run_shots(benv, r, episodes, rng, None) for r in range(k)}
            by_beta[key] = {r: v["rate"] for r, v in runs.items()}
            speed_ratio = max(speed_ratio, *(v["speed_ratio"] for v in runs.values()))
        deferred = {str(r): _run_shots(benv, r, episodes, rng, reaction_decisions) for r in range(k)}
        defer_by_beta[key] = {r: v["rate"] for r, v in deferred.items()}
        speed_ratio = max(speed_ratio, *(v["speed_ratio"] for v in deferred.values()))
    out["cover_rate_by_beta"] = by_beta
    out["defer_cover_rate_by_beta"] = defer_by_beta
    key = f"{cfg.launch.beta:.1f}"
    out["defer_cover_rate"] = defer_by_beta.get(key, {})
    out["max_speed_ratio"] = speed_ratio
    out["envelope_share"] = float(np.mean([v["envelope"] for v in main.values()]))
    out["reaction_delay_s"] = reaction_decisions / cfg.timing.decision_hz
    return out


def main(argv: list[str] | None = None) -> int:
    ap = OneLineParser(prog="python -m actors.check_keeper", description=__doc__.splitlines()[0])
    ap.add_argument("--episodes", type=int, default=100)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--betas", default=",".join(f"{b:.1f}" for b in BETAS),
                    help="comma-separated launch scales for the cover-rate-by-β rows (default 0.8,0.9,1.0)")
    args = ap.parse_args(argv)
    try:
        betas = tuple(float(b) for b in args.betas.split(","))
    except ValueError:
        ap.error(f"--betas must be comma-separated numbers, got {args.betas!r}")
    if args.episodes < 1 or not all(b > 0 for b in betas):
        ap.error("needs --episodes >= 1 and every β > 0")
    print(json.dumps(keeper_metrics(args.episodes, args.seed, EnvConfig(), betas=betas), indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
