"""The deploy-side transport: compact binary messages between a robot's body and its policy runner.

Four channels per robot, on key expressions ``<prefix>/<robot>/<channel>`` (prefix ``penalty``):

* ``obs`` — observation frames (``frame_dim`` float32), body → runner, at the decision rate or faster;
* ``cmd`` — strategic commands (:class:`Command`), runner → body, 10 Hz;
* ``heartbeat`` — runner liveness and counters (:class:`Heartbeat`), runner → body;
* ``estop`` — emergency stop, anyone → runner. Latching: any message on this channel, even a malformed one,
  engages it (fail safe); only a restart of the runner releases it.

Wire format (little endian): a 28-byte header ``magic b"PLK1" | version u8 | kind u8 | count u16 | sender u32 |
seq u64 | stamp f64`` followed by ``count`` float32 values. Decoding is strict: wrong magic, version, kind or
length, a count over :data:`MAX_VALUES`, a non-finite stamp or value, or a sequence number not above the last one
from the same sender is rejected with a reason, counted in :attr:`Bridge.rejected`, and never raises into the
transport. ``stamp`` is the sender's wall clock (for logs); staleness is judged on the receiver's monotonic clock.

Calling loop (the robot runner, :mod:`deploy.runner`)::

    bridge = ZenohBridge("go2", subscribe=RUNNER_CHANNELS, listen=["tcp/127.0.0.1:7447"])
    while running:                                   # 10 Hz
        for frame in bridge.poll_frames():           # decoded, validated, in arrival order
            window.push(frame.values)
        command = decide(window, bridge.estop_engaged)
        bridge.send_command(command)
        bridge.send_heartbeat(heartbeat)
    bridge.close()

and on the body side (the skill host, a simulator, a test)::

    body = ZenohBridge("go2", subscribe=BODY_CHANNELS, connect=["tcp/127.0.0.1:7447"])
    body.send_frame(frame)                           # float32 [frame_dim]
    for command in body.poll_commands(): ...
"""

from __future__ import annotations

import json
import math
import os
import struct
import threading
import time
from abc import ABC, abstractmethod
from collections import Counter, OrderedDict, deque
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from enum import StrEnum
from typing import Any

import numpy as np

MAGIC = b"PLK1"
VERSION = 1
HEADER = struct.Struct("<4sBBHIQd")
HEADER_SIZE = HEADER.size
#: Most float32 values one message may carry.
MAX_VALUES = 4096
DEFAULT_PREFIX = "penalty"
ROBOTS = ("g1", "go2")


class Channel(StrEnum):
    """A message stream of one robot; the value is the last segment of its key expression."""

    OBS = "obs"
    CMD = "cmd"
    HEARTBEAT = "heartbeat"
    ESTOP = "estop"


#: Message kind byte of each channel.
KIND = {Channel.OBS: 1, Channel.CMD: 2, Channel.HEARTBEAT: 3, Channel.ESTOP: 4}
#: What the runner listens to, and what the body side listens to.
RUNNER_CHANNELS = (Channel.OBS, Channel.ESTOP)
BODY_CHANNELS = (Channel.CMD, Channel.HEARTBEAT)


class DecodeError(ValueError):
    """A message that must be dropped; ``reason`` is a short counter key (``bad_magic``, ``nan`` …)."""

    def __init__(self, reason: str, detail: str) -> None:
        super().__init__(f"{reason}: {detail}")
        self.reason = reason


@dataclass(frozen=True)
class Message:
    """A decoded message: header fields and the float32 payload."""

    kind: int
    sender: int
    seq: int
    stamp: float
    values: np.ndarray


