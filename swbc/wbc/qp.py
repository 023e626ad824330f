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


@dataclass
class _Layout:
    """The arrays of the QP for one number of stance feet, reused tick after tick (only the entries that
    depend on the state are rewritten)."""

    n: int                      # variables
    H: np.ndarray
    g: np.ndarray
    A: np.ndarray               # constraint rows
    bu: np.ndarray              # [simple upper bounds (n); row upper bounds]
    bl: np.ndarray
    sense: np.ndarray           # equality rows marked; the warm start is added per solve
    jct: np.ndarray             # nv × nf: Σ J_fᵀ G_f
    fmap: np.ndarray            # 3 × nf total-force map
    mmap: np.ndarray            # 3 × nf moment map about the CoM
    jct_blocks: list[np.ndarray]
    mmap_blocks: list[np.ndarray]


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
        #: when a list, every problem solved is appended to it as (H, g, A, lo, hi, bound_lo, bound_hi, n_eq)
        #: (benchmarks/qp_solvers.py times other solvers on the same problems)
        self.record: list | None = None
        self._force_map = np.tile(np.eye(3), (1, self.nc))
        self._grasp = np.zeros((6, 3 * self.nc))
        self._grasp[:3] = self._force_map
        self._layouts: dict[int, _Layout] = {}
        self._wcache: dict[tuple[int, float], np.ndarray] = {}
        self._fcache: dict[tuple[int, float], tuple[np.ndarray, np.ndarray]] = {}

    # -------------------------------------------------------------- contact geometry
    def _contact_into(self, jct: np.ndarray, moment: np.ndarray, jac6: np.ndarray, rot: np.ndarray,
                      site: np.ndarray, com: np.ndarray) -> None:
        """For one stance foot, into the caller's buffers: ``jct`` (nv × 3n_c) the generalized force J_cᵀ of
        its corner forces, ``moment`` (3 × 3n_c, zero off the skew pattern) the map from them to the moment
        about the CoM. (Their total force is the fixed map [I I I I].)"""
        r_world = self.corners @ rot.T                     # corner offsets from the site, world frame
        grasp = self._grasp                                # wrench at the site from the corner forces
        _skew_into(grasp[3:], r_world)
        _skew_into(moment, r_world + (site - com))
        jct[:] = jac6.T @ grasp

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
        lay = self._layouts.get(len(feet)) or self._layout(len(feet))
        n, per = lay.n, 3 * self.nc
        H, g, A, jct = lay.H, lay.g, lay.A, lay.jct
        for k, name in enumerate(feet):
            jac6, rot, pos = stance[name]
            self._contact_into(lay.jct_blocks[k], lay.mmap_blocks[k], jac6, rot, pos, com)
        # cost: stack every motion row, weigh, one product each
        rows, targets, weights = [], [], []
        for J, target, w in motion:
            rows.append(J)
            targets.append(target)
            weights.append(self._weights(len(J), w) if isinstance(w, (int, float)) else w)
        A_m = np.concatenate(rows)
        wA = np.concatenate(weights)[:, None] * A_m
        H[:nv, :nv] = A_m.T @ wA
        H[nv:, nv:] = 0.0
        g[:nv] = -wA.T @ np.concatenate(targets)
        g[nv:] = 0.0
        for kind, target, w in force_tasks:
            if kind == "force" and isinstance(w, (int, float)):
                wA, AtwA = self._force_terms(lay, w)      # the total-force map is constant: its terms too
            else:
                Af = lay.fmap if kind == "force" else lay.mmap
                wA = np.asarray(w, dtype=float).reshape(-1, 1) * Af
                AtwA = Af.T @ wA
            H[nv:, nv:] += AtwA
            g[nv:] -= wA.T @ target
        H.flat[::n + 1] += self.reg
        # constraints: [floating base (6, equality); joint torques (nj); friction (4 per corner)]; the bounds
        # vectors hold the simple bounds first (accelerations free, corner f_z in [f_min, f_max]), then the rows
        A[:6 + nj, :nv] = M
        np.negative(jct, out=A[:6 + nj, nv:])
        bu, bl = lay.bu, lay.bl
        bu[n:n + 6] = -h[:6]
        bl[n:n + 6] = bu[n:n + 6]
        np.subtract(tau_lo, h[6:], out=bl[n + 6:n + 6 + nj])
        np.subtract(tau_hi, h[6:], out=bu[n + 6:n + 6 + nj])
        sense = lay.sense.copy()
        warm = self._warm.get(feet)
        if warm is not None:
            sense[warm] |= 1
        if self.record is not None:
            self.record.append((H.copy(), g.copy(), A.copy(), bl[n:].copy(), bu[n:].copy(), bl[:n].copy(),
                                bu[:n].copy(), 6))
        x, _, flag, info = daqp.solve(H, g, A, bu, bl, sense)
        ok = flag > 0
        if ok:
            self._warm[feet] = np.flatnonzero(np.abs(info["lam"]) > 1e-9)
        x = np.asarray(x)
        vdot = x[:nv].copy()
        f = x[nv:]
        tau = M[6:] @ vdot + h[6:] - jct[6:] @ f
        forces = {name: f[per * k:per * (k + 1)].reshape(self.nc, 3).copy() for k, name in enumerate(feet)}
        return Solution(vdot, forces, tau, ok, int(info.get("iterations", 0)))

    def _force_terms(self, lay: _Layout, w: float) -> tuple[np.ndarray, np.ndarray]:
        """(w · F, Fᵀ w F) of the total-force map F of ``lay``, kept per layout and weight: F does not
        change between ticks (only the moment map does)."""
        key = (lay.n, w)
        out = self._fcache.get(key)
        if out is None:
            wA = np.asarray(w, dtype=float).reshape(-1, 1) * lay.fmap
            out = self._fcache[key] = (wA, lay.fmap.T @ wA)
        return out

    def _weights(self, rows: int, w: float) -> np.ndarray:
        """``np.full(rows, w)``, kept: the same scalar task weights recur every tick."""
        key = (rows, w)
        out = self._wcache.get(key)
        if out is None:
            out = self._wcache[key] = np.full(rows, w)
        return out

    def _layout(self, n_feet: int) -> _Layout:
        """The QP's arrays for ``n_feet`` stance feet, with every entry that does not change between ticks
        filled in once (friction rows and their bounds, the simple bounds, the equality senses)."""
        nv, nj, per = self.nv, self.nj, 3 * self.nc
        nf = per * n_feet
        n = nv + nf
        fric = self._friction(n_feet)
        m_rows = 6 + nj + len(fric)
        A = np.zeros((m_rows, n))
        A[6 + nj:, nv:] = fric
        bu = np.empty(n + m_rows)
        bl = np.empty(n + m_rows)
        bl[:n], bu[:n] = -_BIG, _BIG
        bl[nv + 2:n:3], bu[nv + 2:n:3] = self.f_min, self.f_max
        bl[n + 6 + nj:], bu[n + 6 + nj:] = -_BIG, 0.0
        sense = np.zeros(n + m_rows, dtype=np.int32)
        sense[n:n + 6] = 5
        jct = np.empty((nv, nf))
        fmap = np.tile(self._force_map, (1, n_feet))
        mmap = np.zeros((3, nf))
        lay = _Layout(n, np.zeros((n, n)), np.zeros(n), A, bu, bl, sense, jct, fmap, mmap,
                      [jct[:, per * k:per * (k + 1)] for k in range(n_feet)],
                      [mmap[:, per * k:per * (k + 1)] for k in range(n_feet)])
        self._layouts[n_feet] = lay
        return lay

    def warm_state(self) -> dict[str, np.ndarray]:
        """The solver's warm-start active sets (part of a skill's state: a restored skill must solve the
        same QP from the same start to continue bit-identically)."""
        return {"|".join(k): v.copy() for k, v in self._warm.items()}

    def set_warm_state(self, state: dict[str, np.ndarray]) -> None:
        self._warm = {tuple(k.split("|")): np.array(v, dtype=int) for k, v in state.items()}

    def _friction(self, n_feet: int) -> np.ndarray:
        """Friction-pyramid rows (f_t − μ f_z ≤ 0, both signs, both tangents) for ``n_feet`` feet (built once
        per layout, :meth:`_layout`)."""
        per = np.array([[1.0, 0.0, -self.mu], [-1.0, 0.0, -self.mu],
                        [0.0, 1.0, -self.mu], [0.0, -1.0, -self.mu]])
        k = self.nc * n_feet
        out = np.zeros((4 * k, 3 * k))
        for c in range(k):
            out[4 * c:4 * c + 4, 3 * c:3 * c + 3] = per
        return out


