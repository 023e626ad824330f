"""SavingSWBC: the reference Go2 keeper skill (model-based; no learned parts, no balance assist).

Command c^G (:class:`swbc.core.KeeperCommand`): ``defer`` holds a ready stance at the centre; ``cover(y)``
launches a lateral lunge toward the side of ``y``. The command is revisable at every decision.

The motion
----------
The keeper stands facing the shooter (``PitchConfig.keeper_yaw`` = π, or 0). A cover is a phase-based,
open-loop sequence of joint-target keyframes, tracked by the Go2's torque-limited position servos
(whatever the targets, the torques stay inside the limits):

1. **load** (~75 ms): the legs swing toward the far side under the body and the knees fold, so the feet
   sit on the far side of the centre of mass and the legs are loaded for a push;
2. **push-off** (~75 ms): the far legs extend hard (knee and hip abduction at their torque limits) while
   the near legs fold and swing out. The body leaves the ground sideways and up, and yaws about a quarter
   turn in the air, so it lands (~0.4 s) **side-on**, its whole ~0.6 m length across the ball's path
   instead of its 0.3 m width;
3. **reach** (held): all legs stretch out; the body sprawls on its belly across the line at ball height
   (0–0.35 m) and stays there, base up-axis z > 0.3, until past the ball's arrival (~0.9 s at β = 0.8).
   About 1 s after the push it tips onto its side; by then the shot is over (the env only counts a fall
   before the outcome);
4. **recover**: :data:`RECOVER_AFTER_S` after the lunge started, the targets blend back to the stand pose
   (this relaxes the legs; it does not right a keeper lying on its side).

Why a twisting side-lunge rather than a side-step or a roll: the ball needs the body ~0.6–1.0 m off
centre within ~0.85 s. A side-step gait is too slow for that from rest, and a roll alone moves the base
only ~0.4 m (its height). One hard push from the far legs gets the body there by ~0.4–0.6 s, and arriving
side-on doubles the lateral span that blocks, so one motion covers the whole region (0.5–1.2 m).

Revision: a cover toward the other side starts that side's lunge from the current state at once (the
physics, not a rule, decides whether a late revision still works: mid-flight the body is committed by
its momentum and the torque limits); a cover on the same side keeps the running lunge; ``defer`` or a
cover within :data:`CENTRE_BAND` m of the centre returns to the ready stance.

Internal state is a tick counter and a few scalars (:meth:`get_state` / :meth:`set_state`); ``act`` is a
table look-up (a few µs).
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
#: Seconds after a lunge starts when the targets begin blending back to the stand pose, and the blend time.
RECOVER_AFTER_S = 1.6
RECOVER_BLEND_S = 0.6

#: Ready stance while deferring (and the pose a lunge starts from).
READY_QPOS: tuple[float, ...] = go2.STAND_QPOS

#: A lunge to the robot's right (body -y): (duration s, 12 joint targets in go2.JOINTS order: FL, FR, RL,
#: RR legs, each hip, thigh, calf, rad). The right legs (FR, RR) are the near legs. The last keyframe is
#: held until the recovery.
LUNGE_KEYFRAMES: tuple[tuple[float, tuple[float, ...]], ...] = (
    (0.074, (0.380, 0.818, -2.305, -0.603, 1.225, -2.380, 0.018, 1.256, -2.723, -0.958, 0.876, -1.824)),
    (0.076, (-0.627, 0.765, -0.838, -0.498, 0.451, -2.582, -0.789, 0.983, -1.401, -1.047, 1.535, -2.612)),
    (0.663, (-0.747, 1.046, -0.995, -0.874, 0.352, -0.838, -1.047, 0.603, -0.838, -0.492, 1.296, -0.838)),
)

_LO = np.array([r[0] for r in go2.JOINT_RANGES])
_HI = np.array([r[1] for r in go2.JOINT_RANGES])


def mirror_targets(q: np.ndarray) -> np.ndarray:
    """Left-right mirror of 12 joint targets: swap FL↔FR and RL↔RR, negate hip abduction."""
    out = np.asarray(q, dtype=float).reshape(4, 3)[[1, 0, 3, 2]].copy()
    out[:, 0] *= -1.0
    return out.reshape(go2.NUM_JOINTS)


_RIGHT_FRAMES = tuple(np.clip(np.array(kf[1], dtype=float), _LO, _HI) for kf in LUNGE_KEYFRAMES)
_LEFT_FRAMES = tuple(mirror_targets(q) for q in _RIGHT_FRAMES)
_FRAME_ENDS = tuple(np.cumsum([kf[0] for kf in LUNGE_KEYFRAMES]).tolist())


class SavingSWBC(SkillController):
    """The reference keeper S-WBC (see the module docstring)."""

    def __init__(self, handle: RobotHandle, cfg: EnvConfig, scene: SceneInfo) -> None:
        if handle.name != go2.NAME or len(handle.actuator_ids) != go2.NUM_JOINTS:
            raise ValueError(f"SavingSWBC drives the Go2, got robot {handle.name!r}")
        self.handle = handle
        self.dt = 1.0 / cfg.timing.control_hz
        yaw = float(scene.go2_start[2])
        # The robot's right (body -y) in world y: -cos(yaw). Facing the shooter (yaw = pi) it is +y.
        c = -math.cos(yaw)
        if abs(c) < 0.5:
            raise ValueError(f"SavingSWBC needs a keeper facing along the x axis (yaw 0 or pi), got yaw {yaw:.3f}")
        self._right_is_world = 1.0 if c > 0 else -1.0
        self._ready = np.asarray(READY_QPOS, dtype=float)
        self._reset_state()

    # ------------------------------------------------------------------ state
    def _reset_state(self) -> None:
        self._tick = 0                 # control ticks since reset
        self._mode = "defer"
        self._target = 0.0
        self._lunge_dir = 0            # +1: to the robot's right, -1: to its left, 0: none
        self._lunge_tick = -1          # tick at which the running lunge started (its first act)
        self._pending = False          # a lunge was requested; it starts at the next act
        self._last = self._ready.copy()

    def reset(self, model: mujoco.MjModel, data: mujoco.MjData, rng: np.random.Generator) -> None:
        self._reset_state()

    def get_state(self) -> StateBlob:
        return {"tick": self._tick, "mode": self._mode, "target": self._target, "lunge_dir": self._lunge_dir,
                "lunge_tick": self._lunge_tick, "pending": self._pending, "last": self._last.copy()}

    def set_state(self, state: StateBlob) -> None:
        self._tick = int(state["tick"])
        self._mode = str(state["mode"])
        self._target = float(state["target"])
        self._lunge_dir = int(state["lunge_dir"])
        self._lunge_tick = int(state["lunge_tick"])
        self._pending = bool(state["pending"])
        self._last = np.array(state["last"], dtype=float)

    # ------------------------------------------------------------------ command
    def set_command(self, command: Any) -> None:
        command = expect_command(command, KeeperCommand, "SavingSWBC")
        mode, y = command.mode, command.target_y
        self._mode, self._target = mode, float(y)
        want = 0
        if mode == "cover" and abs(y) >= CENTRE_BAND:
            want = 1 if y * self._right_is_world > 0 else -1
        if want != self._lunge_dir:
            self._lunge_dir = want
            self._pending = want != 0
            self._lunge_tick = -1

    # ------------------------------------------------------------------ control
    def _targets(self) -> np.ndarray:
        if self._lunge_dir == 0:
            return self._ready
        tau = (self._tick - self._lunge_tick) * self.dt
        frames = _RIGHT_FRAMES if self._lunge_dir > 0 else _LEFT_FRAMES
        if tau >= RECOVER_AFTER_S:
            w = min(1.0, (tau - RECOVER_AFTER_S) / RECOVER_BLEND_S)
            return (1.0 - w) * frames[-1] + w * self._ready
        for end, q in zip(_FRAME_ENDS, frames, strict=True):
            if tau < end:
                return q
        return frames[-1]

    def act(self, model: mujoco.MjModel, data: mujoco.MjData) -> None:
        if self._pending:
            self._lunge_tick = self._tick
            self._pending = False
        q = self._targets()
        self.handle.write_command(data, q)
        self._last = q.copy()
        self._tick += 1

    def info(self) -> dict[str, float]:
        tau = (self._tick - self._lunge_tick) * self.dt if self._lunge_dir != 0 and self._lunge_tick >= 0 else -1.0
        return {"lunge_dir": float(self._lunge_dir), "lunge_time": float(tau), "cover": float(self._mode == "cover")}