def encode(kind: int, values: Sequence[float] | np.ndarray, *, seq: int, stamp: float, sender: int) -> bytes:
    """Header + float32 payload. Raises ``ValueError`` for values the decoder would reject."""
    arr = np.ascontiguousarray(values, dtype="<f4").reshape(-1)
    if arr.size > MAX_VALUES:
        raise ValueError(f"a message carries at most {MAX_VALUES} values, got {arr.size}")
    if not np.all(np.isfinite(arr)) or not math.isfinite(stamp):
        raise ValueError("message values and stamp must be finite")
    return HEADER.pack(MAGIC, VERSION, kind, arr.size, sender & 0xFFFFFFFF, seq, stamp) + arr.tobytes()


def decode(data: bytes, expected_kind: int | None = None) -> Message:
    """Strictly decode one message (see the module docstring); :class:`DecodeError` names the reason."""
    if not isinstance(data, (bytes, bytearray, memoryview)):
        raise DecodeError("bad_type", f"payload is {type(data).__name__}, not bytes")
    data = bytes(data)
    if len(data) < HEADER_SIZE:
        raise DecodeError("short", f"{len(data)} bytes is shorter than the {HEADER_SIZE}-byte header")
    magic, version, kind, count, sender, seq, stamp = HEADER.unpack_from(data)
    if magic != MAGIC:
        raise DecodeError("bad_magic", f"magic {magic!r} is not {MAGIC!r}")
    if version != VERSION:
        raise DecodeError("bad_version", f"version {version} is not {VERSION}")
    if kind not in KIND.values():
        raise DecodeError("bad_kind", f"unknown message kind {kind}")
    if expected_kind is not None and kind != expected_kind:
        raise DecodeError("wrong_kind", f"message kind {kind} on a channel of kind {expected_kind}")
    if count > MAX_VALUES:
        raise DecodeError("too_long", f"{count} values is more than {MAX_VALUES}")
    if len(data) != HEADER_SIZE + 4 * count:
        raise DecodeError("bad_length", f"{len(data)} bytes for {count} values (expected {HEADER_SIZE + 4 * count})")
    if not math.isfinite(stamp):
        raise DecodeError("nan", "non-finite timestamp")
    values = np.frombuffer(data, dtype="<f4", count=count, offset=HEADER_SIZE).astype(np.float32)
    if not np.all(np.isfinite(values)):
        raise DecodeError("nan", "non-finite value in payload")
    return Message(kind=kind, sender=sender, seq=seq, stamp=stamp, values=values)


# ------------------------------------------------------------------------------------------- typed messages
#: Command flag bits.
FLAG_SAFE = 1          # not the policy's choice: the robot's safe behaviour (Go2: defer; G1: stand)
FLAG_WATCHDOG = 2      # ... because observations stopped
FLAG_ESTOP = 4         # ... because the e-stop is engaged
FLAG_HELD = 8          # the previous command, held by the change-rate limit
FLAG_INVALID = 16      # ... because the policy's output failed validation
#: The action of a command that asks the shooter to stand (it has no "defer" action).
STAND = -1


@dataclass(frozen=True)
class Command:
    """A strategic command: ``action`` indexes the bundle's action names (``STAND`` = −1 for "stand still").

    ``confidence`` is π(action | h) for a policy choice, 1 for a safe command.
    """

    action: int
    flags: int = 0
    confidence: float = 1.0
    seq: int = 0
    stamp: float = 0.0

    @property
    def safe(self) -> bool:
        """True if this is a safe (stand / defer) command rather than the policy's choice."""
        return bool(self.flags & FLAG_SAFE)

    def payload(self) -> list[float]:
        """The float32 payload: ``[action, flags, confidence]``."""
        return [float(self.action), float(self.flags), float(self.confidence)]

    @classmethod
    def from_message(cls, msg: Message) -> Command:
        """Decode a ``cmd`` payload strictly (integral action ≥ −1, flags in 0..255, confidence in [0, 1])."""
        v = msg.values
        if v.shape != (3,):
            raise DecodeError("bad_command", f"command payload has {v.size} values, expected 3")
        action, flags, conf = float(v[0]), float(v[1]), float(v[2])
        if action != int(action) or action < STAND or action > 65535:
            raise DecodeError("bad_command", f"command action {action} is not an index")
        if flags != int(flags) or not 0 <= flags <= 255:
            raise DecodeError("bad_command", f"command flags {flags} are not a byte")
        if not 0.0 <= conf <= 1.0:
            raise DecodeError("bad_command", f"command confidence {conf} is outside [0, 1]")
        return cls(action=int(action), flags=int(flags), confidence=conf, seq=msg.seq, stamp=msg.stamp)


