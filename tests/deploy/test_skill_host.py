"""The MuJoCo adapter (one place for actuators) and the robot-side skill on its mirror of the body."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from actors.env import PenaltyEnv
from configs.schema import EnvConfig
from deploy.joints import clamp_command
from deploy.messages import JointCommand, RobotState, StateFlag
from deploy.mj_adapter import apply_command, command_from_mujoco, state_values
from deploy.skill_host import MirrorBody, SkillHost, skill_command
from swbc.core import KeeperCommand, ShooterCommand, SkillController
from swbc.factory import make_skills
from swbc.scene import build_scene

pytestmark = pytest.mark.timeout(300)


def test_applied_command_gives_the_pd_law_with_feed_forward():
    """Small errors and speeds: inside the motors' torque–speed envelope the delivered torque is the PD law."""
    model, scene = build_scene(EnvConfig())
    data = mujoco.MjData(model)
    h = scene.go2
    data.qpos[h.qpos_adr[7:]] = (-0.1, 0.9, -1.8) * 4          # a standing pose
    mujoco.mj_forward(model, data)
    rng = np.random.default_rng(0)
    data.qvel[h.dof_adr[6:]] = rng.normal(0, 0.5, 12)
    n = 12
    cmd = JointCommand(q=data.qpos[h.qpos_adr[7:]] + rng.normal(0, 0.02, n), dq=rng.normal(0, 0.3, n),
                       kp=rng.uniform(10, 60, n), kd=rng.uniform(0.5, 3, n), tau=rng.normal(0, 2, n))
    apply_command(model, data, h, cmd)
    mujoco.mj_forward(model, data)
    q, qd = data.qpos[h.qpos_adr[7:]], data.qvel[h.dof_adr[6:]]
    expected = cmd.kp * (cmd.q - q) + cmd.kd * (cmd.dq - qd) + cmd.tau
    lim = model.actuator_forcerange[h.actuator_ids, 1]
    np.testing.assert_allclose(data.actuator_force[h.actuator_ids], np.clip(expected, -lim, lim), rtol=1e-9, atol=1e-9)
    back = command_from_mujoco(model, data, h)
    for name in ("q", "dq", "kp", "kd", "tau"):                 # read back through the same one adapter
        np.testing.assert_array_equal(getattr(back, name), getattr(cmd, name))


class Spy(SkillController):
    """The in-process skill on the world's data (after a forward pass of the current state: the information
    a robot's state gives), run beside the robot-side SkillHost fed only that robot's reported state."""

    def __init__(self, skill: SkillController, host: SkillHost, robot: str, scene) -> None:
        self.skill, self.host, self.robot, self.scene = skill, host, robot, scene
        self.handle = skill.handle
        self.facts = host.facts
        self.tick = 0
        self.previous: JointCommand | None = None
        self.max_diff = 0.0

    def reset(self, model, data, rng):
        self.skill.reset(model, data, rng)
        self.tick, self.previous = 0, None

    def set_command(self, command):
        self.skill.set_command(command)
        self.host.pending = command                     # what Runner.host.decide() leaves for the next tick

    def act(self, model, data):
        other = self.scene.go2 if self.robot == "g1" else self.scene.g1
        state = RobotState(**state_values(model, data, self.handle, self.scene, other),
                           flags=StateFlag.EPISODE_START if self.tick == 0 else StateFlag(0), episode=1)
        remote, _ = self.host.tick(state)
        mujoco.mj_forward(model, data)
        self.skill.act(model, data)
        raw = command_from_mujoco(model, data, self.handle)
        local, _ = clamp_command(self.facts, raw, previous=self.previous, measured=state.q, dt=self.host.dt)
        self.previous = local
        apply_command(model, data, self.handle, local)
        self.max_diff = max(self.max_diff, float(np.max(np.abs(remote.values() - local.values()))))
        self.tick += 1

    def get_state(self):
        return self.skill.get_state()

    def set_state(self, state):
        self.skill.set_state(state)


@pytest.mark.parametrize("robot", ["g1", "go2"])
def test_skill_on_its_mirror_gives_the_same_commands_as_in_process(robot):
    """The runner's skill sees only its own body and the ball, yet commands exactly what the skill does on
    the whole world's data."""
    env = EnvConfig()
    _, scene = build_scene(env)
    shooter, keeper = make_skills(env, scene)
    spy = Spy(shooter if robot == "g1" else keeper, SkillHost(robot, env), robot, scene)
    other_robot = "go2" if robot == "g1" else "g1"
    other = MirrorBody(SkillHost(other_robot, env), scene, local_command=True)
    world = PenaltyEnv(env, spy if robot == "g1" else other, other if robot == "g1" else spy)
    world.reset(seed=4)
    for k in range(20):
        aim = skill_command("g1", k % 2, env)
        keep = KeeperCommand("cover", 0.85) if k > 8 else KeeperCommand("defer")
        assert isinstance(aim, ShooterCommand)
        world.step_commands(aim, keep)
        if not world.agents:
            break
    assert spy.tick >= 50
    assert spy.max_diff == 0.0


def test_a_keeping_wait_sends_no_command_and_does_not_stand():
    """Under ``env.wait_action: keep`` the keeper's action 0 leaves the command in force on the robot too (no
    new command, no stand); under ``defer`` it is a defer command. STAND still holds the body."""
    import dataclasses

    from deploy.safety import STAND

    keep = dataclasses.replace(EnvConfig(estimator=""), wait_action="keep")
    assert skill_command("go2", 0, keep) is None
    assert skill_command("go2", 0, EnvConfig(estimator="")) == KeeperCommand("defer")
    host = SkillHost("go2", keep)
    host.decide(0)
    assert host.pending is None and not host.stand_requested
    host.decide(STAND)
    assert host.stand_requested
