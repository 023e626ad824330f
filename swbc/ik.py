"""Fast differential inverse kinematics for the G1 legs (damped least squares on a private model).

The solver owns a standalone G1 model (built with the scene's :class:`~configs.schema.RobotParams`, so
masses and CoM match the robot in the scene) and one scratch ``MjData``; it never touches the simulated
data. A whole-body pose is described by the pelvis orientation and height, the horizontal position of the
whole-body CoM, and the pose (position of the sole centre site, orientation) of each foot. The
unknowns are the pelvis position and the 12 leg joints; waist and arms keep the angles given.

Each call warm-starts from the previous solution, so at the control rate one or two Newton steps per leg
are enough (a few tens of microseconds).
"""

from __future__ import annotations

import math

import mujoco
import numpy as np

from configs.schema import RobotParams
from swbc.robots import g1

#: qpos / dof slices of the two legs in the standalone model (after the 7 / 6 free-joint entries).
LEG_Q = (slice(7, 13), slice(13, 19))
LEG_V = (slice(6, 12), slice(12, 18))


def yaw_pitch_mat(yaw: float, pitch: float = 0.0, roll: float = 0.0) -> np.ndarray:
    """Rotation matrix Rz(yaw) · Ry(pitch) · Rx(roll)."""
    cy, sy = math.cos(yaw), math.sin(yaw)
    cp, sp = math.cos(pitch), math.sin(pitch)
    cr, sr = math.cos(roll), math.sin(roll)
    rz = np.array([[cy, -sy, 0.0], [sy, cy, 0.0], [0.0, 0.0, 1.0]])
    ry = np.array([[cp, 0.0, sp], [0.0, 1.0, 0.0], [-sp, 0.0, cp]])
    rx = np.array([[1.0, 0.0, 0.0], [0.0, cr, -sr], [0.0, sr, cr]])
    return rz @ ry @ rx


def mat_quat(mat: np.ndarray) -> np.ndarray:
    q = np.empty(4)
    mujoco.mju_mat2Quat(q, np.ascontiguousarray(mat).reshape(9))
    return q


def rot_error(cur: np.ndarray, des: np.ndarray) -> np.ndarray:
    """Rotation vector (world frame, small-angle form) taking ``cur`` to ``des``."""
    e = des @ cur.T
    return 0.5 * np.array([e[2, 1] - e[1, 2], e[0, 2] - e[2, 0], e[1, 0] - e[0, 1]])


def _dls(jac: np.ndarray, err: np.ndarray, lam2: float, a: np.ndarray | None = None,
         y: np.ndarray | None = None, diag: np.ndarray | None = None) -> np.ndarray:
    """Damped least squares step Jᵀ (J Jᵀ + λ² I)⁻¹ e (Cholesky; 6×6).

    ``a`` (n×n, C-contiguous), ``y`` (n) and ``diag`` (a view of ``a``'s diagonal) are optional scratch
    buffers (n = len(err)); they are overwritten.
    """
    n = len(err)
    if a is None:
        a = np.empty((n, n))
        diag = None
    if y is None:
        y = np.empty(n)
    if diag is None:
        diag = a.reshape(-1)[::n + 1]
    np.matmul(jac, jac.T, out=a)
    diag += lam2
    mujoco.mju_cholFactor(a, 0.0)
    mujoco.mju_cholSolve(y, a, err)
    return jac.T @ y


