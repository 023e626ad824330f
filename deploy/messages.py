"""Typed deploy messages over :mod:`deploy.wire`: what each channel carries and how it is checked.

==========  =======================  ==============================================================
channel     direction                payload
==========  =======================  ==============================================================
obs         body/perception → runner  one observation frame (``frame_dim`` values); ``seq`` = decision
state       robot → runner            :class:`RobotState`; ``seq`` = control tick, ``stamp`` = robot time,
                                      ``ref_seq`` = the last obs frame published before it
cmd         runner → robot, monitors  :class:`Command` (strategic); ``ref_seq/ref_stamp`` = its frame
joint_cmd   runner → robot            :class:`JointCommand` per joint (q, dq, kp, kd, tau) in the robot's
                                      joint order; ``ref_seq/ref_stamp`` = the state it answers
heartbeat   runner → anyone           :class:`Heartbeat`
estop       operator → robot, runner  anything: latching (fail safe), persisted on disk by the robot
arm         operator → robot          re-arm after a watchdog or separation stop (refused under e-stop)
status      robot → operator          :class:`Status`
==========  =======================  ==============================================================

Calling loop (the runner answering one state)::

    state = RobotState.from_message(msg, num_joints)           # DecodeError if malformed
    command = JointCommand(q=..., dq=..., kp=..., kd=..., tau=...)
    bridge.send(Channel.JOINT_CMD, command.values(), ref_seq=state.seq, ref_stamp=state.stamp)
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import IntFlag, StrEnum

import numpy as np

from deploy.wire import DecodeError, Kind, Message


class Channel(StrEnum):
    """A message stream of one robot; the value is the last segment of its key expression."""

    OBS = "obs"
    STATE = "state"
    CMD = "cmd"
    JOINT_CMD = "joint_cmd"
    HEARTBEAT = "heartbeat"
    ESTOP = "estop"
    ARM = "arm"
    STATUS = "status"


KIND = {Channel.OBS: Kind.OBS, Channel.CMD: Kind.CMD, Channel.HEARTBEAT: Kind.HEARTBEAT,
        Channel.ESTOP: Kind.ESTOP, Channel.STATE: Kind.STATE, Channel.JOINT_CMD: Kind.JOINT_CMD,
        Channel.ARM: Kind.ARM, Channel.STATUS: Kind.STATUS}


class CommandFlag(IntFlag):
    """Why a strategic command is what it is."""

    SAFE = 1          # not the policy's choice: the robot's safe behaviour (Go2: defer; G1: stand)
    WATCHDOG = 2      # ... because observations stopped (judged on their robot-time stamps)
    ESTOP = 4         # ... because the e-stop is engaged
    HELD = 8          # the previous action, held by the change-rate limit
    INVALID = 16      # ... because the policy's output failed validation


class StateFlag(IntFlag):
    """The robot's mode, carried by every :class:`RobotState`."""

    ARMED = 1         # joint commands are applied
    DAMPING = 2       # latched damping (watchdog, separation, e-stop or not yet armed)
    ESTOP = 4         # e-stop engaged (persisted)
    EPISODE_START = 8
    OTHER_KNOWN = 16  # other_base holds the other robot's position
    EPISODE_END = 32


class Reason(IntFlag):
    """Why a robot is damping (:class:`Status`)."""

    NONE = 0
    NOT_ARMED = 1
    WATCHDOG = 2
    ESTOP = 4
    SEPARATION = 8
    BAD_STATE = 16


#: The action of a strategic command that asks the shooter to stand (it has no "defer" action).
STAND = -1


@dataclass(frozen=True)
class Command:
    """A strategic command: ``action`` indexes the bundle's action names (``STAND`` = −1 for "stand still")."""

    action: int
    flags: CommandFlag = CommandFlag(0)
    confidence: float = 1.0

    @property
    def safe(self) -> bool:
        return bool(self.flags & CommandFlag.SAFE)

    def values(self) -> list[float]:
        return [float(self.action), float(self.confidence)]

    @classmethod
    def from_message(cls, msg: Message) -> Command:
        v = msg.values
        if v.shape != (2,):
            raise DecodeError("bad_command", f"command payload has {v.size} values, expected 2")
        action, conf = float(v[0]), float(v[1])
        if action != int(action) or not STAND <= action <= 65535:
            raise DecodeError("bad_command", f"command action {action} is not an index")
        if not 0.0 <= conf <= 1.0:
            raise DecodeError("bad_command", f"command confidence {conf} is outside [0, 1]")
        return cls(action=int(action), flags=CommandFlag(msg.flags & 0x1F), confidence=conf)


