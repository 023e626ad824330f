"""The body-layer boundary: one small interface for every soccer whole-body controller (S-WBC).

Calling loop (this is what :class:`actors.env.PenaltyEnv` does)::

    ctrl = SomeSWBC(handle, config)            # handle: where this robot lives in the compiled scene
    ctrl.reset(model, data, rng)               # once per episode, after the scene pose is set
    while not done:                            # strategic decisions, 10 Hz
        ctrl.set_command(command)              # revisable at every decision; validated here
        for _ in range(controls_per_decision): # S-WBC ticks, 50 Hz
            ctrl.act(model, data)              # writes its motors' commands (handle.write_command: position and
                                               # velocity setpoints, feed-forward torque)
            for _ in range(substeps):          # physics, 500 Hz
                mujoco.mj_step(model, data)
    blob = ctrl.get_state()                    # plain data: numpy arrays, floats, ints, strings
    ctrl.set_state(blob)                       # restores it exactly (branch rollouts depend on this)

A controller never reads the game state (scores, opponent commands) and never writes the model. Its
actuators are DC motors with an on-board PD controller (:func:`swbc.robots.common.add_motor`): whatever
it commands, the delivered torque stays inside each motor's torque–speed envelope.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import Any, Literal

import mujoco
import numpy as np

StateBlob = dict[str, Any]


class CommandError(ValueError):
    """A strategic command the skill cannot accept (unknown region, NaN target, wrong type)."""


@dataclass(frozen=True)
class ShooterCommand:
    """c^S: the target lateral point (m) on the goal plane."""

    target_y: float

    def __post_init__(self) -> None:
        _check_target("shooter", self.target_y)


@dataclass(frozen=True)
class KeeperCommand:
    """c^G: ``defer`` (stay centred and ready), ``cover`` the lateral point ``target_y`` (m), or ``decoy``: stay
    on the ground but lean visibly toward the side of ``target_y`` (a bluff; the body can still cover either
    side afterwards, at the cost of the lean)."""

    mode: Literal["defer", "cover", "decoy"]
    target_y: float = 0.0

    def __post_init__(self) -> None:
        if self.mode not in ("defer", "cover", "decoy"):
            raise CommandError(f"keeper mode must be 'defer', 'cover' or 'decoy', got {self.mode!r}")
        _check_target("keeper", self.target_y)


def _check_target(who: str, y: object) -> None:
    if isinstance(y, bool) or not isinstance(y, (int, float)) or not math.isfinite(y):
        raise CommandError(f"{who} target_y must be a finite number, got {y!r}")


def expect_command(command: Any, kind: type, who: str) -> Any:
    """Check that ``command`` is a valid ``kind`` (re-validated: frozen dataclasses can be forged)."""
    if not isinstance(command, kind):
        raise CommandError(f"{who} expects a {kind.__name__}, got {type(command).__name__}: {command!r}")
    command.__post_init__()
    return command


@dataclass(frozen=True)
class RobotHandle:
    """Addresses of one robot inside a compiled scene (filled by :func:`swbc.scene.robot_handle`)."""

    name: str
    root_body: int                 # body id of the floating base (pelvis / base)
    qpos_adr: np.ndarray           # qpos addresses: 7 free-joint entries, then the actuated joints
    dof_adr: np.ndarray            # dof addresses: 6 free-joint dofs, then the actuated joints
    actuator_ids: np.ndarray       # actuator ids in the robot's actuator order
    joint_ids: np.ndarray          # hinge joint ids matching actuator_ids
    body_ids: np.ndarray           # every body of the robot
    geom_ids: np.ndarray           # every geom of the robot
    torque_limits: np.ndarray      # N·m per actuator: peak (stall) torque, after θ scaling
    velocity_limits: np.ndarray    # rad/s per actuator: the motors' no-load speed
    ctrl_adr: np.ndarray           # index in data.ctrl of each actuator's first input (pos; vel, ff follow)
    total_mass: float              # kg (after θ scaling)

    def joint_qpos(self, data: mujoco.MjData) -> np.ndarray:
        return data.qpos[self.qpos_adr[7:]]

    def joint_qvel(self, data: mujoco.MjData) -> np.ndarray:
        return data.qvel[self.dof_adr[6:]]

    def write_command(self, data: mujoco.MjData, q: np.ndarray, qd: np.ndarray | None = None,
                      tau: np.ndarray | None = None) -> None:
        """Command every motor: position setpoints ``q``, velocity setpoints ``qd`` (default 0) and
        feed-forward torques ``tau`` (default 0), in actuator order."""
        data.ctrl[self.ctrl_adr] = q
        data.ctrl[self.ctrl_adr + 1] = 0.0 if qd is None else qd
        data.ctrl[self.ctrl_adr + 2] = 0.0 if tau is None else tau

    def read_command(self, data: mujoco.MjData) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The (q, qd, tau) setpoints last written by :meth:`write_command` (copies)."""
        return (data.ctrl[self.ctrl_adr].copy(), data.ctrl[self.ctrl_adr + 1].copy(),
                data.ctrl[self.ctrl_adr + 2].copy())


class SkillController(ABC):
    """An S-WBC: turns a revisable strategic command into joint targets at the control rate."""

    handle: RobotHandle

    @abstractmethod
    def reset(self, model: mujoco.MjModel, data: mujoco.MjData, rng: np.random.Generator) -> None:
        """Start an episode from the current scene pose."""

    @abstractmethod
    def set_command(self, command: Any) -> None:
        """Accept a strategic command (validated; raise :class:`CommandError` on a bad one)."""

    @abstractmethod
    def act(self, model: mujoco.MjModel, data: mujoco.MjData) -> None:
        """One control tick: write this robot's motor commands."""

    @abstractmethod
    def get_state(self) -> StateBlob:
        """All internal state as plain data (copied, never aliased)."""

    @abstractmethod
    def set_state(self, state: StateBlob) -> None:
        """Restore internal state saved by :meth:`get_state`."""

    # Optional telemetry, read by the env after each control tick.
    def info(self) -> dict[str, float]:
        """Small scalar telemetry (phase, etc.) for logging."""
        return {}

    def committed(self) -> bool:
        """True while no new command can change what the body does: the physics has taken over (a
        keeper in a ballistic dive, a shooter after ball contact). The skill still accepts commands;
        this only reports that they cannot act yet. The env puts it in the observations and the
        learners mask such decisions out of the policy loss. Default: never committed."""
        return False


class ShooterSkill(SkillController):
    """Common ground of the G1 shooting skills: the command is a lateral aim point ``target_y`` on the goal
    plane."""

    target_y: float

    def set_command(self, command: Any) -> None:
        self.target_y = float(expect_command(command, ShooterCommand, "shooter").target_y)
