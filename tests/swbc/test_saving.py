"""Tests of the reference keeper skill swbc.saving.SavingSWBC (small N; the acceptance numbers are actors.check)."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from actors.check_keeper import launch_shot, make_env, shot_velocity
from configs.schema import EnvConfig, SkillsConfig
from swbc.core import CommandError, KeeperCommand
from swbc.saving import PLAN_SPEED_FRACTION, READY_QPOS, SavingSWBC, feasible_duration, quintic


@pytest.fixture(scope="module")
def env():
    return make_env(EnvConfig(), 0.8)


def _keeper(env) -> SavingSWBC:
    k = env.keeper
    assert isinstance(k, SavingSWBC)
    return k


def _shot(env, seed: int, y: float, lift: float = 0.0, wait: int = 3, revise: KeeperCommand | None = None,
          cover: float | None = None):
    env.reset(seed=seed)
    for _ in range(wait):
        env.step_commands(None, KeeperCommand("defer"))
    v, w = shot_velocity(env.cfg, y, lift, env.cfg.launch.beta * env.cfg.launch.nominal_speed)
    launch_shot(env, v, w)
    c = math.copysign(0.85, y) if cover is None else cover
    env.step_commands(None, KeeperCommand("cover", c))
    while env.agents:
        env.step_commands(None, revise)
    return env.result()


def _base(env) -> np.ndarray:
    return env.data.qpos[env.scene.go2.qpos_adr[:3]].copy()


def _up(env) -> float:
    return float(env.data.xmat[env.scene.go2.root_body][8])


def _ticks(env, seconds: float):
    """Run the keeper alone (no decisions) for ``seconds``, yielding after every control tick."""
    m, d = env.model, env.data
    for _ in range(int(round(seconds * env.cfg.timing.control_hz))):
        mujoco.mj_forward(m, d)
        env.keeper.act(m, d)
        mujoco.mj_step(m, d, nstep=env._substeps)
        yield


@pytest.mark.parametrize("side", [1.0, -1.0], ids=["left", "right"])
def test_covers_both_sides(env, side: float) -> None:
    # Saves by realized physics: the touched ball stays out of the mouth (the env simulates on after the
    # touch). Four shots across the region per side; the rate itself (≥ 0.9 asked, a few percent of misses
    # and falls at the far edge) is measured by actors.check_keeper, so one miss or fall of four is let pass.
    shots = [(0.6, 0.0), (0.85, 2.0), (1.0, 0.0), (0.75, 1.0)]
    results = [_shot(env, seed, side * y, lift) for seed, (y, lift) in enumerate(shots)]
    assert sum(r.outcome == "save" for r in results) >= 3, [r.outcome for r in results]
    assert sum(r.keeper_fell for r in results) <= 1
    for r in results:
        assert r.keeper_touched
        assert r.max_speed_ratio_go2 <= 1.0
        assert r.assist_impulse_go2 == 0.0 and r.assist_angular_impulse_go2 == 0.0


def test_quintic_segments_are_smooth_and_within_speed_limits() -> None:
    q0, q1, v0 = np.array([0.0, 1.0]), np.array([1.5, -0.5]), np.array([2.0, 0.0])
    vmax = np.array([20.0, 20.0])
    T = feasible_duration(q0, v0, q1, 0.01, vmax)
    q, v = quintic(q0, v0, q1, T, 0.0)
    np.testing.assert_allclose(q, q0)
    np.testing.assert_allclose(v, v0)
    q, v = quintic(q0, v0, q1, T, T)
    np.testing.assert_allclose(q, q1)
    np.testing.assert_allclose(v, 0.0)
    speeds = np.array([np.abs(quintic(q0, v0, q1, T, t)[1]) for t in np.linspace(0, T, 400)])
    assert speeds.max() <= vmax[0] * 1.01
    assert T < 1.3 * 1.875 * 1.5 / 20.0 + 0.1        # not padded far beyond what the limit needs


def test_joint_speeds_stay_within_limits_during_a_dive(env) -> None:
    # The setpoints are trajectories, not jumps: between two control ticks no position setpoint moves faster
    # than the joint's speed limit, and the measured joint speeds stay within the limits at every physics
    # step of a whole dive (both sides).
    h = env.scene.go2
    limits = h.velocity_limits
    dt = 1.0 / env.cfg.timing.control_hz
    m, d = env.model, env.data
    for y in (0.85, -0.85):
        env.reset(seed=5)
        env.step_commands(None, KeeperCommand("defer"))
        env.keeper.set_command(KeeperCommand("cover", y))
        prev = h.read_command(d)[0]
        worst_cmd = worst_meas = 0.0
        for _ in range(int(1.5 / dt)):
            mujoco.mj_forward(m, d)
            env.keeper.act(m, d)
            q = h.read_command(d)[0]
            worst_cmd = max(worst_cmd, float(np.max(np.abs(q - prev) / dt / limits)))
            prev = q
            for _ in range(env._substeps):
                mujoco.mj_step(m, d)
                worst_meas = max(worst_meas, float(np.max(np.abs(h.joint_qvel(d)) / limits)))
        assert worst_cmd <= PLAN_SPEED_FRACTION + 1e-6, f"setpoints move at {worst_cmd:.2f} of the speed limit"
        assert worst_meas <= 1.0, f"joints reached {worst_meas:.2f} of their speed limit"


def test_airborne_means_committed_and_commands_change_nothing(env) -> None:
    k = _keeper(env)
    h = env.scene.go2
    m, d = env.model, env.data
    env.reset(seed=2)
    env.step_commands(None, KeeperCommand("defer"))
    assert not k.committed() and env.can_act()["responder"]     # standing
    env.step_commands(None, KeeperCommand("cover", 0.85))
    # Lift the diving body clear of the ground (no contact, at rest): it is in ballistic flight.
    d.qpos[h.qpos_adr[2]] += 0.6
    d.qvel[h.dof_adr[:6]] = 0.0
    mujoco.mj_forward(m, d)
    mujoco.mj_step(m, d)                            # contacts of the lifted state
    mine = np.isin(d.contact.geom[: d.ncon], h.geom_ids).any(axis=1)
    assert not mine.any()
    assert k.committed()
    assert not env.can_act()["responder"]
    snap = env.snapshot()

    def fly(cmd):
        env.restore(snap)
        obs, *_ = env.step_commands(None, cmd)
        return d.qpos.copy(), obs["responder"][-1]

    same, frame = fly(None)
    other, _ = fly(KeeperCommand("cover", -0.85))
    centre, _ = fly(KeeperCommand("defer"))
    np.testing.assert_array_equal(same, other)
    np.testing.assert_array_equal(same, centre)
    from actors.env import RESP_CAN_ACT
    assert frame[RESP_CAN_ACT] == 0.0              # the responder's frame says it cannot act
    env.restore(snap)
    # Once it lands it is supported again and no longer committed.
    for _ in _ticks(env, 0.6):
        pass
    assert not k.committed()


def test_a_dive_with_a_flight_phase_reports_committed(env) -> None:
    # The designed dive leaves the ground: at some decision of a cover the keeper is airborne and the
    # env's can-act flag (and the responder frame's column) is off.
    from actors.env import RESP_CAN_ACT

    k = _keeper(env)
    env.reset(seed=4)
    obs, *_ = env.step_commands(None, KeeperCommand("cover", 0.85))
    flags = []
    for _ in range(8):
        obs, _, _, _, infos = env.step_commands(None, None)
        flags.append((k.committed(), infos["responder"]["can_act"], obs["responder"][-1][RESP_CAN_ACT]))
    assert any(c for c, _, _ in flags)
    for c, can, col in flags:
        assert can == (not c) and col == float(not c)


def test_gets_up_after_a_dive(env) -> None:
    k = _keeper(env)
    h = env.scene.go2
    env.reset(seed=6)
    k.set_command(KeeperCommand("cover", 0.85))
    started = False
    for _ in _ticks(env, 4.0):
        started = started or k.info()["getup"] == 1.0
    assert started, "no get-up after the dive"
    np.testing.assert_allclose(h.read_command(env.data)[0], READY_QPOS)
    assert _up(env) > 0.7 and _base(env)[2] > 0.2, "the keeper did not get back onto its feet"


def test_defer_stands_centred_whole_episode(env) -> None:
    env.reset(seed=7)
    worst_up, worst_y = 1.0, 0.0
    while env.agents:
        env.step_commands(None, KeeperCommand("defer"))
        worst_up = min(worst_up, _up(env))
        worst_y = max(worst_y, abs(float(_base(env)[1])))
    assert env.result().outcome == "timeout"
    assert env.data.time >= env.cfg.timing.max_episode_s - 1e-9
    assert worst_up > 0.95 and worst_y < 0.1
    np.testing.assert_allclose(env.scene.go2.read_command(env.data)[0], READY_QPOS)


def test_snapshot_exact_mid_dive(env) -> None:
    env.reset(seed=3)
    v, w = shot_velocity(env.cfg, 1.0, 1.0, 8.0)
    launch_shot(env, v, w)
    env.step_commands(None, KeeperCommand("cover", 0.85))
    env.step_commands(None, None)
    env.step_commands(None, None)
    assert _keeper(env).info()["dive_time"] > 0.2
    snap = env.snapshot()

    def finish() -> tuple[np.ndarray, str]:
        traj = []
        while env.agents:
            env.step_commands(None, None)
            traj.append(env.data.qpos.copy())
        return np.array(traj), env.result().outcome

    a, out_a = finish()
    env.restore(snap)
    b, out_b = finish()
    assert out_a == out_b
    np.testing.assert_array_equal(a, b)


def test_state_blob_is_plain_copy(env) -> None:
    k = _keeper(env)
    env.reset(seed=0)
    env.step_commands(None, KeeperCommand("cover", -0.85))
    blob = k.get_state()
    blob["last"][:] = 99.0
    blob["plan_q"][:] = 99.0
    assert not np.any(k.get_state()["last"] == 99.0)
    assert not np.any(k.get_state()["plan_q"] == 99.0)
    assert all(isinstance(v, (int, float, str, bool, np.ndarray)) for v in blob.values())


def test_revision_to_other_side_and_same_side(env) -> None:
    k = _keeper(env)
    h = env.scene.go2
    # A revision to the other side before take-off (one control tick after the cover, feet still down)
    # starts that side's dive: the keeper ends up there.
    env.reset(seed=1)
    env.step_commands(None, KeeperCommand("defer"))
    k.set_command(KeeperCommand("cover", 0.85))
    ticks = _ticks(env, 1.0)
    next(ticks)
    assert k._supported()
    k.set_command(KeeperCommand("cover", -0.85))
    for _ in ticks:
        pass
    assert _base(env)[1] < -0.3
    # Same-side revision keeps the running dive (its clock goes on).
    env.reset(seed=2)
    env.step_commands(None, KeeperCommand("cover", 0.85))
    t0 = k.info()["dive_time"]
    env.step_commands(None, KeeperCommand("cover", 1.0))
    assert k.info()["dive_time"] == pytest.approx(t0 + 0.1)
    assert k.info()["dive_dir"] != 0
    # Back to defer: the setpoints return to the ready stance along a trajectory, not in a jump.
    before = h.read_command(env.data)[0]
    env.step_commands(None, KeeperCommand("defer"))
    dt = 1.0 / env.cfg.timing.control_hz
    assert np.all(np.abs(h.read_command(env.data)[0] - before) <= h.velocity_limits * dt * env._ticks)
    for _ in range(10):
        env.step_commands(None, None)
    np.testing.assert_allclose(h.read_command(env.data)[0], READY_QPOS)
    # A cover at the centre is the ready stance.
    env.reset(seed=4)
    env.step_commands(None, KeeperCommand("cover", 0.0))
    np.testing.assert_allclose(h.read_command(env.data)[0], READY_QPOS)


def _raw_command(mode, target) -> KeeperCommand:
    c = object.__new__(KeeperCommand)
    object.__setattr__(c, "mode", mode)
    object.__setattr__(c, "target_y", target)
    return c


@pytest.mark.parametrize("bad", ["cover", 0.85, None, {"mode": "cover"}, _raw_command("dive", 0.5),
                                 _raw_command("cover", math.nan), _raw_command("cover", math.inf),
                                 _raw_command("cover", "left"), _raw_command("cover", True)])
def test_bad_commands_rejected(env, bad) -> None:
    with pytest.raises(CommandError):
        _keeper(env).set_command(bad)


def test_command_validation_in_keeper_command() -> None:
    with pytest.raises(CommandError):
        KeeperCommand("dive")
    with pytest.raises(CommandError):
        KeeperCommand("cover", math.nan)


def test_bad_dive_design_rejected(env) -> None:
    with pytest.raises(ValueError, match="one duration per dive pose"):
        SavingSWBC(env.scene.go2, env.cfg, env.scene, poses=(READY_QPOS,), durations=(0.1, 0.2))


def test_factory_builds_saving_swbc() -> None:
    from actors.env import PenaltyEnv

    e = PenaltyEnv(EnvConfig(skills=SkillsConfig(shooter="hold", keeper="reference")))
    assert isinstance(e.keeper, SavingSWBC)
    e.reset(seed=0)
    e.step_commands(None, KeeperCommand("cover", 0.85))
    assert not e.data.xfrc_applied[e.scene.go2.body_ids].any()     # no assist: the motors alone
    assert e.result().assist_impulse_go2 == 0.0


@pytest.mark.parametrize("side", [0.85, -0.85], ids=["left", "right"])
def test_decoy_leans_toward_its_side_on_the_ground_and_a_cover_still_dives(env, side: float) -> None:
    k = _keeper(env)
    env.reset(seed=7)
    y0 = float(_base(env)[1])
    for _ in range(6):                                   # 0.6 s of decoy
        env.step_commands(None, KeeperCommand("decoy", side))
        assert not k.committed() and k._supported()
    shift = float(_base(env)[1]) - y0
    assert math.copysign(1.0, shift) == math.copysign(1.0, side) and abs(shift) > 0.05
    assert _up(env) > 0.95
    env.step_commands(None, KeeperCommand("cover", -side))      # cover the other side from the lean
    for _ in range(4):
        env.step_commands(None, None)
    assert k.info()["dive_dir"] != 0 and (float(_base(env)[1]) - y0) * side < -0.1
