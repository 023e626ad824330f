"""Task-space inverse dynamics as one quadratic program per control tick.

Decision variables ``x = [v̇, f]``: the robot's generalized accelerations (free joint first) and, for every
foot in contact, the 3-D forces at the four corners of its sole (world frame). The QP

    minimise   Σ_k w_k ‖A_k x − b_k‖² + ε ‖x‖²
    subject to M_b v̇ + h_b = (Σ_feet J_fᵀ G_f f_f)_b                  (floating-base dynamics, 6 rows)
               τ_lo ≤ M_j v̇ + h_j − (Σ_feet J_fᵀ G_f f_f)_j ≤ τ_hi   (motor torque bounds, 1 row per joint)
               |f_x|, |f_y| ≤ μ f_z,  f_min ≤ f_z ≤ f_max               (friction pyramid at each corner)

has exact rigid-body dynamics from MuJoCo (mass matrix with armature, bias forces, Jacobians); the
torques are not variables but the linear function of x above, returned with the solution. Tasks come in
two kinds: motion tasks on accelerations (``J v̇ + J̇v = a*``) and centroidal tasks on the forces (the
CoM obeys ``m c̈ = Σ f + m g`` and the centroidal angular momentum ``L̇ = Σ (p_i − c) × f_i`` exactly, so
neither needs a Jacobian rate). Solved with DAQP (a dual active-set solver for small dense QPs,
warm-started from the previous tick's active set).
"""

from __future__ import annotations

from dataclasses import dataclass

import daqp
import numpy as np

#: Sole corners in the sole-site frame (m): the G1's contact patch x −0.05…0.13, y ±0.03 around a site at
#: x = 0.04 (see swbc.robots.g1).
GRAVITY = np.array([0.0, 0.0, -9.81])
_BIG = 1e6


@dataclass
class Task:
    """One least-squares term ``weight · ‖A x − b‖²`` over the QP variables (A: k × n, b: k)."""

    A: np.ndarray
    b: np.ndarray
    weight: float | np.ndarray


@dataclass
class Solution:
    """The QP's answer: accelerations, corner forces per stance foot (4 × 3), joint torques, status."""

    vdot: np.ndarray
    forces: dict[str, np.ndarray]
    tau: np.ndarray
    ok: bool
    iterations: int


def skew(r: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -r[2], r[1]], [r[2], 0.0, -r[0]], [-r[1], r[0], 0.0]])


