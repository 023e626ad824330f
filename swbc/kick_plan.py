"""The phase-based motion generator of the reference shooting skill (G1, right-foot kick).

Phases (times from the episode start, :class:`KickTiming`)::

    shift1   double support, CoM moves over the left foot
    step1    right foot steps to the run-up point behind the ball
    shift2   double support, CoM moves over the right foot
    step2    left foot steps to the plant point beside the ball
    shift3   double support, CoM moves over the plant (left) foot
    kick     right foot: back-lift, then a swing through the impact point whose position and approach
             direction follow the current aim (re-planned every tick from the swing's current state)
    follow   follow-through and set-down; CoM moves between the feet

The run-up footsteps and the CoM are planned once at reset from the measured start pose: the CoM
follows a linear-inverted-pendulum trajectory whose ZMP tracks the stance foot (least squares over the
whole run-up, starting and ending at rest). Only the kick swing depends on the command.

Foot poses are poses of the sole-centre sites (``left_foot``/``right_foot``); the kicking surface is the
front (toe) face of the right foot (sole box and upper box together: x = 0.13 m in the ankle_roll frame,
0 … 4.4 cm above the sole), whose centre is :data:`TOE_OFFSET` from the site in the foot frame.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numpy as np
from scipy import sparse
from scipy.sparse.linalg import spsolve

GRAVITY = 9.81
#: Centre of the toe face (sole box + upper box, 4.4 cm tall), in the foot-site frame.
TOE_OFFSET = np.array([0.09, 0.0, 0.022])


def phase_starts(timing: object) -> dict[str, float]:
    """Start time of each phase of a timing dataclass (its fields are the phase durations, in order),
    plus ``end``."""
    t, out = 0.0, {}
    for f in fields(timing):
        out[f.name] = t
        t += getattr(timing, f.name)
    out["end"] = t
    return out


@dataclass(frozen=True)
class KickTiming:
    """Phase durations (s)."""

    shift1: float = 0.35
    step1: float = 0.40
    shift2: float = 0.30
    step2: float = 0.45
    shift3: float = 0.30
    backlift: float = 0.20
    downswing: float = 0.25
    follow: float = 0.15
    setdown: float = 0.35

    def starts(self) -> dict[str, float]:
        return phase_starts(self)


@dataclass(frozen=True)
class KickGeometry:
    """Where things go, relative to the ball (m); x toward the goal."""

    runup: tuple[float, float] = (-0.40, 0.0)        # right foot site after step 1
    plant: tuple[float, float] = (-0.22, 0.20)       # left (plant) foot site beside the ball
    step_height: float = 0.07                        # swing-foot clearance of the run-up steps
    touch_depth: float = 0.01                        # run-up steps aim this far into the ground
    backlift: tuple[float, float] = (-0.30, 0.13)    # swing apex: (distance behind the impact site along
    #                                                  the aim, site height)
    backlift_speed: float = 0.3                      # forward site speed at the apex (m/s)
    backlift_pitch: float = 0.45                     # toe-down foot pitch at the top of the back-lift (rad)
    toe_height: float = 0.11                         # toe-face centre height at impact (= ball centre)
    impact_speed: float = 2.0                        # planned site speed through the ball (m/s)
    follow_dist: float = 0.20                        # follow-through past the impact site
    setdown_dist: float = 0.12                       # where the kicking foot comes down, past the impact site
    pelvis_height: float = 0.70
    com_height: float = 0.62                         # LIPM height
    aim_accel: float = 8.0                           # rad/s²: bound on how fast the swing can be re-aimed
    aim_rate: float = 4.0                            # rad/s: bound on the re-aiming rate
    yaw_trim: float = -0.006                            # rad: toe-face yaw offset at impact (calibration of
    #                                                  the ball direction against the face direction)


def min_jerk(s: float) -> tuple[float, float]:
    """Min-jerk blend 10s³−15s⁴+6s⁵ and its derivative wrt s, for s clipped to [0, 1]."""
    s = min(max(s, 0.0), 1.0)
    return s * s * s * (10.0 - 15.0 * s + 6.0 * s * s), 30.0 * s * s * (1.0 - s) * (1.0 - s)


def hermite(p0: np.ndarray, v0: np.ndarray, p1: np.ndarray, v1: np.ndarray, T: float, t: float
            ) -> tuple[np.ndarray, np.ndarray]:
    """Cubic Hermite from (p0, v0) at 0 to (p1, v1) at T, evaluated at t: (position, velocity)."""
    if T <= 1e-9:
        return p1.copy(), v1.copy()
    s = min(max(t / T, 0.0), 1.0)
    h00 = 2 * s ** 3 - 3 * s ** 2 + 1
    h10 = s ** 3 - 2 * s ** 2 + s
    h01 = -2 * s ** 3 + 3 * s ** 2
    h11 = s ** 3 - s ** 2
    d00 = (6 * s ** 2 - 6 * s) / T
    d10 = 3 * s ** 2 - 4 * s + 1
    d01 = (-6 * s ** 2 + 6 * s) / T
    d11 = 3 * s ** 2 - 2 * s
    pos = h00 * p0 + h10 * T * v0 + h01 * p1 + h11 * T * v1
    vel = d00 * p0 + d10 * v0 + d01 * p1 + d11 * v1
    return pos, vel


def aim_angle(target_y: float, ball_xy: np.ndarray, goal_x: float) -> float:
    """Ball direction (rad, about z) that sends the ball from ``ball_xy`` to (goal_x, target_y)."""
    return math.atan2(target_y - float(ball_xy[1]), goal_x - float(ball_xy[0]))


def impact_site(theta: float, ball: np.ndarray, ball_radius: float, toe_height: float) -> np.ndarray:
    """Right-foot site position at which the toe face, yawed to ``theta``, touches the ball's back."""
    u = np.array([math.cos(theta), math.sin(theta), 0.0])
    c, s = math.cos(theta), math.sin(theta)
    toe = np.array([c * TOE_OFFSET[0] - s * TOE_OFFSET[1], s * TOE_OFFSET[0] + c * TOE_OFFSET[1], TOE_OFFSET[2]])
    p = np.array([ball[0], ball[1], toe_height]) - ball_radius * u - toe
    return p


