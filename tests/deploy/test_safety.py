"""Safety layer: watchdog, gate precedence, change-rate limit, validation, joint-target clamps."""

from __future__ import annotations

import types

import numpy as np
import pytest

from deploy.bridge import FLAG_ESTOP, FLAG_HELD, FLAG_INVALID, FLAG_SAFE, FLAG_WATCHDOG, STAND
from deploy.safety import (
    ChangeRateLimiter,
    JointLimits,
    RobotFactsError,
    SafetyConfig,
    SafetyGate,
    Watchdog,
    validate_action,
)


def test_watchdog_expiry_and_trip_count():
    wd = Watchdog(0.3)
    assert wd.expired(0.0) and wd.trips == 0          # nothing seen yet: expired, not a trip
    wd.feed(1.0)
    assert not wd.expired(1.2)
    assert wd.expired(1.31) and wd.trips == 1
    assert wd.expired(2.0) and wd.trips == 1           # still the same trip
    wd.feed(2.1)
    wd.feed(2.05)                                      # an older stamp never moves it back
    assert not wd.expired(2.35) and wd.last_feed == 2.1
    assert wd.expired(2.5) and wd.trips == 2


def test_gate_precedence():
    gate = SafetyGate(3, safe_action=0, config=SafetyConfig(watchdog_ms=200))
    cmd = gate.decide(0.0, 2, 0.9)
    assert cmd.action == 0 and cmd.flags == FLAG_SAFE | FLAG_WATCHDOG     # no frame yet
    gate.observe(0.0)
    assert gate.decide(0.1, 2, 0.9).action == 2
    assert gate.decide(0.1, 2, 0.9, estop=True).flags == FLAG_SAFE | FLAG_ESTOP
    for bad in (3, -1, 1.0, True, None, np.float64(1)):
        assert gate.decide(0.1, bad).flags == FLAG_SAFE | FLAG_INVALID
    assert gate.decide(0.1, 1, float("nan")).flags == FLAG_SAFE | FLAG_INVALID
    assert gate.invalid == 7
    assert gate.decide(0.25, 1).flags == FLAG_SAFE | FLAG_WATCHDOG
    assert gate.decide(0.25, 1, estop=True).flags == FLAG_SAFE | FLAG_ESTOP   # e-stop wins over the watchdog


def test_shooter_safe_command_is_stand():
    gate = SafetyGate(2, safe_action=None)
    cmd = gate.decide(0.0, 1)
    assert cmd.action == STAND and cmd.safe


def test_change_rate_limit():
    gate = SafetyGate(3, safe_action=0, config=SafetyConfig(watchdog_ms=10_000, min_change_interval_s=0.5))
    gate.observe(0.0)
    assert gate.decide(0.0, 1).action == 1
    held = gate.decide(0.2, 2)
    assert (held.action, held.flags) == (1, FLAG_HELD) and gate.held == 1
    assert gate.decide(0.3, 1).flags == 0                       # no change: not held
    assert gate.decide(0.5, 2).action == 2                      # interval passed
    assert gate.decide(0.6, 0, estop=True).safe                 # safe commands are never held
    lim = ChangeRateLimiter(0.0)
    assert [lim.filter(t, a)[0] for t, a in ((0, 1), (0, 2), (0, 1))] == [1, 2, 1]


def test_validate_action():
    assert validate_action(np.int64(2), 3) == 2
    for bad in (3, -1, 2.0, True, "1", None):
        with pytest.raises(ValueError):
            validate_action(bad, 3)
    with pytest.raises(ValueError):
        SafetyConfig(watchdog_ms=0)
    with pytest.raises(ValueError):
        SafetyGate(3, safe_action=5)


@pytest.mark.parametrize("robot", ["g1", "go2"])
def test_joint_limits_from_robot_constants(robot):
    module = pytest.importorskip(f"swbc.robots.{robot}")
    lim = JointLimits.for_robot(robot)
    n = len(module.JOINTS)
    assert lim.num_joints == n and lim.lower.shape == (n,) and np.all(lim.lower < lim.upper)
    np.testing.assert_allclose(lim.velocity, module.VELOCITY_LIMITS)
    stand = np.asarray(module.STAND_QPOS)
    out, changed = lim.clamp(stand)
    np.testing.assert_array_equal(out, stand)
    assert changed == 0
    wild = stand + 100.0
    wild[0] = np.nan
    out, changed = lim.clamp(wild)
    assert changed == n and out[0] == stand[0] and np.all(out <= lim.upper) and np.all(out >= lim.lower)
    out, _ = lim.clamp(stand + 1.0, previous=stand, dt=0.002)
    np.testing.assert_allclose(out, np.minimum(np.minimum(stand + lim.velocity * 0.002, stand + 1.0), lim.upper))
    ramp = np.arange(n, dtype=float)
    np.testing.assert_array_equal(lim.from_hardware(lim.to_hardware(ramp)), ramp)


def test_go2_hardware_order():
    go2 = pytest.importorskip("swbc.robots.go2")
    lim = JointLimits.for_robot("go2")
    hw = lim.to_hardware(np.arange(12))
    assert [go2.ACTUATORS[i] for i in hw] == list(go2.HW_MOTOR_ORDER)


def test_joint_limits_adapts_to_other_names_and_reports_missing_facts():
    mod = types.ModuleType("fake_robot")
    mod.JOINTS = ("a", "b", "c")
    mod.JOINT_LOWER, mod.JOINT_UPPER = (-1.0, -2.0, 0.0), (1.0, 2.0, 3.0)
    mod.HW_MOTOR_ORDER = ("c", "a", "b")
    lim = JointLimits.from_module("go2", mod)
    assert np.all(np.isinf(lim.velocity)) and lim.stand is None
    assert lim.to_hardware(np.array([10, 20, 30])).tolist() == [30, 10, 20]
    out, changed = lim.clamp(np.array([np.nan, 5.0, -1.0]))
    assert out.tolist() == [0.0, 2.0, 0.0] and changed == 3       # NaN → range midpoint without a stand pose
    del mod.JOINT_LOWER
    with pytest.raises(RobotFactsError, match="no joint ranges"):
        JointLimits.from_module("go2", mod)
    with pytest.raises(RobotFactsError, match="no JOINTS"):
        JointLimits.from_module("go2", types.ModuleType("empty"))
    mod.JOINT_RANGES = ((0.0, 1.0), (0.0, 1.0), (0.0, 1.0))
    mod.HW_MOTOR_ORDER = ("a", "a", "b")
    with pytest.raises(RobotFactsError, match="permutation"):
        JointLimits.from_module("go2", mod)
    with pytest.raises(RobotFactsError, match="unknown robot"):
        JointLimits.for_robot("h1")
