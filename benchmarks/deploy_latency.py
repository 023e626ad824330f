"""Deploy latencies across processes on loopback: Zenoh round trip, observation → command (inference
included), robot state → joint command (the skill tick included), and bundle transfer over Zenoh.

    python benchmarks/deploy_latency.py [--pings N] [--frames N] [--states N] [--pushes N]

Prints one JSON object; every figure is measured in this run against real processes:

* ``zenoh_rtt_us``: this process (runner-go2's identity) puts a message the size of a go2 robot state on the
  joint-command key, an echo process (this script with ``--echo``, robot-go2's identity) puts it back on the
  state key; p50 / p99 / mean of the round trip, over TCP and over mutual TLS with the shipped access
  control (``tls_over_tcp_p50`` is their ratio).
* ``obs_to_cmd_us``: a real runner process (``python -m deploy.runner``, responder bundle of the default env:
  8-frame history in the env's layout, numpy MLP) gets observation frames; the time from this process's put to the arrival of
  the command that carries the frame's sequence number (two transport legs plus the runner's checks,
  inference and gate). ``runner_decide_us``: the runner's own arrival → send time, from its status line
  (the "leaves within 2 ms of its arrival" figure).
* ``state_to_joint_cmd_us``: the same for robot states → joint commands, per robot (the skill's 50 Hz tick:
  mirror update, skill act, adapter, clamps), with the robot at its start pose each time.
* ``bundle_push_ms``: a bundle sent as a query over an open operator session until the runner's reply
  (transfer, verify, atomic install), per push, with the bundle size; ``bundle_push_one_shot_ms``: the
  whole ``python -m deploy.bundle push`` path, session open and connect included.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import signal
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from common.cli import OneLineParser  # noqa: E402
from deploy.match import Proc, demo_bundles, free_port  # noqa: E402

#: The round trip runs on the control path's own keys (runner → robot → runner), so mutual TLS and the
#: shipped access-control rules apply to it unmodified.
PING, PONG = "penalty/go2/joint_cmd", "penalty/go2/state"


def _stats(samples_s: list[float]) -> dict[str, float]:
    a = np.asarray(samples_s) * 1e6
    return {"n": int(a.size), "p50": round(float(np.percentile(a, 50)), 1), "p99": round(float(np.percentile(a, 99)), 1),
            "mean": round(float(a.mean()), 1), "max": round(float(a.max()), 1)}


def echo(args: argparse.Namespace) -> int:
    """Echo process (the robot's side): what arrives on the joint-command key goes back on the state key."""
    import zenoh

    from deploy.zenoh_config import ZenohOptions, build_config

    opts = ZenohOptions(config_file=Path(args.zenoh_config) if args.zenoh_config else None, listen=(args.listen,))
    session = zenoh.open(build_config(opts))
    pub = session.declare_publisher(PONG, express=True, congestion_control=zenoh.CongestionControl.DROP,
                                    priority=zenoh.Priority.DATA_HIGH)
    session.declare_subscriber(PING, lambda s: pub.put(s.payload))
    print("echo ready", flush=True)
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    stop.wait()
    session.close()
    return 0


def rtt(n: int, tls_dir: Path | None) -> dict[str, float]:
    import zenoh

    from deploy.zenoh_config import ZenohOptions, build_config

    port = free_port()
    scheme = "tls" if tls_dir else "tcp"
    extra = ["--zenoh-config", str(tls_dir / "robot-go2.json5")] if tls_dir else []
    proc = Proc("echo", ["benchmarks.deploy_latency", "--echo", "--listen", f"{scheme}/127.0.0.1:{port}", *extra])
    try:
        proc.wait_line("echo ready", 60)
        opts = ZenohOptions(config_file=tls_dir / "runner-go2.json5" if tls_dir else None,
                            listen=(f"{scheme}/127.0.0.1:{free_port()}",),
                            connect=(f"{scheme}/{'localhost' if tls_dir else '127.0.0.1'}:{port}",))
        session = zenoh.open(build_config(opts))
        got = threading.Event()
        session.declare_subscriber(PONG, lambda s: got.set())
        pub = session.declare_publisher(PING, express=True, congestion_control=zenoh.CongestionControl.DROP,
                                        priority=zenoh.Priority.INTERACTIVE_HIGH)
        payload = bytes(52 + 8 * (29 + 3 * 12))
        samples = []
        for i in range(n + 50):
            got.clear()
            t0 = time.perf_counter()
            pub.put(payload)
            if not got.wait(2.0):
                raise RuntimeError("echo did not answer")
            if i >= 50:                                   # warm-up
                samples.append(time.perf_counter() - t0)
        session.close()
        return _stats(samples)
    finally:
        proc.stop()


def _tls_dir(work: Path) -> Path:
    """Certificates and the shipped configs for the TLS round trip (echo: robot-go2; this process: runner-go2)."""
    from deploy.certs import CertAuthority
    from deploy.zenoh_config import SHIPPED_DIR

    d = work / "tls"
    ca = CertAuthority.create(d / "certs")
    for name in ("robot-go2", "runner-go2"):
        ca.issue(name)
        shutil.copy(SHIPPED_DIR / f"{name}.json5", d / f"{name}.json5")
    return d


class Answers:
    """Arrival times of a runner's answers by the sequence number they carry."""

    def __init__(self) -> None:
        self.cv = threading.Condition()
        self.at: dict[tuple[str, int], float] = {}

    def on(self, d) -> None:
        with self.cv:
            self.at[(d.channel.value, d.msg.ref_seq)] = time.perf_counter()
            self.cv.notify_all()

    def measure(self, bridge, robot: str, channel, answer: str, count: int, make) -> list[float]:
        samples = []
        for i in range(count + 20):
            values, kw = make(i)
            t0 = time.perf_counter()
            seq = bridge.send(robot, channel, values, **kw)
            with self.cv:
                if not self.cv.wait_for(lambda k=(answer, seq): k in self.at, 2.0):
                    raise RuntimeError(f"no answer to {channel.value} {seq}")
                t1 = self.at.pop((answer, seq))
            if i >= 20:                                   # warm-up
                samples.append(t1 - t0)
            time.sleep(0.005)
        return samples


def _start_state(robot: str) -> np.ndarray:
    """A robot state at the robot's start pose in the default scene."""
    import mujoco

    from configs.schema import EnvConfig
    from deploy.messages import RobotState
    from deploy.mj_adapter import state_values
    from swbc.robots import g1, go2
    from swbc.scene import build_scene, place_robot

    model, scene = build_scene(EnvConfig())
    data = mujoco.MjData(model)
    handle, start, mod = (scene.go2, scene.go2_start, go2) if robot == "go2" else (scene.g1, scene.g1_start, g1)
    place_robot(model, data, handle, mod, *start)
    mujoco.mj_forward(model, data)
    return RobotState(**state_values(model, data, handle, scene, scene.g1 if robot == "go2" else scene.go2)).values()


def one_runner(work: Path, robot: str, bundle: Path, pub: Path, n_frames: int, n_states: int) -> dict[str, object]:
    from deploy.bridge import ZenohBridge
    from deploy.install import BundleStore
    from deploy.keys import load_public_key
    from deploy.messages import Channel, StateFlag
    from deploy.zenoh_config import ZenohOptions, build_config

    store = work / f"store-{robot}"
    st = BundleStore(store, robot=robot)
    st.install(bundle, load_public_key(pub))
    frame_dim = st.load_installed(load_public_key(pub)).manifest.obs.frame_dim     # the bundle's own layout
    port = free_port()
    proc = Proc(f"runner {robot}", ["deploy.runner", "--robot", robot, "--pubkey", str(pub), "--store", str(store),
                                    "--listen", f"tcp/127.0.0.1:{port}", "--status-period", "3600"])
    answers = Answers()
    rng = np.random.default_rng(0)
    state = _start_state(robot)
    try:
        proc.wait_line("ready", 120)
        bridge = ZenohBridge(build_config(ZenohOptions(listen=(f"tcp/127.0.0.1:{free_port()}",),
                                                       connect=(f"tcp/127.0.0.1:{port}",))))
        bridge.subscribe(robot, Channel.CMD, answers.on)
        bridge.subscribe(robot, Channel.JOINT_CMD, answers.on)
        if not bridge.wait_for_subscriber(robot, Channel.OBS, 30):
            raise RuntimeError("runner does not subscribe to frames")
        frames = answers.measure(bridge, robot, Channel.OBS, "cmd", n_frames, lambda i: (
            rng.uniform(0.0, 0.5, frame_dim), {"stamp": 0.1 * i, "episode": 1}))   # inside every column range
        states = answers.measure(bridge, robot, Channel.STATE, "joint_cmd", n_states, lambda i: (state, {
            "stamp": 0.02 * i, "episode": 1,
            "flags": int(StateFlag.ARMED | (StateFlag.EPISODE_START if i == 0 else StateFlag(0)))}))
        bridge.close()
    finally:
        proc.stop()
    line = next((x for x in proc.out if "decide_ms" in x and "stopped" in x), "")
    m = re.search(r"decide_ms p50=([\d.]+) p99=([\d.]+)", line)
    return {"obs_to_cmd_us": _stats(frames), "state_to_joint_cmd_us": _stats(states),
            "runner_decide_us": {"p50": round(float(m.group(1)) * 1e3, 1), "p99": round(float(m.group(2)) * 1e3, 1)}
            if m else None}


def runner_latency(work: Path, n_frames: int, n_states: int) -> dict[str, object]:
    bundles, pub = demo_bundles(work / "demo", seed=0)
    return {robot: one_runner(work, robot, bundles[robot], pub, n_frames, n_states) for robot in ("go2", "g1")}


def bundle_push(work: Path, n: int) -> dict[str, object]:
    from configs.schema import RunConfig
    from deploy.bridge import ZenohBridge
    from deploy.bundle_topic import push_bundle, push_on
    from deploy.export import export_bundle, read_pool_member
    from deploy.install import BundleStore
    from deploy.keys import load_private_key, load_public_key
    from deploy.zenoh_config import ZenohOptions, build_config

    bundles, pub = demo_bundles(work / "push-demo", seed=1)
    store = work / "push-store"
    BundleStore(store, robot="go2").install(bundles["go2"], load_public_key(pub))
    port = free_port()
    proc = Proc("runner push", ["deploy.runner", "--robot", "go2", "--pubkey", str(pub), "--store", str(store),
                                "--listen", f"tcp/127.0.0.1:{port}", "--status-period", "3600"])
    member = read_pool_member(next((work / "push-demo" / "pool").glob("responder-*.json")).with_suffix(""))
    paths = []
    for v in range(2, n + 3):
        paths.append(work / f"push-v{v}.tar")
        export_bundle(member, load_private_key(work / "push-demo" / "keys"), paths[-1], env=RunConfig().env, version=v)
    session_s, one_shot_s = [], 0.0
    try:
        proc.wait_line("ready", 120)
        opts = ZenohOptions(listen=(f"tcp/127.0.0.1:{free_port()}",), connect=(f"tcp/127.0.0.1:{port}",))
        with ZenohBridge(build_config(opts, default_listen=())) as op:
            if not op.wait_for_peers(10.0):
                raise RuntimeError("operator did not connect")
            for path in paths[:-1]:
                t0 = time.perf_counter()
                ok, line = push_on(op, "go2", path.read_bytes(), timeout_s=20)
                session_s.append(time.perf_counter() - t0)
                if not ok:
                    raise RuntimeError(line)
        opts = ZenohOptions(listen=(f"tcp/127.0.0.1:{free_port()}",), connect=(f"tcp/127.0.0.1:{port}",))
        t0 = time.perf_counter()
        ok, line = push_bundle(opts, "go2", paths[-1].read_bytes(), timeout_s=20)
        one_shot_s = time.perf_counter() - t0
        if not ok:
            raise RuntimeError(line)
    finally:
        proc.stop()
    return {"bundle_bytes": paths[0].stat().st_size,
            "bundle_push_ms": {"n": len(session_s), "median": round(float(np.median(session_s)) * 1e3, 1),
                               "max": round(max(session_s) * 1e3, 1)},
            "bundle_push_one_shot_ms": round(one_shot_s * 1e3, 1),
            "note": "bundle_push_ms: query with the tar over an open operator session until the runner's reply "
                    "(transfer, verify, install); one_shot: what deploy.bundle push does (session open and connect too)"}


def main(argv: list[str] | None = None) -> int:
    ap = OneLineParser(prog="python benchmarks/deploy_latency.py", description=__doc__.splitlines()[0])
    ap.add_argument("--echo", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--listen", help=argparse.SUPPRESS)
    ap.add_argument("--zenoh-config", help=argparse.SUPPRESS)
    ap.add_argument("--pings", type=int, default=2000)
    ap.add_argument("--frames", type=int, default=1000)
    ap.add_argument("--states", type=int, default=500)
    ap.add_argument("--pushes", type=int, default=5)
    args = ap.parse_args(argv)
    if args.echo:
        return echo(args)
    work = Path(tempfile.mkdtemp(prefix="deploy-bench-"))
    try:
        tls = _tls_dir(work)
        tcp_rtt, tls_rtt = rtt(args.pings, None), rtt(args.pings, tls)
        out: dict[str, object] = {"zenoh_rtt_us": {"tcp": tcp_rtt, "tls_mtls": tls_rtt},
                                  "tls_over_tcp_p50": round(tls_rtt["p50"] / tcp_rtt["p50"], 2)}
        out["runners"] = runner_latency(work, args.frames, args.states)
        out.update(bundle_push(work, args.pushes))
        out["cpu_count"] = os.cpu_count()
        out["load_avg_1m"] = round(os.getloadavg()[0], 2)
        print(json.dumps(out))
    finally:
        shutil.rmtree(work, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