#: Runner states carried by heartbeats.
STATE_WAITING, STATE_RUNNING, STATE_WATCHDOG, STATE_ESTOP = 0, 1, 2, 3
STATE_NAMES = {STATE_WAITING: "waiting", STATE_RUNNING: "running", STATE_WATCHDOG: "watchdog",
               STATE_ESTOP: "estop"}


@dataclass(frozen=True)
class Heartbeat:
    """Runner liveness: uptime, state (``STATE_*``) and counters."""

    uptime_s: float
    state: int
    frames: int
    rejected: int
    commands: int
    watchdog_trips: int
    seq: int = 0
    stamp: float = 0.0

    def payload(self) -> list[float]:
        """The float32 payload, in field order."""
        return [self.uptime_s, float(self.state), float(self.frames), float(self.rejected),
                float(self.commands), float(self.watchdog_trips)]

    @classmethod
    def from_message(cls, msg: Message) -> Heartbeat:
        """Decode a ``heartbeat`` payload strictly."""
        v = msg.values
        if v.shape != (6,):
            raise DecodeError("bad_heartbeat", f"heartbeat payload has {v.size} values, expected 6")
        if int(v[1]) not in STATE_NAMES or v[1] != int(v[1]) or np.any(v < 0):
            raise DecodeError("bad_heartbeat", f"heartbeat fields out of range: {v.tolist()}")
        return cls(uptime_s=float(v[0]), state=int(v[1]), frames=int(v[2]), rejected=int(v[3]),
                   commands=int(v[4]), watchdog_trips=int(v[5]), seq=msg.seq, stamp=msg.stamp)


@dataclass(frozen=True)
class Frame:
    """A received observation frame; ``received`` is the receiver's monotonic clock at arrival."""

    values: np.ndarray
    seq: int
    stamp: float
    sender: int
    received: float


