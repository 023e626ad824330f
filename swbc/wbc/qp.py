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
        self._fric: dict[int, np.ndarray] = {}
        #: when a list, every problem solved is appended to it as (H, g, A, lo, hi, bound_lo, bound_hi, n_eq)
        #: (benchmarks/qp_solvers.py times other solvers on the same problems)
        self.record: list | None = None
        self._force_map = np.tile(np.eye(3), (1, self.nc))

    # -------------------------------------------------------------- contact geometry
    def contact_map(self, jac6: np.ndarray, rot: np.ndarray, site: np.ndarray, com: np.ndarray
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """For one stance foot: (J_cᵀ: nv × 3n_c generalized force of the corner forces, the 3 × 3n_c
        total-force map, the 3 × 3n_c moment-about-the-CoM map)."""
        r_world = self.corners @ rot.T                     # corner offsets from the site, world frame
        force = self._force_map                            # [I I I I]
        grasp = np.empty((6, 3 * self.nc))                 # wrench at the site from the corner forces
        grasp[:3] = force
        grasp[3:] = _skew_row(r_world)
        moment = _skew_row(r_world + (site - com))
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
        jct = np.empty((nv, nf))
        fmap = np.empty((3, nf))
        mmap = np.empty((3, nf))
        for k, name in enumerate(feet):
            jac6, rot, pos = stance[name]
            sl = slice(3 * self.nc * k, 3 * self.nc * (k + 1))
            jct[:, sl], fmap[:, sl], mmap[:, sl] = self.contact_map(jac6, rot, pos, com)
        # cost: stack every motion row, weigh, one product each
        A_m = np.vstack([J for J, _, _ in motion])
        b_m = np.concatenate([t for _, t, _ in motion])
        w_m = np.concatenate([np.full(len(J), w) if isinstance(w, (int, float)) else w for J, _, w in motion])
        H = np.zeros((n, n))
        g = np.zeros(n)
        wA = w_m[:, None] * A_m
        H[:nv, :nv] = A_m.T @ wA
        g[:nv] = -wA.T @ b_m
        for kind, target, w in force_tasks:
            A = fmap if kind == "force" else mmap
            wA = np.asarray(w, dtype=float).reshape(-1, 1) * A
            H[nv:, nv:] += A.T @ wA
            g[nv:] -= wA.T @ target
        H.flat[::n + 1] += self.reg
        # constraints: [floating base (6, equality); joint torques (nj); friction (4 per corner)]
        fric = self._friction(len(feet))
        m_rows = 6 + nj + len(fric)
        A = np.zeros((m_rows, n))
        lo = np.empty(m_rows)
        hi = np.empty(m_rows)
        A[:6 + nj, :nv] = M
        A[:6 + nj, nv:] = -jct
        lo[:6] = hi[:6] = -h[:6]
        lo[6:6 + nj] = tau_lo - h[6:]
        hi[6:6 + nj] = tau_hi - h[6:]
        A[6 + nj:, nv:] = fric
        lo[6 + nj:] = -_BIG
        hi[6 + nj:] = 0.0
        # simple bounds: accelerations free, corner f_z in [f_min, f_max]
        blo = np.full(n, -_BIG)
        bhi = np.full(n, _BIG)
        blo[nv + 2::3] = self.f_min
        bhi[nv + 2::3] = self.f_max
        sense = np.zeros(n + m_rows, dtype=np.int32)
        sense[n:n + 6] = 5
        warm = self._warm.get(feet)
        if warm is not None:
            sense[warm] |= 1
        if self.record is not None:
            self.record.append((H.copy(), g.copy(), A.copy(), lo.copy(), hi.copy(), blo.copy(), bhi.copy(), 6))
        x, _, flag, info = daqp.solve(H, g, A, np.concatenate((bhi, hi)), np.concatenate((blo, lo)), sense)
        ok = flag > 0
        if ok:
            self._warm[feet] = np.flatnonzero(np.abs(np.asarray(info["lam"])) > 1e-9)
        x = np.asarray(x)
        vdot = x[:nv].copy()
        f = x[nv:]
        tau = M[6:] @ vdot + h[6:] - jct[6:] @ f
        forces = {name: f[3 * self.nc * k:3 * self.nc * (k + 1)].reshape(self.nc, 3).copy()
                  for k, name in enumerate(feet)}
        return Solution(vdot, forces, tau, ok, int(info.get("iterations", 0)))

    def warm_state(self) -> dict[str, np.ndarray]:
        """The solver's warm-start active sets (part of a skill's state: a restored skill must solve the
        same QP from the same start to continue bit-identically)."""
        return {"|".join(k): v.copy() for k, v in self._warm.items()}

    def set_warm_state(self, state: dict[str, np.ndarray]) -> None:
        self._warm = {tuple(k.split("|")): np.array(v, dtype=int) for k, v in state.items()}

    def _friction(self, n_feet: int) -> np.ndarray:
        """Friction-pyramid rows (f_t − μ f_z ≤ 0, both signs, both tangents) for ``n_feet`` feet (cached)."""
        if n_feet not in self._fric:
            per = np.array([[1.0, 0.0, -self.mu], [-1.0, 0.0, -self.mu],
                            [0.0, 1.0, -self.mu], [0.0, -1.0, -self.mu]])
            k = self.nc * n_feet
            out = np.zeros((4 * k, 3 * k))
            for c in range(k):
                out[4 * c:4 * c + 4, 3 * c:3 * c + 3] = per
            self._fric[n_feet] = out
        return self._fric[n_feet]


def _skew_row(r: np.ndarray) -> np.ndarray:
    """[skew(r_0) skew(r_1) …] (3 × 3n) for points r (n × 3): maps stacked forces to Σ r_i × f_i."""
    n = len(r)
    out = np.zeros((3, 3 * n))
    x, y, z = r[:, 0], r[:, 1], r[:, 2]
    out[0, 1::3], out[0, 2::3] = -z, y
    out[1, 0::3], out[1, 2::3] = z, -x
    out[2, 0::3], out[2, 1::3] = -y, x
    return out
