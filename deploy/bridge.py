"""The deploy transport boundary: robot channels over Zenoh (or an in-process bus for unit tests).

Key expressions are ``penalty/<robot>/<channel>`` (:class:`deploy.messages.Channel`); ``penalty/all/estop``
stops every robot. A :class:`Bridge` sends encoded messages and files decoded ones, checking on the way in:
strict decoding (:mod:`deploy.wire`), and per (key, sender) a sequence number above the last one seen (a
replay is dropped). Bad input is counted in :attr:`Bridge.rejected` and never raises into the transport.
Anything arriving on an e-stop key latches :attr:`Bridge.estop_engaged`, even when malformed (fail safe:
only the operator's identity may publish there, see ``deploy/zenoh/``).

Calling loop (any deploy process)::

    bridge = ZenohBridge(build_config(options))              # deploy.zenoh_config
    bridge.subscribe("go2", Channel.OBS, on_frame)           # on_frame(delivery) on Zenoh's thread
    bridge.subscribe("go2", Channel.ESTOP)                   # latches bridge.estop_engaged
    seq = bridge.send("go2", Channel.CMD, command.values(), flags=..., ref_seq=frame_seq)
    for d in bridge.poll("go2", Channel.STATUS): ...         # subscriptions without a callback
    bridge.close()
"""

from __future__ import annotations

import logging
import os
import threading
import time
from abc import ABC, abstractmethod
from collections import Counter, OrderedDict, deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from deploy.messages import KIND, Channel
from deploy.wire import DecodeError, Message, decode, encode

PREFIX = "penalty"
#: Liveliness tokens of the deploy processes: ``penalty/alive/<name>`` (``runner-go2``, ``robot-g1`` …).
ALIVE = f"{PREFIX}/alive"
TARGETS = ("g1", "go2", "all")
#: How many (key, sender) pairs the replay check remembers (oldest forgotten first).
SEQ_MEMORY = 64

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class Delivery:
    """A decoded message as received: where, when (receiver's monotonic clock) and what."""

    robot: str
    channel: Channel
    msg: Message
    received: float


Callback = Callable[[Delivery], None]


def key(robot: str, channel: Channel) -> str:
    """``penalty/<robot>/<channel>``."""
    if robot not in TARGETS:
        raise ValueError(f"robot must be one of {TARGETS}, got {robot!r}")
    return f"{PREFIX}/{robot}/{Channel(channel).value}"