# ------------------------------------------------------------------------------------------- Bridge
class Bridge(ABC):
    """One robot's four channels over some transport; see the module docstring for the calling loop.

    Subclasses implement :meth:`_transmit` (send encoded bytes on a channel) and :meth:`close`, and call
    :meth:`_deliver` from their receive path (any thread). Everything else — encoding, strict decoding,
    per-sender ordering, bounded inboxes, counters, the latching e-stop — lives here.
    """

    def __init__(self, robot: str, subscribe: Iterable[Channel], *, prefix: str = DEFAULT_PREFIX,
                 frame_dim: int | None = None, inbox_size: int = 256,
                 clock: Callable[[], float] = time.monotonic) -> None:
        if robot not in ROBOTS:
            raise ValueError(f"robot must be one of {ROBOTS}, got {robot!r}")
        if not prefix or any(c in prefix for c in "*$?#"):
            raise ValueError(f"key prefix must be a plain key expression, got {prefix!r}")
        self.robot = robot
        self.prefix = prefix
        self.subscribed = tuple(Channel(c) for c in subscribe)
        self.frame_dim = frame_dim
        self._clock = clock
        self._sender = int.from_bytes(os.urandom(4), "little")
        self._seq = dict.fromkeys(Channel, 0)
        self._lock = threading.Lock()
        self._inbox: dict[Channel, deque[Any]] = {c: deque(maxlen=inbox_size) for c in Channel}
        self._last_seq: OrderedDict[tuple[Channel, int], int] = OrderedDict()
        self._estop = False
        self.sent: Counter[str] = Counter()
        self.received: Counter[str] = Counter()
        self.rejected: Counter[str] = Counter()
        self.last_heartbeat: Heartbeat | None = None

    def key(self, channel: Channel) -> str:
        """The key expression of ``channel`` for this robot."""
        return f"{self.prefix}/{self.robot}/{Channel(channel).value}"

    # ---------------------------------------------------------------- transport
    @abstractmethod
    def _transmit(self, channel: Channel, data: bytes) -> None:
        """Send one encoded message on ``channel``."""

    @abstractmethod
    def close(self) -> None:
        """Release the transport (idempotent)."""

    def __enter__(self) -> Bridge:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ---------------------------------------------------------------- sending
    def _send(self, channel: Channel, values: Sequence[float] | np.ndarray) -> int:
        with self._lock:
            self._seq[channel] += 1
            seq = self._seq[channel]
        self._transmit(channel, encode(KIND[channel], values, seq=seq, stamp=time.time(), sender=self._sender))
        self.sent[channel.value] += 1
        return seq

    def send_frame(self, values: Sequence[float] | np.ndarray) -> int:
        """Publish one observation frame; returns its sequence number."""
        arr = np.asarray(values, dtype=np.float32).reshape(-1)
        if self.frame_dim is not None and arr.size != self.frame_dim:
            raise ValueError(f"frame has {arr.size} values, the bridge expects {self.frame_dim}")
        return self._send(Channel.OBS, arr)

    def send_command(self, command: Command) -> int:
        """Publish a strategic command; returns its sequence number."""
        return self._send(Channel.CMD, command.payload())

    def send_heartbeat(self, heartbeat: Heartbeat) -> int:
        """Publish a heartbeat; returns its sequence number."""
        return self._send(Channel.HEARTBEAT, heartbeat.payload())

    def send_estop(self) -> int:
        """Engage the e-stop of whoever runs this robot's policy."""
        return self._send(Channel.ESTOP, [1.0])

    # ---------------------------------------------------------------- receiving
    def _deliver(self, channel: Channel, data: bytes) -> None:
        """Decode and file one received message; never raises (bad input is counted in :attr:`rejected`)."""
        try:
            self._deliver_checked(Channel(channel), data)
        except DecodeError as exc:
            with self._lock:
                self.rejected[exc.reason] += 1
        except Exception:  # a receive callback must never raise into the transport
            with self._lock:
                self.rejected["internal"] += 1

    def _deliver_checked(self, channel: Channel, data: bytes) -> None:
        if channel == Channel.ESTOP:
            self._estop = True          # latch first: a garbled e-stop still stops
        msg = decode(data, KIND[channel])
        item: Any
        if channel == Channel.OBS:
            if self.frame_dim is not None and msg.values.size != self.frame_dim:
                raise DecodeError("wrong_dim", f"frame has {msg.values.size} values, expected {self.frame_dim}")
            item = Frame(values=msg.values, seq=msg.seq, stamp=msg.stamp, sender=msg.sender,
                         received=self._clock())
        elif channel == Channel.CMD:
            item = Command.from_message(msg)
        elif channel == Channel.HEARTBEAT:
            item = Heartbeat.from_message(msg)
        else:
            if msg.values.size != 1:
                raise DecodeError("bad_estop", f"e-stop payload has {msg.values.size} values, expected 1")
            item = msg
        with self._lock:
            key = (channel, msg.sender)
            last = self._last_seq.get(key)
            if last is not None and msg.seq <= last:
                raise DecodeError("stale", f"seq {msg.seq} from sender {msg.sender:08x} is not above {last}")
            self._last_seq[key] = msg.seq
            self._last_seq.move_to_end(key)
            while len(self._last_seq) > 64:
                self._last_seq.popitem(last=False)
            self._inbox[channel].append(item)
            self.received[channel.value] += 1
            if isinstance(item, Heartbeat):
                self.last_heartbeat = item

    def _drain(self, channel: Channel) -> list[Any]:
        with self._lock:
            items = list(self._inbox[channel])
            self._inbox[channel].clear()
        return items

    def poll_frames(self) -> list[Frame]:
        """Observation frames received since the last call, oldest first."""
        return self._drain(Channel.OBS)

    def poll_commands(self) -> list[Command]:
        """Commands received since the last call, oldest first."""
        return self._drain(Channel.CMD)

    def poll_heartbeats(self) -> list[Heartbeat]:
        """Heartbeats received since the last call, oldest first."""
        return self._drain(Channel.HEARTBEAT)

    @property
    def estop_engaged(self) -> bool:
        """True once anything arrived on the e-stop channel (latched until this bridge is discarded)."""
        return self._estop

    @property
    def rejected_total(self) -> int:
        """Number of received messages dropped so far."""
        with self._lock:
            return sum(self.rejected.values())


