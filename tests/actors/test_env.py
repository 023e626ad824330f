"""PenaltyEnv with PD-hold skills: determinism, snapshot/restore identity, scripted-launch scoring."""

import numpy as np
import pytest

from actors import scoring
from actors.env import PenaltyEnv
from configs.loader import load
from configs.schema import RunConfig


@pytest.fixture(scope="module")
def hold_cfg():
    return load(RunConfig, overrides=["env.skills.shooter=hold", "env.skills.keeper=hold"]).env


@pytest.fixture(scope="module")
def env(hold_cfg):
    return PenaltyEnv(hold_cfg)


def _roll(env, n, seed=3):
    env.reset(seed=seed)
    obs = None
    for _ in range(n):
        obs, *_ = env.step({"initiator": 1, "responder": 0})
    return obs


def test_spaces_and_shapes(env, hold_cfg):
    obs, infos = env.reset(seed=0)
    assert set(obs) == {"initiator", "responder"}
    for a in env.possible_agents:
        assert env.observation_space(a).contains(obs[a])
    assert env.action_space("initiator").n == hold_cfg.pitch.num_regions
    assert env.action_space("responder").n == hold_cfg.pitch.num_regions + 1


def test_same_seed_same_episode(env):
    a = _roll(env, 6)
    qa = env.data.qpos.copy()
    b = _roll(env, 6)
    assert np.array_equal(qa, env.data.qpos)
    assert np.array_equal(a["initiator"], b["initiator"])


def test_snapshot_restore_is_bit_identical(env):
    env.reset(seed=11)
    # 200 physics steps = 4 decisions; then snapshot and continue.
    for _ in range(4):
        env.step({"initiator": 0, "responder": 0})
    snap = env.snapshot()
    trace = []
    for _ in range(5):
        obs, *_ = env.step({"initiator": 1, "responder": 2})
        trace.append((env.data.qpos.copy(), env.data.qvel.copy(), obs["responder"].copy()))
    env.restore(snap)
    for q, v, o in trace:
        obs, *_ = env.step({"initiator": 1, "responder": 2})
        assert np.array_equal(q, env.data.qpos)
        assert np.array_equal(v, env.data.qvel)
        assert np.array_equal(o, obs["responder"])


def _launch_to(env, y_target, speed=8.0, z_target=0.3, seed=0):
    """Scripted ballistic launch from the spot toward (goal_x, y_target, z_target)."""
    env.reset(seed=seed)
    gx = env.cfg.pitch.goal_distance
    r = env.cfg.pitch.ball_radius
    dt = gx / speed
    vy = y_target / dt
    vz = (z_target - r + 0.5 * scoring.GRAVITY * dt * dt) / dt
    env.launch_ball(np.array([speed, vy, vz]))
    while env.agents:
        env.step({"initiator": 0, "responder": 0})
    return env.result()


@pytest.mark.parametrize("y,side", [(0.85, 1), (-0.85, 0), (0.0, scoring.CENTRE)])
def test_scripted_launch_scored_in_known_region(env, y, side):
    # The keeper holds its stance on the centre line, so aim above it for the centre case.
    res = _launch_to(env, y, z_target=0.6 if y == 0.0 else 0.3)
    assert res.outcome == "goal"
    assert res.side == side
    assert abs(res.crossing_y - y) < 0.05


def test_wide_shot_is_a_miss(env):
    res = _launch_to(env, 2.0)
    assert res.outcome == "miss" and res.side == scoring.OUTSIDE


def _roll_at(env, y, speed=8.0, seed=0):
    """A ground shot with rolling spin from the spot toward (goal_x, y)."""
    from actors.check_keeper import launch_shot, shot_velocity

    env.reset(seed=seed)
    v, w = shot_velocity(env.cfg, y, 0.0, speed)
    launch_shot(env, v, w)
    while env.agents:
        env.step({"initiator": 0, "responder": 0})
    return env.result()


def test_blocked_ball_keeps_its_side(env):
    # Rolled straight into the standing keeper: touched, kept out; the pre-block flight decides the side.
    res = _roll_at(env, 0.15)
    assert res.outcome == "save" and res.keeper_touched
    assert res.side == scoring.CENTRE
    assert abs(res.crossing_y - 0.15) < 0.1
    assert res.t_block > 0 and np.isnan(res.t_cross)


def test_touched_ball_that_crosses_inside_the_mouth_is_a_goal(env):
    # Lifted at the standing keeper: the ball glances off its back and still goes in. The first touch used
    # to end the episode as a save; the outcome is where the ball goes after it.
    res = _launch_to(env, 0.15, z_target=0.15)
    assert res.keeper_touched and res.t_block < res.t_cross
    assert res.outcome == "goal"
    assert scoring.in_mouth(res.crossing_y, res.crossing_z, env.cfg.pitch)
    assert res.side == scoring.classify(res.crossing_y, res.crossing_z, env.cfg.pitch)