class WholeBodyQP:
    """Builds and solves the QP above for a robot of ``nv`` dofs (6 free + ``nv − 6`` actuated joints).

    ``corners``: the contact points of one foot in its sole frame (n_c × 3); every foot uses the same set.
    """

    def __init__(self, nv: int, corners: np.ndarray, mu: float, f_min: float = 0.0, f_max: float = 1500.0,
                 reg: float = 1e-6) -> None:
        self.nv = nv
        self.nj = nv - 6
        self.corners = np.asarray(corners, dtype=float)
        self.nc = len(self.corners)
        self.mu = mu
        self.f_min = f_min
        self.f_max = f_max
        self.reg = reg
        self._warm: dict[tuple[str, ...], np.ndarray] = {}

    # -------------------------------------------------------------- contact geometry
    def contact_map(self, jac6: np.ndarray, rot: np.ndarray, site: np.ndarray, com: np.ndarray
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """For one stance foot: (J_cᵀ: nv × 3n_c generalized force of the corner forces, the 3 × 3n_c
        total-force map, the 3 × 3n_c moment-about-the-CoM map)."""
        r_world = self.corners @ rot.T                     # corner offsets from the site, world frame
        n3 = 3 * self.nc
        grasp = np.zeros((6, n3))                          # wrench at the site from the corner forces
        force = np.zeros((3, n3))
        moment = np.zeros((3, n3))
        arm = site - com
        for i, r in enumerate(r_world):
            sl = slice(3 * i, 3 * i + 3)
            grasp[:3, sl] = np.eye(3)
            grasp[3:, sl] = skew(r)
            force[:, sl] = np.eye(3)
            moment[:, sl] = skew(arm + r)
        return jac6.T @ grasp, force, moment

    # -------------------------------------------------------------- solve
    def solve(self, M: np.ndarray, h: np.ndarray, stance: dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]],
              motion: list[tuple[np.ndarray, np.ndarray, float | np.ndarray]],
              force_tasks: list[tuple[str, np.ndarray, float | np.ndarray]],
              tau_lo: np.ndarray, tau_hi: np.ndarray, com: np.ndarray) -> Solution:
        """One QP.

        ``stance``: foot name → (6 × nv Jacobian of its sole site, its rotation, its position).
        ``motion``: (J (k × nv), target J v̇ = target, weight) terms (the caller folds J̇v into target).
        ``force_tasks``: ("force", target Σf (3), w) or ("moment", target Σ (p−c)×f (3), w).
        """
        nv, nj = self.nv, self.nj
        feet = tuple(stance)
        nf = 3 * self.nc * len(feet)
        n = nv + nf
        jct = np.zeros((nv, nf))
        fmap = np.zeros((3, nf))
        mmap = np.zeros((3, nf))
        for k, name in enumerate(feet):
            jac6, rot, pos = stance[name]
            sl = slice(3 * self.nc * k, 3 * self.nc * (k + 1))
            jct[:, sl], fmap[:, sl], mmap[:, sl] = self.contact_map(jac6, rot, pos, com)
        H = np.zeros((n, n))
        g = np.zeros(n)
        for J, target, w in motion:
            wJ = (np.asarray(w)[:, None] * J) if np.ndim(w) else w * J
            H[:nv, :nv] += J.T @ wJ
            g[:nv] -= wJ.T @ target
        for kind, target, w in force_tasks:
            A = fmap if kind == "force" else mmap
            wA = (np.asarray(w)[:, None] * A) if np.ndim(w) else w * A
            H[nv:, nv:] += A.T @ wA
            g[nv:] -= wA.T @ target
        H[np.diag_indices(n)] += self.reg
        # constraints: [floating base (6, equality); joint torques (nj); friction (4 per corner)]
        n_fric = 4 * self.nc * len(feet)
        A = np.zeros((6 + nj + n_fric, n))
        lo = np.zeros(6 + nj + n_fric)
        hi = np.zeros(6 + nj + n_fric)
        A[:6, :nv] = M[:6]
        A[:6, nv:] = -jct[:6]
        lo[:6] = hi[:6] = -h[:6]
        A[6:6 + nj, :nv] = M[6:]
        A[6:6 + nj, nv:] = -jct[6:]
        lo[6:6 + nj] = tau_lo - h[6:]
        hi[6:6 + nj] = tau_hi - h[6:]
        r = 6 + nj
        mu = self.mu
        for c in range(self.nc * len(feet)):
            ix, iy, iz = nv + 3 * c, nv + 3 * c + 1, nv + 3 * c + 2
            for axis in (ix, iy):
                A[r, axis], A[r, iz] = 1.0, -mu       # f_t − μ f_z ≤ 0
                A[r + 1, axis], A[r + 1, iz] = -1.0, -mu
                lo[r] = lo[r + 1] = -_BIG
                r += 2
        # simple bounds: accelerations free, corner f_z in [f_min, f_max]
        blo = np.full(n, -_BIG)
        bhi = np.full(n, _BIG)
        blo[nv + 2::3] = self.f_min
        bhi[nv + 2::3] = self.f_max
        sense = np.zeros(n + len(lo), dtype=np.int32)
        sense[n:n + 6] = 5
        warm = self._warm.get(feet)
        if warm is not None and len(warm) == len(sense):
            sense[warm] |= 1
        x, _, flag, info = daqp.solve(H, g, A, np.r_[bhi, hi], np.r_[blo, lo], sense)
        ok = flag > 0
        if ok:
            lam = np.asarray(info["lam"]) if "lam" in info else None
            if lam is not None:
                self._warm[feet] = np.flatnonzero(np.abs(lam) > 1e-9)
        x = np.asarray(x)
        vdot = x[:nv].copy()
        f = x[nv:]
        tau = M[6:] @ vdot + h[6:] - jct[6:] @ f
        forces = {name: f[3 * self.nc * k:3 * self.nc * (k + 1)].reshape(self.nc, 3).copy()
                  for k, name in enumerate(feet)}
        return Solution(vdot, forces, tau, ok, int(info.get("iterations", 0)) if isinstance(info, dict) else 0)
