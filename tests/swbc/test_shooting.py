"""Properties of the reference shooting skill (swbc.shooting.ShootingSWBC) at small N.

The N = 100 measurement is ``python -m actors.check``; these tests check the same properties on a few
seeds, and that the commitment responds to the body: a revision at a fixed lead turns the ball further
with stronger or lighter legs, which no planner constant would do.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from actors.check_shooter import _cfg as check_cfg
from actors.check_shooter import _run
from actors.env import PenaltyEnv
from configs.schema import EnvConfig, LaunchConfig, RobotParams, SkillsConfig
from swbc.core import CommandError, KeeperCommand, ShooterCommand
from swbc.shooting import ShootingSWBC

SEEDS = (100, 101)
CENTERS = EnvConfig().pitch.region_centers


def _cfg(beta: float = 0.8, mode: str = "scaled", robots: RobotParams | None = None) -> EnvConfig:
    return EnvConfig(skills=SkillsConfig(shooter="reference", keeper="hold"),
                     launch=LaunchConfig(mode=mode, beta=beta), robots=robots or RobotParams())


def _episode(env: PenaltyEnv, seed: int, target: float):
    env.reset(seed=seed)
    while env.agents:
        env.step_commands(ShooterCommand(target), KeeperCommand("defer"))
    return env.result()


@pytest.fixture(scope="module")
def fixed_results() -> dict[int, list]:
    env = PenaltyEnv(_cfg(mode="contact"))
    return {r: [_episode(env, s, CENTERS[r]) for s in SEEDS] for r in range(len(CENTERS))}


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


def test_walks_up_and_hits_the_commanded_region_without_falling(fixed_results) -> None:
    for r, results in fixed_results.items():
        for res in results:
            assert res.outcome != "fall"
            assert math.isfinite(res.t_contact)
            assert res.side == r, f"region {r}: crossed at y = {res.crossing_y}"


def test_kicks_hard_with_no_outside_hand(fixed_results) -> None:
    """With ``launch: contact`` the ball leaves at ≥ 5 m/s, and nothing but the motors moved the G1."""
    for results in fixed_results.values():
        for res in results:
            assert res.contact_speed >= 5.0
            assert res.assist_impulse_g1 == 0.0 and res.assist_angular_impulse_g1 == 0.0


def test_the_run_up_and_its_timing_follow_the_start_pose(fixed_results) -> None:
    """The start distance is jittered, so the number of steps and the contact time differ across seeds."""
    env = PenaltyEnv(_cfg())
    steps, contacts = set(), set()
    for seed in range(12):
        env.reset(seed=seed)
        steps.add(len(env.shooter.plan.steps))
        contacts.add(round(env.shooter.contact_time(), 3))
    assert len(steps) >= 2 and len(contacts) >= 2
    assert min(steps) >= 4                                     # several steps from >= 1.5 m


def test_joint_speeds_stay_within_the_motors_no_load_speeds_up_to_contact() -> None:
    """Sampled at every control tick of the run-up and kick (after the ball has gone the body's recovery
    is not part of the skill's claim; ``actors.check`` reports the whole-episode maximum)."""
    env = PenaltyEnv(_cfg())
    h = env.scene.g1
    for seed in SEEDS:
        env.reset(seed=seed)
        worst = 0.0
        while env.agents and not env.state.launched:
            env.step_commands(ShooterCommand(CENTERS[1]), KeeperCommand("defer"))
            worst = max(worst, float(np.max(np.abs(env.data.qvel[h.dof_adr[6:]]) / h.velocity_limits)))
        assert env.state.launched and 0.15 < worst <= 1.0


def test_state_blob_is_plain_copies() -> None:
    env = PenaltyEnv(_cfg())
    env.reset(seed=1)
    for _ in range(20):
        env.step_commands(ShooterCommand(0.85))
    blob = env.shooter.get_state()
    blob["kick_ref"][:] = 99.0
    blob["plan"]["latched"][:] = 99.0
    again = env.shooter.get_state()
    assert not np.any(again["kick_ref"] == 99.0) and not np.any(again["plan"]["latched"] == 99.0)


def test_snapshot_restore_is_exact_mid_kick() -> None:
    env = PenaltyEnv(_cfg())
    env.reset(seed=3)
    t_kick = env.shooter.plan.phase_times()["kick"]
    while env.data.time < t_kick - 0.1:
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
    assert len(first) == len(second)
    for a, b in zip(first, second, strict=True):
        np.testing.assert_array_equal(a, b)


def test_launch_scaling_keeps_the_body_trajectory_up_to_contact() -> None:
    trajs = {}
    for beta in (0.8, 1.0):
        env = PenaltyEnv(_cfg(beta))
        env.reset(seed=3)
        traj = []
        while env.agents:
            traj.append(env.data.qpos[env.scene.g1.qpos_adr].copy())
            env.step_commands(ShooterCommand(CENTERS[1]))
        trajs[beta] = (traj, env.result())
    (a, ra), (b, rb) = trajs[0.8], trajs[1.0]
    assert ra.t_contact == rb.t_contact and ra.contact_speed == rb.contact_speed
    assert ra.ball_speed == pytest.approx(8.0) and rb.ball_speed == pytest.approx(10.0)
    assert ra.launch_yaw == rb.launch_yaw
    n = int(ra.t_contact / 0.1)
    for qa, qb in zip(a[:n], b[:n], strict=True):
        np.testing.assert_array_equal(qa, qb)


def test_the_body_shows_the_side_before_it_kicks() -> None:
    """From the last steps on the plant foot and the pelvis turn toward the commanded side."""
    env = PenaltyEnv(_cfg())
    yaws = {}
    for r, target in enumerate(CENTERS):
        env.reset(seed=4)
        t_view = env.shooter.contact_time() - 0.3
        while env.data.time < t_view:
            env.step_commands(ShooterCommand(target))
        rot = env.data.xmat[env.scene.g1.root_body].reshape(3, 3)
        yaws[r] = math.atan2(rot[1, 0], rot[0, 0])
    assert yaws[1] - yaws[0] > 0.1              # facing the left region vs the right one, 0.3 s before contact


def _switched_launch(robots: RobotParams, seed: int, lead: float) -> tuple[float, float]:
    """(nominal launch direction, launch direction after a switch to the other region ``lead`` s before
    contact) of one episode, in rad."""
    env = PenaltyEnv(check_cfg(_cfg(robots=robots)))
    res, snaps, _ = _run(env, seed, CENTERS[0], snapshot_after=0.0)
    tick = int(round((res.t_contact - lead) * env.cfg.timing.control_hz))
    env.restore(snaps[tick])
    while env.agents:
        env.step_commands(ShooterCommand(CENTERS[1]))
    return res.launch_yaw, env.result().launch_yaw


def test_revisions_early_land_and_late_do_not() -> None:
    early_nominal, early = _switched_launch(RobotParams(), 100, 0.5)
    _, late = _switched_launch(RobotParams(), 100, 0.04)
    new_dir = math.atan2(CENTERS[1], 7.5)
    assert abs(early - new_dir) < 0.04                 # reached the new side
    assert late < 0.5 * new_dir                        # still (mostly) on the old one
    assert early_nominal < 0.0


@pytest.mark.slow
def test_commitment_responds_to_the_body() -> None:
    """After the plant foot is down a revision has to turn the whole body on that foot, and how far it
    can turn by contact is decided by the torsion the sole's friction can hold: at a fixed lead, a
    grippier sole turns the ball further toward the new side, a slippery one less far (a planner
    constant would give the same turn for both)."""
    lead = 0.16

    def turned(robots: RobotParams) -> float:
        return float(np.mean([np.subtract(*_switched_launch(robots, seed, lead)[::-1]) for seed in SEEDS]))

    slippery, grippy = turned(RobotParams(foot_friction_scale=0.5)), turned(RobotParams(foot_friction_scale=1.5))
    assert grippy > slippery + 0.02


def test_restore_into_a_fresh_env_without_reset() -> None:
    env = PenaltyEnv(_cfg())
    env.reset(seed=2)
    for _ in range(30):
        env.step_commands(ShooterCommand(0.85))
    snap = env.snapshot()
    fresh = PenaltyEnv(_cfg())
    fresh.restore(snap)
    for _ in range(5):
        env.step_commands(None)
        fresh.step_commands(None)
    np.testing.assert_array_equal(env.data.qpos, fresh.data.qpos)


def test_set_geometry_rebuilds_the_plan() -> None:
    env = PenaltyEnv(_cfg())
    sh = env.shooter
    sh.set_geometry(dataclasses.replace(sh.geom, max_stride=0.3))
    env.reset(seed=0)
    many = len(sh.plan.steps)
    sh.set_geometry(dataclasses.replace(sh.geom, max_stride=0.6))
    env.reset(seed=0)
    assert len(sh.plan.steps) < many


def test_split_step_is_the_same_physics_as_forward_then_step() -> None:
    """The control tick runs mj_step1, the skills, then mj_step2 (no separate mj_forward): bit for bit the
    trajectory of a plain tick (mj_forward, the skills, then whole mj_steps) up to the foot–ball contact
    (where the env's launch scaling, which the plain tick leaves out, takes over the ball)."""
    import mujoco

    def trajectory(plain: bool) -> list[np.ndarray]:
        env = PenaltyEnv(_cfg())
        if plain:
            def tick() -> None:
                m, d = env.model, env.data
                mujoco.mj_forward(m, d)
                env.shooter.act(m, d)
                env.keeper.act(m, d)
                mujoco.mj_step(m, d, nstep=env._substeps)
            env._control_tick = tick
        env.reset(seed=5)
        out = []
        while env.agents and env.data.time < env.shooter.plan.phase_times()["impact"] - 0.02:
            env.step_commands(ShooterCommand(CENTERS[1]), KeeperCommand("defer"))
            out.append(np.concatenate(([env.data.time], env.data.qpos, env.data.qvel, env.data.ctrl)))
        return out

    split, plain = trajectory(False), trajectory(True)
    assert len(split) > 40 and len(plain) >= len(split)
    for a, b in zip(split, plain[:len(split)], strict=True):
        np.testing.assert_array_equal(a, b)


def test_robot_state_reads_the_robots_own_block() -> None:
    """RobotState slices the robot's contiguous dofs and reads the same M and h as indexing with them; a
    scattered index set is left to fancy indexing."""
    import mujoco

    from swbc.wbc.robot import RobotState, _block

    env = PenaltyEnv(_cfg())
    env.reset(seed=1)
    m, d = env.model, env.data
    mujoco.mj_forward(m, d)
    rs = RobotState(m, env.shooter.handle, (), ())
    rs.update(d)
    full = np.zeros((m.nv, m.nv))
    mujoco.mj_fullM(m, d, full)
    dofs = np.asarray(env.shooter.handle.dof_adr)
    np.testing.assert_array_equal(rs.M, full[np.ix_(dofs, dofs)])
    np.testing.assert_array_equal(rs.h, d.qfrc_bias[dofs])
    assert isinstance(_block(dofs), slice)
    scattered = np.array([0, 2, 3])
    assert _block(scattered) is scattered
