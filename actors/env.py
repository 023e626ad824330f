"""PenaltyEnv: the two-agent penalty game at the strategic rate, over MuJoCo physics.

PettingZoo ParallelEnv conventions: agents ``initiator`` (the G1 shooter) and ``responder`` (the Go2 keeper);
``reset(seed) -> (obs, infos)``; ``step(actions) -> (obs, rewards, terminations, truncations, infos)``.

One ``step`` is one strategic decision (10 Hz by default). Inside it each S-WBC ticks at the control rate
(50 Hz) and physics runs at 500 Hz. Actions: the initiator picks an aim region ``k`` (Discrete(K)); the
responder picks ``0`` = wait or ``k + 1`` = cover region ``k`` (Discrete(K + 1)); waiting is ``defer`` (back to
the ready stance) or, with ``env.wait_action: keep``, leaving the command in force. ``step_commands`` takes
skill commands directly (continuous targets, scripted revisions, DIC-Map branches).

Observations are histories of decision-rate frames, shape ``(history_len, frame_dim)``, oldest first. The
initiator's frames are delayed by ℓ (``timing.initiator_delay_s``). The responder's frames carry the frozen
estimator's ŷ_t (K probabilities) in their last K columns when an estimator is configured.

Decisions act through the skills as the bodies allow. A role *can act* while a new command could still
change what its body does: the initiator until its foot first touches the ball (and while its skill is not
:meth:`~swbc.core.SkillController.committed`), the responder while its skill is not committed (e.g. a dive
in the air). A command issued while a role cannot act is not passed on (the body goes on with the command in
force, the switch count ignores it). :meth:`PenaltyEnv.can_act` tells, each frame carries the own role's flag
(columns ``INIT_CAN_ACT``, ``RESP_CAN_ACT``), and every ``infos[agent]`` carries ``can_act`` for the next decision, so that
learners can mask those decisions out of the policy loss.

:meth:`PenaltyEnv.critic_state` gives the simulator's current state (both roles' undelayed frames) for a
privileged critic (``learner.critic: privileged``); no policy observes it.

A timeout (``timing.max_episode_s``, with the normalised time in every frame) is terminal with its reward,
never a truncation.

Scoring comes only from realized physics (see :mod:`actors.scoring`). A keeper touch does not end the
episode: it is recorded (``keeper_touched``, ``t_block``) and the simulation goes on until the ball crosses
the goal plane, stops, moves away from the goal or leaves the pitch. A touched ball that still crosses inside
the mouth is a ``goal``; one kept out is a ``save``, on the side its flight just before the touch would have
crossed. ``snapshot()`` / ``restore()`` capture
MuJoCo's integration state, both controllers' internal state, the episode bookkeeping and the RNG, so that
a restored episode continues bit-identically.
"""

from __future__ import annotations

import copy
import math
import time
from dataclasses import dataclass, field
from typing import Any, Protocol

import gymnasium.spaces as spaces
import mujoco
import numpy as np
from pettingzoo import ParallelEnv

from actors import scoring
from configs.schema import EnvConfig
from swbc.core import KeeperCommand, ShooterCommand, SkillController, StateBlob
from swbc.robots import g1, go2
from swbc.robots.common import envelope_limits
from swbc.scene import build_scene, place_robot, shooter_start

AGENTS = ("initiator", "responder")
INIT_FRAME_DIM = 21
RESP_FRAME_BASE_DIM = 30
INIT_CAN_ACT = INIT_FRAME_DIM - 1          # frame column: the role can act (1.0) or not (0.0)
RESP_CAN_ACT = RESP_FRAME_BASE_DIM - 1
CRITIC_STATE_DIM = INIT_FRAME_DIM + RESP_FRAME_BASE_DIM   # PenaltyEnv.critic_state: both roles' current frames
SHOOTER_FALL_HEIGHT = 0.45   # pelvis below this before contact: the shooter has fallen
KEEPER_FALL_UP = 0.3         # base z-axis up-component below this: the keeper has fallen
# Step physics one by one while a sole centre is this close to the ball: contact needs ~0.2 m (ball radius +
# half a foot) and a foot moves < 0.2 m in one 20 ms tick, so no contact can start inside a batched tick.
FINE_WINDOW_M = 0.45
# A motor is "at its envelope" when its torque is within this fraction of its peak of the envelope's bound.
ENVELOPE_TOL = 0.02