def lipm_com(zmp: np.ndarray, weights: np.ndarray, c0: np.ndarray, v0: np.ndarray, dt: float, height: float,
             smooth: float = 1e-4) -> np.ndarray:
    """CoM (N×2) whose LIPM ZMP x − ẍ/ω² follows ``zmp`` (N×2) in weighted least squares.

    Starts at ``c0`` with velocity ``v0`` and ends at rest; ``smooth`` weighs squared third differences.
    """
    n = len(zmp)
    w2 = GRAVITY / height
    k = 1.0 / (w2 * dt * dt)
    big = 1e3
    rows, cols, vals = [0, 1, 2, 2], [0, 1, n - 1, n - 2], [big, big, big, -big]
    b = [big * c0, big * (c0 + v0 * dt), np.zeros(2)]
    idx = np.arange(1, n - 1)
    sw = np.sqrt(weights[1:n - 1])
    r = 3 + idx - 1
    for off, coef in ((0, 1.0 + 2.0 * k), (-1, -k), (1, -k)):
        rows += list(r)
        cols += list(idx + off)
        vals += list(coef * sw)
    b.extend(sw[:, None] * zmp[1:n - 1])
    sj = math.sqrt(smooth)
    jdx = np.arange(1, n - 2)
    r = 3 + (n - 2) + jdx - 1
    for off, coef in ((-1, -sj), (0, 3 * sj), (1, -3 * sj), (2, sj)):
        rows += list(r)
        cols += list(jdx + off)
        vals += [coef] * len(jdx)
    m = 3 + (n - 2) + max(n - 3, 0)
    a = sparse.csr_matrix((vals, (rows, cols)), shape=(m, n))
    b.append(np.zeros((m - 3 - (n - 2), 2)))
    bb = np.vstack([np.atleast_2d(x) for x in b])
    ata = (a.T @ a).tocsc()
    atb = a.T @ bb
    sol = np.column_stack([spsolve(ata, atb[:, j]) for j in range(2)])
    return sol


