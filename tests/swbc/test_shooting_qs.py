"""Acceptance properties of the quasi-static shooter (swbc.shooting_qs.QuasiStaticShooter) at small N.

The full measurement is ``python -m swbc.check_shooter --shooter quasistatic --episodes N``; these tests check
the same properties on a few seeds (each episode is deterministic given its seed).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from actors.env import PenaltyEnv
from configs.schema import EnvConfig, LaunchConfig, SkillsConfig
from swbc.core import CommandError, KeeperCommand, ShooterCommand
from swbc.shooting_qs import QuasiStaticShooter

SEEDS = (100, 101, 102)
CENTERS = EnvConfig().pitch.region_centers


def _cfg(beta: float = 0.8) -> EnvConfig:
    return EnvConfig(skills=SkillsConfig(shooter="quasistatic", keeper="hold"),
                     launch=LaunchConfig(mode="scaled", beta=beta))


def _episode(env: PenaltyEnv, seed: int, target: float):
    env.reset(seed=seed)
    while env.agents:
        env.step_commands(ShooterCommand(target), KeeperCommand("defer"))
    return env.result()


@pytest.fixture(scope="module")
def env() -> PenaltyEnv:
    return PenaltyEnv(_cfg())


@pytest.fixture(scope="module")
def fixed_results(env) -> dict[int, list]:
    return {r: [_episode(env, s, CENTERS[r]) for s in SEEDS] for r in range(len(CENTERS))}


def test_factory_builds_the_quasistatic_shooter(env) -> None:
    assert isinstance(env.shooter, QuasiStaticShooter)


@pytest.mark.parametrize("bad", [float("nan"), float("inf"), "0.85", None])
def test_bad_target_rejected_by_the_command(bad) -> None:
    with pytest.raises(CommandError):
        ShooterCommand(bad)


@pytest.mark.parametrize("bad", [0.85, 1, KeeperCommand("defer"), None])
def test_bad_commands_rejected_by_the_skill(env, bad) -> None:
    env.reset(seed=0)
    with pytest.raises(CommandError):
        env.shooter.set_command(bad)


def test_no_fall_and_contact_every_episode(fixed_results) -> None:
    results = [r for rs in fixed_results.values() for r in rs]
    assert all(r.outcome != "fall" for r in results), [r.outcome for r in results]
    assert all(math.isfinite(r.t_contact) for r in results)


def test_fixed_command_hits_the_commanded_region(fixed_results) -> None:
    for region, results in fixed_results.items():
        assert all(r.side == region for r in results), (region, [(r.outcome, r.side, r.crossing_y) for r in results])


def test_torques_inside_limits(fixed_results) -> None:
    results = [r for rs in fixed_results.values() for r in rs]
    assert max(r.max_torque_ratio for r in results) <= 1.0 + 1e-9


def test_assist_is_bounded_and_reported(env) -> None:
    env.reset(seed=5)
    sh = env.shooter
    bound = env.cfg.skills.max_assist_fraction * env.scene.g1.total_mass * 9.81
    forces, torques = [], []
    orig = sh.act

    def act(model, data):
        orig(model, data)
        w = sh.assist_wrench()
        np.testing.assert_array_equal(w, data.xfrc_applied[env.scene.g1.root_body])
        forces.append(float(np.linalg.norm(w[:3])))
        torques.append(float(np.linalg.norm(w[3:])))

    sh.act = act
    try:
        for _ in range(10):
            env.step_commands(ShooterCommand(CENTERS[1]))
    finally:
        del sh.act
    assert max(forces) <= bound + 1e-6 and max(torques) <= bound * sh.assist.gains.lever + 1e-6
    assert env.state.assist_impulse["g1"] > 0.0


def test_state_blob_is_plain_copies(env) -> None:
    env.reset(seed=0)
    for _ in range(5):
        env.step_commands(ShooterCommand(0.85))
    blob = env.shooter.get_state()
    before = {k: (v.copy() if isinstance(v, np.ndarray) else v) for k, v in blob.items()}
    for v in blob.values():
        if isinstance(v, np.ndarray):
            v[...] = 99.0
    again = env.shooter.get_state()
    for k, v in before.items():
        np.testing.assert_array_equal(again[k], v)


def test_snapshot_restore_is_exact_mid_kick(env) -> None:
    env.reset(seed=3)
    t_plant = env.shooter.starts["shift3"] + 0.1       # the plant foot is down, the kick is coming
    while env.data.time < t_plant:
        env.step_commands(ShooterCommand(0.85))
    snap = env.snapshot()

    def run() -> list[np.ndarray]:
        out = []
        for i in range(8):
            env.step_commands(ShooterCommand(-0.85) if i == 2 else None)
            out.append(env.data.qpos.copy())
            if not env.agents:
                break
        return out

    first = run()
    env.restore(snap)
    second = run()
    assert len(first) == len(second) == 8
    for a, b in zip(first, second, strict=True):
        np.testing.assert_array_equal(a, b)


def _trajectory(beta: float, seed: int):
    env = PenaltyEnv(_cfg(beta))
    env.reset(seed=seed)
    traj = []
    while env.agents:
        traj.append((float(env.data.time), env.data.qpos[env.scene.g1.qpos_adr].copy()))
        env.step_commands(ShooterCommand(CENTERS[1]))
    return traj, env.result()


def test_body_trajectory_up_to_contact_is_the_same_for_every_beta() -> None:
    a, ra = _trajectory(0.8, 3)
    b, rb = _trajectory(1.0, 3)
    assert math.isfinite(ra.t_contact) and ra.t_contact == rb.t_contact
    assert ra.contact_speed == rb.contact_speed
    assert ra.ball_speed == pytest.approx(8.0) and rb.ball_speed == pytest.approx(10.0)
    before = [(t, q) for t, q in a if t <= ra.t_contact]
    assert len(before) > 10
    for (ta, qa), (tb, qb) in zip(before, b, strict=False):
        assert ta == tb
        np.testing.assert_array_equal(qa, qb)


def test_command_revision_early_lands_late_does_not(env) -> None:
    dec = 1.0 / env.cfg.timing.decision_hz
    early, late = [], []
    for seed in (200, 201):
        env.reset(seed=seed)
        snaps = []
        while env.agents:
            snaps.append(env.snapshot())
            env.step_commands(ShooterCommand(CENTERS[0]))
        tc = env.result().t_contact
        assert math.isfinite(tc)
        for lead, out in ((0.6, early), (0.05, late)):
            env.restore(snaps[int(round((tc - lead) / dec))])
            while env.agents:
                env.step_commands(ShooterCommand(CENTERS[1]))
            out.append(env.result().side == 1)
    assert all(early) and not any(late), (early, late)


def test_revision_is_followed_until_contact(env) -> None:
    """No rule ignores late commands: a revision 0.1 s before contact still turns the body's aim."""
    env.reset(seed=3)
    sh = env.shooter
    t_imp = sh.starts["follow"]
    while env.data.time < t_imp - 0.15:
        env.step_commands(ShooterCommand(CENTERS[0]))
    snap = env.snapshot()
    env.step_commands(ShooterCommand(CENTERS[0]))
    keep = (sh.psi, sh.swing_p.copy())
    env.restore(snap)
    env.step_commands(ShooterCommand(CENTERS[1]))
    assert sh.psi - keep[0] > 1e-3
    assert keep[1][1] - sh.swing_p[1] > 1e-4      # aiming further left: the foot comes in further right
