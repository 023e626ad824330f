"""The runner's strategic safety: frame range checks, the watchdog on robot time, rate limits, the gate,
and the decider's history (reset on a gap and on a new episode)."""

from __future__ import annotations

import numpy as np
import pytest

from deploy.decider import Decider, HistoryWindow
from deploy.keys import load_public_key
from deploy.messages import STAND, CommandFlag
from deploy.policy_runtime import MlpPolicy
from deploy.safety import ChangeRateLimiter, FrameWatchdog, SafetyConfig, SafetyGate, check_frame
from deploy.verify import load_bundle

pytestmark = pytest.mark.timeout(60)


@pytest.fixture
def policy(make_bundle, keys) -> MlpPolicy:
    return MlpPolicy(load_bundle(make_bundle(), load_public_key(keys.public)))


def test_frames_outside_their_column_ranges_are_refused(policy):
    obs = policy.manifest.obs
    ok = np.zeros(obs.frame_dim)
    assert check_frame(ok, obs) is None
    for bad, reason in ((np.full(obs.frame_dim, 1e30), "range"), (np.r_[ok[:-1], np.nan], "nan"),
                        (np.zeros(obs.frame_dim + 1), "wrong_dim")):
        assert check_frame(bad, obs) == reason
    edge = ok.copy()
    edge[0] = obs.high[0]
    assert check_frame(edge, obs) is None
    edge[0] = np.nextafter(obs.high[0], np.inf)
    assert check_frame(edge, obs) == "range"


def test_default_watchdog_is_two_decision_periods_of_robot_time():
    gate = SafetyGate(3, safe_action=0)
    gate.watchdog.feed(1.0)
    assert not gate.watchdog.expired(1.2)
    assert gate.watchdog.expired(1.2 + 1e-6)          # judged on robot time: no slack for arrival jitter
    assert SafetyConfig().watchdog_s == pytest.approx(0.2)
    wd = FrameWatchdog(0.2)
    assert wd.expired(0.0) and wd.trips == 0           # nothing fed yet: expired, not a trip
    wd.feed(5.0)
    wd.feed(4.0)                                       # an older stamp does not move it back
    assert not wd.expired(5.1) and wd.expired(5.3) and wd.trips == 1


def test_gate_precedence_and_safe_commands():
    gate = SafetyGate(3, safe_action=0, config=SafetyConfig(min_change_interval_s=0.0))
    gate.watchdog.feed(0.0)
    assert gate.decide(0.0, 2).action == 2
    assert gate.decide(0.0, 2, estop=True).flags == CommandFlag.SAFE | CommandFlag.ESTOP
    for bad in (3, -1, 1.0, True, None, np.float64(1.0)):
        assert gate.decide(0.0, bad).flags == CommandFlag.SAFE | CommandFlag.INVALID
    assert gate.decide(0.0, 1, confidence=float("nan")).flags & CommandFlag.INVALID
    assert gate.decide(0.5, 1).flags == CommandFlag.SAFE | CommandFlag.WATCHDOG
    shooter = SafetyGate(2, safe_action=None)
    assert shooter.safe_command(CommandFlag(0)).action == STAND


def test_change_rate_limit_is_on_by_default():
    gate = SafetyGate(3, safe_action=0)
    assert gate.config.min_change_interval_s > 0
    gate.watchdog.feed(0.3)
    assert gate.decide(0.0, 1).action == 1
    held = gate.decide(0.1, 2)
    assert held.action == 1 and held.flags == CommandFlag.HELD
    assert gate.decide(0.2, 2).action == 2
    lim = ChangeRateLimiter(0.2)
    assert lim.filter(0.0, 1) == (1, False) and lim.filter(0.05, 0, force=True) == (0, False)


def test_history_window_pads_with_the_oldest_frame():
    w = HistoryWindow(3, 2)
    with pytest.raises(ValueError, match="empty"):
        w.array()
    w.push(np.array([1.0, 1.0]))
    w.push(np.array([2.0, 2.0]))
    np.testing.assert_array_equal(w.array(), [[1, 1], [1, 1], [2, 2]])
    with pytest.raises(ValueError):
        w.push(np.array([np.nan, 0.0]))


def _frame(policy, value: float) -> np.ndarray:
    return np.full(policy.frame_dim, value)


def test_decider_restarts_the_history_after_a_gap_and_on_a_new_episode(policy):
    """After a gap in the frames (robot time) the policy must not see frames from before it."""
    d = Decider(policy, SafetyConfig(min_change_interval_s=0.0))
    for i in range(3):
        assert d.on_frame(_frame(policy, 0.1 * i), stamp=0.1 * i, episode=1, estop=False) is not None
    assert len(d.window) == 3
    after_gap = d.on_frame(_frame(policy, 0.5), stamp=1.0, episode=1, estop=False)
    assert len(d.window) == 1 and d.history_resets == 1
    fresh = policy.act(np.stack([_frame(policy, 0.5)] * policy.history_len)).action
    assert after_gap is not None and after_gap.proposal == fresh
    d.on_frame(_frame(policy, 0.2), stamp=1.1, episode=1, estop=False)
    assert len(d.window) == 2
    d.on_frame(_frame(policy, 0.2), stamp=0.0, episode=2, estop=False)      # a new episode starts over
    assert len(d.window) == 1


def test_decider_refuses_stale_fast_and_out_of_range_frames(policy):
    d = Decider(policy, SafetyConfig())
    assert d.on_frame(_frame(policy, 0.0), stamp=1.0, episode=1, estop=False) is not None
    assert d.on_frame(_frame(policy, 0.0), stamp=1.0, episode=1, estop=False) is None      # replayed stamp
    assert d.on_frame(_frame(policy, 0.0), stamp=1.01, episode=1, estop=False) is None     # faster than 2x rate
    assert d.on_frame(_frame(policy, 1e30), stamp=1.1, episode=1, estop=False) is None
    assert dict(d.refused) == {"stale": 1, "rate": 1, "range": 1}
    assert d.on_robot_time(1.15, estop=False) is None
    safe = d.on_robot_time(1.21, estop=False)
    assert safe is not None and safe.flags & CommandFlag.WATCHDOG and d.on_robot_time(1.3, estop=False) is None
