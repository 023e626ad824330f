"""The S-WBC on the robot side: the bundle's skill, run at the control rate on a mirror of the robot's body.

:class:`SkillHost` builds the scene of the bundle's env config, takes this robot's skill from
:func:`swbc.factory.make_skills` (only the :class:`~swbc.core.SkillController` interface is used), and per
robot state: loads the state into its mirror (:func:`deploy.mj_adapter.load_state`), applies the pending
strategic command, lets the skill act (it sees its own body and the ball as reported, with the mirror's
forward pass: mass matrix, bias forces, contacts of that pose), reads its output
(:func:`deploy.mj_adapter.command_from_mujoco`) and
clamps it (:func:`deploy.joints.clamp_command`). A new episode (a state flagged ``EPISODE_START``) resets
the skill from the reported pose, as :class:`actors.env.PenaltyEnv` does after placing the robots.

:class:`MirrorBody` is the same chain without the transport (world state → mirror → skill → adapter →
clamps → actuators), for the in-process reference episode that the match over Zenoh is compared with.

Calling loop (inside :class:`deploy.runner.Runner`)::

    host = SkillHost("go2", manifest.env)
    host.decide(action)                          # on every decision: the bundle's action index, or STAND
    command, changed = host.tick(state)          # on every RobotState (50 Hz)
"""

from __future__ import annotations

import dataclasses

import mujoco
import numpy as np

from configs.schema import EnvConfig
from deploy.joints import JointFacts, clamp_command
from deploy.messages import STAND, JointCommand, RobotState, StateFlag
from deploy.mj_adapter import apply_command, command_from_mujoco, load_state, state_values
from swbc.core import KeeperCommand, RobotHandle, ShooterCommand, SkillController, StateBlob
from swbc.factory import make_skills
from swbc.scene import SceneInfo, build_scene

SkillCommand = ShooterCommand | KeeperCommand


def skill_command(robot: str, action: int, env: EnvConfig) -> SkillCommand | None:
    """The skill command of a strategic action: the shooter aims at region ``action``; the keeper waits (0)
    or covers region ``action - 1``. Waiting is ``defer``, or under ``env.wait_action: keep`` no new command
    (None: the command in force goes on, as in :meth:`actors.env.PenaltyEnv.step`). ``STAND`` gives None too
    (:meth:`SkillHost.decide` tells the two apart: STAND holds the body still)."""
    centers = env.pitch.region_centers
    if action == STAND:
        return None
    if robot == "g1":
        return ShooterCommand(float(centers[action]))
    if action == 0:
        return KeeperCommand("defer") if env.wait_action == "defer" else None
    return KeeperCommand("cover", float(centers[action - 1]))


def initial_command(robot: str) -> SkillCommand:
    """The command a skill starts an episode with (as the env's episode state does)."""
    return ShooterCommand(0.0) if robot == "g1" else KeeperCommand("defer")


def robot_facts(robot: str, env: EnvConfig, handle: RobotHandle) -> JointFacts:
    """The clamp facts of ``robot`` under ``env``'s θ (torque scale)."""
    return JointFacts.for_robot(robot, torque_scale=env.robots.torque_scale)


class SkillHost:
    """One robot's skill on its own mirror of the scene (see the module docstring)."""

    def __init__(self, robot: str, env: EnvConfig, rng: np.random.Generator | None = None) -> None:
        self.robot = robot
        self.env = env
        self.model, self.scene = build_scene(env)
        self.data = mujoco.MjData(self.model)
        shooter, keeper = make_skills(env, self.scene)
        self.skill: SkillController = shooter if robot == "g1" else keeper
        hold_env = dataclasses.replace(env, skills=dataclasses.replace(
            env.skills, **({"shooter": "hold"} if robot == "g1" else {"keeper": "hold"})))
        hold_shooter, hold_keeper = make_skills(hold_env, self.scene)
        self.hold: SkillController = hold_shooter if robot == "g1" else hold_keeper
        self.handle = self.scene.g1 if robot == "g1" else self.scene.go2
        self.facts = robot_facts(robot, env, self.handle)
        self.dt = 1.0 / env.timing.control_hz
        self.rng = rng if rng is not None else np.random.default_rng(0)
        self.active: SkillController = self.skill
        self.episode: int | None = None
        self.pending: SkillCommand | None = None
        self.stand_requested = False
        self.previous: JointCommand | None = None
        self.ticks = 0
        self.clamped = 0

    def decide(self, action: int) -> None:
        """The strategic decision for the next tick (applied once, before the skill acts)."""
        command = skill_command(self.robot, action, self.env)
        self.pending, self.stand_requested = command, action == STAND

    def tick(self, state: RobotState) -> tuple[JointCommand, int]:
        """The clamped joint command answering ``state``."""
        m, d, h = self.model, self.data, self.handle
        load_state(m, d, h, self.scene, state.base_qpos, state.q, state.base_qvel, state.dq, state.ball_qpos,
                   state.ball_qvel)
        if state.episode != self.episode or state.flags & StateFlag.EPISODE_START:
            self.episode = state.episode
            d.ctrl[h.actuator_ids] = state.q
            self.active, self.previous = self.skill, None
            self.skill.reset(m, d, self.rng)
            self.skill.set_command(initial_command(self.robot))
        if self.stand_requested and self.active is not self.hold:
            self.active = self.hold
            self.hold.reset(m, d, self.rng)
        if self.pending is not None:
            self.active = self.skill
            self.skill.set_command(self.pending)
            self.pending = None
        self.active.act(m, d)
        raw = command_from_mujoco(m, d, h)
        command, changed = clamp_command(self.facts, raw, previous=self.previous, measured=state.q, dt=self.dt)
        self.previous = command
        self.ticks += 1
        self.clamped += changed
        return command, changed


class MirrorBody(SkillController):
    """A robot in an in-process world driven the robot-side way: its state goes to a :class:`SkillHost`
    (which acts on its own mirror), and the clamped command comes back through the adapter. The same
    chain as runner + robot process without the transport: the in-process reference of a match, and the
    sim's unserved robots."""

    def __init__(self, host: SkillHost, scene: SceneInfo, local_command: bool = False) -> None:
        self.host = host
        self.handle = host.handle
        self.scene = scene
        self.other = scene.go2 if host.robot == "g1" else scene.g1
        self.local_command = local_command
        self.episode = 0
        self.tick = 0
        self.last: JointCommand | None = None

    def reset(self, model: mujoco.MjModel, data: mujoco.MjData, rng: np.random.Generator) -> None:
        self.episode += 1
        self.tick = 0

    def set_command(self, command: SkillCommand) -> None:
        if self.local_command:                  # the env's command is this robot's (a scripted robot)
            self.host.pending = command

    def act(self, model: mujoco.MjModel, data: mujoco.MjData) -> None:
        flags = StateFlag.ARMED | (StateFlag.EPISODE_START if self.tick == 0 else StateFlag(0))
        state = RobotState(**state_values(model, data, self.handle, self.scene, self.other), flags=flags,
                           stamp=float(data.time), seq=self.tick + 1, episode=self.episode)
        self.last, _ = self.host.tick(state)
        apply_command(model, data, self.handle, self.last)
        self.tick += 1

    def get_state(self) -> StateBlob:
        raise NotImplementedError("a mirrored robot is not snapshotted")

    def set_state(self, state: StateBlob) -> None:
        raise NotImplementedError("a mirrored robot is not restored")


__all__ = ["MirrorBody", "SkillHost", "initial_command", "robot_facts", "skill_command"]
