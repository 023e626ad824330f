"""The wire codec and the Bridge's receive path: round trips, strict rejection, counting, the latching e-stop."""

from __future__ import annotations

import struct

import numpy as np
import pytest

from deploy.bridge import (
    BODY_CHANNELS,
    FLAG_SAFE,
    FLAG_WATCHDOG,
    HEADER_SIZE,
    KIND,
    MAGIC,
    MAX_VALUES,
    RUNNER_CHANNELS,
    STAND,
    STATE_WATCHDOG,
    Channel,
    Command,
    DecodeError,
    Heartbeat,
    LocalBridge,
    LocalBus,
    decode,
    encode,
)

OBS = KIND[Channel.OBS]


def _msg(values=(1.0, 2.0, 3.0), **kw) -> bytes:
    return encode(kw.pop("kind", OBS), values, seq=kw.pop("seq", 1), stamp=kw.pop("stamp", 12.5),
                  sender=kw.pop("sender", 7))


def test_round_trip():
    data = _msg([0.5, -1.25, 3e8], seq=42)
    assert len(data) == HEADER_SIZE + 12 and HEADER_SIZE == 28 and data[:4] == MAGIC
    msg = decode(data, OBS)
    assert (msg.kind, msg.sender, msg.seq, msg.stamp) == (OBS, 7, 42, 12.5)
    assert msg.values.dtype == np.float32
    np.testing.assert_array_equal(msg.values, np.float32([0.5, -1.25, 3e8]))
    assert decode(_msg([])).values.shape == (0,)


def _patch(data: bytes, offset: int, fmt: str, value) -> bytes:
    b = bytearray(data)
    struct.pack_into(fmt, b, offset, value)
    return bytes(b)


@pytest.mark.parametrize("data, reason", [
    (b"", "short"),
    (b"PLK1" + b"\x00" * 10, "short"),
    (b"XXXX" + _msg()[4:], "bad_magic"),
    (_patch(_msg(), 4, "<B", 9), "bad_version"),
    (_patch(_msg(), 5, "<B", 77), "bad_kind"),
    (_msg() + b"\x00", "bad_length"),
    (_msg()[:-1], "bad_length"),
    (_patch(_msg(), 6, "<H", 4), "bad_length"),
    (_patch(_msg(), 6, "<H", MAX_VALUES + 1), "too_long"),
    (_patch(_msg(), HEADER_SIZE, "<f", float("nan")), "nan"),
    (_patch(_msg(), HEADER_SIZE + 4, "<f", float("inf")), "nan"),
    (_patch(_msg(), 20, "<d", float("nan")), "nan"),
    (_msg(kind=KIND[Channel.CMD]), "wrong_kind"),
    ("a string", "bad_type"),
])
def test_rejects_malformed(data, reason):
    with pytest.raises(DecodeError) as info:
        decode(data, OBS)
    assert info.value.reason == reason


def test_encode_refuses_what_decode_would_reject():
    with pytest.raises(ValueError):
        encode(OBS, [np.nan], seq=1, stamp=0.0, sender=1)
    with pytest.raises(ValueError):
        encode(OBS, np.zeros(MAX_VALUES + 1), seq=1, stamp=0.0, sender=1)


def test_command_and_heartbeat_payloads():
    cmd = Command(action=2, flags=0, confidence=0.75)
    back = Command.from_message(decode(encode(KIND[Channel.CMD], cmd.payload(), seq=3, stamp=1.0, sender=1)))
    assert (back.action, back.flags, back.confidence, back.seq) == (2, 0, 0.75, 3)
    stand = Command(action=STAND, flags=FLAG_SAFE | FLAG_WATCHDOG)
    assert Command.from_message(decode(encode(2, stand.payload(), seq=1, stamp=0.0, sender=1))).safe
    for bad in ([1.5, 0, 1], [0, 300, 1], [0, 0, 2.0], [-2, 0, 1], [1, 0]):
        with pytest.raises(DecodeError, match="bad_command"):
            Command.from_message(decode(encode(2, bad, seq=1, stamp=0.0, sender=1)))
    hb = Heartbeat(uptime_s=1.5, state=STATE_WATCHDOG, frames=10, rejected=2, commands=15, watchdog_trips=1)
    back_hb = Heartbeat.from_message(decode(encode(3, hb.payload(), seq=1, stamp=0.0, sender=1)))
    assert (back_hb.state, back_hb.frames, back_hb.watchdog_trips) == (STATE_WATCHDOG, 10, 1)
    with pytest.raises(DecodeError, match="bad_heartbeat"):
        Heartbeat.from_message(decode(encode(3, [0, 9, 0, 0, 0, 0], seq=1, stamp=0.0, sender=1)))


@pytest.fixture
def pair():
    bus = LocalBus()
    runner = LocalBridge(bus, "go2", RUNNER_CHANNELS, frame_dim=3)
    body = LocalBridge(bus, "go2", BODY_CHANNELS)
    yield runner, body
    runner.close()
    body.close()


def test_local_bridge_delivers_and_counts_rejections(pair):
    runner, body = pair
    body.send_frame([1.0, 2.0, 3.0])
    body.send_frame([4.0, 5.0, 6.0])
    frames = runner.poll_frames()
    assert [f.seq for f in frames] == [1, 2] and frames[1].values.tolist() == [4.0, 5.0, 6.0]
    assert runner.poll_frames() == []
    runner.send_command(Command(action=1, confidence=0.5))
    assert [c.action for c in body.poll_commands()] == [1]
    # garbage of every kind is counted, never raised, never delivered
    for data in (b"junk", _msg([1.0, 2.0]), _msg([1.0, 2.0, 3.0], seq=5, sender=9) + b"x",
                 _patch(_msg(), HEADER_SIZE, "<f", float("nan"))):
        runner.inject(Channel.OBS, data)
    runner.inject(Channel.OBS, _msg(sender=9, seq=5))
    runner.inject(Channel.OBS, _msg(sender=9, seq=5))           # duplicate
    runner.inject(Channel.OBS, _msg(sender=9, seq=4))           # out of order
    runner.inject(Channel.OBS, _msg(sender=10, seq=1))          # another sender starts its own sequence
    assert [f.sender for f in runner.poll_frames()] == [9, 10]
    assert dict(runner.rejected) == {"short": 1, "wrong_dim": 1, "bad_length": 1, "nan": 1, "stale": 2}
    assert runner.rejected_total == 6
    with pytest.raises(ValueError, match="expects 3"):
        runner.send_frame([1.0])


def test_estop_latches_even_when_garbled(pair):
    runner, body = pair
    assert not runner.estop_engaged
    runner.inject(Channel.ESTOP, b"\xff\x00")
    assert runner.estop_engaged and runner.rejected["short"] == 1
    bus = LocalBus()
    r2, b2 = LocalBridge(bus, "g1", RUNNER_CHANNELS), LocalBridge(bus, "g1", BODY_CHANNELS)
    b2.send_estop()
    assert r2.estop_engaged and r2.rejected_total == 0
    r2.close()
    b2.close()


def test_key_expressions_and_robot_isolation():
    bus = LocalBus()
    g1_runner = LocalBridge(bus, "g1", RUNNER_CHANNELS)
    go2_body = LocalBridge(bus, "go2", BODY_CHANNELS)
    assert g1_runner.key(Channel.OBS) == "penalty/g1/obs" and go2_body.key(Channel.CMD) == "penalty/go2/cmd"
    go2_body.send_frame([1.0])                # nobody listens to go2 frames
    assert g1_runner.poll_frames() == []
    with pytest.raises(ValueError):
        LocalBridge(bus, "h1", RUNNER_CHANNELS)
