"""ShootingSWBC: the G1's reference shooting skill — a run-up and a right-foot kick on a whole-body QP.

Every 50 Hz control tick the skill

1. reads the robot's dynamics from MuJoCo (:class:`swbc.wbc.robot.RobotState`: mass matrix, bias forces,
   Jacobians of the soles, pelvis and torso, CoM, centroidal angular momentum) and which soles touch the
   ground;
2. advances the plan (:class:`swbc.kick_plan.RunupPlan`): footholds follow the current aim until they are
   landed (a landed foot is latched where it actually is); the CoM follows the DCM of the ZMP path over
   the footholds (:mod:`swbc.wbc.gait`) with DCM feedback, and a swinging foot's foothold moves by the DCM
   error it will have grown to at touchdown (capture stepping);
3. sets the tasks: stance soles stay put; a run-up swing foot follows a smooth curve to its foothold; the
   kicking foot swings back, then through the ball toward the current aim; pelvis and torso stay upright
   and turn toward the aim (so the body shows the side it kicks to); joints relax toward a stand posture;
4. solves one QP over joint accelerations and sole-corner forces (:class:`swbc.wbc.qp.WholeBodyQP`) with
   the exact floating-base dynamics, friction pyramids and every motor's torque–speed envelope at the
   joint's current speed;
5. sends the QP's joint torques as the motors' feed-forward, their PD holding the measured joint state
   (:meth:`RobotHandle.write_command`): within the 20 ms tick the PD damps whatever the held torque does
   not account for.

No external wrench touches the robot. Where the commitment comes from: at every tick the kicking foot is
re-planned from its *measured* position and velocity to the impact point and direction of the current
aim, to be reached at the planned contact time (a quintic in time), and the QP asks the body for that
motion inside the motors' envelopes and the stance foot's friction and CoP limits. A revision that comes
late needs a larger acceleration the later it comes; once it needs more than the swinging leg's motors
and the balance of the one-footed body can give, the foot arrives only part-way turned and the ball
goes where the foot actually meets it. Nothing caps how fast the aim may change, and no rule stops
listening to it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np

from configs.schema import EnvConfig
from swbc.core import RobotHandle, ShooterSkill, StateBlob
from swbc.kick_plan import LEFT, RIGHT, KickGeometry, KickTiming, RunupPlan, aim_angle, impact_site
from swbc.robots import g1
from swbc.robots.common import envelope_limits
from swbc.scene import SceneInfo
from swbc.wbc.gait import dcm_at, dcm_knots, lipm_omega, poly_eval, quintic
from swbc.wbc.qp import GRAVITY, WholeBodyQP
from swbc.wbc.robot import RobotState, orientation_error

#: A swing foot joins the stance set once its sole touches the ground, from this long (s) before its planned
#: touchdown on (an earlier touch is a scuff: the swing goes on); a late foot keeps coming down until it does.
TOUCHDOWN_EARLY = 0.02
FRAMES = ("pelvis", g1.TORSO_BODY)


@dataclass(frozen=True)
class WbcGains:
    """Task weights and feedback gains of the whole-body QP (controller design, not body facts)."""

    w_stance: float = 100.0
    kd_stance: float = 20.0
    w_swing: float = 30.0            # run-up swing foot
    kp_swing: float = 400.0
    kd_swing: float = 40.0
    w_kick: float = 100.0            # kicking foot: horizontal position rows
    w_kick_z: float = 100.0          # its height row
    w_kick_rot: float = 100.0        # its orientation rows
    kp_kick: float = 400.0
    kd_kick: float = 40.0
    kp_kick_rot: float = 300.0
    kd_kick_rot: float = 35.0
    w_trunk: float = 10.0            # pelvis and torso orientation
    kp_trunk: float = 100.0
    kd_trunk: float = 20.0
    w_yaw: float = 100.0             # their yaw: the kick goes where the pelvis faces
    kp_yaw: float = 400.0
    kd_yaw: float = 40.0
    w_com: float = 1.0
    kp_settle: float = 20.0          # CoM over the feet after the kick (critically damped at 9 s⁻¹)
    kd_settle: float = 9.0
    k_dcm: float = 2.0               # DCM error feedback, in units of ω
    kp_height: float = 50.0
    kd_height: float = 14.0
    w_momentum: float = 0.2
    kd_momentum: float = 2.0
    w_posture_legs: float = 0.05
    w_posture: float = 0.5
    kp_posture: float = 50.0
    kd_posture: float = 10.0
    mu: float = 0.7                  # friction pyramid (inner, of the soles' 1.0)
    torque_margin: float = 0.95      # fraction of the envelope the QP may plan with
    landing_speed: float = 0.3       # descent speed of a foot that has not touched down by its time


def _yaw(rot: np.ndarray) -> float:
    return math.atan2(rot[1, 0], rot[0, 0])


def _wrap(a: float) -> float:
    return (a + math.pi) % (2.0 * math.pi) - math.pi


def _rotz(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _roty(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


class ShootingSWBC(ShooterSkill):
    """Run-up and aimed right-foot kick on a whole-body QP; see the module docstring."""

    def __init__(self, handle: RobotHandle, cfg: EnvConfig, scene: SceneInfo,
                 timing: KickTiming | None = None, geometry: KickGeometry | None = None,
                 gains: WbcGains | None = None) -> None:
        self.handle = handle
        self.cfg = cfg
        self.scene = scene
        self.timing = timing or KickTiming()
        self.geom = geometry or KickGeometry()
        self.gains = gains or WbcGains()
        self.dt = 1.0 / cfg.timing.control_hz
        self.goal_x = cfg.pitch.goal_distance
        self.ball_radius = cfg.pitch.ball_radius
        self.omega = lipm_omega(self.geom.com_height)
        self.plan = RunupPlan(self.timing, self.geom)
        self.stand = np.asarray(g1.STAND_QPOS, dtype=float)
        self.qp = WholeBodyQP(len(handle.dof_adr), g1.sole_corners(), mu=self.gains.mu)
        self._rs: RobotState | None = None
        self._dcm_cache: tuple | None = None      # a pure function of plan state: no need to save it
        g = self.gains
        self._kick_weights = np.array([g.w_kick, g.w_kick, g.w_kick_z, g.w_kick_rot, g.w_kick_rot, g.w_kick_rot])
        self._geoms: tuple[tuple[int, ...], int] | None = None
        nj = len(handle.dof_adr) - 6
        self._posture_jac = np.zeros((nj, nj + 6))
        self._posture_jac[:, 6:] = np.eye(nj)
        self._posture_w = np.full(nj, self.gains.w_posture)
        self._posture_w[:12] = self.gains.w_posture_legs
        self._init_state()

    def set_geometry(self, geometry: KickGeometry) -> None:
        """Use ``geometry`` from the next :meth:`reset` on (calibration runs vary it)."""
        self.geom = geometry
        self.omega = lipm_omega(geometry.com_height)
        self.plan = RunupPlan(self.timing, geometry)

    # ------------------------------------------------------------------ state
    def _init_state(self) -> None:
        self.tick = 0
        self.target_y = 0.0
        self.contact = np.ones(2, dtype=bool)          # soles in stance (the QP's contact set)
        self.swing_ref = np.zeros((2, 3, 3))           # per foot: (position, velocity, acceleration) of the run-up swing
        self.swing_yaw = np.zeros((2, 3))              # per foot: (yaw, rate, acceleration)
        self.kicking = False                           # the kick swing has started
        self.kick_landed = False                       # ... and the kicking foot is back on the ground
        self.kick_ref = np.zeros((3, 3))               # kicking foot reference: (position, velocity, acceleration)
        self.kick_yaw_ref = np.zeros(3)                # kicking foot yaw reference: (yaw, rate, acceleration)

    _ARRAYS = ("contact", "swing_ref", "swing_yaw", "kick_ref", "kick_yaw_ref")
    _FLOATS = ("target_y",)

    def get_state(self) -> StateBlob:
        out: StateBlob = {"tick": int(self.tick), "kicking": bool(self.kicking), "kick_landed": bool(self.kick_landed),
                          "plan": self.plan.to_state(), "qp_warm": self.qp.warm_state()}
        for k in self._FLOATS:
            out[k] = float(getattr(self, k))
        for k in self._ARRAYS:
            out[k] = getattr(self, k).copy()
        return out

    def set_state(self, state: StateBlob) -> None:
        self.tick = int(state["tick"])
        self.kicking = bool(state["kicking"])
        self.kick_landed = bool(state["kick_landed"])
        for k in self._FLOATS:
            setattr(self, k, float(state[k]))
        for k in self._ARRAYS:
            setattr(self, k, np.array(state[k], dtype=getattr(self, k).dtype))
        self.plan.from_state(state["plan"])
        self.qp.set_warm_state(state["qp_warm"])

    def _bind(self, model: mujoco.MjModel) -> RobotState:
        """Per-model lookups (not episode state, so :meth:`set_state` needs no reset)."""
        if self._rs is None or self._rs.model is not model:
            self._rs = RobotState(model, self.handle, g1.FOOT_SITES, FRAMES)
            feet = tuple(int(model.geom(n).id) for n in g1.FOOT_GEOMS)
            ground = model.geom("ground").id if mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, "ground") >= 0 \
                else model.geom("floor").id
            self._geoms = (feet, ground)
        return self._rs

    # ------------------------------------------------------------------ interface
    def reset(self, model: mujoco.MjModel, data: mujoco.MjData, rng: np.random.Generator) -> None:
        self._init_state()
        self.qp.set_warm_state({})
        rs = self._bind(model)
        rs.update(data)
        sc = self.scene
        self.plan.ball = data.qpos[sc.ball_qpos:sc.ball_qpos + 3].copy()
        ball = self.plan.ball
        feet = np.array([rs.frames[n].pos[:2] for n in g1.FOOT_SITES])
        yaws = np.array([_yaw(rs.frames[n].rot) for n in g1.FOOT_SITES])
        self.plan.build(feet, yaws, ball, self.aim())
        for side, n in enumerate(g1.FOOT_SITES):
            self.swing_ref[side, 0] = rs.frames[n].pos
            self.swing_yaw[side, 0] = yaws[side]

    def info(self) -> dict[str, float]:
        return {"t": self.tick * self.dt, "aim": self.aim(), "kick_yaw": float(self.kick_yaw_ref[0])}

    def aim(self) -> float:
        """Direction (rad) the body kicks along for the current command: the ball direction it asks for,
        corrected by the kick's calibrated direction gain and offset (:class:`KickGeometry`)."""
        ball_dir = aim_angle(self.target_y, self.plan.ball[:2], self.goal_x)
        return (ball_dir - self.geom.direction_offset) / self.geom.direction_gain

    def contact_time(self) -> float:
        """Planned time (s from reset) of the foot–ball contact."""
        return self.plan.phase_times()["impact"]

    # ------------------------------------------------------------------ contacts
    def _sole_contacts(self, data: mujoco.MjData) -> list[int]:
        """Number of sole–ground contact points per foot in the current MuJoCo contact set."""
        (left, right), ground = self._geoms
        counts = [0, 0]
        for a, b in data.contact.geom[:data.ncon].tolist():     # a handful of pairs: plain ints beat arrays
            other = b if a == ground else a if b == ground else -1
            if other == left:
                counts[0] += 1
            elif other == right:
                counts[1] += 1
        return counts

    # ------------------------------------------------------------------ control tick
    def act(self, model: mujoco.MjModel, data: mujoco.MjData) -> None:
        rs = self._bind(model)
        rs.update(data)
        t = self.tick * self.dt
        theta = self.aim()
        touching = self._sole_contacts(data)
        plan, ph = self.plan, self.plan.phase_times()
        g = self.gains
        w = self.omega
        path, knots = self._dcm_plan(theta)
        xi_ref, xid_ref = dcm_at(path, knots, w, t)
        xi = rs.com[:2] + rs.com_vel[:2] / w
        motion: list = []
        stance: dict = {}
        for side, name in enumerate(g1.FOOT_SITES):
            f = rs.frames[name]
            k = plan.step_at(t, side)
            if side == RIGHT and t >= ph["kick"]:
                if not self.kick_landed:
                    landed = self.kicking and t >= ph["down"] - TOUCHDOWN_EARLY and touching[side] >= 1
                    if not landed:
                        self.contact[side] = False
                        capture = (xi - xi_ref) * math.exp(w * max(ph["down"] - t, 0.0))
                        motion.append(self._kick_task(f, t, ph, rs, capture))
                        continue
                    self.kick_landed = True
            elif k is not None:
                step = plan.steps[k]
                landed = t >= step.land - TOUCHDOWN_EARLY and touching[side] >= 1
                if not landed:
                    if self.contact[side] and t >= step.lift:
                        self._start_swing(side, f)
                    self.contact[side] = False
                    target = plan.foothold(k, theta)
                    # capture stepping: move the foothold by the DCM error it will have grown to at touchdown
                    adj = (xi - xi_ref) * math.exp(w * max(step.land - t, 0.0))
                    target[:2] += np.clip(adj, -self.geom.max_step_adjust, self.geom.max_step_adjust)
                    motion.append(self._swing_task(side, f, t, step, target))
                    continue
                if not self.contact[side]:
                    plan.latch(k, f.pos[:2], _yaw(f.rot))
                self.contact[side] = True
            self.contact[side] = True
            stance[name] = (f.jac, f.rot, f.pos)
            motion.append((f.jac, -f.jdv - g.kd_stance * f.vel, g.w_stance))
        motion += self._trunk_tasks(rs, t, theta)
        motion.append((self._posture_jac, g.kp_posture * (self.stand - rs.q) - g.kd_posture * rs.v[6:],
                       self._posture_w))
        com_acc = self._com_acc(rs, xi, xi_ref, xid_ref)
        if self.kick_landed:
            # settle: once the kick foot is down, bring the CoM over the middle of both feet, whatever the
            # kick left it with (the plan's DCM no longer matches a body the kick has shoved)
            mid = 0.5 * (rs.frames[g1.FOOT_SITES[0]].pos[:2] + rs.frames[g1.FOOT_SITES[1]].pos[:2])
            com_acc[:2] = g.kp_settle * (mid - rs.com[:2]) - g.kd_settle * rs.com_vel[:2]
        forces = [("force", rs.mass * (com_acc - GRAVITY), g.w_com),
                  ("moment", -g.kd_momentum * rs.ang_mom, g.w_momentum)]
        h = self.handle
        lo, hi = envelope_limits(g.torque_margin * h.torque_limits, h.velocity_limits, rs.v[6:])
        sol = self.qp.solve(rs.M, rs.h, stance, motion, forces, lo, hi, rs.com)
        tau = np.clip(sol.tau, lo, hi) if sol.ok else np.zeros_like(sol.tau)
        # the QP's torques are the motors' feed-forward; their PD holds the measured joint state, so within
        # the 20 ms tick it damps whatever the held torque does not account for
        # feed-forward: the QP's torques; PD setpoints: the joint state the QP's accelerations predict on
        # average over the tick, so the PD adds nothing while the body moves as planned and pushes back
        # on what the held torque does not account for
        qdd, v, dt = (sol.vdot[6:] if sol.ok else np.zeros_like(tau)), rs.v[6:], self.dt
        h.write_command(data, rs.q + v * dt / 2 + qdd * dt * dt / 6, v + qdd * dt / 2, tau)
        self.tick += 1

    def _dcm_plan(self, theta: float) -> tuple:
        """The ZMP path and its knot DCMs for the aim ``theta`` and the footholds landed so far (rebuilt
        only when either changes)."""
        key = (theta, self.plan.latched.tobytes())
        if self._dcm_cache is None or self._dcm_cache[0] != key:
            path = self.plan.zmp_path(theta)
            self._dcm_cache = (key, path, dcm_knots(path, self.omega))
        return self._dcm_cache[1], self._dcm_cache[2]

    # ------------------------------------------------------------------ tasks
    def _com_acc(self, rs: RobotState, xi: np.ndarray, xi_ref: np.ndarray, xid_ref: np.ndarray) -> np.ndarray:
        """CoM acceleration: DCM tracking (ZMP command from the DCM error) horizontally, PD on the height."""
        g, w = self.gains, self.omega
        c, cd = rs.com, rs.com_vel
        p_cmd = xi - xid_ref / w + g.k_dcm * (xi - xi_ref)
        acc_z = g.kp_height * (self.geom.com_height - c[2]) - g.kd_height * cd[2]
        out = np.empty(3)
        out[:2] = w * w * (c[:2] - p_cmd)
        out[2] = acc_z
        return out

    def _trunk_tasks(self, rs: RobotState, t: float, theta: float) -> list:
        """Pelvis and torso upright, facing between the feet's footholds (the aim, once they follow it)."""
        g = self.gains
        yl = self.plan.stance_foothold(LEFT, t + self.timing.single, theta)[2]
        yr = self.plan.stance_foothold(RIGHT, t + self.timing.single, theta)[2]
        yaw = yl + 0.5 * _wrap(yr - yl)
        if t >= self.plan.steps[-1].lift:
            yaw = theta
        des = _rotz(yaw)
        out = []
        weights = np.array([g.w_trunk, g.w_trunk, g.w_yaw])
        for name in FRAMES:
            f = rs.frames[name]
            err = orientation_error(f.rot, des)
            acc = g.kp_trunk * err - g.kd_trunk * f.vel[3:] - f.jdv[3:]
            acc[2] += (g.kp_yaw - g.kp_trunk) * err[2] - (g.kd_yaw - g.kd_trunk) * f.vel[5]
            out.append((f.jac[3:], acc, weights))
        return out

    def _start_swing(self, side: int, f) -> None:
        self.swing_ref[side] = 0.0
        self.swing_ref[side, 0] = f.pos
        self.swing_yaw[side] = (_yaw(f.rot), 0.0, 0.0)

    def _swing_task(self, side: int, f, t: float, step, target: np.ndarray) -> tuple:
        """A run-up swing: horizontal quintic from the reference to the foothold (re-planned every tick, so a
        foothold that moves with the aim bends the curve smoothly), a clearance bump, flat sole."""
        g, dt = self.gains, self.dt
        ref = self.swing_ref[side]
        T = step.land - t
        yaw0 = self.swing_yaw[side].copy()
        if T > 0.5 * dt:
            goal = np.array([target[0], target[1], -self.geom.touch_depth])
            c = quintic(ref[0], ref[1], ref[2], goal, np.zeros(3), np.zeros(3), T)
            p, v = ref[0].copy(), ref[1].copy()
            a = poly_eval(c, 0.5 * dt)[2]
            yaw0 = self.swing_yaw[side].copy()
            yc = quintic(yaw0[:1], yaw0[1:2], yaw0[2:], yaw0[:1] + _wrap(target[2] - yaw0[0]),
                         np.zeros(1), np.zeros(1), T)
            self.swing_ref[side] = poly_eval(c, dt)          # the reference one tick on
            self.swing_yaw[side] = [float(x[0]) for x in poly_eval(yc, dt)]
            u = min(max((t - step.lift) / (step.land - step.lift), 0.0), 1.0)
            # clearance bump h·sin(πu): the sole comes down at h·π/T (~0.5 m/s), a firm touchdown on time
            hgt = self.geom.step_height
            dur = step.land - step.lift
            w = math.pi / dur
            bump = hgt * math.sin(math.pi * u)
            dbump = hgt * w * math.cos(math.pi * u)
            ddbump = -hgt * w * w * math.sin(math.pi * u)
            p, v, a = p.copy(), v.copy(), a.copy()
            p[2] += bump
            v[2] += dbump
            a[2] += ddbump
        else:           # late: keep the foothold, come down slowly until the sole touches
            p = np.array([target[0], target[1], f.pos[2] - g.landing_speed * dt])
            v = np.array([0.0, 0.0, -g.landing_speed])
            a = np.zeros(3)
        a_lin = a + g.kp_swing * (p - f.pos) + g.kd_swing * (v - f.vel[:3])
        des = _rotz(yaw0[0] if T > 0.5 * dt else self.swing_yaw[side, 0])
        a_ang = g.kp_swing * 0.5 * orientation_error(f.rot, des) - 0.7 * g.kd_swing * f.vel[3:]
        return f.jac, np.concatenate((a_lin, a_ang)) - f.jdv, g.w_swing

    def _kick_task(self, f, t: float, ph: dict[str, float], rs: RobotState, capture: np.ndarray) -> tuple:
        """The kicking foot follows a reference that is re-planned every tick from its own state (a quintic
        to the goal of the current phase, for the current aim): the top of the back-swing, then a point
        ``through`` s past the impact site at ``impact_speed`` along the aim (still accelerating, not
        braking, when it meets the ball), the end of the follow-through, the set-down point. The foot's yaw
        reference turns to the aim by the impact. The QP tracks both with feed-forward and PD feedback; a
        late revision bends the reference sharply, and how much of it the foot can follow is up to the
        motors and the balance of the one-footed body."""
        g, geo, dt, tm = self.gains, self.geom, self.dt, self.timing
        if not self.kicking:
            self.kicking = True
            self.kick_ref[:] = 0.0
            self.kick_ref[0] = f.pos
            self.kick_yaw_ref[:] = (_yaw(f.rot), 0.0, 0.0)
        yaw = _yaw(rs.frames["pelvis"].rot)          # the kick goes where the hips face
        u = np.array([math.cos(yaw), math.sin(yaw), 0.0])
        imp = impact_site(yaw, self.plan.ball, self.ball_radius, geo.toe_height)
        zero = np.zeros(3)
        through = ph["impact"] + tm.through
        if t < ph["apex"]:
            goal = imp + geo.backswing[0] * u
            goal[2] = geo.backswing[1]
            goal_v, end = 1.0 * u, ph["apex"]
        elif t < through:
            goal, goal_v, end = imp + geo.impact_speed * tm.through * u, geo.impact_speed * u, through
        elif t < ph["follow"] + tm.through:
            goal = imp + geo.follow[0] * u
            goal[2] = imp[2] + geo.follow[1]
            goal_v, end = zero, ph["follow"] + tm.through
        else:           # set-down, moved by the DCM error it will have grown to (capture stepping)
            goal = imp + geo.setdown * u
            goal[:2] += np.clip(capture, -geo.max_step_adjust, geo.max_step_adjust)
            goal[2] = -geo.touch_depth
            goal_v, end = zero, ph["down"]
        pitch = geo.backswing_pitch * max(math.sin(math.pi * (t - ph["kick"]) / (ph["impact"] - ph["kick"])), 0.0) \
            if t < ph["impact"] else 0.0
        ref, yref = self.kick_ref, self.kick_yaw_ref
        T = end - t
        if T > 0.5 * dt:
            c = quintic(ref[0], ref[1], ref[2], goal, goal_v, zero, T)
            p, v, a = ref[0].copy(), ref[1].copy(), poly_eval(c, 0.5 * dt)[2]
            self.kick_ref[:] = poly_eval(c, dt)
        else:           # late set-down: come down slowly until the sole touches
            p = np.array([goal[0], goal[1], f.pos[2] - g.landing_speed * dt])
            v, a = np.array([0.0, 0.0, -g.landing_speed]), zero
            self.kick_ref[:] = (p, v, zero)
        T_yaw = ph["impact"] - t
        yaw0 = yref.copy()
        if T_yaw > 0.5 * dt:
            yc = quintic(yaw0[:1], yaw0[1:2], yaw0[2:], yaw0[:1] + _wrap(yaw - yaw0[0]), np.zeros(1), np.zeros(1), T_yaw)
            yaw_acc = float(poly_eval(yc, 0.5 * dt)[2][0])
            self.kick_yaw_ref[:] = [float(x[0]) for x in poly_eval(yc, dt)]
        else:
            yaw_acc = 0.0
            self.kick_yaw_ref[:] = (yaw0[0] + _wrap(yaw - yaw0[0]), 0.0, 0.0)
        a_lin = a + g.kp_kick * (p - f.pos) + g.kd_kick * (v - f.vel[:3])
        des = _rotz(yaw0[0]) @ _roty(pitch)
        a_ang = g.kp_kick_rot * orientation_error(f.rot, des) + g.kd_kick_rot * (np.array([0.0, 0.0, yaw0[1]]) - f.vel[3:])
        a_ang[2] += yaw_acc
        return f.jac, np.concatenate((a_lin, a_ang)) - f.jdv, self._kick_weights
