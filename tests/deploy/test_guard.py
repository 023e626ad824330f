"""The robot-side guard: watchdog on robot time → latched damping, re-arming, persisted e-stop, separation
zone, state checks, and clamps on what reaches the motors."""

from __future__ import annotations

import numpy as np
import pytest

from deploy import estop as estop_cli
from deploy.estop import EStopStore
from deploy.guard import WATCHDOG_PERIODS, RobotGuard, SeparationZone
from deploy.joints import JointFacts
from deploy.messages import JointCommand, Reason, StateFlag

pytestmark = pytest.mark.timeout(60)
DT = 0.02
FAR = np.array([7.5, 0.0, 0.3])


def _guard(tmp_path, separation=None) -> RobotGuard:
    return RobotGuard(JointFacts.for_robot("go2"), DT, EStopStore(tmp_path), separation)


def _cmd(g: RobotGuard, q: np.ndarray | None = None) -> JointCommand:
    f = g.facts
    return JointCommand(q=f.stand.copy() if q is None else q, dq=np.zeros(12), kp=f.kp.copy(), kd=f.kd.copy(),
                        tau=np.zeros(12))


def _out(g: RobotGuard, t: float):
    return g.output(t, q=g.facts.stand, dq=np.zeros(12), base=np.zeros(3), other_base=FAR)


def test_starts_disarmed_in_damping(tmp_path):
    g = _guard(tmp_path)
    g.offer(_cmd(g), 0.0)
    out = _out(g, 0.0)
    assert out.flags & StateFlag.DAMPING and out.reason == Reason.NOT_ARMED
    assert np.all(out.command.kp == 0) and np.all(out.command.kd > 0) and np.all(out.command.tau == 0)


def test_damping_within_two_control_periods_of_the_last_fresh_command(tmp_path):
    g = _guard(tmp_path)
    assert g.arm(0.0) is None
    t = 0.0
    for _ in range(10):
        g.offer(_cmd(g), t)
        assert _out(g, t).flags & StateFlag.ARMED
        t += DT
    last_fresh = t - DT
    assert _out(g, t).flags & StateFlag.ARMED                     # one period without: holds the last one
    out = _out(g, t + DT)                                          # two periods without: damping
    assert out.flags & StateFlag.DAMPING and out.reason == Reason.WATCHDOG and g.trips == 1
    assert (t + DT) - last_fresh == pytest.approx(2 * DT)
    g.offer(_cmd(g), t + 2 * DT)                                   # the runner comes back …
    assert _out(g, t + 2 * DT).flags & StateFlag.DAMPING           # … but damping is latched
    assert g.arm(t + 2 * DT) is None
    g.offer(_cmd(g), t + 3 * DT)
    assert _out(g, t + 3 * DT).flags & StateFlag.ARMED
    assert WATCHDOG_PERIODS == 2


def test_a_frozen_repeating_command_does_not_feed_the_watchdog(tmp_path):
    g = _guard(tmp_path)
    g.arm(0.0)
    frozen = _cmd(g)
    g.offer(frozen, 0.0)
    assert _out(g, 0.0).flags & StateFlag.ARMED
    for _ in (1, 2):                                               # same answer re-sent: same ref_stamp
        assert not g.offer(frozen, 0.0)
    assert _out(g, DT).flags & StateFlag.ARMED
    assert _out(g, 2 * DT).flags & StateFlag.DAMPING and g.stale_offers == 2


def test_estop_persists_across_restart_and_blocks_arming(tmp_path):
    g = _guard(tmp_path)
    g.arm(0.0)
    g.offer(_cmd(g), 0.0)
    g.estop.engage("test")
    out = _out(g, 0.0)
    assert out.reason == Reason.ESTOP and out.flags & StateFlag.ESTOP and out.flags & StateFlag.DAMPING
    restarted = _guard(tmp_path)                                   # a new process, same state dir
    assert restarted.estop.engaged and "e-stop engaged" in restarted.arm(0.0)
    assert estop_cli.main(["status", "--state-dir", str(tmp_path)]) == 0
    assert estop_cli.main(["release", "--state-dir", str(tmp_path)]) == 0
    assert _guard(tmp_path).arm(0.0) is None
    (tmp_path / "estop.json").write_text("{garbled")               # unreadable counts as engaged
    assert EStopStore(tmp_path).engaged