class Bridge(ABC):
    """Channels of one or more robots over a transport; see the module docstring for the calling loop.

    Subclasses implement :meth:`_declare` (subscribe a key; call :meth:`_on_bytes` from the receive
    thread), :meth:`_transmit` and :meth:`close`. Everything else lives here.
    """

    def __init__(self, *, inbox_size: int = 256, clock: Callable[[], float] = time.monotonic) -> None:
        self._clock = clock
        self.sender = int.from_bytes(os.urandom(4), "little")
        self._seq: Counter[str] = Counter()
        self._lock = threading.Lock()
        self._inbox_size = inbox_size
        self._inbox: dict[str, deque[Delivery]] = {}
        self._callbacks: dict[str, Callback | None] = {}
        self._last_seq: OrderedDict[tuple[str, int], int] = OrderedDict()
        self._estop = threading.Event()
        self.sent: Counter[str] = Counter()
        self.received: Counter[str] = Counter()
        self.rejected: Counter[str] = Counter()

    # ---------------------------------------------------------------- transport
    @abstractmethod
    def _declare(self, key_expr: str, channel: Channel) -> None:
        """Subscribe ``key_expr``; received bytes go to ``self._on_bytes(key_expr, robot, channel, data)``."""

    @abstractmethod
    def _transmit(self, key_expr: str, channel: Channel, data: bytes) -> None:
        """Publish encoded bytes on ``key_expr``."""

    @abstractmethod
    def close(self) -> None:
        """Release the transport (idempotent)."""

    def __enter__(self) -> Bridge:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ---------------------------------------------------------------- sending
    def send(self, robot: str, channel: Channel, values: Sequence[float] | np.ndarray, *, flags: int = 0,
             ref_seq: int = 0, ref_stamp: float = 0.0, episode: int = 0, stamp: float | None = None) -> int:
        """Encode and publish one message; returns its sequence number on this key."""
        k = key(robot, channel)
        with self._lock:
            self._seq[k] += 1
            seq = self._seq[k]
        data = encode(KIND[Channel(channel)], values, seq=seq, stamp=time.time() if stamp is None else stamp,
                      sender=self.sender, flags=flags, ref_seq=ref_seq, ref_stamp=ref_stamp, episode=episode)
        self._transmit(k, Channel(channel), data)
        self.sent[k] += 1
        return seq

    def send_estop(self, target: str) -> int:
        """Engage the e-stop of ``target`` (``g1``, ``go2`` or ``all``)."""
        return self.send(target, Channel.ESTOP, [1.0])

    # ---------------------------------------------------------------- receiving
    def subscribe(self, robot: str, channel: Channel, callback: Callback | None = None) -> str:
        """Receive ``channel`` of ``robot``: ``callback(delivery)`` on the transport's thread, else :meth:`poll`."""
        k = key(robot, channel)
        with self._lock:
            self._callbacks[k] = callback
            self._inbox.setdefault(k, deque(maxlen=self._inbox_size))
        self._declare(k, Channel(channel))
        return k

    def _on_bytes(self, key_expr: str, channel: Channel, data: bytes) -> None:
        """Decode, check and file one received message; never raises."""
        robot = key_expr.split("/")[1]
        try:
            if channel == Channel.ESTOP:
                self._estop.set()                    # latch first: a garbled e-stop still stops
            msg = decode(data, KIND[channel])
            with self._lock:
                pair = (key_expr, msg.sender)
                last = self._last_seq.get(pair)
                if last is not None and msg.seq <= last:
                    raise DecodeError("stale", f"seq {msg.seq} from sender {msg.sender:08x} is not above {last}")
                self._last_seq[pair] = msg.seq
                self._last_seq.move_to_end(pair)
                while len(self._last_seq) > SEQ_MEMORY:
                    self._last_seq.popitem(last=False)
                self.received[key_expr] += 1
                callback = self._callbacks.get(key_expr)
                delivery = Delivery(robot=robot, channel=channel, msg=msg, received=self._clock())
                if callback is None:
                    self._inbox[key_expr].append(delivery)
            if callback is not None:
                callback(delivery)
        except DecodeError as exc:
            with self._lock:
                self.rejected[exc.reason] += 1
                first = self.rejected[exc.reason] == 1
            if first:                                # one line per reason; later ones are only counted
                log.warning("rejected a message on %s: %s (further %r rejections are counted in .rejected)",
                            key_expr, exc, exc.reason)
        except Exception as exc:  # a receive path must never raise into the transport
            with self._lock:
                self.rejected["internal"] += 1
                first = self.rejected["internal"] == 1
            if first:
                log.warning("receive path failed on %s: %s: %s (further failures are counted in .rejected)",
                            key_expr, type(exc).__name__, exc)

    def poll(self, robot: str, channel: Channel) -> list[Delivery]:
        """Deliveries on a callback-less subscription since the last call, oldest first."""
        k = key(robot, channel)
        with self._lock:
            box = self._inbox.get(k)
            if box is None:
                return []
            items = list(box)
            box.clear()
        return items

    @property
    def estop_engaged(self) -> bool:
        """True once anything arrived on a subscribed e-stop key (latched for this bridge's life)."""
        return self._estop.is_set()

    def wait_estop(self, timeout_s: float) -> bool:
        """Block until the e-stop latches or ``timeout_s`` passes."""
        return self._estop.wait(timeout_s)

    @property
    def rejected_total(self) -> int:
        with self._lock:
            return sum(self.rejected.values())


