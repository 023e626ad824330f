"""ShootingSWBC: the reference (model-based) shooting skill of the G1.

From a standing start behind the ball: two run-up steps (right foot, then the left foot planted beside
the ball) and a right-foot toe kick whose impact point and approach direction follow the current aim
``ShooterCommand.target_y`` (see :mod:`swbc.kick_plan`). Every control tick:

1. the motion generator gives the planned whole-body motion: pelvis orientation (upright, facing +x) and
   height, the CoM (a LIPM trajectory over the run-up footsteps, planned at reset and re-planned from its
   own state when a foot touches down where it actually landed) and both foot poses;
2. the swing is laid out in the vertical plane through the ball along the *aim reference*: a back-lift,
   a straight drive along the aim through the impact point (toe face level, yawed along the aim, its
   centre at the ball-centre height) and a follow-through. The aim reference follows the commanded aim
   at every tick, with bounded angular rate and acceleration (:attr:`KickGeometry.aim_accel`): the swing
   can be re-aimed only as fast as a leg that is already swinging can be redirected, and its turning
   has to be stopped by contact (a foot still turning sweeps the ball sideways). A revision that comes
   too late is carried out only partly: that is where the commitment comes from (no rule ignores a
   command). From the downswing on, the foot's target is corrected by its measured yaw and cross-line
   errors, so that the toe face meets the ball square and centred;
3. differential IK (:class:`swbc.ik.LegIK`) turns the plan into leg joint angles, with the pelvis on its
   plan and the CoM target pushed past the plan by the measured CoM error (:attr:`k_com_fb`), so that
   the stance legs drive the body onto its CoM trajectory; the swing leg of the kick is solved from the
   measured pelvis pose, so the foot goes where it should in the world even when the body sways;
4. gravity (static contact-wrench split) and swing inertial feed-forward torques and the reference joint
   velocities are folded into the position targets, which are rate-limited to the joint speed limits
   (:data:`swbc.robots.g1.VELOCITY_LIMITS`) and written to the torque-limited position servos;
5. a bounded balance assist (:class:`swbc.assist.BalanceAssist`) applies a torque about the pelvis toward
   upright and facing the goal — no force (:data:`ASSIST_GAINS`); it is reported every tick through
   :meth:`assist_wrench` and summed by the env as assist (angular) impulse. Without it the G1 falls in
   its second step.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np

from configs.schema import EnvConfig
from swbc.assist import AssistGains, BalanceAssist
from swbc.core import RobotHandle, ShooterSkill, StateBlob
from swbc.ik import LegIK, yaw_pitch_mat
from swbc.kick_plan import (
    TOE_OFFSET,
    KickGeometry,
    KickTiming,
    RunupPlan,
    aim_angle,
    hermite,
    impact_site,
    min_jerk,
)
from swbc.robots import g1
from swbc.scene import SceneInfo

_LEGS = slice(0, 12)
_EYE = np.eye(3)
_TOE_Z = float(TOE_OFFSET[2])

#: Assist gains (per kg): uprightness and yaw of the pelvis only — no force. The CoM is tracked by the
#: legs themselves (:attr:`ShootingSWBC.k_com_fb`); the G1 still needs a bounded torque about its pelvis
#: to keep its trunk upright through the run-up and kick (without it, it falls in the second step). The
#: wrench is held for a whole 20 ms control tick, so the damping stays well inside the discrete-time
#: stability bound (kd·dt / effective inertia < 1).
ASSIST_GAINS = AssistGains(kp_height=0.0, kd_height=0.0, kp_xy=0.0, kd_xy=0.0,
                           kp_tilt=20.0, kd_tilt=0.2, kp_yaw=4.0, kd_yaw=0.25)


def _yaw_of(mat: np.ndarray) -> float:
    return math.atan2(mat[1, 0], mat[0, 0])


def _wrap(a: float) -> float:
    return (a + math.pi) % (2.0 * math.pi) - math.pi


class ShootingSWBC(ShooterSkill):
    """Run-up and aimed right-foot kick; see the module docstring."""

    def __init__(self, handle: RobotHandle, cfg: EnvConfig, scene: SceneInfo,
                 timing: KickTiming | None = None, geometry: KickGeometry | None = None,
                 use_assist: bool = True) -> None:
        self.handle = handle
        self.cfg = cfg
        self.scene = scene
        self.timing = timing or KickTiming()
        self.geom = geometry or KickGeometry()
        self.dt = 1.0 / cfg.timing.control_hz
        self.ik = LegIK(cfg.robots)
        self.plan = RunupPlan(self.timing, self.geom, self.dt)
        self.starts = self.timing.starts()
        self.goal_x = cfg.pitch.goal_distance
        self.ball_radius = cfg.pitch.ball_radius
        self.kp = np.asarray(g1.KP)
        self.kd = np.asarray(g1.KD)
        self.vmax = np.asarray(g1.VELOCITY_LIMITS)
        self.lo = np.asarray([r[0] for r in g1.JOINT_RANGES])
        self.hi = np.asarray([r[1] for r in g1.JOINT_RANGES])
        self.stand = np.asarray(g1.STAND_QPOS, dtype=float)
        frac = cfg.skills.max_assist_fraction if use_assist else 0.0
        self.assist = BalanceAssist(handle, frac, ASSIST_GAINS)
        self._site_ids: list[int] | None = None
        self.swing_from_measured = True     # solve the kicking leg from the measured pelvis pose
        self.k_id = 1.0                     # weight of the swing-leg inertial feed-forward
        self.kd_ff = 1.0                    # weight of the reference-velocity term kd·q̇_ref/kp
        self.k_yaw_fb = 1.5                 # kicking-foot yaw feedback gain (downswing on)
        self.k_com_fb = 2.0                 # CoM error feedback gain through the leg IK
        self.k_lat_fb = 1.0                 # kicking-foot lateral (across the aim) feedback gain (downswing on)
        self._foot_yaw = 0.0                # measured kicking-foot yaw, refreshed every tick
        self._foot_pos = np.zeros(3)        # measured kicking-foot site position, refreshed every tick
        self._t_touch = {1: int(round(self.starts["shift2"] / self.dt)),
                         0: int(round(self.starts["shift3"] / self.dt))}
        self._init_state()

    # ------------------------------------------------------------------ state
    def _init_state(self) -> None:
        self.tick = 0
        self.target_y = 0.0
        self.ball = np.zeros(3)
        self.aim_ref = 0.0
        self.aim_vel = 0.0
        self.q_ik = self.stand.copy()
        self.q_sw = self.stand.copy()
        self.q_ref = self.stand.copy()
        self.qd_prev = np.zeros(len(self.stand))
        self.base_ik = np.array([0.0, 0.0, g1.STAND_HEIGHT])
        self.targets = self.stand.copy()
        self.height0 = g1.STAND_HEIGHT
        self.swing_p = np.zeros(3)          # the kicking foot's reference site position (telemetry, tests)

    _ARRAYS = ("ball", "q_ik", "q_sw", "q_ref", "qd_prev", "base_ik", "targets", "swing_p")
    _FLOATS = ("target_y", "aim_ref", "aim_vel", "height0")

    def get_state(self) -> StateBlob:
        out: StateBlob = {"tick": int(self.tick)}
        for k in self._FLOATS:
            out[k] = float(getattr(self, k))
        for k in self._ARRAYS:
            out[k] = getattr(self, k).copy()
        out["plan"] = self.plan.to_state()
        out["assist_last"] = self.assist.wrench()
        return out

    def set_state(self, state: StateBlob) -> None:
        self.tick = int(state["tick"])
        for k in self._FLOATS:
            setattr(self, k, float(state[k]))
        for k in self._ARRAYS:
            setattr(self, k, np.array(state[k], dtype=float))
        self.plan.from_state(state["plan"])
        self.assist._last = np.array(state["assist_last"], dtype=float)

    def _sites(self, model: mujoco.MjModel) -> list[int]:
        """Foot site ids (looked up once per model; not episode state, so set_state needs no reset)."""
        if self._site_ids is None:
            self._site_ids = [model.site(n).id for n in g1.FOOT_SITES]
        return self._site_ids

    # ------------------------------------------------------------------ interface
    def reset(self, model: mujoco.MjModel, data: mujoco.MjData, rng: np.random.Generator) -> None:
        self._init_state()
        sites = self._sites(model)
        sc = self.scene
        self.ball = data.qpos[sc.ball_qpos:sc.ball_qpos + 3].copy()
        feet = np.array([data.site_xpos[s] for s in sites])
        yaws = np.array([_yaw_of(data.site_xmat[s].reshape(3, 3)) for s in sites])
        com = data.subtree_com[self.handle.root_body].copy()
        self.plan.build(feet, yaws, com, self.ball)
        self.height0 = float(data.qpos[self.handle.qpos_adr[2]])
        self.q_ik = self.handle.joint_qpos(data).copy()
        self.q_sw = self.q_ik.copy()
        self.q_ref = self.q_ik.copy()
        self.base_ik = data.qpos[self.handle.qpos_adr[:3]].copy()
        self.targets = self.handle.read_command(data)[0]
        self.swing_p = self.plan.anchor[1].copy()
        self.assist.clear(data)

    def info(self) -> dict[str, float]:
        return {"t": self.tick * self.dt, "aim": self.aim(), "aim_ref": self.aim_ref}

    def aim(self) -> float:
        """Ball direction (rad) the current command asks for."""
        return aim_angle(self.target_y, self.ball[:2], self.goal_x)

    # ------------------------------------------------------------------ aim reference
    def _steer(self) -> None:
        """Move the aim reference one tick toward the commanded aim, rate- and acceleration-bounded.

        Two limits on the reference's angular velocity: it can still stop on the target (discrete-time
        braking distance, so it does not overshoot), and until the nominal contact it can still stop by
        contact (a strike with the swing still turning sweeps the ball sideways). A revision that comes
        too late is therefore carried out only partly, and the swing arrives at the ball turned as far
        as the bounds allowed, not turning."""
        g, dt = self.geom, self.dt
        if self.tick == 0:
            self.aim_ref, self.aim_vel = self.aim(), 0.0
            return
        e = _wrap(self.aim() - self.aim_ref)
        adt = g.aim_accel * dt
        # largest speed n·a·dt whose tick-by-tick braking (n−1 + n−2 + … ) a·dt² covers at most |e|
        v_stop = adt * (math.sqrt(0.25 + 2.0 * abs(e) / (adt * dt)) - 0.5)
        ticks_left = (self.starts["follow"] - self.tick * dt) / dt - 1.0
        v_contact = adt * max(ticks_left, 0.0) if ticks_left > -1.0 else math.inf
        v_des = math.copysign(min(v_stop, g.aim_rate, abs(e) / dt, v_contact), e)
        dv = min(max(v_des - self.aim_vel, -adt), adt)
        self.aim_vel += dv
        self.aim_ref += self.aim_vel * dt

    # ------------------------------------------------------------------ the kick swing
    def _kick_profile(self, t: float) -> tuple[float, float, float, float]:
        """(s, z, ṡ, ż) of the kicking-foot site from the downswing on: s along the aim from the impact
        site, z the site height. Depends on time only; the aim rotates the plane it lies in."""
        st, g, tm = self.starts, self.geom, self.timing
        z_imp = g.toe_height - _TOE_Z
        s_a, z_a = g.backlift
        if t < st["follow"]:
            tau, T = t - st["downswing"], tm.downswing
            (s, z), (sd, zd) = hermite(np.array([s_a, z_a]), np.array([g.backlift_speed, 0.0]),
                                       np.array([0.0, z_imp]), np.array([g.impact_speed, 0.0]), T, tau)
        elif t < st["setdown"]:
            tau, T = t - st["follow"], tm.follow
            (s, z), (sd, zd) = hermite(np.array([0.0, z_imp]), np.array([g.impact_speed, 0.0]),
                                       np.array([g.follow_dist, z_imp]), np.zeros(2), T, tau)
        else:
            tau, T = t - st["setdown"], tm.setdown
            (s, z), (sd, zd) = hermite(np.array([g.follow_dist, z_imp]), np.zeros(2),
                                       np.array([g.setdown_dist, -g.touch_depth]), np.zeros(2), T, tau)
        return float(s), float(z), float(sd), float(zd)

    def _kick_foot(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """(site position, rotation) of the kicking foot at t ≥ the back-lift start."""
        st, g, tm = self.starts, self.geom, self.timing
        a = self.aim_ref
        u = np.array([math.cos(a), math.sin(a), 0.0])
        imp = impact_site(a, self.ball, self.ball_radius, g.toe_height)
        if t < st["downswing"]:
            tau = t - st["backlift"]
            start = self.plan.anchor[1]
            apex = imp + g.backlift[0] * u
            apex[2] = g.backlift[1]
            p, _ = hermite(start, np.zeros(3), apex, g.backlift_speed * u, tm.backlift, tau)
            x = min(max(tau / tm.backlift, 0.0), 1.0)
            p[2] = g.backlift[1] * math.sin(0.5 * math.pi * x)
            s_yaw, _ = min_jerk(x)
            yaw = float(self.plan.anchor_yaw[1]) + s_yaw * _wrap(a - float(self.plan.anchor_yaw[1]))
        else:
            s, z, _, _ = self._kick_profile(t)
            p = imp + s * u
            p[2] = z
            # a swing that lags across the line strikes the ball off the toe face's centre: correct the
            # target by the measured cross-line error of this tick (the same feedback as the yaw's)
            n = np.array([-u[1], u[0], 0.0])
            p = p + self.k_lat_fb * float(np.dot(p - self._foot_pos, n)) * n
            # the foot's yaw lags and overshoots in the fast swing: correct the target by the measured
            # yaw error of this tick (proportional feedback on the world foot yaw)
            face = a + self.geom.yaw_trim
            yaw = face + self.k_yaw_fb * _wrap(face - self._foot_yaw)
        self.swing_p = p.copy()
        return p, yaw_pitch_mat(yaw, self._kick_pitch(t))

    def _kick_pitch(self, t: float) -> float:
        """Toe-down pitch of the kicking foot: up during the back-lift (the ankle range does not allow a
        flat foot behind the body), flat (toe face vertical) from the middle of the downswing on."""
        st, g = self.starts, self.geom
        t0 = st["backlift"]
        t1 = st["downswing"] + 0.5 * self.timing.downswing
        if not t0 <= t < t1:
            return 0.0
        return g.backlift_pitch * math.sin(math.pi * (t - t0) / (t1 - t0))

    def _swing_leg(self, t: float) -> int | None:
        st = self.starts
        if st["step1"] <= t < st["shift2"] or st["backlift"] <= t < st["end"]:
            return 1
        if st["step2"] <= t < st["shift3"]:
            return 0
        return None

    def _support(self, t: float, com: np.ndarray, feet: tuple[np.ndarray, np.ndarray]) -> tuple[float, float]:
        """Share of the weight on the (left, right) foot: the swing foot carries none; in double support
        the split follows where the planned CoM lies between the feet."""
        swing = self._swing_leg(t)
        if swing == 1:
            return 1.0, 0.0
        if swing == 0:
            return 0.0, 1.0
        lf, rf = feet[0][:2], feet[1][:2]
        d = rf - lf
        # python min/max instead of np.clip on a scalar (same value; a ±0 weight is a swing foot either way)
        a = float(min(max(float(np.dot(com - lf, d)) / max(float(np.dot(d, d)), 1e-9), 0.0), 1.0))
        return 1.0 - a, a

    # ------------------------------------------------------------------ control tick
    def act(self, model: mujoco.MjModel, data: mujoco.MjData) -> None:
        t = self.tick * self.dt
        root = self.handle.root_body
        self._steer()
        sites = self._sites(model)
        self._foot_yaw = _yaw_of(data.site_xmat[sites[1]].reshape(3, 3))
        self._foot_pos = data.site_xpos[sites[1]].copy()
        # touchdowns: latch where the foot actually landed; re-plan the CoM from its planned state
        for side in (1, 0):
            if self.tick == self._t_touch[side]:
                s_id = sites[side]
                self.plan.touchdown(side, data.site_xpos[s_id], _yaw_of(data.site_xmat[s_id].reshape(3, 3)))
                i = self.tick
                c0 = self.plan.com[i].copy()
                v0 = (self.plan.com[i + 1] - self.plan.com[i]) / self.dt
                self.plan.replan(i, c0, v0)
        s_h, _ = min_jerk(t / max(self.timing.shift1, 1e-6))
        height = (1 - s_h) * self.height0 + s_h * self.geom.pelvis_height
        com = self.plan.com_at(t)
        if self.k_com_fb > 0:
            # CoM feedback through the legs: aim the whole-body IK past the plan by the measured CoM error
            com_meas = data.subtree_com[root][:2]
            com = com + self.k_com_fb * (com - com_meas)
        left = self.plan.step_foot(0, t)
        right = self.plan.step_foot(1, t)
        l_pose = (left[0], yaw_pitch_mat(left[1]))
        r_pose = (right[0], yaw_pitch_mat(right[1])) if right is not None else self._kick_foot(t)
        feet = (l_pose, r_pose)
        base, q = self.ik.solve_body(com, height, _EYE, self.q_ik, feet, self.base_ik, com_iters=1, leg_iters=2)
        q_ref = q.copy()
        swing = self._swing_leg(t)
        kicking = swing == 1 and t >= self.starts["backlift"]
        if kicking and self.swing_from_measured:
            pel_pos = data.qpos[self.handle.qpos_adr[:3]].copy()
            pel_mat = data.xmat[root].reshape(3, 3).copy()
            q_sw = self.ik.solve_legs(pel_pos, pel_mat, self.q_sw, feet, iters=2, legs=(1,))
            self.q_sw = q_sw
            q = q.copy()
            q[6:12] = q_sw[6:12]
            self.ik.set_pose(base, _EYE, q_ref)
        else:
            self.q_sw = q.copy()
        base_vel = (base - self.base_ik) / self.dt if self.tick > 0 else np.zeros(3)
        qd = (q_ref - self.q_ref) / self.dt if self.tick > 0 else np.zeros_like(q)
        qdd = (qd - self.qd_prev) / self.dt if self.tick > 1 else np.zeros_like(q)
        self.qd_prev = qd
        self.q_ref = q_ref
        self.q_ik, self.base_ik = q_ref, base
        tau = self.ik.static_torques(self._support(t, com, (l_pose[0], r_pose[0])))
        if swing is not None and self.k_id > 0:
            sl = slice(6 * swing, 6 * swing + 6)
            tau[sl] += self.k_id * self.ik.swing_torques(swing, qd, qdd)
        desired = self.stand.copy()
        desired[_LEGS] = q[_LEGS]
        desired = desired + (tau + self.kd_ff * self.kd * qd) / self.kp
        step = self.vmax * self.dt
        new = self.targets + np.clip(desired - self.targets, -step, step)
        self.targets = np.clip(new, self.lo, self.hi)
        self.handle.write_command(data, self.targets)
        if self.assist.enabled:
            self.assist.apply(data, height=float(base[2]), xy=base[:2], yaw=0.0, velocity=base_vel)
        else:
            self.assist.clear(data)
        self.tick += 1
