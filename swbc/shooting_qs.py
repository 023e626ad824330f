"""QuasiStaticShooter: a statically stepped run-up and an aimed right-foot toe kick for the G1.

A simpler, more conservative alternative to :class:`swbc.shooting.ShootingSWBC`. Balance comes first:

* **Pelvis plan.** Every phase has a planned pelvis pose (position, yaw; always upright). In double support
  the whole-body CoM is moved over the next stance foot before any foot leaves the ground, so each step is
  taken quasi-statically. The planned pelvis position is found by IK (:class:`swbc.ik.LegIK`) so that the
  CoM lies over the planned support point.
* **Joint targets** come from IK of the desired foot poses. Each leg is solved from a pelvis pose between
  the plan and the measurement, weighted by the share of the body weight its foot carries (contact
  forces recomputed from the current state): a loaded leg's targets push the pelvis toward the plan, an
  unloaded or swinging foot is put where it should be in the world, so it neither drags the body nor gets
  dragged. Added to the angles: the static joint torques of the planned pose over kp (gravity
  compensation of the position servos), the swing leg's inertial torques, kd·q̇_ref over kp; then rate
  limits (:data:`swbc.robots.g1.VELOCITY_LIMITS`).
* **Balance assist.** :class:`swbc.assist.BalanceAssist` holds the measured pelvis toward the planned pose
  (xy, tilt, yaw; height only damped), clipped at ``skills.max_assist_fraction`` and reported by
  :meth:`assist_wrench`. Without it (fraction 0) the robot falls in the run-up: see the issue report.
* **Kick geometry.** The G1's toe is short (0.13 m ahead of the ankle) and its shin thick, so the shank
  must be fairly upright at impact to keep the shin off the ball: the pelvis is raised to 0.72 m on the
  plant and the plant foot stands 0.24 m behind the ball centre. The ankle's range (≥ −0.87 rad) cannot
  keep the foot level behind the body, so the kicking ankle is held still through the swing and the foot
  comes (nearly) level as the hip flexes toward impact.

Phases (:class:`QSTiming`; times from the episode start)::

    shift1    double support: pelvis lowers, CoM moves over the left foot
    step1     the right foot steps forward to the run-up point behind the ball
    shift2    CoM moves over the right foot
    step2     the left foot steps to the plant point beside and behind the ball, pointing along the body yaw
    shift3    CoM moves over the plant (left) foot
    back      the right foot lifts and swings back
    down      forward swing onto the approach line through the ball along the body yaw; straight through
    follow    follow-through, then the foot is set down ahead

**Aim and commitment.** The command sets the aim angle θ (ball → (goal_x, target_y)). The body yaw ψ (the
pelvis yaw, the heading of the run-up footsteps and the plant foot, and the direction of the kick swing)
follows θ as a second-order system whose yaw acceleration is bounded by :data:`YAW_ACCEL` — what the stance
sole's friction torque can give the whole body about the vertical (μ·N·r_eff ≈ 1 · 330 N · 0.03 m ≈ 10 N·m
over a yaw inertia ≈ 1 kg·m²). Nothing ignores a late command: the kick swing is re-planned every tick
toward the line through the ball along the current ψ, but ψ cannot turn faster than the body can, and the
swing's momentum along the old line has to be bent by the leg. A revision long before contact is followed
fully; a revision in the last tenths of a second changes the kick less than the width of a region.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np

from configs.schema import EnvConfig
from swbc.assist import AssistGains, BalanceAssist
from swbc.core import RobotHandle, ShooterSkill, StateBlob
from swbc.ik import LegIK, yaw_pitch_mat
from swbc.kick_plan import hermite, min_jerk, phase_starts
from swbc.robots import g1
from swbc.scene import SceneInfo

_LEGS = slice(0, 12)
#: Toe-face centre of the kicking foot in the foot-site frame: the front faces of the sole box and the
#: upper box are at x = 0.13 in the ankle_roll frame (0.09 ahead of the sole-centre site) and span
#: z = 0 … 0.044 above the sole.
TOE_X = 0.09
#: Bound on the body's yaw acceleration (rad/s²): stance friction torque over the whole-body yaw inertia.
YAW_ACCEL = 6.0
#: Natural frequency (rad/s) of the body-yaw follower (critically damped, acceleration-limited).
YAW_OMEGA = 12.0
#: Smallest knee angle the IK may use (rad): a straight knee is a singularity of the leg.
KNEE_MIN = 0.15
#: Calibrated aim bias (rad): the measured ball lands ≈ 0.15 m left of the commanded point (toe-face
#: friction and the swing's residual sideways velocity), so the body aims this much to the right.
AIM_BIAS = -0.01
#: Largest aim angle the skill kicks toward (rad); commands beyond it are aimed at this angle.
MAX_AIM = 0.35


@dataclass(frozen=True)
class QSTiming:
    """Phase durations (s)."""

    shift1: float = 0.40
    step1: float = 0.40
    shift2: float = 0.40
    step2: float = 0.40
    shift3: float = 0.40
    back: float = 0.22
    down: float = 0.18
    follow: float = 0.15
    setdown: float = 0.40

    def starts(self) -> dict[str, float]:
        return phase_starts(self)


@dataclass(frozen=True)
class QSGeometry:
    """Where things go, in the ball frame turned by the body yaw ψ (m; x along the kick)."""

    runup: tuple[float, float] = (-0.42, 0.14)    # right foot site after step 1 (ball frame, not turned)
    plant: tuple[float, float] = (-0.24, 0.20)    # left (plant) foot site beside and behind the ball
    pelvis_height: float = 0.66                   # through the run-up
    kick_height: float = 0.72                     # on the plant foot (raised during shift 3)
    step_height: float = 0.06                     # swing clearance of the run-up steps
    touch_depth: float = 0.01                     # run-up steps aim this far into the ground
    com_margin: float = 0.015                     # CoM target this far inside the stance foot, toward the other
    back_dist: float = 0.30                       # top of the back-swing: this far behind the impact point
    back_height: float = 0.16                     # ... and this high (sole)
    swing_ankle: float = -0.65                    # kicking ankle pitch held through the swing (rad): the
                                                  # foot is level at impact, toe-down before it
    sole_height: float = 0.072                    # sole height at impact (ball centre 0.11 in the toe face)
    impact_speed: float = 2.5                     # planned foot speed through the ball (m/s)
    approach: float = 0.20                        # straight approach along the kick line before impact
    pursuit: float = 0.06                         # horizon (s) of the line pursuit
    follow_dist: float = 0.30                     # follow-through past the impact point
    lead: float = 0.02                            # swing targets lead the reference by this (s)


def _yaw_of(mat: np.ndarray) -> float:
    return math.atan2(mat[1, 0], mat[0, 0])


def _rot2(yaw: float, v: tuple[float, float] | np.ndarray) -> np.ndarray:
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([c * v[0] - s * v[1], s * v[0] + c * v[1]])


class QuasiStaticShooter(ShooterSkill):
    """Quasi-static two-step run-up and aimed toe kick; see the module docstring."""

    def __init__(self, handle: RobotHandle, cfg: EnvConfig, scene: SceneInfo,
                 timing: QSTiming | None = None, geometry: QSGeometry | None = None,
                 assist_fraction: float | None = None, aim_bias: float = AIM_BIAS) -> None:
        self.handle = handle
        self.cfg = cfg
        self.scene = scene
        self.timing = timing or QSTiming()
        self.geom = geometry or QSGeometry()
        self.starts = self.timing.starts()
        self.dt = 1.0 / cfg.timing.control_hz
        self.ik = LegIK(cfg.robots)
        # keep the IK's knees off the straight-leg singularity
        self.ik.lo[3] = self.ik.lo[9] = KNEE_MIN
        self.goal_x = cfg.pitch.goal_distance
        self.ball_radius = cfg.pitch.ball_radius
        self.aim_bias = aim_bias
        self.kp = np.asarray(g1.KP)
        self.kd = np.asarray(g1.KD)
        self.vmax = np.asarray(g1.VELOCITY_LIMITS)
        self.lo = np.asarray([r[0] for r in g1.JOINT_RANGES])
        self.hi = np.asarray([r[1] for r in g1.JOINT_RANGES])
        self.stand = np.asarray(g1.STAND_QPOS, dtype=float)
        frac = cfg.skills.max_assist_fraction if assist_fraction is None else assist_fraction
        frac = min(frac, cfg.skills.max_assist_fraction)
        self.assist = BalanceAssist(handle, frac, AssistGains(
            kp_height=0.0, kd_height=4.0, kp_xy=40.0, kd_xy=8.0, kp_tilt=15.0, kd_tilt=0.5,
            kp_yaw=10.0, kd_yaw=0.3))
        self.blend_pelvis = True
        self.k_inertia = 1.0
        self._site_ids: list[int] | None = None
        self._scratch: mujoco.MjData | None = None
        self._scratch_model: mujoco.MjModel | None = None
        self._state_buf = np.zeros(0)
        self._tick_of = {k: int(round(v / self.dt)) for k, v in self.starts.items()}
        self._init_state()

    # ------------------------------------------------------------------ state
    def _init_state(self) -> None:
        self.tick = 0
        self.target_y = 0.0
        self.ball = np.zeros(3)
        self.psi = 0.0
        self.psi_v = 0.0
        self.anchor = np.zeros((2, 3))       # where each foot stands (latched at touchdown)
        self.anchor_yaw = np.zeros(2)
        self.swing_p = np.zeros(3)           # kick-foot reference state
        self.swing_v = np.zeros(3)
        self.base = np.array([0.0, 0.0, g1.STAND_HEIGHT])   # planned pelvis position
        self.base_prev = self.base.copy()
        self.height0 = g1.STAND_HEIGHT
        self.q_ik = self.stand.copy()
        self.q_prev = self.stand.copy()
        self.qd_prev = np.zeros(len(self.stand))
        self.targets = self.stand.copy()

    _ARRAYS = ("ball", "anchor", "anchor_yaw", "swing_p", "swing_v", "base", "base_prev", "q_ik", "q_prev", "qd_prev", "targets")
    _SCALARS = ("target_y", "psi", "psi_v", "height0")

    def get_state(self) -> StateBlob:
        out: StateBlob = {"tick": int(self.tick), "assist_last": self.assist.wrench()}
        for k in self._ARRAYS:
            out[k] = np.array(getattr(self, k), dtype=float, copy=True)
        for k in self._SCALARS:
            out[k] = float(getattr(self, k))
        return out

    def set_state(self, state: StateBlob) -> None:
        self.tick = int(state["tick"])
        for k in self._ARRAYS:
            setattr(self, k, np.array(state[k], dtype=float, copy=True))
        for k in self._SCALARS:
            setattr(self, k, float(state[k]))
        self.assist._last = np.array(state["assist_last"], dtype=float, copy=True)

    # ------------------------------------------------------------------ interface
    def reset(self, model: mujoco.MjModel, data: mujoco.MjData, rng: np.random.Generator) -> None:
        self._init_state()
        if self._site_ids is None:
            self._site_ids = [model.site(n).id for n in g1.FOOT_SITES]
            self._foot_geoms = np.zeros((2, model.ngeom), bool)
            for side, body in enumerate(g1.FOOT_BODIES):
                bid = model.body(body).id
                self._foot_geoms[side, model.geom_bodyid == bid] = True
        sc = self.scene
        self.ball = data.qpos[sc.ball_qpos:sc.ball_qpos + 3].copy()
        for side, s in enumerate(self._site_ids):
            self.anchor[side] = data.site_xpos[s]
            self.anchor[side, 2] = 0.0
            self.anchor_yaw[side] = _yaw_of(data.site_xmat[s].reshape(3, 3))
        root = self.handle.root_body
        self.psi = _yaw_of(data.xmat[root].reshape(3, 3))
        self.base = data.qpos[self.handle.qpos_adr[:3]].copy()
        self.base_prev = self.base.copy()
        self.height0 = float(self.base[2])
        self.q_ik = self.handle.joint_qpos(data).copy()
        self.q_prev = self.q_ik.copy()
        self.targets = data.ctrl[self.handle.actuator_ids].copy()
        self.assist.clear(data)

    def info(self) -> dict[str, float]:
        return {"t": self.tick * self.dt, "aim": self.aim(), "psi": self.psi}

    def aim(self) -> float:
        """Aim angle (rad) of the current command, plus the calibrated bias, within ±MAX_AIM."""
        th = math.atan2(self.target_y - float(self.ball[1]), self.goal_x - float(self.ball[0]))
        return float(np.clip(th + self.aim_bias, -MAX_AIM, MAX_AIM))

    # ------------------------------------------------------------------ plan pieces
    def _phase(self, t: float) -> str:
        name = "shift1"
        for k, v in self.starts.items():
            if k != "end" and t >= v - 1e-9:
                name = k
        return name

    def _ball_frame(self, v: tuple[float, float]) -> np.ndarray:
        p = self.ball[:2] + _rot2(self.psi, v)
        return np.array([p[0], p[1], 0.0])

    def _step_foot(self, side: int, t: float, t0: float, dur: float, target: np.ndarray,
                   target_yaw: float) -> tuple[np.ndarray, float]:
        u = min(max((t - t0) / dur, 0.0), 1.0)
        s, _ = min_jerk((u - 0.1) / 0.8)
        p = (1 - s) * self.anchor[side] + s * target
        p[2] = self.geom.step_height * math.sin(math.pi * u) - self.geom.touch_depth * s
        dyaw = (target_yaw - self.anchor_yaw[side] + math.pi) % (2 * math.pi) - math.pi
        return p, float(self.anchor_yaw[side] + s * dyaw)

    def _impact(self) -> tuple[np.ndarray, np.ndarray]:
        """Kick-foot site at impact and the unit kick direction, for the current body yaw."""
        u = np.array([math.cos(self.psi), math.sin(self.psi), 0.0])
        p = np.array([self.ball[0], self.ball[1], self.geom.sole_height]) - (self.ball_radius + TOE_X) * u
        p[2] = self.geom.sole_height
        return p, u

    def _kick_foot(self, t: float) -> tuple[np.ndarray, float, float]:
        """(site position, yaw, pitch) of the kicking foot, advancing its reference state."""
        st, g, tm = self.starts, self.geom, self.timing
        imp, u = self._impact()
        t_imp = st["follow"]
        if t < st["down"]:
            # back-swing: lift the foot and carry it to the top of the swing, on the kick line behind the ball
            start = self.anchor[1]
            apex = imp - g.back_dist * u
            apex[2] = g.back_height
            p, v = hermite(start, np.zeros(3), apex, np.zeros(3), tm.back, t - st["back"])
            s = min(max((t - st["back"]) / tm.back, 0.0), 1.0)
            pitch = min_jerk(s)[0] * self._free_ankle_pitch()
            yaw = float(self.anchor_yaw[1] + min_jerk(s)[0] * (self.psi - self.anchor_yaw[1]))
        else:
            v_imp = g.impact_speed
            t_line = t_imp - g.approach / v_imp
            if t < t_line - 0.5 * self.dt:
                pg, vg, tg = imp - g.approach * u, v_imp * u, t_line
            elif t < st["setdown"]:
                h = g.pursuit
                pg, vg, tg = imp + v_imp * (t + h - t_imp) * u, v_imp * u, t + h
            else:
                pg = imp + g.follow_dist * u
                pg[2] = 0.0
                vg, tg = np.zeros(3), st["end"]
            T = tg - (t - self.dt)
            if T > 0.5 * self.dt:
                p, v = hermite(self.swing_p, self.swing_v, pg, vg, T, self.dt)
            else:
                p, v = pg.copy(), vg.copy()
            pitch = self._free_ankle_pitch()
            yaw = self.psi
        self.swing_p, self.swing_v = p, v
        return p + g.lead * v, yaw, pitch

    def _free_ankle_pitch(self) -> float:
        """Foot pitch (toe down, rad) that leaves the kicking ankle at :attr:`QSGeometry.swing_ankle` for the
        current hip and knee angles (of the last IK solution): the ankle's range (≥ −0.87 rad) and its
        heavily damped servo keep it from levelling the foot fast, so the swing holds it still and the foot
        comes level as the hip flexes toward impact."""
        return float(np.clip(self.q_ik[6] + self.q_ik[9] + self.geom.swing_ankle, 0.0, 1.0))

    def _com_target(self, t: float) -> np.ndarray:
        """Planned CoM xy: midway between the feet at the start, then over each stance foot in turn."""
        st, tm = self.starts, self.timing
        a0, a1 = self.anchor[0, :2], self.anchor[1, :2]
        inward = (a1 - a0) / max(float(np.linalg.norm(a1 - a0)), 1e-6) * self.geom.com_margin
        left, right = a0 + inward, a1 - inward
        ph = self._phase(t)
        if ph == "shift1":
            mid = 0.5 * (left + right)
            s, _ = min_jerk((t - st["shift1"]) / tm.shift1)
            return (1 - s) * mid + s * left
        if ph == "step1":
            return left.copy()
        if ph == "shift2":
            s, _ = min_jerk((t - st["shift2"]) / tm.shift2)
            return (1 - s) * left + s * right
        if ph == "step2":
            return right.copy()
        if ph == "shift3":
            s, _ = min_jerk((t - st["shift3"]) / tm.shift3)
            return (1 - s) * right + s * left
        return left.copy()

    def _advance_yaw(self) -> None:
        err = self.aim() - self.psi
        acc = YAW_OMEGA ** 2 * err - 2.0 * YAW_OMEGA * self.psi_v
        acc = float(np.clip(acc, -YAW_ACCEL, YAW_ACCEL))
        self.psi_v += acc * self.dt
        self.psi += self.psi_v * self.dt

    # ------------------------------------------------------------------ control tick
    def act(self, model: mujoco.MjModel, data: mujoco.MjData) -> None:
        t = self.tick * self.dt
        st, g = self.starts, self.geom
        ph = self._phase(t)
        # touchdowns: latch where the foot actually stands
        for side, phase in ((1, "shift2"), (0, "shift3"), (1, "end")):
            if self.tick == self._tick_of[phase]:
                s_id = self._site_ids[side]
                self.anchor[side] = data.site_xpos[s_id]
                self.anchor[side, 2] = 0.0
                self.anchor_yaw[side] = _yaw_of(data.site_xmat[s_id].reshape(3, 3))
        self._advance_yaw()
        # feet
        left = (self.anchor[0].copy(), float(self.anchor_yaw[0]), 0.0)
        right = (self.anchor[1].copy(), float(self.anchor_yaw[1]), 0.0)
        swing: int | None = None
        if ph == "step1":
            target = np.array([self.ball[0] + g.runup[0], self.ball[1] + g.runup[1], 0.0])
            p, y = self._step_foot(1, t, st["step1"], self.timing.step1, target, self.psi)
            right, swing = (p, y, 0.0), 1
        elif ph == "step2":
            p, y = self._step_foot(0, t, st["step2"], self.timing.step2, self._ball_frame(g.plant), self.psi)
            left, swing = (p, y, 0.0), 0
        elif ph in ("back", "down", "follow", "setdown"):
            right, swing = self._kick_foot(t), 1
        feet = ((left[0], yaw_pitch_mat(left[1], left[2])), (right[0], yaw_pitch_mat(right[1], right[2])))
        # planned pelvis: height, yaw, CoM over the support point (frozen through the kick)
        s_h, _ = min_jerk(t / self.timing.shift1)
        height = (1 - s_h) * self.height0 + s_h * g.pelvis_height
        s_k, _ = min_jerk((t - st["shift3"]) / self.timing.shift3)
        height += s_k * (g.kick_height - g.pelvis_height)
        base_mat = yaw_pitch_mat(self.psi)
        self.base_prev = self.base.copy()
        if t < st["back"]:
            com = self._com_target(t)
            self.base, q = self.ik.solve_body(com, height, base_mat, self.q_ik, feet, self.base,
                                              com_iters=1, leg_iters=2)
        else:
            self.base[2] = height
            q = self.ik.solve_legs(self.base, base_mat, self.q_ik, feet, iters=2)
        self.q_ik = q
        # each leg is solved from a pelvis pose between the plan and the measurement, weighted by the
        # share of the body weight its foot carries: loaded legs push the pelvis toward the plan, an
        # unloaded foot is put where it should be in the world (it neither drags nor gets dragged)
        loads = self._foot_loads(model, data)
        share = loads / max(float(loads.sum()), 1e-6)
        if swing is not None:
            share[swing] = 0.0
        pel_pos = data.qpos[self.handle.qpos_adr[:3]]
        pel_quat = data.qpos[self.handle.qpos_adr[3:7]]
        plan_quat = np.empty(4)
        mujoco.mju_mat2Quat(plan_quat, base_mat.reshape(9))
        q_cmd = q.copy()
        for side in (0, 1):
            w = float(share[side]) if self.blend_pelvis else (1.0 if side != swing else 0.0)
            if w >= 1.0 - 1e-9:
                continue
            pos = w * self.base + (1.0 - w) * pel_pos
            rv = np.empty(3)
            mujoco.mju_subQuat(rv, plan_quat, pel_quat)
            quat = pel_quat.copy()
            mujoco.mju_quatIntegrate(quat, rv, w)
            mat = np.empty(9)
            mujoco.mju_quat2Mat(mat, quat)
            q_side = self.ik.solve_legs(pos, mat.reshape(3, 3), q, feet, iters=2, legs=(side,))
            sl = slice(6 * side, 6 * side + 6)
            q_cmd[sl] = q_side[sl]
        self.ik.set_pose(self.base, base_mat, q)
        tau = self.ik.static_torques((float(share[0]), float(share[1])) if share.sum() > 0.5 else (0.5, 0.5))
        qd = (q - self.q_prev) / self.dt if self.tick > 0 else np.zeros_like(q)
        qdd = (qd - self.qd_prev) / self.dt if self.tick > 1 else np.zeros_like(q)
        self.q_prev, self.qd_prev = q, qd
        if swing is not None and self.k_inertia > 0:
            self.ik.set_pose(self.base, base_mat, q)
            sl = slice(6 * swing, 6 * swing + 6)
            tau[sl] += self.k_inertia * self.ik.swing_torques(swing, qd, qdd)
        desired = self.stand.copy()
        desired[_LEGS] = q_cmd[_LEGS]
        desired = desired + (tau + self.kd * qd) / self.kp
        step = self.vmax * self.dt
        self.targets = np.clip(self.targets + np.clip(desired - self.targets, -step, step), self.lo, self.hi)
        data.ctrl[self.handle.actuator_ids] = self.targets
        if self.assist.enabled:
            # the height damping acts on the velocity error: feed the plan's own vertical velocity forward
            gn, mass = self.assist.gains, self.assist.mass
            v_plan = (self.base[2] - self.base_prev[2]) / self.dt if self.tick > 0 else 0.0
            ff = np.array([0.0, 0.0, mass * gn.kd_height * v_plan, 0.0, 0.0, 0.0])
            self.assist.apply(data, height=float(self.base[2]), xy=self.base[:2], yaw=self.psi, feedforward=ff)
        else:
            self.assist.clear(data)
        self.tick += 1

    def _foot_loads(self, model: mujoco.MjModel, data: mujoco.MjData) -> np.ndarray:
        """Normal contact force (N) on each foot from the ground, at the current state.

        ``data``'s contact forces are those of the last physics step (computed before its integration), which
        a restored snapshot does not reproduce; so the forces are recomputed on a private copy of the current
        integration state, which makes them a function of that state alone (bit-exact after a restore).
        """
        if self._scratch is None or self._scratch_model is not model:
            self._scratch, self._scratch_model = mujoco.MjData(model), model
            self._state_buf = np.empty(mujoco.mj_stateSize(model, mujoco.mjtState.mjSTATE_INTEGRATION))
        spec = mujoco.mjtState.mjSTATE_INTEGRATION
        mujoco.mj_getState(model, data, self._state_buf, spec)
        sd = self._scratch
        mujoco.mj_setState(model, sd, self._state_buf, spec)
        mujoco.mj_forward(model, sd)
        out = np.zeros(2)
        f = np.zeros(6)
        for i in range(sd.ncon):
            c = sd.contact[i]
            g1_, g2_ = int(c.geom[0]), int(c.geom[1])
            for side in (0, 1):
                if self._foot_geoms[side, g1_] or self._foot_geoms[side, g2_]:
                    mujoco.mj_contactForce(model, sd, i, f)
                    out[side] += abs(f[0])
        return out