class RunupPlan:
    """Footsteps, ZMP and CoM of the run-up (plain arrays, see :meth:`to_state`).

    ``anchor`` holds where each foot actually stands (latched at every touchdown); the CoM is re-planned
    from the measured CoM state at every touchdown, toward the remaining planned footsteps.
    """

    def __init__(self, timing: KickTiming, geom: KickGeometry, dt: float) -> None:
        self.timing = timing
        self.geom = geom
        self.dt = dt
        self.starts = timing.starts()
        self.n = int(round(self.starts["end"] / dt)) + 1
        self.anchor = np.zeros((2, 3))       # current stance positions of the sole sites (left, right)
        self.anchor_yaw = np.zeros(2)
        self.lift = np.zeros((2, 3))         # where each foot left the ground for its current swing
        self.lift_yaw = np.zeros(2)
        self.start = np.zeros((2, 2))        # start positions (for the ZMP schedule)
        self.runup = np.zeros(3)
        self.plant = np.zeros(3)
        self.com = np.zeros((self.n, 2))
        self.zmp = np.zeros((self.n, 2))

    def build(self, feet0: np.ndarray, yaw0: np.ndarray, com0: np.ndarray, ball: np.ndarray) -> None:
        g = self.geom
        self.anchor = np.array(feet0, dtype=float)
        self.anchor[:, 2] = 0.0
        self.anchor_yaw = np.array(yaw0, dtype=float)
        self.lift = self.anchor.copy()
        self.lift_yaw = self.anchor_yaw.copy()
        self.start = self.anchor[:, :2].copy()
        self.runup = np.array([ball[0] + g.runup[0], ball[1] + g.runup[1], 0.0])
        self.plant = np.array([ball[0] + g.plant[0], ball[1] + g.plant[1], 0.0])
        self.replan(0, np.asarray(com0[:2], dtype=float), np.zeros(2))

    def _schedule(self, right1: np.ndarray, left2: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        st, tm = self.starts, self.timing
        ts = np.arange(self.n) * self.dt
        zmp = np.zeros((self.n, 2))
        w = np.ones(self.n)
        left0, right0 = self.start[0], self.start[1]
        mid0 = 0.5 * (left0 + right0)
        for i, t in enumerate(ts):
            if t < st["step1"]:
                s, _ = min_jerk((t - 0.1) / (st["step1"] - 0.15))
                zmp[i] = (1 - s) * mid0 + s * left0
                w[i] = 0.2
            elif t < st["shift2"]:
                zmp[i] = left0
                w[i] = 5.0
            elif t < st["step2"]:
                s, _ = min_jerk((t - st["shift2"]) / tm.shift2)
                zmp[i] = (1 - s) * left0 + s * right1
                w[i] = 0.2
            elif t < st["shift3"]:
                zmp[i] = right1
                w[i] = 5.0
            elif t < st["backlift"]:
                s, _ = min_jerk((t - st["shift3"]) / tm.shift3)
                zmp[i] = (1 - s) * right1 + s * left2
                w[i] = 0.2
            else:
                zmp[i] = left2
                w[i] = 5.0
        return zmp, w

    def replan(self, i0: int, c0: np.ndarray, v0: np.ndarray) -> None:
        """Re-plan the CoM from grid index ``i0`` on, starting at (c0, v0), with the current anchors."""
        st = self.starts
        t0 = i0 * self.dt
        right1 = self.anchor[1, :2] if t0 >= st["shift2"] else self.runup[:2]
        left2 = self.anchor[0, :2] if t0 >= st["shift3"] else self.plant[:2]
        zmp, w = self._schedule(right1, left2)
        self.zmp = zmp
        i0 = min(max(i0, 0), self.n - 3)
        self.com[i0:] = lipm_com(zmp[i0:], w[i0:], c0, v0, self.dt, self.geom.com_height)

    def touchdown(self, side: int, pos: np.ndarray, yaw: float) -> None:
        self.anchor[side] = [pos[0], pos[1], 0.0]
        self.anchor_yaw[side] = yaw

    def liftoff(self, side: int) -> None:
        self.lift[side] = self.anchor[side]
        self.lift_yaw[side] = self.anchor_yaw[side]

    def com_at(self, t: float) -> np.ndarray:
        i = t / self.dt
        i0 = int(min(max(math.floor(i), 0), self.n - 1))
        i1 = min(i0 + 1, self.n - 1)
        a = min(max(i - i0, 0.0), 1.0)
        return (1 - a) * self.com[i0] + a * self.com[i1]

    def step_foot(self, side: int, t: float) -> tuple[np.ndarray, float] | None:
        """(site position, yaw) of a run-up foot at t, or None when the kick logic owns it."""
        st, g, tm = self.starts, self.geom, self.timing
        if side == 1:
            if t >= st["backlift"]:
                return None
            if not st["step1"] <= t < st["shift2"]:
                return self.anchor[1].copy(), float(self.anchor_yaw[1])
            s, _ = min_jerk((t - st["step1"]) / tm.step1)
            target, tyaw = self.runup, 0.0
            side_lift, lift_yaw = self.lift[1], self.lift_yaw[1]
        else:
            if not st["step2"] <= t < st["shift3"]:
                return self.anchor[0].copy(), float(self.anchor_yaw[0])
            s, _ = min_jerk((t - st["step2"]) / tm.step2)
            target, tyaw = self.plant, 0.0
            side_lift, lift_yaw = self.lift[0], self.lift_yaw[0]
        p = (1 - s) * side_lift + s * target
        u = (t - (st["step1"] if side == 1 else st["step2"])) / (tm.step1 if side == 1 else tm.step2)
        u = min(max(u, 0.0), 1.0)
        p[2] = g.step_height * math.sin(math.pi * u) - g.touch_depth * s
        return p, (1 - s) * lift_yaw + s * tyaw

    def to_state(self) -> dict:
        return {"anchor": self.anchor.copy(), "anchor_yaw": self.anchor_yaw.copy(), "lift": self.lift.copy(),
                "lift_yaw": self.lift_yaw.copy(), "start": self.start.copy(), "runup": self.runup.copy(),
                "plant": self.plant.copy(), "com": self.com.copy(), "zmp": self.zmp.copy()}

    def from_state(self, s: dict) -> None:
        for key in ("anchor", "anchor_yaw", "lift", "lift_yaw", "start", "runup", "plant", "com", "zmp"):
            setattr(self, key, np.array(s[key], dtype=float))
