"""The one place where deploy meets MuJoCo's actuators and state: skill output → JointCommand, JointCommand →
actuators, world → RobotState, RobotState → a runner's mirror of its own body.

The actuators are DC motors (``swbc.robots.common.add_motor``: MuJoCo's ``dcmotor`` with inputs
``pos vel ff`` and an on-board PD controller). Each has three ctrl entries at ``actuator_ctrladr``
(position setpoint, velocity setpoint, feed-forward torque; :meth:`swbc.core.RobotHandle.write_command`)
and its gains in the controller parameters, ``gainprm[KP_PRM]`` = kp and ``gainprm[KD_PRM]`` = kd, so the
motor asks for ``kp (q* - q) + kd (dq* - qdot) + tau`` within its torque–speed envelope. That is Unitree's
LowCmd per motor (q, dq, kp, kd, tau): :func:`command_from_mujoco` reads a skill's output as one, and
:func:`apply_command` drives a simulated robot's motors with one (setting the gains it carries, as the
real motor driver takes them with every command). Nothing else in deploy reads or writes actuators.

Calling loop (runner side: the skill acts on a mirror; robot side: the sim applies what arrives)::

    load_state(model, data, handle, scene, ...)             # runner: own body and ball from RobotState
    skill.act(model, data)
    command = command_from_mujoco(model, data, handle)
    ...
    apply_command(model, data, handle, command)             # sim: the body's motors
    fields = state_values(model, data, handle, scene, other)
"""

from __future__ import annotations

import mujoco
import numpy as np

from deploy.messages import JointCommand
from swbc.core import RobotHandle
from swbc.scene import SceneInfo

#: Where a ``dcmotor`` actuator keeps its PD gains in ``model.actuator_gainprm`` (MuJoCo 4: the controller
#: parameters ``kp, ki, kd, …`` start at index 4).
KP_PRM, KD_PRM = 4, 6


def command_from_mujoco(model: mujoco.MjModel, data: mujoco.MjData, handle: RobotHandle) -> JointCommand:
    """The joint command a skill has just written into ``data`` for ``handle``'s motors."""
    ids = handle.actuator_ids
    q, dq, tau = handle.read_command(data)
    return JointCommand(q=q, dq=dq, kp=model.actuator_gainprm[ids, KP_PRM].copy(),
                        kd=model.actuator_gainprm[ids, KD_PRM].copy(), tau=tau)


def apply_command(model: mujoco.MjModel, data: mujoco.MjData, handle: RobotHandle, command: JointCommand) -> None:
    """Drive ``handle``'s motors with ``command`` (gains included)."""
    ids = handle.actuator_ids
    model.actuator_gainprm[ids, KP_PRM] = command.kp
    model.actuator_gainprm[ids, KD_PRM] = command.kd
    handle.write_command(data, command.q, command.dq, command.tau)


def state_values(model: mujoco.MjModel, data: mujoco.MjData, handle: RobotHandle, scene: SceneInfo,
                 other: RobotHandle | None) -> dict[str, np.ndarray]:
    """The fields of a :class:`~deploy.messages.RobotState` for ``handle`` in ``data`` (copies)."""
    b, bd = scene.ball_qpos, scene.ball_dof
    return {
        "base_qpos": data.qpos[handle.qpos_adr[:7]].copy(), "q": data.qpos[handle.qpos_adr[7:]].copy(),
        "base_qvel": data.qvel[handle.dof_adr[:6]].copy(), "dq": data.qvel[handle.dof_adr[6:]].copy(),
        "tau": data.actuator_force[handle.actuator_ids].copy(),
        "ball_qpos": data.qpos[b:b + 7].copy(), "ball_qvel": data.qvel[bd:bd + 6].copy(),
        "other_base": (data.qpos[other.qpos_adr[:3]].copy() if other is not None else np.zeros(3)),
    }


def load_state(model: mujoco.MjModel, data: mujoco.MjData, handle: RobotHandle, scene: SceneInfo,
               base_qpos: np.ndarray, q: np.ndarray, base_qvel: np.ndarray, dq: np.ndarray,
               ball_qpos: np.ndarray, ball_qvel: np.ndarray) -> None:
    """Put a reported state into a mirror ``data`` and compute from it everything a skill may read: a full
    forward pass (kinematics, mass matrix, bias forces, velocities, contacts of the reported pose)."""
    data.qpos[handle.qpos_adr[:7]] = base_qpos
    data.qpos[handle.qpos_adr[7:]] = q
    data.qvel[handle.dof_adr[:6]] = base_qvel
    data.qvel[handle.dof_adr[6:]] = dq
    data.qpos[scene.ball_qpos:scene.ball_qpos + 7] = ball_qpos
    data.qvel[scene.ball_dof:scene.ball_dof + 6] = ball_qvel
    mujoco.mj_forward(model, data)


__all__ = ["KD_PRM", "KP_PRM", "apply_command", "command_from_mujoco", "load_state", "state_values"]
