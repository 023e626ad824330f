"""SavingSWBC: the reference Go2 keeper skill (model-based; no learned parts, no balance assist).

Command c^G (:class:`swbc.core.KeeperCommand`): ``defer`` holds a ready stance at the centre; ``cover(y)``
dives toward the side of ``y``; ``decoy(y)`` leans toward the side of ``y`` and holds the lean with every foot
on the ground (below). The command is revisable at every decision while the body can act on it.

The motion
----------
The keeper stands facing the shooter (``PitchConfig.keeper_yaw`` = π, or 0). A cover is a dive: the joint
setpoints follow a time-parameterised trajectory of quintic segments (position, velocity and acceleration
continuous; the motors get the trajectory's position and velocity as their PD setpoints) through three
poses — **load**, **push** and **reach** — and then hold the reach pose. The targets never jump: a segment
starts from the setpoint and setpoint velocity in force, and each segment lasts at least as long as the
joint speed limits need (its peak planned speed is at most :data:`PLAN_SPEED_FRACTION` of every joint's
limit; a longer design duration is kept). Whatever the setpoints, the motors' torque–speed envelope bounds
what they deliver (:func:`swbc.robots.common.add_motor`).

The poses and durations (:data:`DIVE_POSES`, :data:`DIVE_DURATIONS`) were designed by optimisation in the
game's own simulation (:mod:`actors.keeper_design`: a cross-entropy search over the three poses and
durations, scored on shots into the robot's right region at β 0.8), not by hand; a dive to the left is the
mirror image.

After the dive the keeper lies where physics put it. It **gets up** once it is back on the ground, its base
has come to rest, and :data:`GET_UP_AFTER_S` have passed since the dive began (the ball of a penalty has
passed by then): the setpoints follow quintics through a tuck pose (legs folded under the body) back to the
ready stance, whose duration again follows from the speed limits.

Commitment
----------
:meth:`SavingSWBC.committed` is True while a dive is running and no Go2 geom touches the ground or anything
else fixed (from MuJoCo's contacts): the body is in ballistic flight, no command can change where its
centre of mass goes, and the env does not pass commands on (the responder's frames and ``can_act`` say so).
Before take-off a cover toward the other side starts that side's dive from the setpoints in force (whether
it still gets there is physics: the body's momentum and the motors' envelope); a cover on the same side
keeps the running dive; ``defer`` or a cover within :data:`CENTRE_BAND` m of the centre returns smoothly to
the ready stance.

Decoy
-----
A decoy is a visible, non-committing motion: the setpoints follow one quintic (at least
:data:`DECOY_DURATION`, within the speed limits like every segment) to a blend of the ready stance and a dive's
load pose (:data:`DECOY_BLEND` of the way) and hold it. The load pose crouches and shifts the base *away* from
its dive side (the counter-movement before the push), so a lean toward the robot's side ``b`` is the partial
load of the dive toward ``-b``: measured in the game's simulation (seed 7, β-independent: the ball plays no
part), the base moves about 0.07–0.1 m laterally toward ``b`` within 0.4 s, drops to about 0.15 m and stays
upright with its feet on the ground, so :meth:`SavingSWBC.committed` stays False. A cover from the lean
starts its dive from the lean's setpoints (whether it still gets there is physics); ``defer`` returns to the
ready stance.

Internal state is plain data (:meth:`get_state` / :meth:`set_state`): the tick, the command, and the
running plan (its waypoints, durations and start).
"""

from __future__ import annotations

import math
from typing import Any

import mujoco
import numpy as np

from configs.schema import EnvConfig
from swbc.core import KeeperCommand, RobotHandle, SkillController, StateBlob, expect_command
from swbc.robots import go2
from swbc.scene import SceneInfo

#: |target_y| below this (m) counts as the centre: the ready stance already covers it.
CENTRE_BAND = 0.25
#: Every planned segment's peak joint speed is at most this fraction of the joint's speed limit (the motor's
#: no-load speed): the rest of the envelope is left for tracking.
PLAN_SPEED_FRACTION = 0.9
#: Seconds after a dive starts before a get-up may begin (the shot is over), and the base speed (m/s) below
#: which the landed body counts as at rest.
GET_UP_AFTER_S = 1.3
REST_SPEED = 0.3
#: Design durations (s) of the get-up segments: to the tuck pose, then to the ready stance.
GET_UP_DURATIONS: tuple[float, float] = (0.5, 0.6)
#: Smallest duration of a return to the ready stance after a ``defer`` (s).
RETURN_DURATION = 0.3

#: A decoy lean holds this fraction of the way from the ready stance to a dive's load pose, reached over at
#: least DECOY_DURATION seconds (module docstring).
DECOY_BLEND = 0.5
DECOY_DURATION = 0.3

