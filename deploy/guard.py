"""The robot-side guard: the last thing between the network and the motors, whatever the backend.

Every control tick the robot process asks :meth:`RobotGuard.output` what to drive its motors with. Damping
(no stiffness, the servos' damping, no torque) is latched, until the operator re-arms, when:

* no fresh joint command has arrived for :data:`WATCHDOG_PERIODS` control periods. Fresh means: answering a
  robot state newer than the last one answered, judged on the state's robot-time stamp that the command
  echoes (``ref_stamp``), never on arrival; a runner that repeats a frozen command does not feed it;
* the two robots are closer than the separation zone (or the other robot's position is unknown);
* the robot's own state fails its range checks (joint positions far outside their ranges, speeds far past
  their limits, a non-finite value);
* the e-stop is engaged (persisted on disk by :class:`deploy.estop.EStopStore`; re-arming is refused).

The robot starts disarmed (damping). Otherwise the newest command is applied after :func:`clamp_command`
(position, speed, gains, torque), so a NaN or out-of-range command never reaches a motor.

Calling loop (:mod:`deploy.robot` and the sim's bodies, each control tick)::

    guard = RobotGuard(facts, control_dt=0.02, estop=EStopStore(state_dir), separation=SeparationZone(1.0))
    guard.offer(command, ref_stamp=msg.ref_stamp)            # on every joint_cmd that arrives
    out = guard.output(now=state.stamp, q=state.q, dq=state.dq, base=..., other_base=...)
    body.apply(out.command)                                  # out.flags, out.reason for the robot's state
    guard.arm(now)                                           # the operator's arm message; refused under e-stop
"""

from __future__ import annotations

import math
import threading
from dataclasses import dataclass

import numpy as np

from deploy.estop import EStopStore
from deploy.joints import JointFacts, clamp_command
from deploy.messages import JointCommand, Reason, StateFlag

#: Control periods without a fresh command before damping.
WATCHDOG_PERIODS = 2
#: A measured joint position this far (rad) outside its range, or a speed this many times its limit, is a
#: broken state (encoder fault, a model that does not match the robot).
STATE_RANGE_MARGIN = 0.5
STATE_SPEED_FACTOR = 3.0


@dataclass(frozen=True)
class SeparationZone:
    """The robots' bases must stay ``min_distance_m`` apart in the horizontal plane."""

    min_distance_m: float = 1.0

    def violated(self, base: np.ndarray, other_base: np.ndarray | None) -> bool:
        if other_base is None:
            return True                      # unknown separation is unsafe on a shared pitch
        return float(np.hypot(*(np.asarray(base)[:2] - np.asarray(other_base)[:2]))) < self.min_distance_m


@dataclass(frozen=True)
class GuardOutput:
    """What to drive the motors with this tick, and why."""

    command: JointCommand
    flags: StateFlag
    reason: Reason
    clamped: int


class RobotGuard:
    """Watchdog, separation zone, state checks, e-stop and clamps for one robot (see the module docstring)."""

    def __init__(self, facts: JointFacts, control_dt: float, estop: EStopStore,
                 separation: SeparationZone | None = None) -> None:
        if not (math.isfinite(control_dt) and control_dt > 0):
            raise ValueError(f"control_dt must be > 0, got {control_dt}")
        self.facts = facts
        self.dt = control_dt
        self.estop = estop
        self.separation = separation
        self._lock = threading.Lock()
        self._latest: JointCommand | None = None
        self._latest_ref = -math.inf
        self._answered = -math.inf
        self._applied: JointCommand | None = None
        self.armed = False
        self.reason = Reason.NOT_ARMED
        self.trips = 0
        self.clamped = 0
        self.stale_offers = 0
        self.last_fresh_time = -math.inf

    # ---------------------------------------------------------------- inputs
    def offer(self, command: JointCommand, ref_stamp: float) -> bool:
        """A joint command answering the state stamped ``ref_stamp``; kept only if it answers a newer state."""
        with self._lock:
            if not ref_stamp > self._latest_ref:
                self.stale_offers += 1
                return False
            self._latest, self._latest_ref = command, float(ref_stamp)
            return True

    def arm(self, now: float) -> str | None:
        """Re-arm (the operator's arm message). Returns None, or why it is refused."""
        with self._lock:
            if self.estop.engaged:
                return "e-stop engaged (release it on the robot: python -m deploy.estop release)"
            self.armed, self.reason = True, Reason.NONE
            self._answered = now            # a runner gets WATCHDOG_PERIODS from now to answer
            self._applied = None
            return None

    def disarm(self, reason: Reason) -> None:
        with self._lock:
            self._latch(reason)

    def _latch(self, reason: Reason) -> None:
        if self.armed and reason == Reason.WATCHDOG:
            self.trips += 1
        self.armed, self.reason = False, reason

    # ---------------------------------------------------------------- per tick
    def state_ok(self, q: np.ndarray, dq: np.ndarray) -> bool:
        """The robot's own joint state is plausible (finite, near its ranges, below a multiple of its speeds)."""
        f = self.facts
        q, dq = np.asarray(q, float), np.asarray(dq, float)
        return bool(q.shape == dq.shape == (f.num_joints,) and np.all(np.isfinite(q)) and np.all(np.isfinite(dq))
                    and np.all(q >= f.lower - STATE_RANGE_MARGIN) and np.all(q <= f.upper + STATE_RANGE_MARGIN)
                    and np.all(np.abs(dq) <= STATE_SPEED_FACTOR * f.velocity))

    def output(self, now: float, q: np.ndarray, dq: np.ndarray, base: np.ndarray,
               other_base: np.ndarray | None) -> GuardOutput:
        """The motor command for robot time ``now`` given the measured joints and both robots' bases."""
        with self._lock:
            if self.estop.engaged:
                self._latch(Reason.ESTOP)
            elif self.armed and not self.state_ok(q, dq):
                self._latch(Reason.BAD_STATE)
            elif self.armed and self.separation is not None and self.separation.violated(base, other_base):
                self._latch(Reason.SEPARATION)
            if self.armed and self._latest is not None and self._latest_ref > self._answered:
                self._answered = self._latest_ref
                self.last_fresh_time = now
            if self.armed and now - self._answered >= WATCHDOG_PERIODS * self.dt - 1e-9:
                self._latch(Reason.WATCHDOG)
            flags = StateFlag.ESTOP if self.estop.engaged else StateFlag(0)
            if not self.armed or self._latest is None:
                self._applied = None
                hold = np.clip(np.nan_to_num(np.asarray(q, float)), self.facts.lower, self.facts.upper)
                return GuardOutput(self.facts.damping(hold), flags | StateFlag.DAMPING, self.reason, 0)
            safe, changed = clamp_command(self.facts, self._latest, previous=self._applied, measured=q, dt=self.dt)
            self._applied = safe
            self.clamped += changed
            return GuardOutput(safe, flags | StateFlag.ARMED, Reason.NONE, changed)


__all__ = ["GuardOutput", "RobotGuard", "STATE_RANGE_MARGIN", "STATE_SPEED_FACTOR", "SeparationZone",
           "WATCHDOG_PERIODS"]