@dataclass(frozen=True)
class JointCommand:
    """Per-joint motor command in the robot's joint order: position and velocity setpoints, PD gains,
    feed-forward torque: Unitree's LowCmd per motor."""

    q: np.ndarray
    dq: np.ndarray
    kp: np.ndarray
    kd: np.ndarray
    tau: np.ndarray

    def values(self) -> np.ndarray:
        return np.concatenate([self.q, self.dq, self.kp, self.kd, self.tau])

    @property
    def num_joints(self) -> int:
        return int(self.q.shape[0])

    @classmethod
    def from_values(cls, v: np.ndarray, num_joints: int) -> JointCommand:
        n = num_joints
        if v.shape != (5 * n,):
            raise DecodeError("bad_joint_cmd", f"joint command has {v.size} values, expected {5 * n}")
        return cls(q=v[:n].copy(), dq=v[n:2 * n].copy(), kp=v[2 * n:3 * n].copy(), kd=v[3 * n:4 * n].copy(),
                   tau=v[4 * n:5 * n].copy())

    @classmethod
    def damping(cls, num_joints: int, kd: np.ndarray, q: np.ndarray) -> JointCommand:
        """Damping mode: no stiffness, no feed-forward, velocity setpoint zero, ``kd`` per joint."""
        z = np.zeros(num_joints)
        return cls(q=np.asarray(q, dtype=float).copy(), dq=z.copy(), kp=z.copy(), kd=np.asarray(kd, float).copy(),
                   tau=z.copy())


@dataclass(frozen=True)
class RobotState:
    """What a robot reports each control tick: its base and joints, the ball, and the other robot's base."""

    base_qpos: np.ndarray      # x y z qw qx qy qz
    q: np.ndarray
    base_qvel: np.ndarray      # linear (world) and angular (body) velocity, as MuJoCo's free joint
    dq: np.ndarray
    tau: np.ndarray
    ball_qpos: np.ndarray
    ball_qvel: np.ndarray
    other_base: np.ndarray = field(default_factory=lambda: np.zeros(3))
    flags: StateFlag = StateFlag(0)
    seq: int = 0
    stamp: float = 0.0
    frame_seq: int = 0
    episode: int = 0

    def values(self) -> np.ndarray:
        return np.concatenate([self.base_qpos, self.q, self.base_qvel, self.dq, self.tau, self.ball_qpos,
                               self.ball_qvel, self.other_base])

    @staticmethod
    def size(num_joints: int) -> int:
        return 29 + 3 * num_joints

    @classmethod
    def from_message(cls, msg: Message, num_joints: int) -> RobotState:
        v, n = msg.values, num_joints
        if v.shape != (cls.size(n),):
            raise DecodeError("bad_state", f"state has {v.size} values, expected {cls.size(n)}")
        cuts = np.cumsum([7, n, 6, n, n, 7, 6])
        parts = np.split(v, cuts)
        return cls(*[p.copy() for p in parts], flags=StateFlag(msg.flags & 0x3F), seq=msg.seq, stamp=msg.stamp,
                   frame_seq=msg.ref_seq, episode=msg.episode)


#: Runner states carried by heartbeats.
RUNNER_STATES = ("waiting", "running", "watchdog", "estop")


@dataclass(frozen=True)
class Heartbeat:
    """Runner liveness: uptime, state index (:data:`RUNNER_STATES`), counters and the bundle version."""

    uptime_s: float
    state: int
    frames: int
    rejected: int
    commands: int
    watchdog_trips: int
    bundle_version: int

    def values(self) -> list[float]:
        return [self.uptime_s, float(self.state), float(self.frames), float(self.rejected), float(self.commands),
                float(self.watchdog_trips), float(self.bundle_version)]

    @classmethod
    def from_message(cls, msg: Message) -> Heartbeat:
        v = msg.values
        if v.shape != (7,) or np.any(v < 0) or v[1] != int(v[1]) or not 0 <= int(v[1]) < len(RUNNER_STATES):
            raise DecodeError("bad_heartbeat", f"heartbeat payload malformed: {v.tolist()}")
        return cls(uptime_s=float(v[0]), state=int(v[1]), frames=int(v[2]), rejected=int(v[3]), commands=int(v[4]),
                   watchdog_trips=int(v[5]), bundle_version=int(v[6]))


@dataclass(frozen=True)
class Status:
    """A robot's mode report: flags, damping reason, watchdog trips, clamped joint entries, rejected messages."""

    flags: StateFlag
    reason: Reason
    trips: int
    clamped: int
    rejected: int

    def values(self) -> list[float]:
        return [float(self.flags), float(self.reason), float(self.trips), float(self.clamped), float(self.rejected)]

    @classmethod
    def from_message(cls, msg: Message) -> Status:
        v = msg.values
        if v.shape != (5,) or np.any(v < 0) or np.any(v != np.round(v)):
            raise DecodeError("bad_status", f"status payload malformed: {v.tolist()}")
        return cls(flags=StateFlag(int(v[0]) & 0x3F), reason=Reason(int(v[1]) & 0x1F), trips=int(v[2]),
                   clamped=int(v[3]), rejected=int(v[4]))


__all__ = ["Channel", "Command", "CommandFlag", "Heartbeat", "JointCommand", "KIND", "RUNNER_STATES", "Reason",
           "RobotState", "STAND", "StateFlag", "Status"]
