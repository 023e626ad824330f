"""Balance assist: an explicit, bounded external wrench on a robot's floating base.

A skill that cannot balance unaided may use this — and only this — to help itself. The wrench is a PD on
the base pose (height, roll/pitch uprightness, optionally yaw and horizontal position) computed from the
state, clipped so that the force never exceeds ``max_fraction`` × body weight (≤ 30 %) and the torque never
exceeds ``max_fraction`` × body weight × ``lever`` m. It is written to ``data.xfrc_applied[root]`` every
control tick, reported by :meth:`wrench` (the env logs it and sums it per episode as assist impulse), and
set to exactly zero when disabled (``max_fraction = 0``).
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from swbc.core import RobotHandle


@dataclass(frozen=True)
class AssistGains:
    """PD gains of the assist, per unit body mass (so they transfer between robots)."""

    kp_height: float = 200.0      # N/(m·kg)
    kd_height: float = 20.0
    kp_xy: float = 0.0            # horizontal position hold (0: off)
    kd_xy: float = 0.0
    kp_tilt: float = 30.0         # N·m/(rad·kg)
    kd_tilt: float = 3.0
    kp_yaw: float = 0.0
    kd_yaw: float = 0.0
    lever: float = 0.5            # m: torque bound = force bound × lever


class BalanceAssist:
    """Bounded PD wrench on ``handle.root_body``; see the module docstring."""

    def __init__(self, handle: RobotHandle, max_fraction: float, gains: AssistGains | None = None) -> None:
        if not 0.0 <= max_fraction <= 0.3:
            raise ValueError(f"assist max_fraction must be in [0, 0.3], got {max_fraction}")
        self.handle = handle
        self.gains = gains or AssistGains()
        self.mass = handle.total_mass
        self.max_force = max_fraction * self.mass * 9.81
        self.max_torque = self.max_force * self.gains.lever
        self._last = np.zeros(6)

    @property
    def enabled(self) -> bool:
        return self.max_force > 0.0

    def apply(self, data: mujoco.MjData, height: float, xy: np.ndarray | None = None,
              yaw: float | None = None, feedforward: np.ndarray | None = None,
              velocity: np.ndarray | None = None) -> np.ndarray:
        """Compute the wrench toward (xy, height, upright, yaw), clip it, write it, and return it.

        ``velocity`` is the target's own linear velocity (x, y, z): the damping acts on the velocity
        error, so that a planned motion (a crouch, the run-up's CoM travel) is not braked by the assist.
        """
        root = self.handle.root_body
        if not self.enabled:
            data.xfrc_applied[root] = 0.0
            self._last = np.zeros(6)
            return self._last
        g, m = self.gains, self.mass
        q = data.qpos[self.handle.qpos_adr[:7]]
        v = data.qvel[self.handle.dof_adr[:6]]
        pos, quat = q[:3], q[3:7]
        lin, ang_local = v[:3], v[3:6]
        rot = np.empty(9)
        mujoco.mju_quat2Mat(rot, quat)
        rot = rot.reshape(3, 3)
        ang = rot @ ang_local                       # free-joint angular velocity is in the body frame
        v_err = (np.zeros(3) if velocity is None else np.asarray(velocity, dtype=float)) - lin
        force = np.zeros(3)
        force[2] = m * (g.kp_height * (height - pos[2]) + g.kd_height * v_err[2])
        if xy is not None and g.kp_xy > 0:
            force[:2] = m * (g.kp_xy * (np.asarray(xy) - pos[:2]) + g.kd_xy * v_err[:2])
        # Uprightness: rotate the body z axis toward world z.
        z_axis = rot[:, 2]
        tilt = np.cross(z_axis, np.array([0.0, 0.0, 1.0]))
        torque = m * (g.kp_tilt * tilt - g.kd_tilt * np.array([ang[0], ang[1], 0.0]))
        if yaw is not None and g.kp_yaw > 0:
            cur = np.arctan2(rot[1, 0], rot[0, 0])
            err = (yaw - cur + np.pi) % (2 * np.pi) - np.pi
            torque[2] += m * (g.kp_yaw * err - g.kd_yaw * ang[2])
        if feedforward is not None:
            force = force + feedforward[:3]
            torque = torque + feedforward[3:]
        fn = np.linalg.norm(force)
        if fn > self.max_force:
            force *= self.max_force / fn
        tn = np.linalg.norm(torque)
        if tn > self.max_torque:
            torque *= self.max_torque / tn
        self._last = np.concatenate([force, torque])
        data.xfrc_applied[root] = self._last
        return self._last

    def clear(self, data: mujoco.MjData) -> None:
        data.xfrc_applied[self.handle.root_body] = 0.0
        self._last = np.zeros(6)

    def wrench(self) -> np.ndarray:
        """The wrench written at the last tick (for logging)."""
        return self._last.copy()
