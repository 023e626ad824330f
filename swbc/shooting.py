"""ShootingSWBC: the reference (model-based) shooting skill of the G1.

From a standing start behind the ball: two run-up steps (right foot, then the left foot planted beside
the ball) and a right-foot toe kick whose impact point and approach direction follow the current aim
``ShooterCommand.target_y`` (see :mod:`swbc.kick_plan`). Every control tick:

1. the motion generator gives the pelvis orientation and height, the CoM position and both foot poses;
   during the kick swing it re-plans the swing from its current state (position, velocity, yaw) to the
   impact state of the *current* aim, so a revised command is followed until contact;
2. differential IK (:class:`swbc.ik.LegIK`) turns them into leg joint angles; the swing leg is solved
   from the measured pelvis pose, so the foot goes where it should in the world even when the body sways;
3. a stance-ankle stabilizer adds the ankle torque that moves the CoM back toward its plan;
4. the joint targets are rate-limited to the joint speed limits (:data:`swbc.robots.g1.VELOCITY_LIMITS`)
   and written to the torque-limited position servos.

Nothing ignores a late command: what a revision can still change is limited only by the servos'
tracking, the speed and torque limits and the momentum of the swing. A bounded balance assist
(:class:`swbc.assist.BalanceAssist`) is available and reported every tick through :meth:`assist_wrench`.
"""

from __future__ import annotations

import math
from typing import Any

import mujoco
import numpy as np

from configs.schema import EnvConfig
from swbc.assist import AssistGains, BalanceAssist
from swbc.core import CommandError, RobotHandle, ShooterCommand, SkillController, StateBlob
from swbc.ik import LegIK, yaw_pitch_mat
from swbc.kick_plan import KickGeometry, KickTiming, RunupPlan, aim_angle, hermite, impact_site, min_jerk
from swbc.robots import g1
from swbc.scene import SceneInfo

_LEGS = slice(0, 12)


def _yaw_of(mat: np.ndarray) -> float:
    return math.atan2(mat[1, 0], mat[0, 0])


def _rotvec_mat(v: np.ndarray) -> np.ndarray:
    q = np.empty(4)
    mujoco.mju_axisAngle2Quat(q, v / max(float(np.linalg.norm(v)), 1e-12), float(np.linalg.norm(v)))
    mat = np.empty(9)
    mujoco.mju_quat2Mat(mat, q)
    return mat.reshape(3, 3)


