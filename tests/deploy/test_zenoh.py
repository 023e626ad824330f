"""Real Zenoh round trips on 127.0.0.1 (peer mode, multicast scouting off, free ports).

1. In one process: a runner thread on its own ZenohBridge, a body-side ZenohBridge connected to it: frames go
   out, commands come back with the policy's action, the watchdog fires when frames stop, the e-stop latches.
2. The CLI runner as a subprocess connecting to a listening test bridge, ending on ``--max-seconds``.
"""

from __future__ import annotations

import subprocess
import sys
import threading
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
    STATE_WATCHDOG,
    Channel,
    Command,
    ZenohBridge,
)
from deploy.policy_runtime import MlpPolicy
from deploy.runner import PolicyRunner
from deploy.safety import SafetyConfig

pytest.importorskip("zenoh")
REPO = Path(__file__).resolve().parents[2]


def _non_defer_frame(policy: MlpPolicy) -> tuple[np.ndarray, int]:
    """A constant frame whose history makes the policy choose something other than the safe action."""
    rng = np.random.default_rng(0)
    for _ in range(200):
        frame = rng.normal(0, 2, policy.frame_dim).astype(np.float32)
        action = policy.act(np.stack([frame] * policy.history_len)).action
        if action != policy.manifest.safe_action:
            return frame, action
    raise AssertionError("no frame found that the policy answers with a non-safe action")


def _stream(body: ZenohBridge, frame: np.ndarray, seconds: float, hz: float = 50.0) -> list[Command]:
    commands: list[Command] = []
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        body.send_frame(frame)
        time.sleep(1.0 / hz)
        commands += body.poll_commands()
    return commands


def _wait_for(predicate, timeout_s: float, body: ZenohBridge) -> list[Command]:
    commands: list[Command] = []
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        commands += body.poll_commands()
        if predicate(commands):
            return commands
        time.sleep(0.02)
    raise AssertionError(f"condition not met within {timeout_s} s; last commands: {commands[-3:]}")


def test_in_process_round_trip_watchdog_and_estop(make_bundle, keys, free_port):
    policy = MlpPolicy(B.load_bundle(make_bundle(), B.load_public_key(keys.public)))
    frame, expected = _non_defer_frame(policy)
    port = free_port()
    runner_side = ZenohBridge("go2", RUNNER_CHANNELS, listen=[f"tcp/127.0.0.1:{port}"], frame_dim=policy.frame_dim)
    body = ZenohBridge("go2", BODY_CHANNELS, connect=[f"tcp/127.0.0.1:{port}"])
    stop = threading.Event()
    runner = PolicyRunner(policy, runner_side, safety=SafetyConfig(watchdog_ms=300), heartbeat_period_s=0.1)
    thread = threading.Thread(target=runner.run, kwargs={"max_seconds": 30.0, "stop": stop}, daemon=True)
    try:
        assert body.wait_for_peers(5.0) and body.wait_for_subscriber(Channel.OBS, 5.0)
        thread.start()
        _wait_for(lambda cs: len(cs) >= 2, 3.0, body)                 # safe commands while no frames
        commands = _stream(body, frame, 1.0)
        live = [c for c in commands if c.flags == 0]
        assert len(live) >= 5, commands
        assert all(c.action == expected for c in live)
        assert 0.0 < live[-1].confidence <= 1.0
        # frames stop: within watchdog + one tick the runner falls back to defer and says so
        stopped = time.monotonic()
        tripped = _wait_for(lambda cs: any(c.flags & FLAG_WATCHDOG for c in cs), 2.0, body)
        assert time.monotonic() - stopped < 0.3 + 0.1 + 0.6         # timeout + one tick + slack
        assert next(c for c in tripped if c.flags & FLAG_WATCHDOG).action == policy.manifest.safe_action
        time.sleep(0.25)
        assert body.last_heartbeat is not None and body.last_heartbeat.state == STATE_WATCHDOG
        assert body.last_heartbeat.watchdog_trips == 1
        # frames resume, then the e-stop latches despite them
        assert any(c.flags == 0 for c in _stream(body, frame, 0.5))
        body.send_estop()
        _wait_for(lambda cs: any(c.flags & FLAG_ESTOP for c in cs), 2.0, body)
        after = _stream(body, frame, 0.4)
        assert after and all(c.flags & FLAG_ESTOP and c.safe for c in after)
        assert runner_side.rejected_total == 0 and body.rejected_total == 0
    finally:
        stop.set()
        thread.join(5.0)
        body.close()
        runner_side.close()
    assert not thread.is_alive()


def test_cli_runner_subprocess_round_trip(make_bundle, keys, free_port):
    bundle_path = make_bundle()
    policy = MlpPolicy(B.load_bundle(bundle_path, B.load_public_key(keys.public)))
    frame, expected = _non_defer_frame(policy)
    body_port, runner_port = free_port(), free_port()
    body = ZenohBridge("go2", BODY_CHANNELS, listen=[f"tcp/127.0.0.1:{body_port}"])
    proc = subprocess.Popen(
        [sys.executable, "-m", "deploy.runner", "--bundle", str(bundle_path), "--pubkey", str(keys.public),
         "--robot", "go2", "--zenoh-listen", f"tcp/127.0.0.1:{runner_port}",
         "--connect", f"tcp/127.0.0.1:{body_port}", "--max-seconds", "4", "--status-period", "0.5"],
        cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        _wait_for(lambda cs: len(cs) >= 1, 10.0, body)                # the runner is up and publishing
        assert body.wait_for_subscriber(Channel.OBS, 5.0)
        commands = _stream(body, frame, 1.0)
        live = [c for c in commands if c.flags == 0]
        assert len(live) >= 5 and all(c.action == expected for c in live), commands
        out, err = proc.communicate(timeout=15)
        assert proc.returncode == 0, err
        assert "ready" in out and "stopped after" in out and "state=" in out
        final = body.poll_commands()
        assert final and final[-1].safe
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
        body.close()
