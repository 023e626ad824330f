"""The one place where deploy meets MuJoCo's actuators and state: skill output → JointCommand, JointCommand →
actuators, world → RobotState, RobotState → a runner's mirror of its own body.

Today's actuators are torque-limited position servos (``swbc.robots.common``): one ctrl entry per joint (the
position setpoint), ``gainprm[0] = kp``, ``biasprm[:3] = [0, -kp, -kd]``, so ``force = kp (ctrl - q) - kd qdot``
clamped to ``forcerange``. A per-joint command (q, dq, kp, kd, tau) maps onto that exactly:
``ctrl = q``, ``gainprm[0] = kp``, ``biasprm = [kd dq + tau, -kp, -kd]`` gives
``force = kp (q* - q) + kd (dq* - qdot) + tau``. When the body layer moves to MuJoCo's ``dcmotor`` with
``input="pos vel ff"`` (three ctrl entries per actuator at ``actuator_ctrladr``, gains in the actuator,
a torque–speed envelope), :func:`command_from_mujoco` and :func:`apply_command` are what change: nothing
else in deploy reads or writes actuators.

Calling loop (runner side: the skill acts on a mirror; robot side: the sim applies what arrives)::

    load_state(model, data, handle, scene, state)           # runner: own body and ball from RobotState
    skill.act(model, data)
    command = command_from_mujoco(model, data, handle, skill.assist_wrench())
    ...
    apply_command(model, data, handle, command)             # sim: the body's motors
    state = state_values(model, data, handle, scene, other) # sim: what the robot reports
"""

from __future__ import annotations

import mujoco
import numpy as np

from deploy.messages import JointCommand
from swbc.core import RobotHandle
from swbc.scene import SceneInfo


def command_from_mujoco(model: mujoco.MjModel, data: mujoco.MjData, handle: RobotHandle,
                        assist: np.ndarray) -> JointCommand:
    """The joint command a skill has just written into ``data`` for ``handle``'s actuators."""
    ids = handle.actuator_ids
    kp = model.actuator_gainprm[ids, 0].copy()
    kd = -model.actuator_biasprm[ids, 2]
    ff = model.actuator_biasprm[ids, 0]
    return JointCommand(q=data.ctrl[ids].copy(), dq=np.zeros(len(ids)), kp=kp, kd=kd.copy(), tau=ff.copy(),
                        assist=np.asarray(assist, dtype=float).copy())


def apply_command(model: mujoco.MjModel, data: mujoco.MjData, handle: RobotHandle, command: JointCommand) -> None:
    """Drive ``handle``'s actuators with ``command`` (and its assist wrench on the floating base)."""
    ids = handle.actuator_ids
    model.actuator_gainprm[ids, 0] = command.kp
    model.actuator_biasprm[ids, 0] = command.kd * command.dq + command.tau
    model.actuator_biasprm[ids, 1] = -command.kp
    model.actuator_biasprm[ids, 2] = -command.kd
    data.ctrl[ids] = command.q
    data.xfrc_applied[handle.root_body] = command.assist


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
    """Put a reported state into a mirror ``data`` and update what a skill reads (kinematics, CoM)."""
    data.qpos[handle.qpos_adr[:7]] = base_qpos
    data.qpos[handle.qpos_adr[7:]] = q
    data.qvel[handle.dof_adr[:6]] = base_qvel
    data.qvel[handle.dof_adr[6:]] = dq
    data.qpos[scene.ball_qpos:scene.ball_qpos + 7] = ball_qpos
    data.qvel[scene.ball_dof:scene.ball_dof + 6] = ball_qvel
    mujoco.mj_kinematics(model, data)
    mujoco.mj_comPos(model, data)


__all__ = ["apply_command", "command_from_mujoco", "load_state", "state_values"]
