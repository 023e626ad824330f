"""Acceptance measurements of the G1 shooting skill (``env.skills.shooter``), against a holding keeper.

``shooter_metrics(episodes, seed, cfg)`` returns plain JSON-able numbers:

* ``hit_rate`` {region: rate}: fixed command = the region centre for the whole episode; a hit is the env's
  realized ``side`` == region;
* ``fall_rate``: fixed-command episodes ending in ``fall`` (pelvis low before contact);
* ``contact_time_mean_s`` / ``contact_time_std_s``: when the first foot–ball contact starts, over the
  fixed-command episodes (the start pose is jittered, so the run-up and its timing vary);
* ``contact_speed_contact_mode`` (mean, min m/s): ball speed when the first contact ends with
  ``launch: contact`` (nothing rescaled); ``launch_speed`` {β: mean}: ball speed after the ``scaled``
  launch protocol at β = 0.8, 0.9, 1.0 (the body's motion is the same at every β);
* ``revision_success`` {lead: rate}: from each nominal episode (region k = i mod K) the command switches
  to the next region at the control tick ``lead`` s before that episode's contact (branching from the
  env snapshot at that tick; these runs decide at the control rate); success = the ball lands in the new
  region. Leads on the 20 ms grid up to :data:`FINE_MAX` s and :data:`COARSE_LEADS` above;
* ``commitment_lead_s``: the persistent-loss commitment lead of the curve (:func:`commitment_lead`);
* ``max_speed_ratio`` (max |q̇| / speed limit of the G1's joints over all fixed-command episodes, those
  with ``launch: contact`` included, where the episode runs until the slower ball crosses), ``envelope_share``
  (share of control ticks with some G1 motor at its torque–speed envelope), ``assist_impulse`` and
  ``assist_angular_impulse`` (mean ∫|external force| dt, ∫|external torque| dt on the G1 per episode),
  ``wall_per_episode_s`` and ``realtime_factor`` (simulated over wall time, one core).

``body_sweep(episodes, seed, cfg, scales)`` measures ``commitment_lead_s`` (and the curve) for each
``RobotParams`` variant (torque, mass and sole-friction scales): the issue's falsifiable prediction is
that stronger or lighter legs commit later (a smaller lead); the friction variants test the mechanism
the skill's design predicts (a revision after the plant foot is down turns the body on that foot).

``python -m actors.check_shooter --episodes 20 --seed 0`` prints the JSON; ``python -m actors.check`` runs
both skills.
"""

from __future__ import annotations

import dataclasses
import json
import math
import sys
import time

import numpy as np

from actors.env import PenaltyEnv
from common.cli import OneLineParser
from configs.schema import EnvConfig
from swbc.core import KeeperCommand, ShooterCommand

#: 20 ms grid of revision leads up to FINE_MAX s, then coarser leads.
FINE_MAX = 0.6
COARSE_LEADS = (1.0, 0.9, 0.8, 0.7)
BETAS = (0.8, 0.9, 1.0)
#: Body variants of the sweep: (label, torque_scale, mass_scale, foot_friction_scale).
BODY_SCALES = (("torque 0.75", 0.75, 1.0, 1.0), ("nominal", 1.0, 1.0, 1.0), ("torque 1.5", 1.5, 1.0, 1.0),
               ("mass 0.8", 1.0, 0.8, 1.0), ("mass 1.2", 1.0, 1.2, 1.0),
               ("friction 0.5", 1.0, 1.0, 0.5), ("friction 1.5", 1.0, 1.0, 1.5))


def revision_leads(control_hz: float) -> tuple[float, ...]:
    """The leads of the revision curve (s, descending): whole control ticks up to FINE_MAX, then coarse."""
    tick = 1.0 / control_hz
    n = int(round(FINE_MAX / tick))
    fine = [round(k * tick, 6) for k in range(1, n + 1)]
    return tuple(sorted(set(fine) | set(COARSE_LEADS), reverse=True))


