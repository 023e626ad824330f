"""Chaos on the deploy link: a runner process SIGKILLed mid-control-loop. Its liveliness token disappears
from the robot's session, and the robot's guard, fed by the real runner's joint commands until then, goes
to damping on the watchdog two control periods of robot time after the last fresh command.
(The whole-penalty version over the sim robot process is tests/deploy/test_match.py.)"""

from __future__ import annotations

import signal
import threading
import time

import numpy as np
import pytest

pytest.importorskip("zenoh")
pytestmark = [pytest.mark.chaos, pytest.mark.timeout(180)]


def test_killed_runner_vanishes_and_its_robot_damps(tmp_path):
    from benchmarks.deploy_latency import _start_state
    from configs.schema import EnvConfig
    from deploy.bridge import ZenohBridge
    from deploy.endpoint import RobotEndpoint
    from deploy.estop import EStopStore
    from deploy.guard import WATCHDOG_PERIODS, RobotGuard
    from deploy.install import BundleStore
    from deploy.keys import load_public_key
    from deploy.match import Proc, demo_bundles, free_port
    from deploy.messages import Channel, Reason, StateFlag
    from deploy.skill_host import robot_facts
    from deploy.zenoh_config import ZenohOptions, build_config
    from swbc.scene import build_scene

    bundles, pub = demo_bundles(tmp_path / "demo", seed=0)
    store = tmp_path / "store"
    BundleStore(store, robot="go2").install(bundles["go2"], load_public_key(pub))
    port = free_port()
    runner = Proc("runner go2", ["deploy.runner", "--robot", "go2", "--pubkey", str(pub), "--store", str(store),
                                 "--listen", f"tcp/127.0.0.1:{port}", "--status-period", "3600"])
    env = EnvConfig()
    _, scene = build_scene(env)
    dt = 1.0 / env.timing.control_hz
    guard = RobotGuard(robot_facts("go2", env, scene.go2), dt, EStopStore(tmp_path / "estop"))
    events: list[tuple[str, bool]] = []
    changed = threading.Condition()

    def on_alive(name: str, alive: bool) -> None:
        with changed:
            events.append((name, alive))
            changed.notify_all()

    def wait_event(event: tuple[str, bool], timeout_s: float) -> bool:
        with changed:
            return changed.wait_for(lambda: event in events, timeout_s)

    bridge = None
    try:
        runner.wait_line("ready", 120)
        bridge = ZenohBridge(build_config(ZenohOptions(listen=(f"tcp/127.0.0.1:{free_port()}",),
                                                       connect=(f"tcp/127.0.0.1:{port}",))))
        bridge.declare_alive("robot-go2")
        bridge.watch_alive(on_alive)
        assert wait_event(("runner-go2", True), 10.0), events
        assert {"runner-go2", "robot-go2"} <= bridge.alive()
        ep = RobotEndpoint("go2", bridge, guard)
        assert bridge.wait_for_subscriber("go2", Channel.STATE, 30)
        values = _start_state("go2")
        n = guard.facts.num_joints                       # RobotState.values(): base_qpos, q, base_qvel, dq, ...
        q, dq, base = values[7:7 + n], values[13 + n:13 + 2 * n], values[:3]
        guard.arm(0.0)

        def tick(i: int, wait_s: float) -> tuple[bool, object]:
            flags = StateFlag.ARMED | (StateFlag.EPISODE_START if i == 1 else StateFlag(0))
            ep.state_seq = bridge.send("go2", Channel.STATE, values, stamp=i * dt, episode=1, flags=int(flags))
            answered = ep.wait(lambda: ep.answered >= ep.state_seq, time.monotonic() + wait_s)
            return answered, guard.output(i * dt, q=q, dq=dq, base=base, other_base=None)

        for i in range(1, 11):                             # the runner drives the robot
            answered, out = tick(i, 5.0)
            assert answered, f"tick {i}: no joint command"
            assert out.flags & StateFlag.ARMED and out.reason == Reason.NONE, (i, out.reason)
        last_fresh = guard.last_fresh_time
        runner.popen.send_signal(signal.SIGKILL)
        runner.popen.wait(10)
        assert wait_event(("runner-go2", False), 10.0), events     # its token vanished with the process
        assert "runner-go2" not in bridge.alive() and "robot-go2" in bridge.alive()
        reasons = []
        for i in range(11, 11 + WATCHDOG_PERIODS + 2):     # robot time goes on; nobody answers
            answered, out = tick(i, 0.2)
            assert not answered
            reasons.append(out.reason)
            if out.flags & StateFlag.DAMPING:
                break
        assert out.flags & StateFlag.DAMPING and out.reason == Reason.WATCHDOG, reasons
        assert np.isclose(i * dt - last_fresh, WATCHDOG_PERIODS * dt), (i, last_fresh)
        assert guard.trips == 1
    finally:
        if bridge is not None:
            bridge.close()
        runner.stop()
