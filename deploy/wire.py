"""The deploy wire format: one fixed header and float64 values, decoded strictly.

Header (little endian, :data:`HEADER_SIZE` = 52 bytes)::

    magic b"PLK2" | version u8 | kind u8 | flags u16 | sender u32 | seq u64 | stamp f64
    | ref_seq u64 | ref_stamp f64 | episode u32 | count u32

followed by ``count`` float64 values. ``seq`` counts the sender's messages on one channel; ``stamp`` is the
sender's clock (robot time for robot-side messages); ``ref_seq`` / ``ref_stamp`` name the message this one
answers (a command carries the observation frame or robot state it was computed from), so that a receiver
judges staleness on the sender's sequence and time, not on arrival. Values are float64 so that robot states
and joint commands cross the wire exactly.

:func:`decode` rejects, with a short reason (:class:`DecodeError`), anything but a well-formed message of
the expected kind: wrong magic, version or kind, a count over :data:`MAX_VALUES` or a length that does not
match it, a non-finite stamp or value.

Calling loop (inside :class:`deploy.bridge.Bridge`)::

    data = encode(Kind.STATE, values, seq=n, stamp=t, sender=me, ref_seq=k)    # raises on NaN
    msg = decode(data, expected=Kind.STATE)                                    # DecodeError(reason)
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass
from enum import IntEnum

import numpy as np

MAGIC = b"PLK2"
VERSION = 2
HEADER = struct.Struct("<4sBBHIQdQdII")
HEADER_SIZE = HEADER.size
#: Most values one message may carry.
MAX_VALUES = 4096


class Kind(IntEnum):
    """The message kind byte (one per channel)."""

    OBS = 1
    CMD = 2
    HEARTBEAT = 3
    ESTOP = 4
    STATE = 5
    JOINT_CMD = 6
    ARM = 7
    STATUS = 8


class DecodeError(ValueError):
    """A message that must be dropped; ``reason`` is a short counter key (``bad_magic``, ``nan`` …)."""

    def __init__(self, reason: str, detail: str) -> None:
        super().__init__(f"{reason}: {detail}")
        self.reason = reason


@dataclass(frozen=True)
class Message:
    """A decoded message: header fields and the float64 payload."""

    kind: Kind
    flags: int
    sender: int
    seq: int
    stamp: float
    ref_seq: int
    ref_stamp: float
    episode: int
    values: np.ndarray


def encode(kind: Kind, values: np.ndarray | list[float], *, seq: int, stamp: float, sender: int, flags: int = 0,
           ref_seq: int = 0, ref_stamp: float = 0.0, episode: int = 0) -> bytes:
    """Header + float64 payload; ``ValueError`` for anything the decoder would reject."""
    arr = np.ascontiguousarray(values, dtype="<f8").reshape(-1)
    if arr.size > MAX_VALUES:
        raise ValueError(f"a message carries at most {MAX_VALUES} values, got {arr.size}")
    if not (np.all(np.isfinite(arr)) and math.isfinite(stamp) and math.isfinite(ref_stamp)):
        raise ValueError("message values and stamps must be finite")
    return HEADER.pack(MAGIC, VERSION, int(kind), flags & 0xFFFF, sender & 0xFFFFFFFF, seq, stamp, ref_seq,
                       ref_stamp, episode & 0xFFFFFFFF, arr.size) + arr.tobytes()


def decode(data: bytes | bytearray | memoryview, expected: Kind | None = None) -> Message:
    """Strictly decode one message (see the module docstring)."""
    if not isinstance(data, (bytes, bytearray, memoryview)):
        raise DecodeError("bad_type", f"payload is {type(data).__name__}, not bytes")
    data = bytes(data)
    if len(data) < HEADER_SIZE:
        raise DecodeError("short", f"{len(data)} bytes is shorter than the {HEADER_SIZE}-byte header")
    magic, version, kind, flags, sender, seq, stamp, ref_seq, ref_stamp, episode, count = HEADER.unpack_from(data)
    if magic != MAGIC:
        raise DecodeError("bad_magic", f"magic {magic!r} is not {MAGIC!r}")
    if version != VERSION:
        raise DecodeError("bad_version", f"version {version} is not {VERSION}")
    if kind not in Kind._value2member_map_:
        raise DecodeError("bad_kind", f"unknown message kind {kind}")
    if expected is not None and kind != expected:
        raise DecodeError("wrong_kind", f"message kind {kind} on a channel of kind {int(expected)}")
    if count > MAX_VALUES:
        raise DecodeError("too_long", f"{count} values is more than {MAX_VALUES}")
    if len(data) != HEADER_SIZE + 8 * count:
        raise DecodeError("bad_length", f"{len(data)} bytes for {count} values (expected {HEADER_SIZE + 8 * count})")
    if not (math.isfinite(stamp) and math.isfinite(ref_stamp)):
        raise DecodeError("nan", "non-finite timestamp")
    values = np.frombuffer(data, dtype="<f8", count=count, offset=HEADER_SIZE).astype(np.float64)
    if not np.all(np.isfinite(values)):
        raise DecodeError("nan", "non-finite value in payload")
    return Message(kind=Kind(kind), flags=flags, sender=sender, seq=seq, stamp=stamp, ref_seq=ref_seq,
                   ref_stamp=ref_stamp, episode=episode, values=values)


__all__ = ["DecodeError", "HEADER_SIZE", "Kind", "MAGIC", "MAX_VALUES", "Message", "VERSION", "decode", "encode"]