class LegIK:
    """Damped-least-squares IK for pelvis pose + CoM + both feet (see the module docstring)."""

    def __init__(self, params: RobotParams, damping: float = 1e-3) -> None:
        self.model = g1.build(params=params).compile()
        self.data = mujoco.MjData(self.model)
        self.sites = [self.model.site(n).id for n in g1.FOOT_SITES]
        self.lo = self.model.jnt_range[1:, 0].copy()
        self.hi = self.model.jnt_range[1:, 1].copy()
        self.damping = damping
        self.max_step = 0.25
        nv = self.model.nv
        self._jp = np.zeros((3, nv))
        self._jr = np.zeros((3, nv))
        # scratch buffers (results are always copied out or freshly allocated)
        self._jc = np.zeros((12, nv))                  # stacked site Jacobians (static_torques)
        self._jac = np.zeros((6, 6))                   # one leg's 6×6 Jacobian (solve_legs)
        self._err = np.zeros(6)
        self._a = np.zeros((6, 6))
        self._a_diag = self._a.reshape(-1)[::7]        # a view of the diagonal of _a
        self._y = np.zeros(6)
        self._quat = np.zeros(4)
        self._bias = np.zeros(nv)
        self._leg_sl = tuple(slice(s.start - 7, s.stop - 7) for s in LEG_Q)   # leg slices of the 29 angles
        self._leg_lo = tuple(self.lo[s].copy() for s in self._leg_sl)
        self._leg_hi = tuple(self.hi[s].copy() for s in self._leg_sl)
        self.q = np.asarray(g1.STAND_QPOS, dtype=float).copy()   # 29 joint angles (the last solution)
        self.base = np.array([0.0, 0.0, g1.STAND_HEIGHT])           # pelvis position of the last solution

    # ------------------------------------------------------------------ helpers
    def set_pose(self, base_pos: np.ndarray, base_mat: np.ndarray, q: np.ndarray) -> None:
        d = self.data
        d.qpos[0:3] = base_pos
        d.qpos[3:7] = mat_quat(base_mat)
        d.qpos[7:] = q
        mujoco.mj_kinematics(self.model, d)
        mujoco.mj_comPos(self.model, d)     # the Jacobians use subtree_com: never leave it stale

    def com(self) -> np.ndarray:
        mujoco.mj_comPos(self.model, self.data)
        return self.data.subtree_com[1].copy()

    def foot_pose(self, side: int) -> tuple[np.ndarray, np.ndarray]:
        s = self.sites[side]
        return self.data.site_xpos[s].copy(), self.data.site_xmat[s].reshape(3, 3).copy()

    # ------------------------------------------------------------------ solvers
    def solve_legs(self, base_pos: np.ndarray, base_mat: np.ndarray, q: np.ndarray,
                   feet: tuple[tuple[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]],
                   iters: int = 2, legs: tuple[int, ...] = (0, 1)) -> np.ndarray:
        """Leg joint angles putting each foot site at its (position, rotation) for a fixed pelvis pose.

        ``q`` (29 joint angles) is the warm start; its non-leg entries are kept. Returns a new array.
        """
        q = q.copy()
        m, d = self.model, self.data
        lam2 = self.damping ** 2
        jp, jr, jac, e, a, y, a_diag = self._jp, self._jr, self._jac, self._err, self._a, self._y, self._a_diag
        site_xpos, site_xmat, qpos = d.site_xpos, d.site_xmat, d.qpos
        quat = self._quat
        mujoco.mju_mat2Quat(quat, np.ascontiguousarray(base_mat).reshape(9))
        max_step = self.max_step
        for _ in range(iters):
            qpos[0:3] = base_pos
            qpos[3:7] = quat
            qpos[7:] = q
            mujoco.mj_kinematics(m, d)
            mujoco.mj_comPos(m, d)     # the Jacobians use subtree_com: never leave it stale
            for side in legs:
                pos_des, mat_des = feet[side]
                s = self.sites[side]
                np.subtract(pos_des, site_xpos[s], out=e[:3])
                r = mat_des @ site_xmat[s].reshape(3, 3).T
                e[3] = 0.5 * (r[2, 1] - r[1, 2])
                e[4] = 0.5 * (r[0, 2] - r[2, 0])
                e[5] = 0.5 * (r[1, 0] - r[0, 1])
                mujoco.mj_jacSite(m, d, jp, jr, s)
                lv = LEG_V[side]
                jac[:3] = jp[:, lv]
                jac[3:] = jr[:, lv]
                dq = _dls(jac, e, lam2, a, y, a_diag)
                n = float(np.abs(dq).max())
                if n > max_step:
                    dq *= max_step / n
                sl = self._leg_sl[side]
                dq += q[sl]
                np.clip(dq, self._leg_lo[side], self._leg_hi[side], out=dq)
                q[sl] = dq
        return q

    def static_torques(self, support: tuple[float, float]) -> np.ndarray:
        """Joint torques (29) that hold the last solved pose still under gravity.

        The feet carry the weight in the ratio ``support`` (left, right; a zero weight means a swing
        foot): the 6D contact wrenches at the sole sites are the weighted least-norm solution of the
        floating-base equations, and the joint torques follow as g − Jᵀ F. Call after a solve (the
        scratch data then holds the solved pose).
        """
        m, d = self.model, self.data
        d.qvel[:] = 0.0
        mujoco.mj_comPos(m, d)
        bias = self._bias
        mujoco.mj_rne(m, d, 0, bias)
        buf = self._jc
        wts = []
        for side in (0, 1):
            if support[side] <= 1e-3:
                continue
            k = 6 * len(wts)
            mujoco.mj_jacSite(m, d, buf[k:k + 3], buf[k + 3:k + 6], self.sites[side])
            wts.append(support[side])
        if not wts:
            return bias[6:].copy()
        jc = buf[:6 * len(wts)]                            # (6k, nv)
        w = np.repeat(np.asarray(wts), 6)
        a = jc[:, :6].T                                    # (6, 6k): base rows of Jcᵀ
        aw = a * w
        mat = aw @ a.T
        mat.flat[::mat.shape[0] + 1] += 1e-9
        y = np.empty(6)
        mujoco.mju_cholFactor(mat, 0.0)
        mujoco.mju_cholSolve(y, mat, bias[:6])
        f = aw.T @ y
        return bias[6:] - jc[:, 6:].T @ f

    def swing_torques(self, side: int, qd: np.ndarray, qdd: np.ndarray) -> np.ndarray:
        """Inertial + velocity-product torques (6, gravity excluded) of one leg moving with joint velocity/acceleration ``qd``/``qdd``
        (29 each; only that leg's entries are used) from the last solved pose, pelvis held still."""
        m, d = self.model, self.data
        sl = LEG_V[side]
        d.qvel[:] = 0.0
        d.qvel[sl] = qd[sl.start - 6:sl.stop - 6]
        acc = np.zeros(m.nv)
        acc[sl] = qdd[sl.start - 6:sl.stop - 6]
        mujoco.mj_comPos(m, d)
        mujoco.mj_comVel(m, d)
        out = np.zeros(m.nv)
        d.qacc[:] = acc
        mujoco.mj_rne(m, d, 1, out)
        d.qvel[:] = 0.0
        mujoco.mj_comVel(m, d)
        grav = np.zeros(m.nv)
        mujoco.mj_rne(m, d, 0, grav)
        out -= grav
        # armature is not part of mj_rne's mass matrix
        return out[sl] + m.dof_armature[sl] * acc[sl]

    def solve_body(self, com_xy: np.ndarray, height: float, base_mat: np.ndarray, q: np.ndarray,
                   feet: tuple[tuple[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]],
                   base_guess: np.ndarray, com_iters: int = 2, leg_iters: int = 2) -> tuple[np.ndarray, np.ndarray]:
        """Pelvis position and joint angles with the whole-body CoM over ``com_xy``, pelvis at ``height``.

        Returns (pelvis position, 29 joint angles).
        """
        base = np.array([base_guess[0], base_guess[1], height])
        for _ in range(com_iters):
            q = self.solve_legs(base, base_mat, q, feet, iters=leg_iters)
            c = self.com()
            base[:2] += com_xy - c[:2]
        q = self.solve_legs(base, base_mat, q, feet, iters=leg_iters)
        return base, q