def _cfg(cfg: EnvConfig, beta: float | None = None, mode: str | None = None) -> EnvConfig:
    """The configured shooter against a holding keeper, deciding at the control rate (a fixed command is
    the same episode at any decision rate; a revision can then fall on any control tick)."""
    shooter = cfg.skills.shooter if cfg.skills.shooter != "hold" else "reference"
    skills = dataclasses.replace(cfg.skills, shooter=shooter, keeper="hold")
    launch = cfg.launch
    if beta is not None:
        launch = dataclasses.replace(launch, mode="scaled", beta=beta)
    if mode is not None:
        launch = dataclasses.replace(launch, mode=mode)
    timing = dataclasses.replace(cfg.timing, decision_hz=cfg.timing.control_hz)
    return dataclasses.replace(cfg, skills=skills, launch=launch, timing=timing)


def _run(env: PenaltyEnv, seed: int, target: float, snapshot_after: float | None = None
         ) -> tuple[object, dict[int, object], float]:
    """One fixed-command episode; returns (result, {control tick: snapshot} from ``snapshot_after`` s on,
    wall seconds)."""
    t0 = time.perf_counter()
    env.reset(seed=seed)
    snaps: dict[int, object] = {}
    cmd = ShooterCommand(target)
    keeper = KeeperCommand("defer")
    dt = 1.0 / env.cfg.timing.control_hz
    tick = 0
    while env.agents:
        if snapshot_after is not None and tick * dt >= snapshot_after - 1e-9:
            snaps[tick] = env.snapshot()
        env.step_commands(cmd, keeper)
        tick += 1
    return env.result(), snaps, time.perf_counter() - t0


def _branch(env: PenaltyEnv, snap, target: float) -> int:
    env.restore(snap)
    cmd = ShooterCommand(target)
    while env.agents:
        env.step_commands(cmd)
    return env.result().side


def commitment_lead(curve: dict[float, float], level: float = 0.5) -> float:
    """Persistent-loss commitment lead (the paper's Definition 1 on a revision curve): the lead below
    which success stays under ``level`` at every shorter lead, interpolated linearly between the last
    lead that still reaches ``level`` and the next shorter one. NaN when no lead reaches ``level``; the
    shortest lead when even that one still does."""
    leads = sorted(curve)                     # ascending: short leads first
    if not leads or max(curve.values()) < level:
        return math.nan
    if curve[leads[0]] >= level:
        return float(leads[0])
    for short, long in zip(leads, leads[1:], strict=False):
        if curve[long] >= level:
            rs, rl = curve[short], curve[long]
            return float(short + (long - short) * (level - rs) / (rl - rs))
    return math.nan


def revision_curve(env: PenaltyEnv, episodes: int, seed: int, centers: list[float],
                   leads: tuple[float, ...]) -> tuple[dict[float, float], dict[float, int], list]:
    """Success of a switch to the next region at each lead, from ``episodes`` nominal runs; also returns
    the per-lead counts and the nominal results."""
    k = len(centers)
    dt = 1.0 / env.cfg.timing.control_hz
    hits = {ell: 0 for ell in leads}
    counts = {ell: 0 for ell in leads}
    nominal = []
    for i in range(episodes):
        r = i % k
        shooter = env.shooter
        env.reset(seed=seed + i)
        planned = shooter.contact_time() if hasattr(shooter, "contact_time") else 0.0
        res, snaps, _ = _run(env, seed + i, centers[r], snapshot_after=max(planned - max(leads) - 0.3, 0.0))
        nominal.append(res)
        if not math.isfinite(res.t_contact):
            continue
        for ell in leads:
            j = int(round((res.t_contact - ell) / dt))
            if j not in snaps:
                continue
            counts[ell] += 1
            hits[ell] += int(_branch(env, snaps[j], centers[(r + 1) % k]) == (r + 1) % k)
    curve = {ell: hits[ell] / counts[ell] if counts[ell] else math.nan for ell in leads}
    return curve, counts, nominal


