"""StandingSWBC: the G1 standing still on both feet, balanced by the whole-body QP (its ``hold`` skill).

The G1's motor PD gains are low enough for the whole-body QP to do the balancing (a stiff ankle PD would
fight the QP's centre of pressure), so unlike the Go2 it cannot stand on its PD alone. This skill keeps
both soles where they are, the CoM over their midpoint at the height it started at, the pelvis and torso
upright, and the joints at the stand posture. Commands (``ShooterCommand``) are accepted and ignored, as
for :class:`swbc.hold.HoldSWBC`.
"""

from __future__ import annotations

from typing import Any

import mujoco
import numpy as np

from swbc.core import RobotHandle, ShooterCommand, SkillController, StateBlob, expect_command
from swbc.robots import g1
from swbc.robots.common import envelope_limits
from swbc.wbc.qp import GRAVITY, WholeBodyQP
from swbc.wbc.robot import RobotState, orientation_error

_FRAMES = ("pelvis", g1.TORSO_BODY)


class StandingSWBC(SkillController):
    """Balanced double stance; see the module docstring."""

    def __init__(self, handle: RobotHandle, control_hz: float) -> None:
        self.handle = handle
        self.dt = 1.0 / control_hz
        self.qp = WholeBodyQP(len(handle.dof_adr), g1.sole_corners(), mu=0.7)
        self.stand = np.asarray(g1.STAND_QPOS, dtype=float)
        nj = len(handle.dof_adr) - 6
        self._posture_jac = np.hstack([np.zeros((nj, 6)), np.eye(nj)])
        self._rs: RobotState | None = None
        self.com_ref = np.zeros(3)
        self.yaw = np.eye(3)
        self._command: Any = None

    def _bind(self, model: mujoco.MjModel) -> RobotState:
        if self._rs is None or self._rs.model is not model:
            self._rs = RobotState(model, self.handle, g1.FOOT_SITES, _FRAMES)
        return self._rs

    def reset(self, model: mujoco.MjModel, data: mujoco.MjData, rng: np.random.Generator) -> None:
        rs = self._bind(model)
        rs.update(data)
        feet = [rs.frames[n].pos for n in g1.FOOT_SITES]
        self.com_ref = np.array([*(0.5 * (feet[0][:2] + feet[1][:2])), rs.com[2]])
        rot = rs.frames["pelvis"].rot
        c, s = rot[0, 0], rot[1, 0]
        n = float(np.hypot(c, s))
        self.yaw = np.array([[c / n, -s / n, 0.0], [s / n, c / n, 0.0], [0.0, 0.0, 1.0]])
        self.qp.set_warm_state({})
        self._command = None

    def set_command(self, command: Any) -> None:
        self._command = expect_command(command, ShooterCommand, self.handle.name)

    def act(self, model: mujoco.MjModel, data: mujoco.MjData) -> None:
        rs = self._bind(model)
        rs.update(data)
        motion = []
        stance = {}
        for name in g1.FOOT_SITES:
            f = rs.frames[name]
            stance[name] = (f.jac, f.rot, f.pos)
            motion.append((f.jac, -f.jdv - 20.0 * f.vel, 100.0))
        for name in _FRAMES:
            f = rs.frames[name]
            motion.append((f.jac[3:], 100.0 * orientation_error(f.rot, self.yaw) - 20.0 * f.vel[3:] - f.jdv[3:], 10.0))
        motion.append((self._posture_jac, 50.0 * (self.stand - rs.q) - 10.0 * rs.v[6:], 0.5))
        com_acc = 40.0 * (self.com_ref - rs.com) - 12.0 * rs.com_vel
        forces = [("force", rs.mass * (com_acc - GRAVITY), 1.0), ("moment", -2.0 * rs.ang_mom, 0.2)]
        h = self.handle
        lo, hi = envelope_limits(0.95 * h.torque_limits, h.velocity_limits, rs.v[6:])
        sol = self.qp.solve(rs.M, rs.h, stance, motion, forces, lo, hi, rs.com)
        tau = np.clip(sol.tau, lo, hi) if sol.ok else np.zeros_like(sol.tau)
        qdd, v, dt = (sol.vdot[6:] if sol.ok else np.zeros_like(tau)), rs.v[6:], self.dt
        h.write_command(data, rs.q + v * dt / 2 + qdd * dt * dt / 6, v + qdd * dt / 2, tau)

    def get_state(self) -> StateBlob:
        return {"com_ref": self.com_ref.copy(), "yaw": self.yaw.copy(), "command": self._command,
                "qp_warm": self.qp.warm_state()}

    def set_state(self, state: StateBlob) -> None:
        self.com_ref = np.array(state["com_ref"], dtype=float)
        self.yaw = np.array(state["yaw"], dtype=float)
        self._command = state["command"]
        self.qp.set_warm_state(state["qp_warm"])
