"""The wire format and the bridge's receive checks: strict decoding, replays, the latching e-stop."""

from __future__ import annotations

import struct

import numpy as np
import pytest

from deploy.bridge import SEQ_MEMORY, LocalBridge, LocalBus
from deploy.messages import Channel, Command, CommandFlag, Heartbeat, JointCommand, RobotState, StateFlag
from deploy.wire import HEADER, HEADER_SIZE, MAGIC, VERSION, DecodeError, Kind, decode, encode

pytestmark = pytest.mark.timeout(60)


def test_round_trip_keeps_float64_and_reference_fields():
    values = np.array([np.pi, -1e-300, 123456789.123456789])
    data = encode(Kind.STATE, values, seq=7, stamp=1.25, sender=0xDEADBEEF, flags=5, ref_seq=3, ref_stamp=0.5,
                  episode=9)
    assert len(data) == HEADER_SIZE + 8 * 3
    msg = decode(data, Kind.STATE)
    assert (msg.seq, msg.stamp, msg.sender, msg.flags, msg.ref_seq, msg.ref_stamp, msg.episode) == \
        (7, 1.25, 0xDEADBEEF, 5, 3, 0.5, 9)
    np.testing.assert_array_equal(msg.values, values)           # bit-exact, not float32


def _header(**over):
    fields = dict(magic=MAGIC, version=VERSION, kind=int(Kind.OBS), flags=0, sender=1, seq=1, stamp=0.0, ref_seq=0,
                  ref_stamp=0.0, episode=0, count=1)
    fields.update(over)
    return HEADER.pack(*fields.values())


@pytest.mark.parametrize("data, reason", [
    (b"", "short"),
    (_header(magic=b"XXXX") + bytes(8), "bad_magic"),
    (_header(version=1) + bytes(8), "bad_version"),
    (_header(kind=99) + bytes(8), "bad_kind"),
    (_header(kind=int(Kind.CMD)) + bytes(8), "wrong_kind"),
    (_header(count=5000), "too_long"),
    (_header(count=2) + bytes(8), "bad_length"),
    (_header(stamp=float("nan")) + bytes(8), "nan"),
    (_header() + struct.pack("<d", float("inf")), "nan"),
])
def test_rejects_malformed(data, reason):
    with pytest.raises(DecodeError) as info:
        decode(data, Kind.OBS)
    assert info.value.reason == reason


def test_encode_refuses_what_decode_would_reject():
    with pytest.raises(ValueError):
        encode(Kind.OBS, [float("nan")], seq=1, stamp=0.0, sender=1)
    with pytest.raises(ValueError):
        encode(Kind.OBS, np.zeros(5000), seq=1, stamp=0.0, sender=1)


def test_typed_payloads():
    cmd = Command(action=2, flags=CommandFlag.HELD, confidence=0.5)
    msg = decode(encode(Kind.CMD, cmd.values(), seq=1, stamp=0.0, sender=1, flags=int(cmd.flags)), Kind.CMD)
    assert Command.from_message(msg) == cmd
    for bad in ([1.5, 0.5], [-2.0, 0.5], [1.0, 1.5]):
        with pytest.raises(DecodeError, match="bad_command"):
            Command.from_message(decode(encode(Kind.CMD, bad, seq=1, stamp=0.0, sender=1), Kind.CMD))
    n = 12
    jc = JointCommand(q=np.arange(n) * 0.1, dq=np.ones(n), kp=np.full(n, 80.0), kd=np.full(n, 2.0), tau=np.zeros(n),
)
    back = JointCommand.from_values(jc.values(), n)
    for f in ("q", "dq", "kp", "kd", "tau"):
        np.testing.assert_array_equal(getattr(back, f), getattr(jc, f))
    with pytest.raises(DecodeError):
        JointCommand.from_values(jc.values()[:-1], n)
    st = RobotState(base_qpos=np.arange(7.0), q=np.ones(n), base_qvel=np.zeros(6), dq=np.zeros(n), tau=np.zeros(n),
                    ball_qpos=np.arange(7.0), ball_qvel=np.zeros(6), other_base=np.array([7.5, 0.0, 0.3]))
    msg = decode(encode(Kind.STATE, st.values(), seq=4, stamp=0.08, sender=1, flags=int(StateFlag.ARMED),
                        ref_seq=2, episode=3), Kind.STATE)
    back_st = RobotState.from_message(msg, n)
    assert (back_st.seq, back_st.stamp, back_st.frame_seq, back_st.episode, back_st.flags) == \
        (4, 0.08, 2, 3, StateFlag.ARMED)
    np.testing.assert_array_equal(back_st.other_base, st.other_base)
    hb = Heartbeat(1.0, 1, 2, 3, 4, 5, 6)
    assert Heartbeat.from_message(decode(encode(Kind.HEARTBEAT, hb.values(), seq=1, stamp=0, sender=1))) == hb


@pytest.fixture
def pair():
    bus = LocalBus()
    rx, tx = LocalBridge(bus), LocalBridge(bus)
    rx.subscribe("go2", Channel.OBS)
    yield rx, tx
    rx.close()
    tx.close()


def test_local_bridge_delivers_and_counts_rejections(pair):
    rx, tx = pair
    tx.send("go2", Channel.OBS, [1.0, 2.0], stamp=0.1)
    tx.send("g1", Channel.OBS, [3.0])                    # another robot's key: not subscribed
    rx.deliver("penalty/go2/obs", Channel.OBS, b"garbage")
    got = rx.poll("go2", Channel.OBS)
    assert [d.msg.values.tolist() for d in got] == [[1.0, 2.0]] and got[0].msg.stamp == 0.1
    assert rx.rejected["short"] == 1


def test_replays_are_dropped_even_among_many_senders(pair):
    """The per (key, sender) sequence memory holds at least 64 senders (breakage: memory cut)."""
    rx, _ = pair
    others = 63
    first = [encode(Kind.OBS, [float(i)], seq=i, stamp=0.0, sender=1) for i in (1, 2, 3)]
    for data in first:
        rx.deliver("penalty/go2/obs", Channel.OBS, data)
    for sender in range(2, others + 2):                  # 63 other senders, one message each
        rx.deliver("penalty/go2/obs", Channel.OBS, encode(Kind.OBS, [0.0], seq=1, stamp=0.0, sender=sender))
    rx.deliver("penalty/go2/obs", Channel.OBS, first[1])  # sender 1's seq 2 again
    assert rx.rejected["stale"] == 1
    assert len(rx.poll("go2", Channel.OBS)) == 3 + others
    assert SEQ_MEMORY >= 64


def test_estop_latches_even_when_garbled_and_on_the_all_key():
    bus = LocalBus()
    rx, tx = LocalBridge(bus), LocalBridge(bus)
    rx.subscribe("go2", Channel.ESTOP)
    rx.subscribe("go2", Channel.ESTOP)
    assert not rx.estop_engaged
    tx.send("g1", Channel.ESTOP, [1.0])                   # the other robot's e-stop
    assert not rx.estop_engaged
    rx.deliver("penalty/go2/estop", Channel.ESTOP, b"\x00")
    assert rx.estop_engaged and rx.rejected["short"] == 1
    rx2 = LocalBridge(bus)
    rx2.subscribe("go2", Channel.ESTOP)
    tx.send_estop("all")
    assert rx2.estop_engaged