def shooter_metrics(episodes: int, seed: int, cfg: EnvConfig) -> dict:
    centers = list(cfg.pitch.region_centers)
    k = len(centers)
    env = PenaltyEnv(_cfg(cfg))
    t_start = time.perf_counter()

    hits = {str(r): 0 for r in range(k)}
    falls = 0
    t_contacts, walls, sim_t, speed_ratio, envelope, impulses, angular = [], [], [], 0.0, [], [], []
    for i in range(episodes):
        for r in range(k):
            res, _, wall = _run(env, seed + i, centers[r])
            hits[str(r)] += int(res.side == r)
            falls += int(res.outcome == "fall")
            walls.append(wall)
            sim_t.append(res.sim_steps * env.model.opt.timestep)
            speed_ratio = max(speed_ratio, res.max_speed_ratio_g1)
            envelope.append(res.envelope_share_g1)
            impulses.append(res.assist_impulse_g1)
            angular.append(res.assist_angular_impulse_g1)
            if math.isfinite(res.t_contact):
                t_contacts.append(res.t_contact)
        if (i + 1) % max(1, episodes // 10) == 0 or i + 1 == episodes:
            print(f"[check] shooter fixed commands {i + 1}/{episodes}, {time.perf_counter() - t_start:.0f} s",
                  file=sys.stderr)

    leads = revision_leads(cfg.timing.control_hz)
    curve, counts, _ = revision_curve(env, episodes, seed, centers, leads)
    print(f"[check] shooter revision curve done, {time.perf_counter() - t_start:.0f} s", file=sys.stderr)

    cenv = PenaltyEnv(_cfg(cfg, mode="contact"))
    contact_speeds = []
    for i in range(episodes):
        res, _, _ = _run(cenv, seed + i, centers[i % k])
        speed_ratio = max(speed_ratio, res.max_speed_ratio_g1)
        if math.isfinite(res.contact_speed):
            contact_speeds.append(res.contact_speed)
    launch = {}
    for beta in BETAS:
        benv = PenaltyEnv(_cfg(cfg, beta))
        runs = [_run(benv, seed + i, centers[i % k])[0] for i in range(min(episodes, 10))]
        speed_ratio = max([speed_ratio] + [r.max_speed_ratio_g1 for r in runs])
        ls = [r.ball_speed for r in runs if math.isfinite(r.ball_speed)]
        launch[str(beta)] = float(np.mean(ls)) if ls else math.nan

    valid = {ell: v for ell, v in curve.items() if not math.isnan(v)}
    n_fixed = episodes * k
    return {
        "hit_rate": {r: hits[r] / episodes for r in hits},
        "fall_rate": falls / n_fixed,
        "contact_time_mean_s": float(np.mean(t_contacts)) if t_contacts else math.nan,
        "contact_time_std_s": float(np.std(t_contacts)) if t_contacts else math.nan,
        "contact_speed_contact_mode": {"mean": float(np.mean(contact_speeds)) if contact_speeds else math.nan,
                                       "min": float(np.min(contact_speeds)) if contact_speeds else math.nan},
        "launch_speed": launch,
        "revision_success": {f"{ell:g}": curve[ell] for ell in leads},
        "revision_counts": {f"{ell:g}": counts[ell] for ell in leads},
        "commitment_lead_s": commitment_lead(valid),
        "max_speed_ratio": float(speed_ratio),
        "envelope_share": float(np.mean(envelope)),
        "assist_impulse": float(np.mean(impulses)),
        "assist_angular_impulse": float(np.mean(angular)),
        "wall_per_episode_s": float(np.mean(walls)),
        "realtime_factor": float(np.sum(sim_t) / np.sum(walls)),
    }


def body_sweep(episodes: int, seed: int, cfg: EnvConfig,
               scales: tuple[tuple[str, float, float, float], ...] = BODY_SCALES, calibrate: bool = True) -> list[dict]:
    """The commitment lead (and revision curve) for each body variant (label, torque_scale, mass_scale,
    foot_friction_scale), each with the kick's direction calibrated for that body (``calibrate``)."""
    leads = revision_leads(cfg.timing.control_hz)
    out = []
    for label, torque, mass, friction in scales:
        robots = dataclasses.replace(cfg.robots, torque_scale=torque, mass_scale=mass,
                                     foot_friction_scale=friction)
        vcfg = dataclasses.replace(cfg, robots=robots)
        env = PenaltyEnv(_cfg(vcfg))
        t0 = time.perf_counter()
        calib = None
        if calibrate and hasattr(env.shooter, "set_geometry"):
            # the kick's ball direction depends on the body: calibrate it for this body first (as a user
            # would after changing the robot), so the curve measures reachability, not aim
            calib = calibrate_direction(max(3, episodes // 3), seed + 1000, vcfg)
            if 0.5 < calib["direction_gain"] < 2.0:          # a body that cannot kick keeps the shipped one
                env.shooter.set_geometry(dataclasses.replace(
                    env.shooter.geom, direction_gain=calib["direction_gain"],
                    direction_offset=calib["direction_offset"]))
        curve, counts, nominal = revision_curve(env, episodes, seed, list(cfg.pitch.region_centers), leads)
        valid = {ell: v for ell, v in curve.items() if not math.isnan(v)}
        out.append({"label": label, "torque_scale": torque, "mass_scale": mass, "foot_friction_scale": friction,
                    "commitment_lead_s": commitment_lead(valid),
                    "revision_success": {f"{ell:g}": curve[ell] for ell in leads},
                    "nominal_hit_rate": float(np.mean([r.side == i % len(cfg.pitch.region_centers)
                                                       for i, r in enumerate(nominal)])),
                    "direction_calibration": calib})
        print(f"[check] body {label}: commitment lead {out[-1]['commitment_lead_s']:.3f} s "
              f"({time.perf_counter() - t0:.0f} s)", file=sys.stderr)
    return out


def calibrate_direction(episodes: int, seed: int, cfg: EnvConfig, aims: tuple[float, ...] | None = None) -> dict:
    """Fit the kick's ball direction against the body's aim: run nominal kicks with the skill's direction
    calibration switched off (gain 1, offset 0) at each target in ``aims`` (default: every region centre
    and the goal's centre) and fit ``ball direction = offset + gain × body aim`` by least squares."""
    env = PenaltyEnv(_cfg(cfg))
    shooter = env.shooter
    if not hasattr(shooter, "set_geometry"):
        raise ValueError(f"the {cfg.skills.shooter!r} shooter has no kick geometry to calibrate")
    shooter.set_geometry(dataclasses.replace(shooter.geom, direction_gain=1.0, direction_offset=0.0))
    aims = aims if aims is not None else tuple(sorted(set(cfg.pitch.region_centers) | {0.0}))
    body, ball, kicks = [], [], 0
    for target in aims:
        yaws = []
        for i in range(episodes):
            res, _, _ = _run(env, seed + i, target)
            if math.isfinite(res.launch_yaw) and res.outcome != "fall":
                yaws.append(res.launch_yaw)
        if yaws:                 # the median kick per aim: a mishit does not tilt the line
            body.append(math.atan2(target, cfg.pitch.goal_distance))
            ball.append(float(np.median(yaws)))
            kicks += len(yaws)
    if len(body) < 2:
        raise RuntimeError("too few kicks reached the ball to fit the direction calibration")
    gain, offset = np.polyfit(np.array(body), np.array(ball), 1)
    resid = np.array(ball) - (offset + gain * np.array(body))
    return {"direction_gain": float(gain), "direction_offset": float(offset),
            "residual_std_rad": float(np.std(resid)), "kicks": kicks}


def main(argv: list[str] | None = None) -> None:
    ap = OneLineParser(prog="python -m actors.check_shooter", description=__doc__.splitlines()[0])
    ap.add_argument("--episodes", type=int, default=20)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--shooter", default="reference", choices=["reference", "policy"])
    ap.add_argument("--calibrate", action="store_true",
                    help="fit the kick's direction gain and offset (KickGeometry) instead of measuring")
    args = ap.parse_args(argv)
    cfg = EnvConfig()
    cfg = dataclasses.replace(cfg, skills=dataclasses.replace(cfg.skills, shooter=args.shooter))
    if args.calibrate:
        print(json.dumps(calibrate_direction(args.episodes, args.seed, cfg), indent=2))
        return
    print(json.dumps(shooter_metrics(args.episodes, args.seed, cfg), indent=2))


if __name__ == "__main__":
    main()
