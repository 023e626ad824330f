"""The motion plan of the G1's run-up and right-foot kick: footsteps, their timing, the ZMP path.

Frames: the ball sits at ``ball`` (world); the *aim frame* has its origin at the ball centre's ground
point and its x axis along the aim direction θ (the direction the ball should leave in). The shooter
walks from wherever it stands to two final footholds given in the aim frame — the kicking (right) foot's
last stance ``setup`` behind the ball and the plant (left) foot ``plant`` beside it — so that from the
last steps on the feet are placed for the current aim (the body shows the side it is going to kick to).

Step sequence: the feet alternate and the sequence ends with the right foot stepping to ``setup`` and
then the left foot to ``plant``. Each foot's intermediate footholds lie evenly spaced on the straight
line from its start to its final foothold, so the number of steps follows from the start distance:
the fewest steps whose every foot displacement stays within :attr:`KickGeometry.max_stride`. The
contact time therefore moves with the start pose (a farther start takes more steps).

Timing (:class:`KickTiming`): a first weight shift, then every step is a single-support swing of
``single`` s followed by a ``double`` s weight transfer. After the plant foot lands and the weight has
moved onto it, the right leg kicks: back-swing, forward swing through the ball, follow-through,
set-down. The ZMP rests on the stance foot during single support and moves linearly between the feet
during double support (:meth:`RunupPlan.zmp_path`).

Nothing here knows the controller: :class:`swbc.shooting.ShootingSWBC` asks the plan for footholds and
phase times and rebuilds the ZMP path every tick (footholds move with the aim until they are landed).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from swbc.wbc.gait import ZmpPath

#: Centre of the toe face (sole box + upper box, 4.4 cm tall), in the foot-site frame (see swbc.robots.g1).
TOE_OFFSET = np.array([0.09, 0.0, 0.022])
LEFT, RIGHT = 0, 1


@dataclass(frozen=True)
class KickTiming:
    """Phase durations (s)."""

    shift: float = 0.5          # first weight shift onto the first stance foot, from rest
    single: float = 0.40        # swing of one run-up step
    double: float = 0.12        # weight transfer after each touchdown
    transfer: float = 0.12      # weight transfer onto the plant foot before the kick leg lifts
    backswing: float = 0.16     # kick foot from lift-off to the top of the back-swing
    forward: float = 0.16       # from the top of the back-swing to the ball
    through: float = 0.04       # the swing drives on at full speed this long past the ball
    follow: float = 0.18        # follow-through past the ball
    setdown: float = 0.25       # kick foot back to the ground
    settle: float = 0.6         # double support after the set-down


@dataclass(frozen=True)
class KickGeometry:
    """Where things go (m, rad), in the aim frame unless stated."""

    setup: tuple[float, float] = (-0.32, 0.0)       # right (kicking) foot's last stance site
    plant: tuple[float, float] = (-0.15, 0.21)      # left (plant) foot site beside the ball
    half_width: float = 0.11                        # lateral offset of run-up footholds from the path
    max_stride: float = 0.50                        # longest displacement of one foot in one step
    max_step_adjust: float = 0.12                   # how far capture stepping may move a foothold (m, per axis)
    plant_zmp_inset: float = 0.02                   # the ZMP on the plant foot, toward the kicking side (m)
    step_height: float = 0.06                       # swing-foot clearance of a run-up step
    touch_depth: float = 0.005                      # a run-up step aims this far into the ground (firm touchdown)
    com_height: float = 0.64                        # LIPM height of the CoM
    toe_height: float = 0.11                        # toe-face centre height at impact (= ball centre)
    backswing: tuple[float, float] = (-0.40, 0.20)  # top of the back-swing: (along the aim from the impact
    #                                                 site, site height)
    backswing_pitch: float = 0.5                    # toe-down foot pitch at the top of the back-swing
    impact_speed: float = 8.0                       # planned foot-site speed through the ball (m/s)
    follow: tuple[float, float] = (0.30, 0.05)      # end of the follow-through: (past the impact site, height
    #                                                 above it)
    setdown: float = 0.25                           # where the kick foot comes down, past the impact site
    # The ball leaves at direction_offset + direction_gain × (the direction the body kicks along): the
    # toe face, the foot's velocity and the ball's spin at contact do not send it exactly along the hips.
    # The skill aims its body at (aim − offset) / gain. Measured with ``python -m actors.check_shooter
    # --calibrate`` (a straight-line fit of the ball's direction against the body's over nominal kicks).
    direction_gain: float = 1.208
    direction_offset: float = 0.0498


def aim_angle(target_y: float, ball_xy: np.ndarray, goal_x: float) -> float:
    """Ball direction (rad, about z) that sends the ball from ``ball_xy`` to (goal_x, target_y)."""
    return math.atan2(target_y - float(ball_xy[1]), goal_x - float(ball_xy[0]))


def rot2(theta: float) -> np.ndarray:
    c, s = math.cos(theta), math.sin(theta)
    return np.array([[c, -s], [s, c]])


def impact_site(theta: float, ball: np.ndarray, ball_radius: float, toe_height: float) -> np.ndarray:
    """Right-foot site position at which the toe face, yawed to ``theta``, touches the ball's back."""
    c, s = math.cos(theta), math.sin(theta)
    u = np.array([c, s, 0.0])
    toe = np.array([c * TOE_OFFSET[0] - s * TOE_OFFSET[1], s * TOE_OFFSET[0] + c * TOE_OFFSET[1], TOE_OFFSET[2]])
    return np.array([ball[0], ball[1], toe_height]) - ball_radius * u - toe