class EstimatorLike(Protocol):
    """What the env needs of a frozen intent estimator."""

    num_classes: int

    def predict(self, histories: np.ndarray) -> np.ndarray: ...


@dataclass
class DecisionRecord:
    """One row of the decision log: the commands issued and the realized physical state when issued."""

    t: float
    shooter_target: float
    keeper_mode: str
    keeper_target: float
    ball_pos: np.ndarray
    ball_vel: np.ndarray
    g1_pelvis: np.ndarray
    kick_foot: np.ndarray
    go2_base: np.ndarray
    y_hat: np.ndarray | None
    qpos: np.ndarray | None = None     # the whole world's generalized positions, when ``env.record_qpos``


@dataclass
class EpisodeState:
    """Mutable per-episode bookkeeping (deep-copied into snapshots)."""

    decision: int = 0
    sim_steps: int = 0
    done: bool = False
    truncated: bool = False
    outcome: str = ""
    side: int = scoring.OUTSIDE
    crossing: tuple[float, float] | None = None     # (y, z) on the goal plane (realized or pre-block)
    t_contact: float = math.nan
    t_contact_end: float = math.nan
    t_cross: float = math.nan
    t_block: float = math.nan                       # first keeper–ball contact after the launch
    keeper_touched: bool = False
    block: tuple[int, tuple[float, float] | None] | None = None   # (side, crossing) of the pre-block flight
    contact_active: bool = False
    launched: bool = False
    contact_speed: float = math.nan
    launch_speed: float = math.nan
    launch_yaw: float = math.nan          # the ball's horizontal direction when the first contact ends (rad)
    keeper_fell: bool = False
    max_speed_ratio: dict[str, float] = field(default_factory=lambda: {"g1": 0.0, "go2": 0.0})
    envelope_ticks: dict[str, int] = field(default_factory=lambda: {"g1": 0, "go2": 0})
    ticks: int = 0
    assist_impulse: dict[str, float] = field(default_factory=lambda: {"g1": 0.0, "go2": 0.0})
    assist_angular: dict[str, float] = field(default_factory=lambda: {"g1": 0.0, "go2": 0.0})
    shooter_cmd: ShooterCommand = field(default_factory=lambda: ShooterCommand(0.0))
    keeper_cmd: KeeperCommand = field(default_factory=lambda: KeeperCommand("defer"))
    switches: int = 0                               # aim changes the shooter's body could still act on
    keeper_contact_y: float = math.nan              # Go2 base lateral position at the first foot–ball contact
    keeper_contact_vy: float = math.nan             # ... and its lateral velocity
    init_frames: list[np.ndarray] = field(default_factory=list)
    resp_frames: list[np.ndarray] = field(default_factory=list)
    log: list[DecisionRecord] = field(default_factory=list)
    seed: int | None = None


@dataclass(frozen=True)
class EnvSnapshot:
    """Everything needed to continue an episode exactly."""

    physics: np.ndarray
    shooter: StateBlob
    keeper: StateBlob
    episode: EpisodeState
    rng: dict[str, Any]


@dataclass(frozen=True)
class EpisodeResult:
    """Summary of a finished episode (what ``actors.episode --json`` prints)."""

    seed: int | None
    beta: float
    outcome: str
    side: int
    crossing_y: float
    crossing_z: float
    ball_speed: float
    contact_speed: float
    launch_yaw: float                    # the ball's direction when the first contact ends (rad, about z)
    t_contact: float
    t_cross: float
    t_block: float                       # first keeper–ball contact (NaN without one)
    keeper_touched: bool                 # the keeper touched the launched ball (the outcome says where it went)
    sim_steps: int
    decisions: int
    switches: int
    keeper_fell: bool
    keeper_contact_y: float              # Go2 base lateral position (m) and velocity (m/s) at the first
    keeper_contact_vy: float             # foot–ball contact (NaN without contact)
    assist_impulse_g1: float             # ∫ |external force on the robot's bodies| dt over the episode (N·s)
    assist_impulse_go2: float
    assist_angular_impulse_g1: float     # ∫ |external torque on the robot's bodies| dt (N·m·s)
    assist_angular_impulse_go2: float
    max_speed_ratio_g1: float            # max |joint speed| / speed limit, sampled every control tick
    max_speed_ratio_go2: float
    envelope_share_g1: float             # share of control ticks with some motor at its torque–speed envelope
    envelope_share_go2: float