# ------------------------------------------------------------------------------------------- in-process
class LocalBus:
    """An in-process bus: every :class:`LocalBridge` on it receives what the others publish (unit tests)."""

    def __init__(self) -> None:
        self._bridges: list[LocalBridge] = []
        self._lock = threading.Lock()

    def attach(self, bridge: LocalBridge) -> None:
        with self._lock:
            self._bridges.append(bridge)

    def detach(self, bridge: LocalBridge) -> None:
        with self._lock:
            if bridge in self._bridges:
                self._bridges.remove(bridge)

    def publish(self, source: LocalBridge, key_expr: str, channel: Channel, data: bytes) -> None:
        with self._lock:
            targets = [b for b in self._bridges if b is not source]
        for bridge in targets:
            bridge.deliver(key_expr, channel, data)


class LocalBridge(Bridge):
    """A :class:`Bridge` over a :class:`LocalBus`: same codec and checks as Zenoh, no network."""

    def __init__(self, bus: LocalBus, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self._bus: LocalBus | None = bus
        self._keys: set[str] = set()
        bus.attach(self)

    def _declare(self, key_expr: str, channel: Channel) -> None:
        self._keys.add(key_expr)

    def deliver(self, key_expr: str, channel: Channel, data: bytes) -> None:
        """Receive raw bytes as if a peer had published them on ``key_expr`` (fault injection, too)."""
        parts = key_expr.split("/")
        targets = {key_expr} | ({f"{PREFIX}/{r}/{parts[2]}" for r in ("g1", "go2")} if parts[1] == "all" else set())
        for k in sorted(targets & self._keys):
            self._on_bytes(k, channel, data)

    def _transmit(self, key_expr: str, channel: Channel, data: bytes) -> None:
        if self._bus is None:
            raise RuntimeError("bridge is closed")
        self._bus.publish(self, key_expr, channel, data)

    def close(self) -> None:
        if self._bus is not None:
            self._bus.detach(self)
            self._bus = None


# ------------------------------------------------------------------------------------------- Zenoh
def _qos(channel: Channel) -> tuple[str, str]:
    """(congestion control, priority) names per channel: the e-stop at the highest priority, blocking."""
    return {
        Channel.ESTOP: ("BLOCK", "REAL_TIME"),
        Channel.ARM: ("BLOCK", "INTERACTIVE_HIGH"),
        Channel.JOINT_CMD: ("DROP", "INTERACTIVE_HIGH"),
        Channel.CMD: ("BLOCK", "INTERACTIVE_HIGH"),
        Channel.STATE: ("DROP", "DATA_HIGH"),
        Channel.OBS: ("DROP", "DATA_HIGH"),
        Channel.HEARTBEAT: ("DROP", "DATA"),
        Channel.STATUS: ("DROP", "DATA"),
    }[channel]


QOS = {c: _qos(c) for c in Channel}


class ZenohBridge(Bridge):
    """A :class:`Bridge` over a real Zenoh session (``config`` from :func:`deploy.zenoh_config.build_config`).

    Every publisher is express (no batching) and reliable, with the congestion control and priority of
    :data:`QOS`. A subscription to a robot's e-stop also listens on ``penalty/all/estop``.
    """

    def __init__(self, config: Any, **kwargs: Any) -> None:
        import zenoh

        super().__init__(**kwargs)
        self._zenoh = zenoh
        self.session = zenoh.open(config)
        self._closed = False
        self._publishers: dict[str, Any] = {}
        self._subscribers: list[Any] = []
        self._tokens: list[Any] = []

    def _declare(self, key_expr: str, channel: Channel) -> None:
        keys = [key_expr]
        if channel == Channel.ESTOP and not key_expr.startswith(f"{PREFIX}/all/"):
            keys.append(f"{PREFIX}/all/{channel.value}")

        def on_sample(sample: Any, k: str = key_expr) -> None:
            try:
                data = sample.payload.to_bytes()
            except Exception:  # never raise into Zenoh's thread
                with self._lock:
                    self.rejected["unreadable"] += 1
                return
            self._on_bytes(k, channel, data)

        for k in keys:
            self._subscribers.append(self.session.declare_subscriber(k, on_sample))

    def publisher(self, key_expr: str, channel: Channel) -> Any:
        """The (cached) publisher of ``key_expr`` with its channel's QoS."""
        pub = self._publishers.get(key_expr)
        if pub is None:
            z = self._zenoh
            cc, prio = QOS[channel]
            pub = self.session.declare_publisher(key_expr, congestion_control=getattr(z.CongestionControl, cc),
                                                 priority=getattr(z.Priority, prio), express=True,
                                                 reliability=z.Reliability.RELIABLE)
            self._publishers[key_expr] = pub
        return pub

    def _transmit(self, key_expr: str, channel: Channel, data: bytes) -> None:
        if self._closed:
            raise RuntimeError("bridge is closed")
        self.publisher(key_expr, channel).put(data)

    # ------------------------------------------------------------------------------- liveliness
    def declare_alive(self, name: str) -> bool:
        """Declare the liveliness token ``penalty/alive/<name>``: it exists while this session does, so peers
        see it vanish when this process dies, however it dies. Returns False (and logs) where the session
        refuses it (an access-control file that does not allow liveliness tokens)."""
        try:
            self._tokens.append(self.session.liveliness().declare_token(f"{ALIVE}/{name}"))
            return True
        except Exception as exc:  # zenoh.ZError
            log.warning("cannot declare liveliness token %s/%s: %s", ALIVE, name, exc)
            return False

    def alive(self, timeout_s: float = 1.0) -> set[str]:
        """Names of the liveliness tokens under ``penalty/alive/`` that are declared now (this session's too)."""
        names = set()
        for reply in self.session.liveliness().get(f"{ALIVE}/*", timeout=timeout_s):
            if reply.ok is not None:
                names.add(str(reply.ok.key_expr).rsplit("/", 1)[-1])
        return names

    def watch_alive(self, callback: Callable[[str, bool], None]) -> None:
        """Call ``callback(name, alive)`` for every token under ``penalty/alive/`` now and whenever one
        appears (True) or disappears (False)."""
        put = self._zenoh.SampleKind.PUT

        def on_sample(sample: Any) -> None:
            try:
                callback(str(sample.key_expr).rsplit("/", 1)[-1], sample.kind == put)
            except Exception:  # never raise into Zenoh's thread
                log.exception("liveliness callback failed")

        self._subscribers.append(self.session.liveliness().declare_subscriber(f"{ALIVE}/*", on_sample, history=True))

    def peers(self) -> list[str]:
        """Zenoh ids of the peers this session is connected to."""
        return [str(z) for z in self.session.info.peers_zid()]

    def wait_for_peers(self, timeout_s: float, count: int = 1) -> bool:
        """Block until at least ``count`` peers are connected or ``timeout_s`` passes."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if len(self.peers()) >= count:
                return True
            time.sleep(0.02)
        return len(self.peers()) >= count

    def has_subscriber(self, robot: str, channel: Channel) -> bool:
        """Some remote subscriber matches ``channel`` of ``robot`` now."""
        return bool(self.publisher(key(robot, channel), channel).matching_status.matching)

    def wait_for_subscriber(self, robot: str, channel: Channel, timeout_s: float) -> bool:
        """Block until a remote subscriber matches ``channel`` of ``robot`` (so the next put is not lost)."""
        pub = self.publisher(key(robot, channel), channel)
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if pub.matching_status.matching:
                return True
            time.sleep(0.02)
        return bool(pub.matching_status.matching)

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        for ent in [*self._tokens, *self._subscribers, *self._publishers.values()]:
            try:
                ent.undeclare()
            except Exception:  # already gone with the session
                pass
        self.session.close()


__all__ = ["ALIVE", "Bridge", "Callback", "Delivery", "LocalBridge", "LocalBus", "PREFIX", "QOS", "SEQ_MEMORY", "TARGETS",
           "ZenohBridge", "key"]