class ShootingSWBC(SkillController):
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
        self.assist = BalanceAssist(handle, frac, AssistGains(kp_xy=30.0, kd_xy=10.0, kp_yaw=20.0, kd_yaw=2.0))
        self._site_ids: list[int] | None = None
        self._jcom = np.zeros((3, 1))
        self.k_dcm = 1.0
        self.kd_ff = 1.0
        self.swing_actual = True
        self.k_id = 1.0
        self.lead = 0.03
        self.k_tilt = 0.0
        self.d_tilt = 0.0
        self._init_state()

    # ------------------------------------------------------------------ state
    def _init_state(self) -> None:
        self.tick = 0
        self.target_y = 0.0
        self.ball = np.zeros(3)
        self.swing_p = np.zeros(3)
        self.swing_v = np.zeros(3)
        self.swing_yaw = 0.0
        self.swing_yaw_v = 0.0
        self.q_ik = self.stand.copy()
        self.q_sw = self.stand.copy()
        self.qd_prev = np.zeros(len(self.stand))
        self.q_ref = self.stand.copy()
        self.base_ik = np.array([0.0, 0.0, g1.STAND_HEIGHT])
        self.targets = self.stand.copy()
        self.height0 = g1.STAND_HEIGHT

    def get_state(self) -> StateBlob:
        return {
            "tick": int(self.tick), "target_y": float(self.target_y), "ball": self.ball.copy(),
            "swing_p": self.swing_p.copy(), "swing_v": self.swing_v.copy(),
            "swing_yaw": float(self.swing_yaw), "swing_yaw_v": float(self.swing_yaw_v),
            "q_ik": self.q_ik.copy(), "q_sw": self.q_sw.copy(), "qd_prev": self.qd_prev.copy(), "q_ref": self.q_ref.copy(), "base_ik": self.base_ik.copy(), "targets": self.targets.copy(),
            "height0": float(self.height0), "plan": self.plan.to_state(), "assist_last": self.assist.wrench(),
        }

    def set_state(self, state: StateBlob) -> None:
        self.tick = int(state["tick"])
        self.target_y = float(state["target_y"])
        self.ball = np.array(state["ball"], dtype=float)
        self.swing_p = np.array(state["swing_p"], dtype=float)
        self.swing_v = np.array(state["swing_v"], dtype=float)
        self.swing_yaw = float(state["swing_yaw"])
        self.swing_yaw_v = float(state["swing_yaw_v"])
        self.q_ik = np.array(state["q_ik"], dtype=float)
        self.q_sw = np.array(state["q_sw"], dtype=float)
        self.qd_prev = np.array(state["qd_prev"], dtype=float)
        self.q_ref = np.array(state["q_ref"], dtype=float)
        self.base_ik = np.array(state["base_ik"], dtype=float)
        self.targets = np.array(state["targets"], dtype=float)
        self.height0 = float(state["height0"])
        self.plan.from_state(state["plan"])
        self.assist._last = np.array(state["assist_last"], dtype=float)

    # ------------------------------------------------------------------ interface
    def reset(self, model: mujoco.MjModel, data: mujoco.MjData, rng: np.random.Generator) -> None:
        self._init_state()
        if self._site_ids is None:
            self._site_ids = [model.site(n).id for n in g1.FOOT_SITES]
            self._jcom = np.zeros((3, model.nv))
        sc = self.scene
        self.ball = data.qpos[sc.ball_qpos:sc.ball_qpos + 3].copy()
        feet = np.array([data.site_xpos[s] for s in self._site_ids])
        yaws = np.array([_yaw_of(data.site_xmat[s].reshape(3, 3)) for s in self._site_ids])
        com = data.subtree_com[self.handle.root_body].copy()
        self.plan.build(feet, yaws, com, self.ball)
        self.swing_p = self.plan.anchor[1].copy()
        self.height0 = float(data.qpos[self.handle.qpos_adr[2]])
        self.q_ik = self.handle.joint_qpos(data).copy()
        self.q_sw = self.q_ik.copy()
        self.q_ref = self.q_ik.copy()
        self.base_ik = data.qpos[self.handle.qpos_adr[:3]].copy()
        self.targets = data.ctrl[self.handle.actuator_ids].copy()
        self.assist.clear(data)

    def set_command(self, command: Any) -> None:
        if not isinstance(command, ShooterCommand):
            raise CommandError(f"shooter expects a ShooterCommand, got {command!r}")
        y = command.target_y
        if isinstance(y, bool) or not isinstance(y, (int, float)) or not math.isfinite(y):
            raise CommandError(f"shooter target_y must be a finite number, got {y!r}")
        self.target_y = float(y)

    def assist_wrench(self) -> np.ndarray:
        return self.assist.wrench()

    def info(self) -> dict[str, float]:
        return {"t": self.tick * self.dt, "aim": self.aim()}

    def aim(self) -> float:
        return aim_angle(self.target_y, self.ball[:2], self.goal_x)

    # ------------------------------------------------------------------ the kick swing
    def _swing_goal(self, t: float) -> tuple[np.ndarray, np.ndarray, float, float] | None:
        """(position, velocity, time, yaw) the swing foot heads for at time t (None: fixed back-lift)."""
        st, g = self.starts, self.geom
        theta = self.aim()
        u = np.array([math.cos(theta), math.sin(theta), 0.0])
        imp = impact_site(theta, self.ball, self.ball_radius, g.toe_height)
        t_imp = st["follow"]
        if t < st["downswing"]:
            return None
        v = g.impact_speed
        t_line = t_imp - g.approach / v
        if t < t_line:
            # drop onto the approach line of the current aim, arriving with the strike velocity
            return imp - g.approach * u, v * u, t_line, theta
        if t < st["setdown"]:
            # drive straight along the approach line through the ball: pursue the line point a short
            # horizon ahead, so a revised aim bends the swing onto the new line as far as the leg can
            h = g.pursuit
            return imp + v * (t + h - t_imp) * u, v * u, t + h, theta
        down = imp + (g.follow_dist + v * self.timing.follow) * u
        down[2] = 0.0
        return down, np.zeros(3), st["end"], theta

    def _kick_foot(self, t: float) -> tuple[np.ndarray, float]:
        st, g = self.starts, self.geom
        if t < st["downswing"]:
            start = self.plan.anchor[1]
            apex = np.array([self.ball[0] + g.backlift[0], start[1], g.backlift[1]])
            v_apex = np.array([1.0, 0.0, 0.0])
            p, v = hermite(start, np.zeros(3), apex, v_apex, self.timing.backlift, t - st["backlift"])
            self.swing_p, self.swing_v = p, v
            self.swing_yaw, self.swing_yaw_v = 0.0, 0.0
            return p + self.lead * v, 0.0
        goal = self._swing_goal(t)
        assert goal is not None
        pg, vg, tg, yg = goal
        t_prev = t - self.dt
        T = tg - t_prev
        if T > self.dt * 0.5:
            p, v = hermite(self.swing_p, self.swing_v, pg, vg, T, self.dt)
            y, yv = hermite(np.array([self.swing_yaw]), np.array([self.swing_yaw_v]), np.array([yg]),
                            np.zeros(1), T, self.dt)
        else:
            p, v = self.swing_p + self.swing_v * self.dt, self.swing_v
            y, yv = np.array([yg]), np.zeros(1)
        self.swing_p, self.swing_v = p, v
        self.swing_yaw, self.swing_yaw_v = float(y[0]), float(yv[0])
        # the servos lag the reference: command the swing a little ahead along its current velocity
        return p + self.lead * v, self.swing_yaw + self.lead * self.swing_yaw_v

    def _kick_pitch(self, t: float) -> float:
        """Toe-down foot pitch of the kicking foot: up during the back-lift (the ankle range does not
        allow a flat foot behind the body), flat again when it drops onto the approach line."""
        st, g = self.starts, self.geom
        t0 = st["backlift"]
        t1 = st["follow"] - g.approach / g.impact_speed
        if not t0 <= t < t1:
            return 0.0
        return g.backlift_pitch * math.sin(math.pi * (t - t0) / (t1 - t0))

    def _swing_leg(self, t: float) -> int | None:
        st = self.starts
        if st["step1"] <= t < st["shift2"] or st["backlift"] <= t < st["setdown"]:
            return 1
        if st["step2"] <= t < st["shift3"]:
            return 0
        return None

    def _support(self, t: float, com: np.ndarray) -> tuple[float, float]:
        """Share of the weight on the (left, right) foot: the swing foot carries none; in double support
        the split follows where the measured CoM lies between the feet."""
        st = self.starts
        if st["step1"] <= t < st["shift2"] or t >= st["backlift"] and t < st["setdown"]:
            return 1.0, 0.0
        if st["step2"] <= t < st["shift3"]:
            return 0.0, 1.0
        z = com[:2]
        lf, rf = self._foot_refs[0][:2], self._foot_refs[1][:2]
        d = rf - lf
        a = float(np.clip(np.dot(z - lf, d) / max(np.dot(d, d), 1e-9), 0.0, 1.0))
        return 1.0 - a, a

    # ------------------------------------------------------------------ control tick
    def act(self, model: mujoco.MjModel, data: mujoco.MjData) -> None:
        t = self.tick * self.dt
        st = self.starts
        root = self.handle.root_body
        mujoco.mj_jacSubtreeCom(model, data, self._jcom, root)
        c_act = data.subtree_com[root][:2].copy()
        v_act = (self._jcom @ data.qvel)[:2]
        # touchdowns: latch where the foot actually is, re-plan the CoM from the measured state
        for side, phase in ((1, "shift2"), (0, "shift3")):
            if self.tick == int(round(st[phase] / self.dt)):
                s_id = self._site_ids[side]
                self.plan.touchdown(side, data.site_xpos[s_id], _yaw_of(data.site_xmat[s_id].reshape(3, 3)))
                self.plan.replan(self.tick, c_act, v_act)
        # references
        s_h, _ = min_jerk(t / max(self.timing.shift1, 1e-6))
        height = (1 - s_h) * self.height0 + s_h * self.geom.pelvis_height
        # pelvis uprightness: over-rotate the commanded pelvis against the measured tilt (hip strategy)
        pel_mat = data.xmat[root].reshape(3, 3)
        up = pel_mat[:, 2]
        tilt = np.array([up[1], -up[0], 0.0])          # rotation vector taking 'up' to vertical (small)
        w = pel_mat @ data.qvel[self.handle.dof_adr[3:6]]
        corr = self.k_tilt * tilt - self.d_tilt * np.array([w[0], w[1], 0.0])
        base_mat = _rotvec_mat(corr)
        com = self.plan.com_at(t)
        com_v = (self.plan.com_at(t + 0.5 * self.dt) - self.plan.com_at(t - 0.5 * self.dt)) / self.dt
        omega = math.sqrt(9.81 / self.geom.com_height)
        dcm_err = (com + com_v / omega) - (c_act + v_act / omega)
        com = com + self.k_dcm * dcm_err
        left = self.plan.step_foot(0, t)
        right = self.plan.step_foot(1, t)
        if right is None:
            right = self._kick_foot(t)
        feet = ((left[0], yaw_pitch_mat(left[1])), (right[0], yaw_pitch_mat(right[1], self._kick_pitch(t))))
        self._foot_refs = (left[0], right[0])
        base, q = self.ik.solve_body(com, height, base_mat, self.q_ik, feet, self.base_ik,
                                     com_iters=1, leg_iters=2)
        q_ref = q.copy()
        swing = self._swing_leg(t)
        if swing is not None and self.swing_actual:
            # the swing leg is solved from the measured pelvis pose: the foot goes where it should in
            # the world even while the body sways
            pel_pos = data.qpos[self.handle.qpos_adr[:3]].copy()
            pel_mat = data.xmat[root].reshape(3, 3).copy()
            q_sw = self.ik.solve_legs(pel_pos, pel_mat, self.q_sw, feet, iters=2, legs=(swing,))
            sl = slice(6 * swing, 6 * swing + 6)
            self.q_sw = q_sw
            q = q.copy()
            q[sl] = q_sw[sl]
            self.ik.set_pose(base, base_mat, q)
        else:
            self.q_sw = q.copy()
        # joint velocity/acceleration of the reference (pelvis on plan): smooth, unlike the swing-leg
        # solution from the measured pelvis
        qd = (q_ref - self.q_ref) / self.dt if self.tick > 0 else np.zeros_like(q)
        qdd = (qd - self.qd_prev) / self.dt if self.tick > 1 else np.zeros_like(q)
        self.qd_prev = qd
        self.q_ref = q_ref
        self.q_ik, self.base_ik = q, base
        tau = self.ik.static_torques(self._support(t, data.subtree_com[self.handle.root_body]))
        if swing is not None and self.k_id > 0 and st["backlift"] <= t < st["setdown"]:
            sl = slice(6 * swing, 6 * swing + 6)
            tau_sw = self.ik.swing_torques(swing, qd, qdd)
            tau[sl] = tau[sl] + self.k_id * tau_sw
        desired = self.stand.copy()
        desired[_LEGS] = q[_LEGS]
        desired = desired + (tau + self.kd_ff * self.kd * qd) / self.kp
        # joint speed limits on the target trajectory
        step = self.vmax * self.dt
        new = self.targets + np.clip(desired - self.targets, -step, step)
        self.targets = np.clip(new, self.lo, self.hi)
        data.ctrl[self.handle.actuator_ids] = self.targets
        if self.assist.enabled:
            self.assist.apply(data, height=float(base[2]), xy=base[:2], yaw=0.0)
        else:
            self.assist.clear(data)
        self.tick += 1