@dataclass
class Step:
    """One run-up step: which foot, when it lifts and lands, and whether its target follows the aim."""

    side: int
    lift: float
    land: float
    index: int          # this foot's j-th step (1-based) of ``count`` steps
    count: int


class RunupPlan:
    """Footsteps and phase times of one run-up and kick; plain arrays in :meth:`to_state`."""

    def __init__(self, timing: KickTiming, geom: KickGeometry) -> None:
        self.timing = timing
        self.geom = geom
        self.start = np.zeros((2, 2))      # feet sites at reset (left, right), xy
        self.start_yaw = np.zeros(2)
        self.ball = np.zeros(3)
        self.steps: list[Step] = []
        self.latched = np.zeros((0, 4))    # per step: (landed flag, x, y, yaw) where it actually landed
        self.t_kick = 0.0                  # kick leg lift-off
        self._finals: tuple | None = None  # (aim, ball xy) -> finals, the last one asked for
        self._line: tuple | None = None    # (aim, ball xy, start) -> walk line, the last one asked for

    # ------------------------------------------------------------------ building
    def build(self, feet_xy: np.ndarray, feet_yaw: np.ndarray, ball: np.ndarray, theta: float) -> None:
        """Lay out the steps from the feet at ``feet_xy`` (2 × 2) for the aim ``theta``: the fewest steps
        before the plant step whose footholds, spaced evenly from the start to the right foot's ``setup``,
        keep every foot displacement within ``max_stride``; the plant step itself may be longer (the last
        stride onto the plant foot)."""
        self.start = np.array(feet_xy, dtype=float)
        self.start_yaw = np.array(feet_yaw, dtype=float)
        self.ball = np.array(ball, dtype=float)
        g, tm = self.geom, self.timing
        length = self._walk_length(theta)
        n_before = max(1, math.ceil(2.0 * length / g.max_stride - 1e-9))   # steps before the plant step
        side = RIGHT if n_before % 2 == 1 else LEFT                        # so that the last one is RIGHT
        t = tm.shift
        self.steps = []
        for k in range(n_before + 1):
            self.steps.append(Step(side, t, t + tm.single, k + 1, n_before))
            t += tm.single + tm.double
            side = 1 - side
        self.t_kick = self.steps[-1].land + tm.transfer
        self.latched = np.zeros((len(self.steps), 4))

    def _walk_line(self, theta: float) -> tuple[np.ndarray, np.ndarray, float]:
        """(start midpoint, unit direction, length) of the line the run-up footholds are spaced along: from
        the feet's midpoint to the point ``half_width`` left of the right foot's ``setup``."""
        key = (theta, self.ball[0], self.ball[1], *self.start.ravel())
        if self._line is None or self._line[0] != key:
            self._line = (key, self._compute_walk_line(theta))
        mid, e, length = self._line[1]
        return mid.copy(), e.copy(), length

    def _compute_walk_line(self, theta: float) -> tuple[np.ndarray, np.ndarray, float]:
        fin = self.finals(theta)
        n_aim = np.array([-math.sin(theta), math.cos(theta)])
        end = fin[RIGHT, :2] + self.geom.half_width * n_aim
        mid = 0.5 * (self.start[LEFT] + self.start[RIGHT])
        vec = end - mid
        length = float(np.linalg.norm(vec))
        return mid, vec / max(length, 1e-9), length

    def _walk_length(self, theta: float) -> float:
        return self._walk_line(theta)[2]

    def finals(self, theta: float) -> np.ndarray:
        """Final footholds (x, y, yaw) of the left (plant) and right (setup) foot for the aim ``theta``
        (a fresh array; the skill asks for the same aim many times a tick, so the last one is kept)."""
        key = (theta, self.ball[0], self.ball[1])
        if self._finals is None or self._finals[0] != key:
            self._finals = (key, self._compute_finals(theta))
        return self._finals[1].copy()

    def _compute_finals(self, theta: float) -> np.ndarray:
        r = rot2(theta)
        b = self.ball[:2]
        plant = b + r @ np.asarray(self.geom.plant)
        setup = b + r @ np.asarray(self.geom.setup)
        return np.array([[plant[0], plant[1], theta], [setup[0], setup[1], theta]])

    def foothold(self, k: int, theta: float) -> np.ndarray:
        """(x, y, yaw) of step ``k``: where it landed once it has, else its target for the aim ``theta``.
        Before the plant step the footholds advance evenly along the walk line, alternately
        ``half_width`` left and right of it, the right foot ending on ``setup``; the last step is the
        plant foot. Each run-up foothold faces along the walk line; the last two face the aim."""
        if self.latched[k, 0]:
            return self.latched[k, 1:].copy()
        step = self.steps[k]
        fin = self.finals(theta)
        n_before = len(self.steps) - 1
        yaw0 = float(np.mean(self.start_yaw))
        if k == n_before:
            return fin[LEFT].copy()
        if k == n_before - 1:
            return fin[RIGHT].copy()
        mid, e, length = self._walk_line(theta)
        a = (k + 1) / n_before
        normal = np.array([-e[1], e[0]])
        sign = 1.0 if step.side == LEFT else -1.0
        xy = mid + a * length * e + sign * self.geom.half_width * normal
        # walk facing along the line (a step stays a step forward, not sideways, on an oblique approach);
        # the last two footholds face the aim
        heading = math.atan2(e[1], e[0])
        return np.array([xy[0], xy[1], yaw0 + _wrap(heading - yaw0)])

    def latch(self, k: int, xy: np.ndarray, yaw: float) -> None:
        """Step ``k`` has landed at ``xy`` with ``yaw``: from now on it is a foothold, not a target."""
        self.latched[k] = (1.0, float(xy[0]), float(xy[1]), float(yaw))

    def stance_foothold(self, side: int, t: float, theta: float) -> np.ndarray:
        """(x, y, yaw) of foot ``side``'s most recent foothold at time ``t`` (its start before any step)."""
        last = None
        for k, s in enumerate(self.steps):
            if s.side == side and s.lift <= t:
                last = k
        if last is None:
            return np.array([self.start[side, 0], self.start[side, 1], self.start_yaw[side]])
        return self.foothold(last, theta)

    # ------------------------------------------------------------------ phases
    def phase_times(self) -> dict[str, float]:
        """Start times of the kick phases and the end of the plan."""
        tm = self.timing
        lift = self.t_kick
        apex = lift + tm.backswing
        impact = apex + tm.forward
        follow = impact + tm.follow
        down = follow + tm.setdown
        return {"kick": lift, "apex": apex, "impact": impact, "follow": follow, "down": down,
                "end": down + tm.settle}

    def step_at(self, t: float, side: int) -> int | None:
        """Index of the run-up step of foot ``side`` that has lifted by ``t`` and not landed yet, if any."""
        for k, s in enumerate(self.steps):
            if s.side == side and s.lift <= t and not self.latched[k, 0]:
                return k
        return None

    def zmp_path(self, theta: float) -> ZmpPath:
        """The ZMP path for the aim ``theta`` (landed footholds where steps have landed, targets otherwise):
        from the feet's midpoint onto each stance foot in turn, then onto the plant foot for the kick,
        then between the plant foot and the kick foot's set-down point (once the kick foot is down the
        skill settles its CoM over both feet instead, see ShootingSWBC)."""
        tm = self.timing
        pos = {LEFT: self.start[LEFT].copy(), RIGHT: self.start[RIGHT].copy()}
        kt = [0.0]
        kp = [0.5 * (pos[LEFT] + pos[RIGHT])]
        last = len(self.steps) - 1
        for k, s in enumerate(self.steps):
            stance = pos[1 - s.side]
            kt += [s.lift, s.land]
            kp += [stance.copy(), stance.copy()]
            pos[s.side] = self.foothold(k, theta)[:2]
            kt.append(s.land + (tm.double if k < last else tm.transfer))
            kp.append(pos[s.side].copy())
        ph = self.phase_times()
        plant = pos[LEFT]
        # on the plant foot the ZMP sits toward the kicking side, so the body is not left over the foot's
        # outer edge when the kick foot comes down
        inward = -self.geom.plant_zmp_inset * np.array([-math.sin(theta), math.cos(theta)])
        kp[-1] = plant + inward
        settle = 0.5 * (plant + self.kick_setdown(theta))
        kt += [ph["down"], ph["down"] + tm.double, ph["end"]]
        kp += [plant + inward, settle, settle.copy()]
        return ZmpPath(np.array(kt), np.array(kp))

    def kick_setdown(self, theta: float) -> np.ndarray:
        """Where the kick foot sets down after the follow-through (xy)."""
        u = np.array([math.cos(theta), math.sin(theta)])
        return self.ball[:2] + (self.geom.setdown - 0.2) * u

    # ------------------------------------------------------------------ state
    def to_state(self) -> dict:
        return {"start": self.start.copy(), "start_yaw": self.start_yaw.copy(), "ball": self.ball.copy(),
                "latched": self.latched.copy(), "t_kick": float(self.t_kick),
                "steps": np.array([[s.side, s.lift, s.land, s.index, s.count] for s in self.steps])}

    def from_state(self, state: dict) -> None:
        self.start = np.array(state["start"], dtype=float)
        self.start_yaw = np.array(state["start_yaw"], dtype=float)
        self.ball = np.array(state["ball"], dtype=float)
        self.latched = np.array(state["latched"], dtype=float)
        self.t_kick = float(state["t_kick"])
        self.steps = [Step(int(r[0]), float(r[1]), float(r[2]), int(r[3]), int(r[4])) for r in state["steps"]]


def _wrap(a: float) -> float:
    return (a + math.pi) % (2.0 * math.pi) - math.pi
