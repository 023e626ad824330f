"""Acceptance measurements of the reference shooting skill (issue 3, shooter half).

``shooter_metrics(episodes, seed, cfg)`` runs the G1 :class:`swbc.shooting.ShootingSWBC` against the
keeper's ``hold`` skill and returns plain JSON-able numbers:

* ``hit_rate`` {region: rate}: fixed command = the region centre; hit = env result ``side`` == region;
* ``fall_rate``: episodes ending in ``fall`` (pelvis low before contact), over all fixed-command runs;
* ``contact_speed`` / ``launch_speed`` {β: mean}: ball speed when the first G1–ball contact ends, before
  and after the ``scaled`` launch protocol, for β = 0.8, 0.9, 1.0;
* ``revision_success`` {lead: rate}: from each nominal episode (region k = i mod 2) the command switches to
  the other region at the control tick nearest ``t_contact − lead`` (branching from the env snapshot taken
  before that tick: these runs decide at the control rate, so a lead of 0.05 s is 0.04–0.06 s and not
  the nearest 10 Hz decision); success = the ball lands in the new region;
* ``commitment_lead_s``: where the revision curve crosses 0.5 (linear interpolation, scanning from long
  to short leads, over :data:`LEADS` and the finer :data:`FINE_LEADS` where it falls); NaN if it never
  reaches 0.5;
* ``assist_impulse`` (mean ∫|force| dt, N·s per episode) and ``assist_angular_impulse`` (mean ∫|torque| dt,
  N·m·s per episode) of the balance assist, ``max_torque_ratio`` (max over episodes),
  ``nominal_contact_s`` (mean t_contact), ``wall_per_episode_s`` and ``realtime_factor`` (simulated over
  wall time, one core).

``python -m actors.check_shooter --episodes 20 --seed 0`` prints the JSON.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
import time

import numpy as np

from actors.env import PenaltyEnv
from configs.schema import EnvConfig
from swbc.core import KeeperCommand, ShooterCommand

LEADS = (1.0, 0.9, 0.8, 0.7, 0.6, 0.5, 0.4, 0.3, 0.2, 0.1, 0.05)
#: Extra leads (s) where the curve falls, so that ``commitment_lead_s`` is not an interpolation across
#: a 0.1 s gap; reported in the same ``revision_success`` object.
FINE_LEADS = (0.36, 0.34, 0.32, 0.28, 0.26, 0.24, 0.22, 0.18, 0.16, 0.14)
BETAS = (0.8, 0.9, 1.0)


def _cfg(cfg: EnvConfig, beta: float | None = None) -> EnvConfig:
    """The shooter against a holding keeper, deciding at the control rate (a fixed command is the same
    episode at any decision rate; a revision can then fall on any control tick)."""
    shooter = cfg.skills.shooter if cfg.skills.shooter != "hold" else "reference"
    skills = dataclasses.replace(cfg.skills, shooter=shooter, keeper="hold")
    launch = cfg.launch if beta is None else dataclasses.replace(cfg.launch, mode="scaled", beta=beta)
    timing = dataclasses.replace(cfg.timing, decision_hz=cfg.timing.control_hz)
    return dataclasses.replace(cfg, skills=skills, launch=launch, timing=timing)


def _run(env: PenaltyEnv, seed: int, target: float, snapshots: bool = False) -> tuple[object, list, float]:
    """One fixed-command episode; returns (result, decision snapshots, wall seconds)."""
    t0 = time.perf_counter()
    env.reset(seed=seed)
    snaps = []
    cmd = ShooterCommand(target)
    keeper = KeeperCommand("defer")
    while env.agents:
        if snapshots:
            snaps.append(env.snapshot())
        env.step_commands(cmd, keeper)
    return env.result(), snaps, time.perf_counter() - t0


def _branch(env: PenaltyEnv, snap, target: float) -> int:
    env.restore(snap)
    cmd = ShooterCommand(target)
    while env.agents:
        env.step_commands(cmd)
    return env.result().side


def commitment_lead(curve: dict[float, float], level: float = 0.5) -> float:
    """Lead where the success-vs-lead curve first drops below ``level`` (scanning long → short)."""
    leads = sorted(curve, reverse=True)
    if not leads or curve[leads[0]] < level:
        return math.nan
    for a, b in zip(leads, leads[1:], strict=False):
        ra, rb = curve[a], curve[b]
        if ra >= level > rb:
            return float(b + (a - b) * (level - rb) / (ra - rb))
    return float(leads[-1])


def shooter_metrics(episodes: int, seed: int, cfg: EnvConfig) -> dict:
    centers = list(cfg.pitch.region_centers)
    k = len(centers)
    env = PenaltyEnv(_cfg(cfg))
    tick_dt = 1.0 / cfg.timing.control_hz
    t_start = time.perf_counter()

    hits = {str(r): 0 for r in range(k)}
    falls = 0
    impulses, angular, torque, t_contacts, walls, sim_t = [], [], 0.0, [], [], []
    leads = tuple(sorted(set(LEADS) | set(FINE_LEADS), reverse=True))
    rev_hits = {ell: 0 for ell in leads}
    rev_n = {ell: 0 for ell in leads}
    for i in range(episodes):
        for r in range(k):
            res, snaps, wall = _run(env, seed + i, centers[r], snapshots=(r == i % k))
            hits[str(r)] += int(res.side == r)
            falls += int(res.outcome == "fall")
            impulses.append(res.assist_impulse_g1)
            angular.append(res.assist_angular_impulse_g1)
            torque = max(torque, res.max_torque_ratio)
            walls.append(wall)
            sim_t.append(res.sim_steps * env.model.opt.timestep)
            if math.isfinite(res.t_contact):
                t_contacts.append(res.t_contact)
            if r != i % k or not math.isfinite(res.t_contact):
                continue
            new = (r + 1) % k
            for ell in leads:
                j = int(round((res.t_contact - ell) / tick_dt))
                if j < 0 or j >= len(snaps):
                    continue
                rev_n[ell] += 1
                rev_hits[ell] += int(_branch(env, snaps[j], centers[new]) == new)
        if (i + 1) % max(1, episodes // 10) == 0 or i + 1 == episodes:
            print(f"[check] shooter {i + 1}/{episodes} episodes (with their revision branches), "
                  f"{time.perf_counter() - t_start:.0f} s", file=sys.stderr)

    contact, launch = {}, {}
    for beta in BETAS:
        benv = PenaltyEnv(_cfg(cfg, beta))
        cs, ls = [], []
        for i in range(episodes):
            res, _, _ = _run(benv, seed + i, centers[i % k])
            if math.isfinite(res.contact_speed):
                cs.append(res.contact_speed)
                ls.append(res.ball_speed)          # EpisodeResult.ball_speed = launch speed
        contact[str(beta)] = float(np.mean(cs)) if cs else math.nan
        launch[str(beta)] = float(np.mean(ls)) if ls else math.nan

    curve = {ell: rev_hits[ell] / rev_n[ell] if rev_n[ell] else math.nan for ell in leads}
    valid = {ell: v for ell, v in curve.items() if not math.isnan(v)}
    n_fixed = episodes * k
    return {
        "hit_rate": {r: hits[r] / episodes for r in hits},
        "fall_rate": falls / n_fixed,
        "contact_speed": contact,
        "launch_speed": launch,
        "revision_success": {f"{ell:g}": curve[ell] for ell in leads},
        "commitment_lead_s": commitment_lead(valid),
        "assist_impulse": float(np.mean(impulses)),
        "assist_angular_impulse": float(np.mean(angular)),
        "max_torque_ratio": float(torque),
        "nominal_contact_s": float(np.mean(t_contacts)) if t_contacts else math.nan,
        "wall_per_episode_s": float(np.mean(walls)),
        "realtime_factor": float(np.sum(sim_t) / np.sum(walls)),
    }


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--episodes", type=int, default=20)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--shooter", default="reference", choices=["reference", "policy"])
    args = ap.parse_args(argv)
    cfg = EnvConfig()
    cfg = dataclasses.replace(cfg, skills=dataclasses.replace(cfg.skills, shooter=args.shooter))
    print(json.dumps(shooter_metrics(args.episodes, args.seed, cfg), indent=2))


if __name__ == "__main__":
    main()