# ------------------------------------------------------------------------------------------- in-process
class LocalBus:
    """An in-process message bus: every :class:`LocalBridge` on it receives what the others publish."""

    def __init__(self) -> None:
        self._bridges: list[LocalBridge] = []
        self._lock = threading.Lock()

    def attach(self, bridge: LocalBridge) -> None:
        """Add ``bridge`` to the bus."""
        with self._lock:
            self._bridges.append(bridge)

    def detach(self, bridge: LocalBridge) -> None:
        """Remove ``bridge`` from the bus."""
        with self._lock:
            if bridge in self._bridges:
                self._bridges.remove(bridge)

    def publish(self, source: LocalBridge, key: str, data: bytes) -> None:
        """Deliver ``data`` to every other bridge subscribed to ``key``."""
        with self._lock:
            targets = [b for b in self._bridges if b is not source]
        for bridge in targets:
            for channel in bridge.subscribed:
                if bridge.key(channel) == key:
                    bridge._deliver(channel, data)


class LocalBridge(Bridge):
    """A :class:`Bridge` over a :class:`LocalBus` (same codec and checks as Zenoh, no network)."""

    def __init__(self, bus: LocalBus, robot: str, subscribe: Iterable[Channel], **kwargs: Any) -> None:
        super().__init__(robot, subscribe, **kwargs)
        self._bus: LocalBus | None = bus
        bus.attach(self)

    def _transmit(self, channel: Channel, data: bytes) -> None:
        if self._bus is None:
            raise RuntimeError("bridge is closed")
        self._bus.publish(self, self.key(channel), data)

    def inject(self, channel: Channel, data: bytes) -> None:
        """Receive raw bytes on ``channel`` as if a peer had sent them (for fault injection)."""
        self._deliver(Channel(channel), data)

    def close(self) -> None:
        if self._bus is not None:
            self._bus.detach(self)
            self._bus = None


# ------------------------------------------------------------------------------------------- Zenoh
def zenoh_config(listen: Sequence[str] = (), connect: Sequence[str] = (), *, mode: str = "peer") -> Any:
    """A ``zenoh.Config``: ``mode`` (peer), explicit ``listen`` / ``connect`` endpoints, multicast scouting off.

    With scouting off a session only talks to the endpoints named here (and the peers they lead to), so a
    loopback-only setup (``tcp/127.0.0.1:PORT``) never sends traffic off the machine.
    """
    import zenoh

    cfg = zenoh.Config()
    cfg.insert_json5("mode", json.dumps(mode))
    cfg.insert_json5("listen/endpoints", json.dumps(list(listen)))
    cfg.insert_json5("connect/endpoints", json.dumps(list(connect)))
    cfg.insert_json5("scouting/multicast/enabled", "false")
    cfg.insert_json5("connect/retry", json.dumps({"period_init_ms": 100, "period_max_ms": 1000,
                                                  "period_increase_factor": 2}))
    return cfg


