"""The S-WBC on the robot side: the bundle's skill, run at the control rate on a mirror of the robot's body.

:class:`SkillHost` builds the scene of the bundle's env config, takes this robot's skill from
:func:`swbc.factory.make_skills` (only the :class:`~swbc.core.SkillController` interface is used), and per
robot state: loads the state into its mirror (:func:`deploy.mj_adapter.load_state`), applies the pending
strategic command, lets the skill act, reads its output (:func:`deploy.mj_adapter.command_from_mujoco`) and
clamps it (:func:`deploy.joints.clamp_command`). A new episode (a state flagged ``EPISODE_START``) resets
the skill from the reported pose, as :class:`actors.env.PenaltyEnv` does after placing the robots.

:class:`ClampedSkill` is the same chain without the transport (skill → adapter → clamps → actuators),
for the in-process reference episode that the match over Zenoh is compared with.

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
from deploy.mj_adapter import apply_command, command_from_mujoco, load_state
from swbc.core import KeeperCommand, RobotHandle, ShooterCommand, SkillController, StateBlob
from swbc.factory import make_skills
from swbc.scene import build_scene

SkillCommand = ShooterCommand | KeeperCommand


def skill_command(robot: str, action: int, env: EnvConfig) -> SkillCommand | None:
    """The skill command of a strategic action: the shooter aims at region ``action``; the keeper defers
    (0) or covers region ``action - 1``. ``STAND`` gives None (the host holds the body still)."""
    centers = env.pitch.region_centers
    if action == STAND:
        return None
    if robot == "g1":
        return ShooterCommand(float(centers[action]))
    return KeeperCommand("defer") if action == 0 else KeeperCommand("cover", float(centers[action - 1]))


def initial_command(robot: str) -> SkillCommand:
    """The command a skill starts an episode with (as the env's episode state does)."""
    return ShooterCommand(0.0) if robot == "g1" else KeeperCommand("defer")


def robot_facts(robot: str, env: EnvConfig, handle: RobotHandle) -> JointFacts:
    """The clamp facts of ``robot`` under ``env``'s θ (torque scale, assist bound of the compiled mass)."""
    facts = JointFacts.for_robot(robot, torque_scale=env.robots.torque_scale)
    return facts.with_assist_bound(handle.total_mass, env.skills.max_assist_fraction)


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

    def decide(self, action: int) -> None:
        """The strategic decision for the next tick (applied once, before the skill acts)."""
        command = skill_command(self.robot, action, self.env)
        self.pending, self.stand_requested = command, command is None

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
        raw = command_from_mujoco(m, d, h, self.active.assist_wrench())
        command, changed = clamp_command(self.facts, raw, previous=self.previous, measured=state.q, dt=self.dt)
        self.previous = command
        self.ticks += 1
        return command, changed


class ClampedSkill(SkillController):
    """A skill whose output passes the deploy chain (adapter → clamps → actuators) inside one process."""

    def __init__(self, skill: SkillController, robot: str, env: EnvConfig) -> None:
        self.skill = skill
        self.handle = skill.handle
        self.facts = robot_facts(robot, env, skill.handle)
        self.dt = 1.0 / env.timing.control_hz
        self.previous: JointCommand | None = None
        self.clamped = 0

    def reset(self, model: mujoco.MjModel, data: mujoco.MjData, rng: np.random.Generator) -> None:
        self.previous = None
        self.skill.reset(model, data, rng)

    def set_command(self, command: SkillCommand) -> None:
        self.skill.set_command(command)

    def act(self, model: mujoco.MjModel, data: mujoco.MjData) -> None:
        measured = data.qpos[self.handle.qpos_adr[7:]].copy()
        self.skill.act(model, data)
        raw = command_from_mujoco(model, data, self.handle, self.skill.assist_wrench())
        command, changed = clamp_command(self.facts, raw, previous=self.previous, measured=measured, dt=self.dt)
        self.previous, self.clamped = command, self.clamped + changed
        apply_command(model, data, self.handle, command)

    def assist_wrench(self) -> np.ndarray:
        return np.asarray(self.previous.assist if self.previous is not None else np.zeros(6))

    def get_state(self) -> StateBlob:
        return {"skill": self.skill.get_state(), "previous": None if self.previous is None else self.previous.values()}

    def set_state(self, state: StateBlob) -> None:
        self.skill.set_state(state["skill"])
        prev = state["previous"]
        self.previous = None if prev is None else JointCommand.from_values(np.asarray(prev), self.facts.num_joints)


__all__ = ["ClampedSkill", "SkillHost", "initial_command", "robot_facts", "skill_command"]
