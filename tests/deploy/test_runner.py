"""PolicyRunner over an in-process bus with a fake clock: history window, watchdog, e-stop, heartbeats, CLI errors."""

from __future__ import annotations

import io
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from deploy import bundle as B
from deploy.bridge import (
    BODY_CHANNELS,
    FLAG_ESTOP,
    FLAG_WATCHDOG,
    RUNNER_CHANNELS,
    STATE_ESTOP,
    STATE_RUNNING,
    STATE_WATCHDOG,
    LocalBridge,
    LocalBus,
)
from deploy.policy_runtime import MlpPolicy
from deploy.runner import HistoryWindow, PolicyRunner, main
from deploy.safety import SafetyConfig

REPO = Path(__file__).resolve().parents[2]


class FakeClock:
    """A settable monotonic clock."""

    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


@pytest.fixture
def setup(make_bundle, keys):
    policy = MlpPolicy(B.load_bundle(make_bundle(), B.load_public_key(keys.public)))
    clock = FakeClock()
    bus = LocalBus()
    runner_side = LocalBridge(bus, "go2", RUNNER_CHANNELS, frame_dim=policy.frame_dim, clock=clock)
    body = LocalBridge(bus, "go2", BODY_CHANNELS, clock=clock)
    status = io.StringIO()
    runner = PolicyRunner(policy, runner_side, safety=SafetyConfig(watchdog_ms=250), status_out=status,
                          clock=clock)
    yield policy, clock, runner, body, status
    runner_side.close()
    body.close()


def test_history_window_pads_with_the_oldest_frame():
    w = HistoryWindow(3, 2)
    with pytest.raises(ValueError, match="empty"):
        w.array()
    w.push([1, 1])
    w.push([2, 2])
    np.testing.assert_array_equal(w.array(), [[1, 1], [1, 1], [2, 2]])
    w.push([3, 3])
    w.push([4, 4])
    np.testing.assert_array_equal(w.array(), [[2, 2], [3, 3], [4, 4]])
    for bad in ([1.0], [np.nan, 1.0]):
        with pytest.raises(ValueError):
            w.push(bad)


def test_runner_acts_then_watchdog_then_recovers(setup):
    policy, clock, runner, body, status = setup
    assert runner.tick().flags & FLAG_WATCHDOG                       # nothing received yet
    rng = np.random.default_rng(0)
    frames = rng.normal(0, 1, (6, policy.frame_dim)).astype(np.float32)
    sent: list[np.ndarray] = []
    for f in frames:
        body.send_frame(f)
        sent.append(f)
        clock.t += 0.1
        cmd = runner.tick()
        window = np.stack(([sent[0]] * policy.history_len + sent)[-policy.history_len:])
        assert cmd.flags == 0 and cmd.action == policy.act(window).action
        assert cmd.confidence == pytest.approx(policy.probs(window)[cmd.action], rel=1e-6)
    assert runner.state == STATE_RUNNING
    clock.t += 0.3                                                   # frames stop
    cmd = runner.tick()
    assert cmd.flags & FLAG_WATCHDOG and cmd.action == policy.manifest.safe_action
    assert runner.state == STATE_WATCHDOG and runner.gate.watchdog.trips == 1
    body.send_frame(frames[0])                                       # frames resume: the window restarts
    clock.t += 0.1
    cmd = runner.tick()
    assert cmd.flags == 0 and cmd.action == policy.act(np.stack([frames[0]] * policy.history_len)).action
    commands = body.poll_commands()
    assert len(commands) == 9 and [c.seq for c in commands] == list(range(1, 10))
    beats = body.poll_heartbeats()                                   # every 0.5 s of runner time
    assert len(beats) == 2 and beats[-1].state == STATE_RUNNING and beats[-1].frames == 6
    hb = runner.heartbeat(clock.t)
    assert (hb.watchdog_trips, hb.frames, hb.commands, hb.state) == (1, 7, 9, STATE_RUNNING)
    assert "runner go2:" in status.getvalue()


def test_runner_estop_latches(setup):
    policy, clock, runner, body, _ = setup
    body.send_frame(np.zeros(policy.frame_dim))
    assert runner.tick().flags == 0
    body.send_estop()
    for _ in range(3):
        body.send_frame(np.zeros(policy.frame_dim))
        clock.t += 0.1
        cmd = runner.tick()
        assert cmd.flags & FLAG_ESTOP and cmd.safe and cmd.action == 0
    assert runner.state == STATE_ESTOP
    assert "estop" in runner.status_line(clock.t)


def test_run_loop_ends_with_a_safe_command(make_bundle, keys):
    policy = MlpPolicy(B.load_bundle(make_bundle(), B.load_public_key(keys.public)))
    bus = LocalBus()
    with LocalBridge(bus, "go2", RUNNER_CHANNELS) as runner_side, LocalBridge(bus, "go2", BODY_CHANNELS) as body:
        runner = PolicyRunner(policy, runner_side, rate_hz=10.0)
        t0 = time.monotonic()
        ticks = runner.run(max_seconds=0.35)
        assert 3 <= ticks <= 5 and time.monotonic() - t0 < 1.0
        commands = body.poll_commands()
        assert len(commands) == ticks + 1 and all(c.safe for c in commands) and commands[-1].action == 0


def test_cli_bad_input_exits_2_with_one_line(make_bundle, keys, other_keys, tmp_path, capsys):
    path = make_bundle()
    cases = [
        (["--bundle", str(path), "--pubkey", str(other_keys.public), "--robot", "go2"], "signed by key"),
        (["--bundle", str(path), "--pubkey", str(keys.public), "--robot", "g1"], "is for robot go2"),
        (["--bundle", str(tmp_path / "none"), "--pubkey", str(keys.public), "--robot", "go2"], "does not exist"),
        (["--bundle", str(path), "--pubkey", str(keys.public), "--robot", "h1"], "invalid choice"),
        (["--bundle", str(path), "--pubkey", str(keys.public), "--robot", "go2", "--watchdog-ms", "0"],
         "watchdog_ms"),
        (["--bundle", str(path), "--pubkey", str(keys.public), "--robot", "go2", "--zenoh-listen", "tcp/x:y"],
         "cannot open Zenoh session"),
    ]
    for argv, message in cases:
        assert main(argv) == 2, argv
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and message in err[0], (argv, err)


def test_cli_subprocess_rejects_tampered_bundle(make_bundle, keys):
    path = make_bundle()
    (path / B.WEIGHTS_FILE).write_bytes((path / B.WEIGHTS_FILE).read_bytes()[:-4] + b"\0\0\0\0")
    proc = subprocess.run([sys.executable, "-m", "deploy.runner", "--bundle", str(path), "--pubkey",
                           str(keys.public), "--robot", "go2", "--max-seconds", "1"],
                          cwd=REPO, capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2 and len(proc.stderr.strip().splitlines()) == 1 and "tampered" in proc.stderr
