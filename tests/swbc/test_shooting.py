"""Acceptance properties of the reference shooting skill (swbc.shooting.ShootingSWBC) at small N.

The full measurement (N ≥ 100 per cell) is ``actors.check_shooter.shooter_metrics``; these tests check the
same properties on a few seeds.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from actors.env import PenaltyEnv
from configs.schema import EnvConfig, LaunchConfig, SkillsConfig
from swbc.core import CommandError, KeeperCommand, ShooterCommand
from swbc.shooting import ShootingSWBC

N = 6
CENTERS = EnvConfig().pitch.region_centers


def _cfg(beta: float = 0.8) -> EnvConfig:
    return EnvConfig(skills=SkillsConfig(shooter="reference", keeper="hold"),
                     launch=LaunchConfig(mode="scaled", beta=beta))


def _episode(env: PenaltyEnv, seed: int, target: float):
    env.reset(seed=seed)
    while env.agents:
        env.step_commands(ShooterCommand(target), KeeperCommand("defer"))
    return env.result()


@pytest.fixture(scope="module")
def fixed_results() -> dict[int, list]:
    env = PenaltyEnv(_cfg())
    return {r: [_episode(env, 100 + i, CENTERS[r]) for i in range(N)] for r in range(len(CENTERS))}


def test_factory_builds_the_reference_shooter() -> None:
    env = PenaltyEnv(_cfg())
    assert isinstance(env.shooter, ShootingSWBC)


@pytest.mark.parametrize("bad", [float("nan"), float("inf"), "0.85", None, 1, KeeperCommand("defer")])
def test_bad_commands_rejected(bad) -> None:
    env = PenaltyEnv(_cfg())
    env.reset(seed=0)
    with pytest.raises(CommandError):
        if isinstance(bad, (float, str)) or bad is None:
            env.shooter.set_command(ShooterCommand(bad))   # the command type validates, too
        else:
            env.shooter.set_command(bad)


def test_torques_inside_limits(fixed_results) -> None:
    results = [r for rs in fixed_results.values() for r in rs]
    assert max(r.max_torque_ratio for r in results) <= 1.0 + 1e-9


def test_no_fall_before_contact(fixed_results) -> None:
    results = [r for rs in fixed_results.values() for r in rs]
    assert all(r.outcome != "fall" for r in results), [r.outcome for r in results]
    assert all(math.isfinite(r.t_contact) for r in results)


def test_fixed_command_hits_the_commanded_region(fixed_results) -> None:
    for region, results in fixed_results.items():
        hits = sum(r.side == region for r in results)
        assert hits >= N - 1, (region, [(r.outcome, r.side, r.crossing_y) for r in results])


def test_assist_stays_inside_its_bound_and_is_reported(fixed_results) -> None:
    """The G1's assist is a pelvis torque only (the legs track the CoM): its force impulse is zero, its
    angular impulse is reported and stays inside the torque bound (0.3 × weight × 0.5 m lever)."""
    bound = 0.3 * EnvConfig().robots.mass_scale * 33.341 * 9.81
    for rs in fixed_results.values():
        for r in rs:
            assert r.assist_impulse_g1 == 0.0
            assert 0.0 < r.assist_angular_impulse_g1 <= 0.5 * bound * r.sim_steps * 0.002 + 1e-6


def test_state_blob_is_plain_copies() -> None:
    env = PenaltyEnv(_cfg())
    env.reset(seed=0)
    for _ in range(5):
        env.step_commands(ShooterCommand(0.85))
    blob = env.shooter.get_state()
    before = {k: (v.copy() if isinstance(v, np.ndarray) else v) for k, v in blob.items() if k != "plan"}
    blob["q_ik"][:] = 99.0
    blob["plan"]["com"][:] = 99.0
    again = env.shooter.get_state()
    np.testing.assert_array_equal(again["q_ik"], before["q_ik"])
    assert not np.any(again["plan"]["com"] == 99.0)


def test_snapshot_restore_is_exact_mid_kick() -> None:
    env = PenaltyEnv(_cfg())
    env.reset(seed=3)
    t_plant = env.shooter.starts["shift3"] + 0.1       # the plant foot is down, the kick is coming
    while env.data.time < t_plant:
        env.step_commands(ShooterCommand(0.85))
    snap = env.snapshot()

    def run() -> list[np.ndarray]:
        out = []
        for i in range(8):
            env.step_commands(ShooterCommand(-0.85 if i == 2 else None) if i == 2 else None)
            out.append(env.data.qpos.copy())
            if not env.agents:
                break
        return out

    first = run()
    env.restore(snap)
    second = run()
    assert len(first) == len(second)
    for a, b in zip(first, second, strict=True):
        np.testing.assert_array_equal(a, b)


def _trajectory(beta: float, seed: int) -> tuple[list[tuple[float, np.ndarray]], float, np.ndarray, object]:
    env = PenaltyEnv(_cfg(beta))
    launched: list[np.ndarray] = []
    orig = env._launch

    def launch() -> None:
        orig()
        d, sc = env.data, env.scene
        launched.append(d.qvel[sc.ball_dof:sc.ball_dof + 3].copy())

    env._launch = launch
    env.reset(seed=seed)
    traj = []
    while env.agents:
        traj.append((float(env.data.time), env.data.qpos[env.scene.g1.qpos_adr].copy()))
        env.step_commands(ShooterCommand(CENTERS[1]))
    res = env.result()
    return traj, res.t_contact, launched[0] if launched else np.full(3, np.nan), res


def test_launch_scaling_keeps_direction_and_the_body_trajectory_up_to_contact() -> None:
    a, tc_a, va, ra = _trajectory(0.8, 3)      # a seed whose episode reaches contact
    b, tc_b, vb, rb = _trajectory(1.0, 3)
    assert math.isfinite(tc_a) and tc_a == tc_b
    assert ra.contact_speed == rb.contact_speed
    assert np.linalg.norm(va) == pytest.approx(8.0) and np.linalg.norm(vb) == pytest.approx(10.0)
    np.testing.assert_allclose(va / np.linalg.norm(va), vb / np.linalg.norm(vb), atol=1e-12)
    before = [(t, q) for t, q in a if t <= tc_a]
    assert len(before) > 10
    for (ta, qa), (tb, qb) in zip(before, b, strict=False):
        assert ta == tb
        np.testing.assert_array_equal(qa, qb)


def test_command_revision_early_lands_late_does_not() -> None:
    env = PenaltyEnv(_cfg())
    dec = 1.0 / env.cfg.timing.decision_hz
    early, late = [], []
    for seed in range(200, 203):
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
    assert sum(early) >= 2 and sum(late) <= 1, (early, late)


def test_revision_curve_falls_monotonically_with_the_lead() -> None:
    """Switching later never lands more often: per seed, the ball's landing point moves monotonically from
    the new region back to the old one as the switch comes closer to contact (no late bump)."""
    from actors.check_shooter import _cfg as check_cfg

    env = PenaltyEnv(check_cfg(_cfg()))
    dt = 1.0 / env.cfg.timing.control_hz
    leads = (0.6, 0.4, 0.32, 0.26, 0.2, 0.14, 0.1, 0.05)
    for seed in (210, 211):
        env.reset(seed=seed)
        snaps = []
        while env.agents:
            snaps.append(env.snapshot())
            env.step_commands(ShooterCommand(CENTERS[0]), KeeperCommand("defer"))
        tc = env.result().t_contact
        ys = []
        for lead in leads:
            env.restore(snaps[int(round((tc - lead) / dt))])
            while env.agents:
                env.step_commands(ShooterCommand(CENTERS[1]))
            res = env.result()
            assert math.isfinite(res.crossing_y), (seed, lead, res.outcome)
            ys.append(res.crossing_y)
        # the region-1 end of the curve lands in region 1, the late end in region 0
        assert CENTERS[1] - 0.35 <= ys[0] <= CENTERS[1] + 0.35, ys
        assert ys[-1] < CENTERS[0] + 0.35, ys
        # landing in the new region never comes back once lost (no late bump) ...
        lands = [abs(y - CENTERS[1]) <= 0.35 for y in ys]
        assert lands == sorted(lands, reverse=True), (seed, ys)
        # ... and the landing point falls with the lead up to the shot-to-shot scatter of a fixed command
        # (sd ≈ 0.1 m) where the swing had finished turning; the old late bump was a 1–2 m jump
        assert all(b <= a + 0.25 for a, b in zip(ys, ys[1:], strict=False)), (seed, ys)


def test_revision_is_followed_until_contact() -> None:
    """No rule ignores late commands: a revision 0.1 s before contact still changes the swing reference."""
    env = PenaltyEnv(_cfg())
    env.reset(seed=3)
    sh = env.shooter
    t_imp = sh.starts["follow"]
    while env.data.time < t_imp - 0.15:
        env.step_commands(ShooterCommand(CENTERS[0]))
    snap = env.snapshot()
    env.step_commands(ShooterCommand(CENTERS[0]))
    keep = sh.swing_p.copy()
    env.restore(snap)
    env.step_commands(ShooterCommand(CENTERS[1]))
    # aiming further left means striking the ball further right of its centre
    assert keep[1] - sh.swing_p[1] > 1e-3
    assert dataclasses.asdict(ShooterCommand(CENTERS[1]))["target_y"] == sh.target_y


def test_restore_into_a_fresh_env_without_reset():
    """A probe worker restores snapshots into an env that never ran reset(); the kick continues identically."""
    from actors.env import PenaltyEnv
    from configs.loader import load
    from configs.schema import RunConfig

    cfg = load(RunConfig, overrides=["env.skills.keeper=hold"]).env
    a = PenaltyEnv(cfg)
    a.reset(seed=3)
    for _ in range(18):
        a.step({"initiator": 1, "responder": 0})
    snap = a.snapshot()
    b = PenaltyEnv(cfg)
    b.restore(snap)
    for _ in range(4):
        a.step({"initiator": 0, "responder": 0})
        b.step({"initiator": 0, "responder": 0})
        assert (a.data.qpos == b.data.qpos).all()
