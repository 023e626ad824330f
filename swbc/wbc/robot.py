"""What the whole-body QP needs of the robot at one control tick, read from MuJoCo.

:class:`RobotState` holds, for one floating-base robot inside a (possibly larger) scene, its joint-space
mass matrix and bias forces, the CoM, its velocity and the centroidal angular momentum, and for a set of
frames (sole sites, pelvis, torso) their poses, 6-D Jacobians and the Jacobian-rate terms J̇·v. Everything
is sliced to the robot's own dofs (free joint first), so the QP never sees the ball or the other robot.

The caller runs ``mj_forward`` (or at least kinematics, com, velocities and the inertia) first; this module
only reads. Arrays are preallocated once per model and reused every tick.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from swbc.core import RobotHandle


def orientation_error(rot: np.ndarray, des: np.ndarray) -> np.ndarray:
    """Rotation vector (world frame, small-angle form) from ``rot`` to ``des``."""
    e = des @ rot.T
    return 0.5 * np.array([e[2, 1] - e[1, 2], e[0, 2] - e[2, 0], e[1, 0] - e[0, 1]])


@dataclass
class Frame:
    """One tracked frame: world position, rotation, 6×nv Jacobian (linear rows first) and J̇·v (6)."""

    pos: np.ndarray
    rot: np.ndarray
    jac: np.ndarray
    jdv: np.ndarray
    vel: np.ndarray          # spatial velocity J·v (6): linear, then angular (world frame)


class RobotState:
    """Per-tick dynamics of the robot ``handle`` in ``model``; call :meth:`update` after ``mj_forward``.

    ``sites`` names the site frames to track (feet); ``bodies`` the body frames (pelvis, torso).
    """

    def __init__(self, model: mujoco.MjModel, handle: RobotHandle, sites: tuple[str, ...],
                 bodies: tuple[str, ...]) -> None:
        self.model = model
        self.handle = handle
        self.dofs = np.asarray(handle.dof_adr, dtype=int)
        self.nv = len(self.dofs)
        # a robot's dofs (and joint qpos) are one contiguous block in a scene built by swbc.scene: slicing
        # reads the same numbers as indexing with the address arrays, without the copies of fancy indexing
        self._dsl = _block(self.dofs)
        self._qsl = _block(np.asarray(handle.qpos_adr[7:], dtype=int))
        self._mix = (self._dsl, self._dsl) if isinstance(self._dsl, slice) else np.ix_(self.dofs, self.dofs)
        self.root = handle.root_body
        self.mass = float(model.body_subtreemass[self.root])
        self._full_m = np.zeros((model.nv, model.nv))
        self.M = np.zeros((self.nv, self.nv))
        self.h = np.zeros(self.nv)
        self.q = np.zeros(len(handle.qpos_adr) - 7)
        self.v = np.zeros(self.nv)
        self.com = np.zeros(3)
        self.com_vel = np.zeros(3)
        self.ang_mom = np.zeros(3)
        self._site_ids = [model.site(n).id for n in sites]
        self._body_ids = [model.body(n).id for n in bodies]
        self._site_body = [int(model.site_bodyid[s]) for s in self._site_ids]
        self.frames: dict[str, Frame] = {}
        self._names = (*sites, *bodies)
        for n in self._names:
            self.frames[n] = Frame(np.zeros(3), np.eye(3), np.zeros((6, self.nv)), np.zeros(6), np.zeros(6))
        self._jp = np.zeros((3, model.nv))
        self._jr = np.zeros((3, model.nv))
        self._jdp = np.zeros((3, model.nv))
        self._jdr = np.zeros((3, model.nv))

    def update(self, data: mujoco.MjData) -> None:
        m = self.model
        mujoco.mj_fullM(m, data, self._full_m)
        ds = self._dsl
        self.M[:] = self._full_m[self._mix]
        self.h[:] = data.qfrc_bias[ds]
        self.q[:] = data.qpos[self._qsl]
        self.v[:] = data.qvel[ds]
        mujoco.mj_subtreeVel(m, data)
        self.com[:] = data.subtree_com[self.root]
        self.com_vel[:] = data.subtree_linvel[self.root]
        self.ang_mom[:] = data.subtree_angmom[self.root]
        qvel = data.qvel
        for i, sid in enumerate(self._site_ids):
            f = self.frames[self._names[i]]
            pos = data.site_xpos[sid]
            mujoco.mj_jacSite(m, data, self._jp, self._jr, sid)
            mujoco.mj_jacDot(m, data, self._jdp, self._jdr, pos, self._site_body[i])
            self._fill(f, pos, data.site_xmat[sid], qvel)
        for j, bid in enumerate(self._body_ids):
            f = self.frames[self._names[len(self._site_ids) + j]]
            pos = data.xpos[bid]
            mujoco.mj_jacBody(m, data, self._jp, self._jr, bid)
            mujoco.mj_jacDot(m, data, self._jdp, self._jdr, pos, bid)
            self._fill(f, pos, data.xmat[bid], qvel)

    def _fill(self, f: Frame, pos: np.ndarray, xmat: np.ndarray, qvel: np.ndarray) -> None:
        d = self._dsl
        f.pos[:] = pos
        f.rot[:] = xmat.reshape(3, 3)
        f.jac[:3] = self._jp[:, d]
        f.jac[3:] = self._jr[:, d]
        f.jdv[:3] = self._jdp @ qvel
        f.jdv[3:] = self._jdr @ qvel
        f.vel[:3] = self._jp @ qvel
        f.vel[3:] = self._jr @ qvel


def _block(idx: np.ndarray) -> slice | np.ndarray:
    """``idx`` as a slice when it is one contiguous ascending run, else unchanged (fancy indexing)."""
    if len(idx) and np.array_equal(idx, np.arange(idx[0], idx[0] + len(idx))):
        return slice(int(idx[0]), int(idx[0]) + len(idx))
    return idx