#: Ready stance while deferring (and the pose a dive starts from).
READY_QPOS: tuple[float, ...] = go2.STAND_QPOS
#: Tuck pose of the get-up (every leg folded under the body, feet near the hips).
TUCK_QPOS: tuple[float, ...] = (0.0, 1.2, -2.6) * 4

#: A dive to the robot's right (body -y): the load, push and reach poses, 12 joint targets each in
#: go2.JOINTS order (FL, FR, RL, RR legs, each hip, thigh, calf; rad), and each segment's design duration (s)
#: (the speed limits may stretch a segment; see :func:`feasible_duration`). Obtained by the cross-entropy
#: search of ``python -m actors.keeper_design`` in the game's simulation, in three bounded stages from the
#: earlier hand-set keyframes: ``--seed 1 --minutes 7`` and ``--seed 2 --minutes 7 --init <stage 1>`` on six
#: shots (0.55 / 0.85 / 1.15 m, lift 0 / 2 m/s; 6/6 saved, no fall), then ``--seed 3 --minutes 7 --population
#: 12 --sigma 0.07 --init <stage 2>`` on the 15 shots of ``DESIGN_SHOTS`` (20 generations: 15/15 saved on the
#: search's jitter seeds, 11/15 re-scored on fresh ones). Chosen over stage 2 by 80 random region shots
#: (``actors.check_keeper``'s protocol, rng seed 99): 0.89 saved against 0.84. Re-derive rather than edit.
DIVE_POSES: tuple[tuple[float, ...], ...] = (
    (0.615, 0.733, -2.581, -0.977, 0.848, -2.549, 0.619, 0.459, -2.61, -0.977, 0.862, -1.853),
    (-0.526, 0.897, -0.838, -0.21, 0.504, -2.444, -0.086, 1.436, -1.459, -0.97, 1.568, -2.598),
    (-0.757, 1.052, -1.308, -1.037, 0.151, -1.212, -0.052, 0.098, -1.039, -0.242, 1.393, -0.98),
)
DIVE_DURATIONS: tuple[float, ...] = (0.079, 0.065, 0.304)

_LO = np.array([r[0] for r in go2.JOINT_RANGES])
_HI = np.array([r[1] for r in go2.JOINT_RANGES])


def mirror_targets(q: np.ndarray) -> np.ndarray:
    """Left-right mirror of 12 joint targets: swap FL↔FR and RL↔RR, negate hip abduction."""
    out = np.asarray(q, dtype=float).reshape(4, 3)[[1, 0, 3, 2]].copy()
    out[:, 0] *= -1.0
    return out.reshape(go2.NUM_JOINTS)


def quintic(q0: np.ndarray, v0: np.ndarray, q1: np.ndarray, duration: float, t: float
            ) -> tuple[np.ndarray, np.ndarray]:
    """Position and velocity at time ``t`` of the quintic from (q0, v0, zero acceleration) to (q1, at rest)
    over ``duration``; held at q1 after it."""
    if t >= duration:
        return np.array(q1, dtype=float), np.zeros_like(q1, dtype=float)
    t = max(t, 0.0)
    T = duration
    h = q1 - q0
    c3 = (10.0 * h - 6.0 * v0 * T) / T**3
    c4 = (-15.0 * h + 8.0 * v0 * T) / T**4
    c5 = (6.0 * h - 3.0 * v0 * T) / T**5
    q = q0 + v0 * t + c3 * t**3 + c4 * t**4 + c5 * t**5
    v = v0 + 3.0 * c3 * t**2 + 4.0 * c4 * t**3 + 5.0 * c5 * t**4
    return q, v


_PEAK_SAMPLES = np.linspace(0.0, 1.0, 41)


def feasible_duration(q0: np.ndarray, v0: np.ndarray, q1: np.ndarray, design: float,
                      vmax: np.ndarray) -> float:
    """The shortest duration ≥ ``design`` of the quintic q0 (v0) → q1 whose sampled speed stays within
    ``vmax`` on every joint (``|v0|`` itself must be within ``vmax``; it is clipped if not)."""
    v0 = np.clip(v0, -vmax, vmax)
    h = np.abs(np.asarray(q1) - np.asarray(q0))
    T = max(design, float(np.max(1.875 * h / vmax)), 1e-3)   # 1.875 h / T: the rest-to-rest peak speed
    for _ in range(60):
        speeds = np.array([np.abs(quintic(q0, v0, q1, T, s * T)[1]) for s in _PEAK_SAMPLES])
        if np.all(speeds <= vmax * (1.0 + 1e-9)):
            return T
        T *= 1.05
    return T