def test_untouched_goal_reports_no_touch(env):
    res = _launch_to(env, 0.85)
    assert res.outcome == "goal" and not res.keeper_touched and np.isnan(res.t_block)


def test_rewards_are_zero_sum(env):
    env.reset(seed=1)
    env.launch_ball(np.array([8.0, 0.85 / (7.5 / 8.0), 1.2]))
    while env.agents:
        _, rew, term, trunc, info = env.step({"initiator": 0, "responder": 0})
    assert rew["initiator"] == -rew["responder"] and abs(rew["responder"]) == 5.0


def test_decision_log_records_commands_beside_physics(env):
    env.reset(seed=2)
    env.step({"initiator": 0, "responder": 1})
    env.step({"initiator": 1, "responder": 0})
    log = env.state.log
    assert [r.shooter_target for r in log] == [-0.85, 0.85]
    assert log[0].keeper_mode == "cover" and log[1].keeper_mode == "defer"
    assert log[1].t > log[0].t and log[0].ball_pos.shape == (3,)
    assert env.state.switches == 1


def test_bad_actions_rejected(env):
    env.reset(seed=0)
    with pytest.raises(ValueError):
        env.step({"initiator": 5, "responder": 0})
    with pytest.raises(ValueError):
        env.step({"initiator": 0, "responder": -1})


class _PushingShooter:
    """Wraps a shooter and pushes the G1's pelvis with a constant external wrench at every tick."""

    def __init__(self, inner, wrench):
        self.inner, self.wrench = inner, np.asarray(wrench, dtype=float)
        self.handle = inner.handle

    def __getattr__(self, name):
        return getattr(self.inner, name)

    def act(self, model, data):
        self.inner.act(model, data)
        data.xfrc_applied[self.handle.root_body] = self.wrench


def test_any_external_wrench_on_a_robot_is_summed_as_assist_impulse(hold_cfg):
    """The env measures external wrenches on the robots' bodies itself (it does not ask the skill), so a
    skill that pushes its own body cannot hide it."""
    env = PenaltyEnv(hold_cfg)
    env.shooter = _PushingShooter(env.shooter, [3.0, 4.0, 0.0, 0.0, 0.0, 2.0])
    env.reset(seed=0)
    for _ in range(2):
        env.step_commands(None, None)
    ticks = 2 * hold_cfg.timing.controls_per_decision
    dt = 1.0 / hold_cfg.timing.control_hz
    res = env.result()
    assert res.assist_impulse_g1 == pytest.approx(5.0 * ticks * dt)
    assert res.assist_angular_impulse_g1 == pytest.approx(2.0 * ticks * dt)
    assert res.assist_impulse_go2 == 0.0


def test_motor_metrics_are_kept_per_robot(hold_cfg):
    """Both robots' motors are checked in one pass; each robot's speed ratio and envelope ticks come from its
    own motors only."""
    env = PenaltyEnv(hold_cfg)
    env.reset(seed=0)
    g1, go2 = env.scene.g1, env.scene.go2
    d, st = env.data, env.state
    d.qvel[:] = 0.0
    d.actuator_force[:] = 0.0
    d.qvel[go2.dof_adr[6 + 4]] = 0.5 * go2.velocity_limits[4]         # one Go2 joint at half its no-load speed
    d.actuator_force[g1.actuator_ids[7]] = g1.torque_limits[7]          # one G1 motor at its stall torque
    ticks = dict(st.envelope_ticks)
    env._motor_metrics()
    assert st.max_speed_ratio["go2"] == pytest.approx(0.5)
    assert st.max_speed_ratio["g1"] < 0.5
    assert st.envelope_ticks["g1"] == ticks["g1"] + 1
    assert st.envelope_ticks["go2"] == ticks["go2"]


# ----------------------------------------------------------------------------------------------- acting
def test_timeout_is_terminal_with_its_reward_once(hold_cfg):
    """A timeout ends the episode as a terminal step carrying +5 for the responder, never also a truncation
    (which the learner would bootstrap on top of the reward)."""
    import dataclasses

    cfg = dataclasses.replace(hold_cfg, timing=dataclasses.replace(hold_cfg.timing, max_episode_s=0.5))
    env = PenaltyEnv(cfg)
    env.reset(seed=0)
    total, steps, ends = 0.0, 0, []
    while env.agents:
        _, rew, term, trunc, info = env.step({"initiator": 0, "responder": 0})
        total += rew["responder"]
        steps += 1
        ends.append((term["responder"], trunc["responder"]))
    assert env.result().outcome == "timeout" and steps == cfg.timing.max_decisions
    assert total == 5.0
    assert ends[-1] == (True, False) and all(e == (False, False) for e in ends[:-1])
    assert info["responder"]["outcome"] == "timeout"