def _skew_into(out: np.ndarray, r: np.ndarray) -> None:
    """Write [skew(r_0) skew(r_1) …] (3 × 3n) for points r (n × 3) into ``out``, which maps stacked forces to
    Σ r_i × f_i; the entries off the skew pattern are left as they are (zero in every caller's buffer)."""
    rows, cols, src, sign = _skew_pattern(len(r))
    out[rows, cols] = sign * r.ravel()[src]          # one scatter: −z, y / z, −x / −y, x per point


_SKEW_PATTERNS: dict[int, tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]] = {}


def _skew_pattern(n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(rows, cols, source index into the flat r, sign) of the six non-zero entries of each point's skew."""
    if n not in _SKEW_PATTERNS:
        i = np.arange(n)
        # (row, column offset, coordinate, sign) of skew(r) = [[0, −z, y], [z, 0, −x], [−y, x, 0]]
        entries = ((0, 1, 2, -1.0), (0, 2, 1, 1.0), (1, 0, 2, 1.0), (1, 2, 0, -1.0), (2, 0, 1, -1.0), (2, 1, 0, 1.0))
        rows = np.concatenate([np.full(n, e[0]) for e in entries])
        cols = np.concatenate([3 * i + e[1] for e in entries])
        src = np.concatenate([3 * i + e[2] for e in entries])
        sign = np.concatenate([np.full(n, e[3]) for e in entries])
        _SKEW_PATTERNS[n] = (rows, cols, src, sign)
    return _SKEW_PATTERNS[n]