def test_separation_zone_and_unknown_other_robot(tmp_path):
    g = _guard(tmp_path, SeparationZone(1.0))
    g.arm(0.0)
    g.offer(_cmd(g), 0.0)
    ok = g.output(0.0, q=g.facts.stand, dq=np.zeros(12), base=np.zeros(3), other_base=np.array([1.2, 0.0, 0.0]))
    assert ok.flags & StateFlag.ARMED
    g.offer(_cmd(g), DT)
    near = g.output(DT, q=g.facts.stand, dq=np.zeros(12), base=np.zeros(3), other_base=np.array([0.6, 0.5, 0.0]))
    assert near.reason == Reason.SEPARATION and near.flags & StateFlag.DAMPING
    g.arm(2 * DT)
    g.offer(_cmd(g), 2 * DT)
    assert g.output(2 * DT, q=g.facts.stand, dq=np.zeros(12), base=np.zeros(3), other_base=None).reason \
        == Reason.SEPARATION


def test_broken_state_damps(tmp_path):
    g = _guard(tmp_path)
    g.arm(0.0)
    g.offer(_cmd(g), 0.0)
    q = g.facts.stand.copy()
    q[2] = np.nan
    assert g.output(0.0, q=q, dq=np.zeros(12), base=np.zeros(3), other_base=FAR).reason == Reason.BAD_STATE


def test_nan_and_out_of_range_commands_never_reach_the_motors(tmp_path):
    g = _guard(tmp_path)
    g.arm(0.0)
    rng = np.random.default_rng(1)
    for k in range(50):
        wild = rng.choice([np.nan, np.inf, 1e6, -1e6, 0.3], size=(5, 12))
        g.offer(JointCommand(q=wild[0], dq=wild[1], kp=wild[2], kd=wild[3], tau=wild[4]), k * DT)
        out = _out(g, k * DT).command
        f = g.facts
        assert np.all(np.isfinite(out.values()))
        assert np.all((out.q >= f.lower) & (out.q <= f.upper)) and np.all(np.abs(out.tau) <= f.torque)


# ---- what mutation testing left unchecked (docs/MUTATION.md)
def test_separation_is_measured_between_the_bases_in_the_plane():
    z = SeparationZone(1.0)
    assert z.violated(np.array([3.0, 2.0, 0.3]), np.array([3.5, 2.0, 0.3]))         # 0.5 m apart, far from 0
    assert not z.violated(np.array([3.0, 2.0, 0.3]), np.array([4.5, 2.0, 0.3]))
    assert not z.violated(np.array([0.0, 0.0, 0.0]), np.array([1.0, 0.0, 5.0]))     # exactly 1 m: allowed
    assert z.violated(np.array([0.0, 0.0, 0.0]), np.array([1.0 - 1e-9, 0.0, 0.0]))
    assert SeparationZone().min_distance_m == 1.0
    with pytest.raises(AttributeError):
        z.min_distance_m = 0.0  # type: ignore[misc]


@pytest.mark.parametrize("dt", [0.0, -0.02, float("inf"), float("nan")])
def test_control_period_must_be_positive_and_finite(tmp_path, dt):
    with pytest.raises(ValueError, match=r"^control_dt must be > 0"):
        RobotGuard(JointFacts.for_robot("go2"), dt, EStopStore(tmp_path))


def test_state_check_margins_are_half_a_radian_and_three_times_the_speed(tmp_path):
    g = _guard(tmp_path)
    f = g.facts
    for q_off, dq_factor, ok in ((0.45, 0.0, True), (0.55, 0.0, False), (0.0, 2.9, True), (0.0, 3.1, False)):
        q = f.stand.copy()
        q[0] = f.upper[0] + q_off
        dq = np.zeros(12)
        dq[1] = dq_factor * f.velocity[1]
        assert g.state_ok(q, dq) is ok, (q_off, dq_factor)


def test_armed_before_any_command_damps_without_error_and_counters_start_at_zero(tmp_path):
    g = _guard(tmp_path)
    assert (g.clamped, g.trips, g.stale_offers, g.last_fresh_time) == (0, 0, 0, -np.inf)
    g.arm(0.0)
    out = _out(g, 0.0)
    assert out.flags & StateFlag.DAMPING and out.reason == Reason.NONE and np.all(out.command.kp == 0)