class PenaltyEnv(ParallelEnv):
    """G1 (initiator) vs Go2 (responder) penalty kick; see the module docstring."""

    metadata = {"name": "penalty_v0", "render_modes": ["rgb_array"]}

    def __init__(self, cfg: EnvConfig, shooter: SkillController | None = None,
                 keeper: SkillController | None = None, estimator: EstimatorLike | None = None) -> None:
        from swbc.factory import make_skills

        self.cfg = cfg
        self.model, self.scene = build_scene(cfg)
        self.data = mujoco.MjData(self.model)
        default_shooter, default_keeper = (None, None)
        if shooter is None or keeper is None:
            default_shooter, default_keeper = make_skills(cfg, self.scene)
        self.shooter = shooter or default_shooter
        self.keeper = keeper or default_keeper
        self.estimator = estimator
        shape = getattr(estimator, "obs_shape", None)
        if shape is not None and tuple(shape) != (cfg.timing.history_len, RESP_FRAME_BASE_DIM):
            raise ValueError(f"the intent estimator reads histories of shape {tuple(shape)}, this env gives "
                             f"({cfg.timing.history_len}, {RESP_FRAME_BASE_DIM}); retrain it with "
                             "`python -m learners.estimator`")
        self.possible_agents = list(AGENTS)
        self.agents: list[str] = []
        t = cfg.timing
        self._substeps = t.substeps
        self._ticks = t.controls_per_decision
        self._delay = int(round(t.initiator_delay_s * t.decision_hz))
        self._k = cfg.pitch.num_regions
        self._centers = np.array(cfg.pitch.region_centers, dtype=float)
        self._resp_dim = RESP_FRAME_BASE_DIM + (self._k if estimator is not None else 0)
        self._obs_spaces = {
            "initiator": spaces.Box(-np.inf, np.inf, (t.history_len, INIT_FRAME_DIM), np.float64),
            "responder": spaces.Box(-np.inf, np.inf, (t.history_len, self._resp_dim), np.float64),
        }
        self._act_spaces = {"initiator": spaces.Discrete(self._k), "responder": spaces.Discrete(self._k + 1)}
        m = self.model
        self._foot_geoms = np.array([m.geom(n).id for n in g1.FOOT_GEOMS])
        self._kick_foot = m.geom(g1.FOOT_GEOMS[1]).id   # right foot kicks
        self._ball_geom = self.scene.ball_geom
        self._touch_g1 = int(m.sensor_adr[m.sensor("ball_touch_g1").id])
        self._touch_go2 = int(m.sensor_adr[m.sensor("ball_touch_go2").id])
        # both robots' motors in one set of arrays (one pass per tick), with each robot's slice of them
        robots = (self.scene.g1, self.scene.go2)
        self._motor_acts = np.concatenate([h.actuator_ids for h in robots])
        self._motor_dofs = np.concatenate([h.dof_adr[6:] for h in robots])
        self._motor_peak = np.concatenate([h.torque_limits for h in robots])
        self._motor_w0 = np.concatenate([h.velocity_limits for h in robots])
        self._motor_tol = ENVELOPE_TOL * self._motor_peak
        ends = np.cumsum([len(h.actuator_ids) for h in robots])
        self._motor_slices = [(h.name, slice(int(e - len(h.actuator_ids)), int(e))) for h, e in zip(robots, ends, strict=True)]
        self._robot_bodies = {h.name: h.body_ids for h in robots}
        self._weight = {"g1": self.scene.g1.total_mass * 9.81, "go2": self.scene.go2.total_mass * 9.81}
        self.rng = np.random.default_rng(0)
        self.state = EpisodeState()
        #: Keep the whole ``qpos`` in every decision record (recordings that can be re-rendered); off in training.
        self.record_qpos = False

    # ------------------------------------------------------------------ PettingZoo API
    def observation_space(self, agent: str) -> spaces.Box:
        return self._obs_spaces[agent]

    def action_space(self, agent: str) -> spaces.Discrete:
        return self._act_spaces[agent]

    def reset(self, seed: int | None = None, options: dict | None = None
              ) -> tuple[dict[str, np.ndarray], dict[str, dict]]:
        if seed is not None:
            self.rng = np.random.default_rng(seed)
        m, d = self.model, self.data
        mujoco.mj_resetData(m, d)
        jit = self.cfg.skills.start_jitter
        sc = self.scene
        g1_jit = self.rng.normal(0.0, jit, 2 + len(g1.JOINTS)) * np.r_[1.0, 1.0, np.full(len(g1.JOINTS), 0.25)]
        go2_jit = self.rng.normal(0.0, jit, 2 + len(go2.JOINTS)) * np.r_[0.5, 0.5, np.full(len(go2.JOINTS), 0.25)]
        place_robot(m, d, sc.g1, g1, *shooter_start(self.cfg.pitch, *self.rng.uniform(0.0, 1.0, 3)), jitter=g1_jit)
        place_robot(m, d, sc.go2, go2, *sc.go2_start, jitter=go2_jit)
        d.qpos[sc.ball_qpos:sc.ball_qpos + 7] = [0.0, 0.0, self.cfg.pitch.ball_radius, 1.0, 0.0, 0.0, 0.0]
        mujoco.mj_forward(m, d)
        self.state = EpisodeState(seed=seed)
        self.shooter.reset(m, d, self.rng)
        self.keeper.reset(m, d, self.rng)
        self.shooter.set_command(self.state.shooter_cmd)
        self.keeper.set_command(self.state.keeper_cmd)
        self.agents = list(AGENTS)
        self._append_frames()
        acts = self.can_act()
        return self._observations(), {a: {"can_act": acts[a]} for a in AGENTS}

    def critic_state(self) -> np.ndarray:
        """The simulator's current state for a privileged critic (``learner.critic: privileged``), float32
        [CRITIC_STATE_DIM]: the initiator's current frame, undelayed (with the aim in force), then the
        responder's without ŷ (with the keeper's command in force). Neither policy observes it."""
        st = self.state
        return np.concatenate([st.init_frames[-1], st.resp_frames[-1][:RESP_FRAME_BASE_DIM]]).astype(np.float32)

    def can_act(self) -> dict[str, bool]:
        """Whether a command issued now could still change what each role's body does (module docstring)."""
        st = self.state
        return {"initiator": not (st.launched or st.contact_active or self.shooter.committed()),
                "responder": not self.keeper.committed()}

    def step(self, actions: dict[str, int]):
        """One strategic decision from discrete actions (see the module docstring)."""
        a_i = int(actions["initiator"])
        a_r = int(actions["responder"])
        if not 0 <= a_i < self._k:
            raise ValueError(f"initiator action {a_i} outside 0..{self._k - 1}")
        if not 0 <= a_r <= self._k:
            raise ValueError(f"responder action {a_r} outside 0..{self._k}")
        shooter_cmd = ShooterCommand(float(self._centers[a_i]))
        if a_r:
            keeper_cmd: KeeperCommand | None = KeeperCommand("cover", float(self._centers[a_r - 1]))
        else:   # action 0: defer, or keep the command in force (env.wait_action)
            keeper_cmd = KeeperCommand("defer") if self.cfg.wait_action == "defer" else None
        return self.step_commands(shooter_cmd, keeper_cmd)

    def step_commands(self, shooter_cmd: ShooterCommand | None = None, keeper_cmd: KeeperCommand | None = None):
        """One strategic decision from skill commands (``None`` keeps the current command)."""
        if not self.agents:
            raise RuntimeError("step() called on a finished episode; call reset()")
        st = self.state
        acts = self.can_act()
        if shooter_cmd is not None and acts["initiator"]:
            self.shooter.set_command(shooter_cmd)
            if shooter_cmd.target_y != st.shooter_cmd.target_y:
                st.switches += 1 if st.decision > 0 else 0
            st.shooter_cmd = shooter_cmd
        if keeper_cmd is not None and acts["responder"]:
            self.keeper.set_command(keeper_cmd)
            st.keeper_cmd = keeper_cmd
        st.log.append(self._record())
        for _ in range(self._ticks):
            self._control_tick()
            if st.done:
                break
        st.decision += 1
        if not st.done and st.decision >= self.cfg.timing.max_decisions:
            if st.keeper_touched:       # touched and still out of the mouth at the time limit (held, trapped)
                self._finish_blocked()
            else:
                self._finish("timeout")  # terminal: the time limit is part of the game and in every frame
        self._append_frames()
        obs = self._observations()
        r = scoring.responder_reward(st.outcome) if st.done else 0.0
        rewards = {"initiator": -r, "responder": r}
        term = {a: st.done and not st.truncated for a in AGENTS}
        trunc = {a: st.truncated for a in AGENTS}
        acts = self.can_act()
        infos: dict[str, dict] = {a: {"can_act": acts[a]} for a in AGENTS}
        if st.done:
            for a in AGENTS:
                infos[a].update(outcome=st.outcome, side=st.side)
        if st.done:
            self.agents = []
        return obs, rewards, term, trunc, infos

    # ------------------------------------------------------------------ physics loop
    def _control_tick(self) -> None:
        m, d, st = self.model, self.data, self.state
        # the skills read positions, velocities, inertia, bias forces and contacts: the position and velocity
        # stages of the coming step (mj_step1), which mj_step2 then completes with the skills' new controls,
        # so the tick's first physics step does not compute them twice
        mujoco.mj_step1(m, d)
        self.shooter.act(m, d)
        self.keeper.act(m, d)
        if d.xfrc_applied.any():     # one test for the whole scene: no shipped skill applies a wrench
            dt_ctrl = self._substeps * m.opt.timestep
            for name, bodies in self._robot_bodies.items():
                # any external wrench on a robot: summed as assist impulse
                w = d.xfrc_applied[bodies]
                if w.any():
                    st.assist_impulse[name] += float(np.linalg.norm(w[:, :3], axis=1).sum()) * dt_ctrl
                    st.assist_angular[name] += float(np.linalg.norm(w[:, 3:], axis=1).sum()) * dt_ctrl
        ball = self.scene.ball_qpos
        if self._fine_window():
            for i in range(self._substeps):
                p0 = d.qpos[ball:ball + 3].copy()
                v0 = d.qvel[self.scene.ball_dof:self.scene.ball_dof + 3].copy()
                t0 = d.time
                if i == 0:
                    mujoco.mj_step2(m, d)
                else:
                    mujoco.mj_step(m, d)
                st.sim_steps += 1
                self._contact_events(p0, v0, t0)
                if st.done:
                    return
                self._check_crossing(t0, p0)
                if st.done:
                    return
        else:
            p0 = d.qpos[ball:ball + 3].copy()
            t0 = d.time
            mujoco.mj_step2(m, d)
            if self._substeps > 1:
                mujoco.mj_step(m, d, nstep=self._substeps - 1)
            st.sim_steps += self._substeps
            self._check_crossing(t0, p0)
        self._motor_metrics()
        if not st.done:
            self._check_falls()

    def _motor_metrics(self) -> None:
        """Joint speeds against the limits, and whether any motor delivers the most its envelope allows."""
        d, st = self.data, self.state
        st.ticks += 1
        speed = d.qvel[self._motor_dofs]
        ratio = np.abs(speed) / self._motor_w0
        lo, hi = envelope_limits(self._motor_peak, self._motor_w0, speed)
        tau = d.actuator_force[self._motor_acts]
        at_limit = (tau >= hi - self._motor_tol) | (tau <= lo + self._motor_tol)
        for name, part in self._motor_slices:
            st.max_speed_ratio[name] = max(st.max_speed_ratio[name], float(ratio[part].max()))
            if at_limit[part].any():
                st.envelope_ticks[name] += 1

    def _fine_window(self) -> bool:
        """Step physics one by one while a ball contact could start or end within this tick."""
        d, st = self.data, self.state
        ball = d.qpos[self.scene.ball_qpos:self.scene.ball_qpos + 3]
        if st.contact_active:
            return True
        if not st.launched:
            feet = d.geom_xpos[self._foot_geoms]
            return bool(np.min(np.linalg.norm(feet - ball, axis=1)) < FINE_WINDOW_M)
        vel = d.qvel[self.scene.ball_dof:self.scene.ball_dof + 3]
        keeper = d.xpos[self.scene.go2.root_body]
        reach = 1.2 + float(np.linalg.norm(vel)) * self._substeps * self.model.opt.timestep
        return bool(np.linalg.norm(keeper[:2] - ball[:2]) < reach)

    def _ball_contacts(self) -> tuple[bool, bool]:
        """(G1 touches the ball, Go2 touches the ball) in the last step, from the scene's contact sensors."""
        sd = self.data.sensordata
        return bool(sd[self._touch_g1] > 0), bool(sd[self._touch_go2] > 0)

    def _contact_events(self, p0: np.ndarray, v0: np.ndarray, t0: float) -> None:
        st = self.state
        touch_g1, touch_go2 = self._ball_contacts()
        if not st.launched:
            if touch_g1 and not st.contact_active:
                st.contact_active = True
                st.t_contact = t0
                self._keeper_at_contact()
            elif st.contact_active and not touch_g1:
                st.contact_active = False
                st.launched = True
                st.t_contact_end = t0
                self._launch()
        if touch_go2 and st.launched and not st.keeper_touched:
            # The first keeper touch is recorded, and the simulation goes on: the outcome is where the ball
            # goes after it (_check_crossing). The pre-block flight gives the side of a ball kept out.
            st.keeper_touched = True
            st.t_block = t0
            cross = scoring.extrapolate_crossing(t0, p0, v0, self.cfg.pitch.goal_distance,
                                                 self.cfg.pitch.ball_radius)
            if cross is None:
                st.block = (scoring.OUTSIDE, None)
            else:
                st.block = (scoring.classify(cross.y, cross.z, self.cfg.pitch), (cross.y, cross.z))

    def _keeper_at_contact(self) -> None:
        d, st, go = self.data, self.state, self.scene.go2
        st.keeper_contact_y = float(d.qpos[go.qpos_adr[1]])
        st.keeper_contact_vy = float(d.qvel[go.dof_adr[1]])

    def _launch(self) -> None:
        """End of the first foot–ball contact: apply the launch protocol (β) to the ball."""
        d, st, lc = self.data, self.state, self.cfg.launch
        v = d.qvel[self.scene.ball_dof:self.scene.ball_dof + 3]
        speed = float(np.linalg.norm(v))
        st.contact_speed = speed
        st.launch_yaw = math.atan2(float(v[1]), float(v[0]))
        if lc.mode == "scaled" and speed > 1e-9:
            d.qvel[self.scene.ball_dof:self.scene.ball_dof + 3] = v * (lc.beta * lc.nominal_speed / speed)
            if lc.spin == "rolling":
                self._set_rolling_spin()
        st.launch_speed = float(np.linalg.norm(d.qvel[self.scene.ball_dof:self.scene.ball_dof + 3]))

    def _set_rolling_spin(self) -> None:
        """Spin of rolling without slip for the ball's horizontal velocity: ω = ẑ × v_h / r."""
        d, sc = self.data, self.scene
        v = d.qvel[sc.ball_dof:sc.ball_dof + 3]
        w_world = np.array([-v[1], v[0], 0.0]) / self.cfg.pitch.ball_radius
        rot = np.empty(9)
        mujoco.mju_quat2Mat(rot, d.qpos[sc.ball_qpos + 3:sc.ball_qpos + 7])
        d.qvel[sc.ball_dof + 3:sc.ball_dof + 6] = rot.reshape(3, 3).T @ w_world   # free joint: body frame

    def _check_crossing(self, t0: float, p0: np.ndarray) -> None:
        d, st, pitch = self.data, self.state, self.cfg.pitch
        p1 = d.qpos[self.scene.ball_qpos:self.scene.ball_qpos + 3]
        gx = pitch.goal_distance
        if p0[0] < gx <= p1[0]:
            c = scoring.interpolate_crossing(t0, p0, d.time, p1.copy(), gx)
            st.t_cross = c.t
            side = scoring.classify(c.y, c.z, pitch)
            if side != scoring.OUTSIDE:             # inside the mouth: a goal, touched by the keeper or not
                st.crossing, st.side = (c.y, c.z), side
                self._finish("goal")
            elif st.keeper_touched:                 # touched and kept out of the mouth
                self._finish_blocked()
            else:
                st.crossing, st.side = (c.y, c.z), side
                self._finish("miss")
            return
        if st.launched:
            v = d.qvel[self.scene.ball_dof:self.scene.ball_dof + 3]
            # The ball has stopped, or moves away from the goal (and no keeper is pushing it): it stays out.
            away = v[0] < 0 and p1[0] < gx and not self._ball_contacts()[1]
            if float(np.linalg.norm(v)) < 0.05 or away:
                if st.keeper_touched:
                    self._finish_blocked()
                else:
                    self._finish("miss")
                return
            if st.keeper_touched and not self._on_pitch(p1):
                self._finish_blocked()

    def _on_pitch(self, p: np.ndarray) -> bool:
        """Whether a ball position is still in play: in front of the goal plane, within the pitch's width."""
        pitch = self.cfg.pitch
        return -1.0 < float(p[0]) < pitch.goal_distance + 1.0 and abs(float(p[1])) < pitch.goal_width + 2.0

    def _finish_blocked(self) -> None:
        """A touched ball that stayed out of the mouth: a save, on the side its pre-block flight had."""
        st = self.state
        assert st.block is not None
        st.side, st.crossing = st.block
        self._finish("save")

    def _check_falls(self) -> None:
        d, st = self.data, self.state
        if not st.launched and not st.contact_active:
            if d.qpos[self.scene.g1.qpos_adr[2]] < SHOOTER_FALL_HEIGHT:
                self._finish("fall")
                return
        if not st.keeper_fell:
            up = d.xmat[self.scene.go2.root_body].reshape(3, 3)[2, 2]
            st.keeper_fell = bool(up < KEEPER_FALL_UP)

    def _finish(self, outcome: str, truncated: bool = False) -> None:
        st = self.state
        st.done = True
        st.truncated = truncated
        st.outcome = outcome

    # ------------------------------------------------------------------ observations
    def _record(self) -> DecisionRecord:
        d, sc, st = self.data, self.scene, self.state
        y_hat = None
        if self.estimator is not None and st.resp_frames:
            y_hat = st.resp_frames[-1][RESP_FRAME_BASE_DIM:].copy()
        return DecisionRecord(
            t=float(d.time), shooter_target=st.shooter_cmd.target_y, keeper_mode=st.keeper_cmd.mode,
            keeper_target=st.keeper_cmd.target_y,
            ball_pos=d.qpos[sc.ball_qpos:sc.ball_qpos + 3].copy(),
            ball_vel=d.qvel[sc.ball_dof:sc.ball_dof + 3].copy(),
            g1_pelvis=d.qpos[sc.g1.qpos_adr[:3]].copy(),
            kick_foot=d.geom_xpos[self._kick_foot].copy(),
            go2_base=d.qpos[sc.go2.qpos_adr[:3]].copy(), y_hat=y_hat,
            qpos=d.qpos.copy() if self.record_qpos else None)

    def _append_frames(self) -> None:
        m, d, sc, st = self.model, self.data, self.scene, self.state
        mujoco.mj_kinematics(m, d)
        ball_p = d.qpos[sc.ball_qpos:sc.ball_qpos + 3]
        ball_v = d.qvel[sc.ball_dof:sc.ball_dof + 3]
        pel = d.qpos[sc.g1.qpos_adr[:3]]
        pel_v = d.qvel[sc.g1.dof_adr[:3]]
        q = d.qpos[sc.g1.qpos_adr[3:7]]
        yaw = math.atan2(2 * (q[0] * q[3] + q[1] * q[2]), 1 - 2 * (q[2] ** 2 + q[3] ** 2))
        kp = d.qpos[sc.go2.qpos_adr[:2]] - np.array([self.cfg.pitch.goal_distance, 0.0])
        kv = d.qvel[sc.go2.dof_adr[:2]]
        # the keeper's own body: base height and the up-component of its z axis (standing, diving, down)
        k_body = [float(d.qpos[sc.go2.qpos_adr[2]]), float(d.xmat[sc.go2.root_body].reshape(3, 3)[2, 2])]
        tn = d.time / self.cfg.timing.max_episode_s
        acts = self.can_act()
        init = np.concatenate([[tn], ball_p, ball_v, pel - ball_p, pel_v, [math.cos(yaw), math.sin(yaw)],
                               kp, kv, [st.shooter_cmd.target_y, float(acts["initiator"])]])
        feet = d.geom_xpos[self._foot_geoms] - ball_p
        kmode = 1.0 if st.keeper_cmd.mode == "cover" else 0.0      # a decoy is not a cover (it commits to nothing)
        resp = np.concatenate([[tn], ball_p, ball_v, pel, pel_v, feet[0], feet[1],
                               [math.cos(yaw), math.sin(yaw)], kp, kv, k_body,
                               [kmode, st.keeper_cmd.target_y, float(acts["responder"])]])
        st.init_frames.append(init)
        if self.estimator is not None:
            st.resp_frames.append(np.concatenate([resp, np.zeros(self._k)]))
            hist = self._history(st.resp_frames, 0)[None, :, :RESP_FRAME_BASE_DIM]
            st.resp_frames[-1][RESP_FRAME_BASE_DIM:] = self.estimator.predict(hist)[0]
        else:
            st.resp_frames.append(resp)

    def _history(self, frames: list[np.ndarray], delay: int) -> np.ndarray:
        h = self.cfg.timing.history_len
        end = len(frames) - delay
        idx = np.clip(np.arange(end - h, end), 0, len(frames) - 1)
        return np.stack([frames[i] for i in idx])

    def _observations(self) -> dict[str, np.ndarray]:
        st = self.state
        return {"initiator": self._history(st.init_frames, self._delay),
                "responder": self._history(st.resp_frames, 0)}

    # ------------------------------------------------------------------ snapshots
    def snapshot(self) -> EnvSnapshot:
        """Capture the whole episode state (physics, controllers, bookkeeping, RNG)."""
        m, d = self.model, self.data
        spec = mujoco.mjtState.mjSTATE_INTEGRATION
        phys = np.empty(mujoco.mj_stateSize(m, spec))
        mujoco.mj_getState(m, d, phys, spec)
        return EnvSnapshot(physics=phys, shooter=copy.deepcopy(self.shooter.get_state()),
                           keeper=copy.deepcopy(self.keeper.get_state()),
                           episode=copy.deepcopy(self.state), rng=copy.deepcopy(self.rng.bit_generator.state))

    def restore(self, snap: EnvSnapshot) -> None:
        """Return to ``snap`` exactly; the episode then continues bit-identically."""
        m, d = self.model, self.data
        mujoco.mj_resetData(m, d)
        mujoco.mj_setState(m, d, snap.physics, mujoco.mjtState.mjSTATE_INTEGRATION)
        mujoco.mj_forward(m, d)
        self.shooter.set_state(copy.deepcopy(snap.shooter))
        self.keeper.set_state(copy.deepcopy(snap.keeper))
        self.state = copy.deepcopy(snap.episode)
        self.rng.bit_generator.state = copy.deepcopy(snap.rng)
        self.agents = [] if self.state.done else list(AGENTS)

    # ------------------------------------------------------------------ results
    @property
    def done(self) -> bool:
        return self.state.done

    def result(self) -> EpisodeResult:
        st = self.state
        cy, cz = st.crossing if st.crossing is not None else (math.nan, math.nan)
        return EpisodeResult(
            seed=st.seed, beta=self.cfg.launch.beta, outcome=st.outcome, side=st.side, crossing_y=cy,
            crossing_z=cz, ball_speed=st.launch_speed, contact_speed=st.contact_speed, launch_yaw=st.launch_yaw,
            t_contact=st.t_contact,
            t_cross=st.t_cross, t_block=st.t_block,
            keeper_touched=st.keeper_touched, sim_steps=st.sim_steps, decisions=st.decision,
            switches=st.switches, keeper_fell=st.keeper_fell, keeper_contact_y=st.keeper_contact_y,
            keeper_contact_vy=st.keeper_contact_vy, assist_impulse_g1=st.assist_impulse["g1"],
            assist_impulse_go2=st.assist_impulse["go2"], assist_angular_impulse_g1=st.assist_angular["g1"],
            assist_angular_impulse_go2=st.assist_angular["go2"], max_speed_ratio_g1=st.max_speed_ratio["g1"],
            max_speed_ratio_go2=st.max_speed_ratio["go2"],
            envelope_share_g1=st.envelope_ticks["g1"] / max(st.ticks, 1),
            envelope_share_go2=st.envelope_ticks["go2"] / max(st.ticks, 1))

    def launch_ball(self, velocity: np.ndarray) -> None:
        """Scripted launch (tests, calibration): give the ball ``velocity`` now and mark it launched."""
        d, st = self.data, self.state
        d.qvel[self.scene.ball_dof:self.scene.ball_dof + 3] = velocity
        st.launched = True
        st.t_contact = st.t_contact_end = float(d.time)
        self._keeper_at_contact()
        st.contact_speed = st.launch_speed = float(np.linalg.norm(velocity))


def run_episode(env: PenaltyEnv, seed: int, shooter_region: int = 1, keeper_action: int = 0) -> EpisodeResult:
    """Run one episode with fixed discrete actions and return its result (wall time excluded)."""
    env.reset(seed=seed)
    while env.agents:
        env.step({"initiator": shooter_region, "responder": keeper_action})
    return env.result()


def timed_episode(env: PenaltyEnv, seed: int, **kwargs) -> tuple[EpisodeResult, float]:
    t0 = time.perf_counter()
    res = run_episode(env, seed, **kwargs)
    return res, time.perf_counter() - t0