class SavingSWBC(SkillController):
    """The reference keeper S-WBC (see the module docstring)."""

    def __init__(self, handle: RobotHandle, cfg: EnvConfig, scene: SceneInfo,
                 poses: tuple[tuple[float, ...], ...] = DIVE_POSES,
                 durations: tuple[float, ...] = DIVE_DURATIONS) -> None:
        if handle.name != go2.NAME or len(handle.actuator_ids) != go2.NUM_JOINTS:
            raise ValueError(f"SavingSWBC drives the Go2, got robot {handle.name!r}")
        if len(poses) != len(durations) or not poses:
            raise ValueError(f"SavingSWBC needs one duration per dive pose, got {len(poses)} poses and "
                             f"{len(durations)} durations")
        if any(len(p) != go2.NUM_JOINTS for p in poses) or not all(d > 0 for d in durations):
            raise ValueError("SavingSWBC dive poses need 12 joint targets each and durations > 0")
        self.handle = handle
        self.dt = 1.0 / cfg.timing.control_hz
        yaw = float(scene.go2_start[2])
        # The robot's right (body -y) in world y: -cos(yaw). Facing the shooter (yaw = pi) it is +y.
        c = -math.cos(yaw)
        if abs(c) < 0.5:
            raise ValueError(f"SavingSWBC needs a keeper facing along the x axis (yaw 0 or pi), got yaw {yaw:.3f}")
        self._right_is_world = 1.0 if c > 0 else -1.0
        self._ready = np.asarray(READY_QPOS, dtype=float)
        self._tuck = np.asarray(TUCK_QPOS, dtype=float)
        right = tuple(np.clip(np.asarray(p, dtype=float), _LO, _HI) for p in poses)
        self._frames = {1: right, -1: tuple(mirror_targets(q) for q in right)}
        # a lean toward side b: the partial load of the dive toward -b (the load shifts the base away from its dive)
        self._decoys = {b: self._ready + DECOY_BLEND * (self._frames[-b][0] - self._ready) for b in (1, -1)}
        self._durations = tuple(float(d) for d in durations)
        self._vmax = PLAN_SPEED_FRACTION * np.asarray(handle.velocity_limits, dtype=float)
        self._geoms = np.asarray(handle.geom_ids)
        self._data: mujoco.MjData | None = None
        self._model: mujoco.MjModel | None = None
        self._fixed_geoms = np.zeros(0, dtype=int)
        self._reset_state()

    # ------------------------------------------------------------------ state
    def _reset_state(self) -> None:
        self._tick = 0                 # control ticks since reset
        self._mode = "defer"
        self._target = 0.0
        self._dive_dir = 0             # +1: to the robot's right, -1: to its left, 0: none
        self._decoy_dir = 0            # side of the decoy lean in force (same convention), 0: none
        self._phase = "ready"          # ready | decoy | dive | getup
        self._dive_tick = -1           # tick at which the running dive started (its first act)
        self._pending = ""             # a plan to start at the next act: "dive", "decoy", "ready" or ""
        # The running plan: waypoints (n + 1, 12), durations (n), start velocity (12), start tick.
        self._plan_q = self._ready[None, :].copy()
        self._plan_T = np.zeros(0)
        self._plan_v0 = np.zeros(go2.NUM_JOINTS)
        self._plan_tick = 0
        self._last = self._ready.copy()
        self._last_v = np.zeros(go2.NUM_JOINTS)

    def reset(self, model: mujoco.MjModel, data: mujoco.MjData, rng: np.random.Generator) -> None:
        self._model, self._data = model, data
        self._fixed_geoms = np.flatnonzero(model.geom_bodyid == 0)
        self._reset_state()

    def get_state(self) -> StateBlob:
        return {"tick": self._tick, "mode": self._mode, "target": self._target, "dive_dir": self._dive_dir,
                "decoy_dir": self._decoy_dir, "phase": self._phase, "dive_tick": self._dive_tick, "pending": self._pending,
                "plan_q": self._plan_q.copy(), "plan_T": self._plan_T.copy(), "plan_v0": self._plan_v0.copy(),
                "plan_tick": self._plan_tick, "last": self._last.copy(), "last_v": self._last_v.copy()}

    def set_state(self, state: StateBlob) -> None:
        self._tick = int(state["tick"])
        self._mode = str(state["mode"])
        self._target = float(state["target"])
        self._dive_dir = int(state["dive_dir"])
        self._decoy_dir = int(state["decoy_dir"])
        self._phase = str(state["phase"])
        self._dive_tick = int(state["dive_tick"])
        self._pending = str(state["pending"])
        self._plan_q = np.array(state["plan_q"], dtype=float)
        self._plan_T = np.array(state["plan_T"], dtype=float)
        self._plan_v0 = np.array(state["plan_v0"], dtype=float)
        self._plan_tick = int(state["plan_tick"])
        self._last = np.array(state["last"], dtype=float)
        self._last_v = np.array(state["last_v"], dtype=float)

    # ------------------------------------------------------------------ command
    def set_command(self, command: Any) -> None:
        command = expect_command(command, KeeperCommand, "SavingSWBC")
        mode, y = command.mode, command.target_y
        self._mode, self._target = mode, float(y)
        side = 0 if abs(y) < CENTRE_BAND else (1 if y * self._right_is_world > 0 else -1)
        want = side if mode == "cover" else 0
        lean = side if mode == "decoy" else 0
        if want != self._dive_dir or (want == 0 and lean != self._decoy_dir):
            self._pending = "dive" if want != 0 else ("decoy" if lean != 0 else "ready")
            self._dive_dir, self._decoy_dir = want, lean

    # ------------------------------------------------------------------ planning
    def _plan(self, waypoints: tuple[np.ndarray, ...], durations: tuple[float, ...]) -> None:
        """Start a chain of quintics from the setpoint in force through ``waypoints``; each segment lasts at
        least its design duration and as long as the speed limits need."""
        q = [self._last.copy()]
        T = []
        v0 = self._last_v.copy()
        for k, (w, d) in enumerate(zip(waypoints, durations, strict=True)):
            T.append(feasible_duration(q[-1], v0 if k == 0 else np.zeros_like(v0), w, d, self._vmax))
            q.append(np.asarray(w, dtype=float))
        self._plan_q = np.array(q)
        self._plan_T = np.array(T)
        self._plan_v0 = np.clip(v0, -self._vmax, self._vmax)
        self._plan_tick = self._tick

    def _setpoint(self) -> tuple[np.ndarray, np.ndarray]:
        t = (self._tick - self._plan_tick) * self.dt
        for k, T in enumerate(self._plan_T):
            if t < T:
                v0 = self._plan_v0 if k == 0 else np.zeros(go2.NUM_JOINTS)
                return quintic(self._plan_q[k], v0, self._plan_q[k + 1], float(T), t)
            t -= T
        return self._plan_q[-1].copy(), np.zeros(go2.NUM_JOINTS)

    def _plan_done(self) -> bool:
        return (self._tick - self._plan_tick) * self.dt >= float(self._plan_T.sum())

    # ------------------------------------------------------------------ contacts
    def _supported(self) -> bool:
        """Whether any Go2 geom touches the ground or another fixed geom (MuJoCo's current contacts)."""
        d = self._data
        if d is None or d.ncon == 0:
            return False
        pairs = d.contact.geom[: d.ncon]
        mine = np.isin(pairs, self._geoms)
        fixed = np.isin(pairs, self._fixed_geoms)
        return bool(np.any((mine[:, 0] & fixed[:, 1]) | (mine[:, 1] & fixed[:, 0])))

    def committed(self) -> bool:
        """True while a dive runs and the body is airborne (no Go2 geom in contact with anything fixed)."""
        return self._phase == "dive" and not self._supported()

    def _at_rest(self) -> bool:
        d = self._data
        if d is None:
            return False
        v = d.qvel[self.handle.dof_adr[:3]]
        return bool(np.linalg.norm(v) < REST_SPEED)

    # ------------------------------------------------------------------ control
    def act(self, model: mujoco.MjModel, data: mujoco.MjData) -> None:
        self._data, self._model = data, model
        if self._pending == "dive":
            self._plan(self._frames[self._dive_dir], self._durations)
            self._phase, self._dive_tick = "dive", self._tick
        elif self._pending == "decoy":
            self._plan((self._decoys[self._decoy_dir],), (DECOY_DURATION,))
            self._phase = "decoy"
        elif self._pending == "ready":
            self._plan((self._ready,), (RETURN_DURATION,))
            self._phase = "ready"
        self._pending = ""
        if (self._phase == "dive" and (self._tick - self._dive_tick) * self.dt >= GET_UP_AFTER_S
                and self._supported() and self._at_rest()):
            self._plan((self._tuck, self._ready), GET_UP_DURATIONS)
            self._phase = "getup"
        q, qd = self._setpoint()
        self.handle.write_command(data, q, qd)
        self._last, self._last_v = q, qd
        self._tick += 1

    def info(self) -> dict[str, float]:
        diving = self._phase in ("dive", "getup") and self._dive_tick >= 0
        tau = (self._tick - self._dive_tick) * self.dt if diving else -1.0
        return {"dive_dir": float(self._dive_dir), "dive_time": float(tau), "cover": float(self._mode == "cover"),
                "decoy_dir": float(self._decoy_dir),
                "getup": float(self._phase == "getup")}