class CommittedHold:
    """A keeper skill wrapper whose committed() the test switches on and off (a fake ballistic dive)."""

    def __init__(self, inner):
        self.inner, self.commands, self.on = inner, [], False

    def __getattr__(self, name):
        return getattr(self.inner, name)

    def set_command(self, command):
        self.commands.append(command)
        self.inner.set_command(command)

    def committed(self):
        return self.on


def test_committed_keeper_drops_commands_flags_them_and_says_so(hold_cfg):
    """While the keeper's skill is committed, commands are not passed on, the observation's can-act column is 0
    and infos carry can_act False; outside that window every decision acts."""
    from actors.env import RESP_CAN_ACT
    from swbc.factory import make_skills

    probe = PenaltyEnv(hold_cfg)
    _, keeper = make_skills(hold_cfg, probe.scene)
    fake = CommittedHold(keeper)
    env = PenaltyEnv(hold_cfg, keeper=fake)
    obs, infos = env.reset(seed=0)
    assert infos["responder"]["can_act"] and obs["responder"][-1, RESP_CAN_ACT] == 1.0
    n0 = len(fake.commands)
    env.step({"initiator": 0, "responder": 1})
    assert len(fake.commands) == n0 + 1
    fake.on = True
    obs, _, _, _, infos = env.step({"initiator": 0, "responder": 2})     # this one still acts (issued before)
    assert not infos["responder"]["can_act"] and obs["responder"][-1, RESP_CAN_ACT] == 0.0
    before = len(fake.commands)
    env.step({"initiator": 0, "responder": 0})                          # issued while committed: dropped
    assert len(fake.commands) == before and env.state.keeper_cmd.mode == "cover"
    fake.on = False
    env.step({"initiator": 0, "responder": 0})
    assert len(fake.commands) == before + 1 and env.state.keeper_cmd.mode == "defer"


def test_shooter_cannot_act_after_contact(hold_cfg):
    """After the ball is struck the shooter's commands do nothing: not passed on, not counted as switches."""
    from actors.env import INIT_CAN_ACT

    env = PenaltyEnv(hold_cfg)
    env.reset(seed=0)
    env.step({"initiator": 0, "responder": 0})
    env.step({"initiator": 1, "responder": 0})
    assert env.state.switches == 1 and env.can_act()["initiator"]
    env.launch_ball(np.array([0.5, 0.0, 0.0]))          # a slow scripted kick: the episode goes on
    assert not env.can_act()["initiator"]
    env.step({"initiator": 0, "responder": 0})
    obs, *_, infos = env.step({"initiator": 0, "responder": 0})
    assert env.state.switches == 1 and env.state.shooter_cmd.target_y == hold_cfg.pitch.region_centers[1]
    assert not infos["initiator"]["can_act"]
    assert obs["initiator"][-1, INIT_CAN_ACT] == 0.0           # (delayed by ℓ = one decision)
    assert env.state.log[-1].shooter_target == hold_cfg.pitch.region_centers[1]


def test_keeping_wait_leaves_a_cover_in_force(hold_cfg):
    """Under ``env.wait_action: keep`` action 0 issues no command (the cover goes on); under ``defer`` it
    sends the keeper back to its ready stance."""
    import dataclasses

    for wait, mode in (("keep", "cover"), ("defer", "defer")):
        env = PenaltyEnv(dataclasses.replace(hold_cfg, wait_action=wait))
        env.reset(seed=0)
        env.step({"initiator": 0, "responder": 2})
        env.step({"initiator": 0, "responder": 0})
        assert env.state.keeper_cmd.mode == mode, wait
        assert env.state.log[-1].keeper_mode == mode


def test_one_late_cover_saves_when_kept_and_not_when_deferred():
    """Physics, reference skills: one cover decision 0.13 s after contact, waits after it. Kept, the dive runs
    on and saves; under ``defer`` the next decision calls it off before take-off and the ball goes in."""
    cfg = load(RunConfig, overrides=["env.estimator="]).env
    import dataclasses

    out = {}
    for wait in ("keep", "defer"):
        env = PenaltyEnv(dataclasses.replace(cfg, wait_action=wait))
        env.reset(seed=0)
        t, done = 0, False
        while not done:
            _, _, term, trunc, _ = env.step({"initiator": 1, "responder": 2 if t == 46 else 0})
            done, t = term["responder"] or trunc["responder"], t + 1
        out[wait] = (env.state.outcome, env.state.t_contact)
    assert 4.4 < out["keep"][1] < 4.6, out          # the cover came 0.0–0.2 s after contact
    assert out == {"keep": ("save", out["keep"][1]), "defer": ("goal", out["keep"][1])}