class ZenohBridge(Bridge):
    """A :class:`Bridge` over a real Zenoh session (peer mode by default).

    Commands and e-stops are published reliably with blocking congestion control at high priority; frames
    and heartbeats drop under congestion (a newer one is coming). Received samples are decoded on Zenoh's
    callback thread and filed for the ``poll_*`` methods.
    """

    def __init__(self, robot: str, subscribe: Iterable[Channel], *, listen: Sequence[str] = (),
                 connect: Sequence[str] = (), config: Any = None, **kwargs: Any) -> None:
        import zenoh

        super().__init__(robot, subscribe, **kwargs)
        if config is None and not listen and not connect:
            raise ValueError("ZenohBridge needs a listen or connect endpoint (or an explicit config)")
        self._session = zenoh.open(config if config is not None else zenoh_config(listen, connect))
        self._closed = False
        qos = {
            Channel.OBS: (zenoh.CongestionControl.DROP, zenoh.Priority.DATA_HIGH),
            Channel.CMD: (zenoh.CongestionControl.BLOCK, zenoh.Priority.INTERACTIVE_HIGH),
            Channel.HEARTBEAT: (zenoh.CongestionControl.DROP, zenoh.Priority.DATA),
            Channel.ESTOP: (zenoh.CongestionControl.BLOCK, zenoh.Priority.REAL_TIME),
        }
        self._publishers: dict[Channel, Any] = {}
        self._subscribers: list[Any] = []
        try:
            for channel, (cc, prio) in qos.items():
                self._publishers[channel] = self._session.declare_publisher(
                    self.key(channel), congestion_control=cc, priority=prio, express=True,
                    reliability=zenoh.Reliability.RELIABLE)
            for channel in self.subscribed:
                self._subscribers.append(self._session.declare_subscriber(
                    self.key(channel), self._callback(channel)))
        except BaseException:
            self.close()
            raise

    def _callback(self, channel: Channel) -> Callable[[Any], None]:
        def on_sample(sample: Any) -> None:
            try:
                data = sample.payload.to_bytes()
            except Exception:  # never raise into Zenoh's thread
                with self._lock:
                    self.rejected["unreadable"] += 1
                return
            self._deliver(channel, data)
        return on_sample

    def _transmit(self, channel: Channel, data: bytes) -> None:
        if self._closed:
            raise RuntimeError("bridge is closed")
        self._publishers[channel].put(data)

    def peers(self) -> list[str]:
        """Zenoh ids of the peers this session is connected to."""
        return [str(z) for z in self._session.info.peers_zid()]

    def wait_for_peers(self, timeout_s: float, count: int = 1) -> bool:
        """Block until at least ``count`` peers are connected or ``timeout_s`` passes; True if they are."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if len(self.peers()) >= count:
                return True
            time.sleep(0.02)
        return len(self.peers()) >= count

    def wait_for_subscriber(self, channel: Channel, timeout_s: float) -> bool:
        """Block until some remote subscriber matches ``channel`` (so the next put is not lost)."""
        deadline = time.monotonic() + timeout_s
        pub = self._publishers[channel]
        while time.monotonic() < deadline:
            if pub.matching_status.matching:
                return True
            time.sleep(0.02)
        return bool(pub.matching_status.matching)

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        for sub in self._subscribers:
            try:
                sub.undeclare()
            except Exception:  # already gone with the session
                pass
        for pub in self._publishers.values():
            try:
                pub.undeclare()
            except Exception:  # already gone with the session
                pass
        self._session.close()


__all__ = [
    "BODY_CHANNELS", "Bridge", "Channel", "Command", "DecodeError", "FLAG_ESTOP", "FLAG_HELD", "FLAG_INVALID",
    "FLAG_SAFE", "FLAG_WATCHDOG", "Frame", "HEADER_SIZE", "Heartbeat", "KIND", "LocalBridge", "LocalBus",
    "MAGIC", "MAX_VALUES", "Message", "RUNNER_CHANNELS", "STAND", "STATE_ESTOP", "STATE_NAMES", "STATE_RUNNING",
    "STATE_WAITING", "STATE_WATCHDOG", "VERSION", "ZenohBridge", "decode", "encode", "zenoh_config",
]
