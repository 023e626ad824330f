"""``python -m deploy.robot``: a robot process, the body side of the deploy topics.

    --backend sim     --robot go2 [--robot g1] --state-dir DIR [--config RUN.yaml] [--seed S] [--episodes N]
                      [--pace P] [--arm-timeout S] [--json]
    --backend unitree --robot go2 --state-dir DIR [--network-interface IF] [--config RUN.yaml] [--max-seconds S]

Each served robot has its own Zenoh session (``--zenoh-config`` once per ``--robot``, in order, or one for
all; ``--listen`` once per robot; default ``tcp/127.0.0.1:7447``, ``:7448``), its own guard
(:mod:`deploy.guard`: watchdog → latched damping, separation zone ``--separation`` m, e-stop persisted in
``STATE_DIR/<robot>/``, clamps) and waits for the operator to arm it (``python -m deploy.estop arm``).
The sim backend (:mod:`deploy.sim`) plays both bodies in one MuJoCo world (they share the ball); a robot
not served is played by its own skill there. With ``--json`` each episode prints one JSON line.
The unitree backend (:mod:`deploy.unitree`) needs unitree_sdk2py (one clear line, exit 2, where missing).
Bad input: one line on stderr, exit 2.

Calling loop (the unitree backend; the sim's is :meth:`deploy.sim.SimWorld.run_episode`)::

    while running:                                        # control rate
        q, dq, tau, quat, gyro = body.read()
        ep.state_seq = bridge.send(robot, Channel.STATE, state.values(), stamp=robot_time)
        ep.wait(lambda: ep.answered >= ep.state_seq, deadline)
        body.write(ep.guard.output(robot_time, q, dq, base, other_base).command)
"""

from __future__ import annotations

import argparse
import json
import math
import signal
import sys
import threading
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from configs.loader import load
from configs.schema import EnvConfig, RunConfig
from deploy.cli import CliError, Parser, positive, run
from deploy.endpoint import RobotEndpoint
from deploy.estop import EStopStore
from deploy.guard import RobotGuard, SeparationZone
from deploy.manifest import ROBOTS
from deploy.messages import Channel, RobotState, StateFlag
from deploy.zenoh_config import ZenohOptions, add_zenoh_args, build_config

DEFAULT_PORT = 7447


def _parser() -> argparse.ArgumentParser:
    p = Parser(prog="python -m deploy.robot", description="A robot process: sim (MuJoCo) or unitree backend.")
    p.add_argument("--backend", required=True, choices=("sim", "unitree"))
    p.add_argument("--robot", action="append", required=True, choices=ROBOTS, help="robot to serve (repeatable)")
    p.add_argument("--state-dir", required=True, help="per-robot e-stop files live in STATE_DIR/<robot>/")
    p.add_argument("--config", help="run config YAML whose env the world uses (default: built-in defaults)")
    p.add_argument("--separation", type=float, default=1.0, help="separation zone between the robots, m (0: off)")
    p.add_argument("--arm-timeout", type=positive(), default=60.0, help="seconds to wait for the operator's arm")
    p.add_argument("--seed", type=int, default=0, help="sim: first episode seed")
    p.add_argument("--episodes", type=positive(int), default=1, help="sim: episodes to play")
    p.add_argument("--pace", type=float, default=1.0, help="sim: wall seconds per simulated second (0: lockstep)")
    p.add_argument("--answer-timeout", type=positive(), default=0.5, help="sim lockstep: wait per tick (s)")
    p.add_argument("--json", action="store_true", help="sim: one JSON line per episode")
    p.add_argument("--network-interface", help="unitree: the interface to the robot (e.g. eth0)")
    p.add_argument("--max-seconds", type=positive(), help="unitree: stop after this long")
    add_zenoh_args(p, per_robot=True)
    return p


def _sessions(args: argparse.Namespace) -> list[ZenohOptions]:
    robots = args.robot
    if len(set(robots)) != len(robots):
        raise CliError("each --robot may be given once")
    files = list(args.zenoh_config)
    if len(files) not in (0, 1, len(robots)):
        raise CliError(f"give --zenoh-config once, or once per --robot ({len(robots)})")
    if len(args.listen) not in (0, len(robots)):
        raise CliError(f"give --listen once per --robot ({len(robots)}), in the same order")
    out = []
    for i, _ in enumerate(robots):
        f = files[i] if len(files) == len(robots) else (files[0] if files else None)
        listen = (args.listen[i],) if args.listen else ((f"tcp/127.0.0.1:{DEFAULT_PORT + i}",) if not f else ())
        out.append(ZenohOptions(config_file=Path(f) if f else None, listen=listen, connect=tuple(args.connect)))
    return out


def _endpoints(args: argparse.Namespace, env: EnvConfig) -> dict[str, RobotEndpoint]:
    from deploy.bridge import ZenohBridge
    from deploy.skill_host import robot_facts
    from swbc.scene import build_scene

    _, scene = build_scene(env)
    separation = SeparationZone(args.separation) if args.separation > 0 else None
    endpoints: dict[str, RobotEndpoint] = {}
    for robot, options in zip(args.robot, _sessions(args), strict=True):
        config = build_config(options, default_listen=(f"tcp/127.0.0.1:{DEFAULT_PORT}",))
        try:
            bridge = ZenohBridge(config)
        except Exception as exc:  # zenoh.ZError: endpoints in use, TLS files
            raise CliError(f"cannot open the Zenoh session of {robot} ({' '.join(str(exc).split())})") from None
        bridge.declare_alive(f"robot-{robot}")
        handle = scene.g1 if robot == "g1" else scene.go2
        guard = RobotGuard(robot_facts(robot, env, handle), 1.0 / env.timing.control_hz,
                           EStopStore(Path(args.state_dir) / robot), separation)
        endpoints[robot] = RobotEndpoint(robot, bridge, guard)
    return endpoints


def _run_sim(args: argparse.Namespace, env: EnvConfig) -> int:
    from deploy.sim import SimWorld

    if not math.isfinite(args.pace) or args.pace < 0:
        raise CliError(f"--pace must be >= 0, got {args.pace}")
    endpoints = _endpoints(args, env)
    signal.signal(signal.SIGTERM, _exit_on_signal)
    try:
        world = SimWorld(env, endpoints, pace=args.pace, answer_timeout_s=args.answer_timeout)
        print(f"robot sim: serving {', '.join(endpoints)}; waiting for the operator to arm", file=sys.stderr, flush=True)
        for i in range(args.episodes):
            world.wait_armed(args.arm_timeout)
            for robot, ep in endpoints.items():
                for refusal in ep.refused_arms:
                    print(f"robot {robot}: arm refused: {refusal}", file=sys.stderr, flush=True)
            result = world.run_episode(args.seed + i)
            result["over_zenoh"] = True
            if args.json:
                print(json.dumps(result, allow_nan=True).replace("NaN", "null"), flush=True)
            else:
                print(f"episode seed {args.seed + i}: {result['outcome']} side {result['side']}", flush=True)
    except RuntimeError as exc:
        raise CliError(str(exc)) from None
    finally:
        print(json.dumps({"summary": summary(endpoints)}), flush=True)
        for ep in endpoints.values():
            ep.bridge.close()
    return 0


def _exit_on_signal(signum: int, _frame: object) -> None:
    raise SystemExit(128 + signum)


def summary(endpoints: dict[str, RobotEndpoint]) -> dict[str, dict[str, object]]:
    """Per served robot: armed, e-stop, damping reason and what its session received and rejected."""
    out: dict[str, dict[str, object]] = {}
    for robot, ep in endpoints.items():
        g = ep.guard
        out[robot] = {"armed": g.armed, "estop": g.estop.engaged, "reason": g.reason.name or "NONE", "trips": g.trips,
                      "received": {k.split("/")[-1]: v for k, v in ep.bridge.received.items()},
                      "rejected": dict(ep.bridge.rejected), "refused_arms": ep.refused_arms}
    return out


def _run_unitree(args: argparse.Namespace, env: EnvConfig) -> int:
    from deploy.unitree import SdkMissing, UnitreeBody

    if len(args.robot) != 1:
        raise CliError("the unitree backend serves one robot per process")
    robot = args.robot[0]
    try:
        from deploy.unitree import load_sdk

        load_sdk()
    except SdkMissing as exc:
        raise CliError(str(exc)) from None
    endpoints = _endpoints(args, env)
    ep = endpoints[robot]
    body = UnitreeBody(robot, ep.guard.facts, args.network_interface)
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    dt, t0 = ep.guard.dt, time.monotonic()
    end = None if args.max_seconds is None else t0 + args.max_seconds
    n = ep.guard.facts.num_joints
    try:
        while not stop.is_set() and (end is None or time.monotonic() < end):
            tick_start = time.monotonic()
            reading = body.read()
            if reading is None:
                stop.wait(dt)
                continue
            q, dq, tau, quat, gyro = reading
            now = tick_start - t0
            if ep.arm_requests:
                ep.arm_requests = 0
                refusal = ep.guard.arm(now)
                if refusal:
                    print(f"robot {robot}: arm refused: {refusal}", file=sys.stderr, flush=True)
            flags = StateFlag.ARMED if ep.guard.armed else StateFlag.DAMPING
            state = RobotState(base_qpos=np.r_[0.0, 0.0, 0.0, quat], q=q, base_qvel=np.r_[0.0, 0.0, 0.0, gyro],
                               dq=dq, tau=tau, ball_qpos=np.r_[0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0], ball_qvel=np.zeros(6))
            ep.state_seq = ep.bridge.send(robot, Channel.STATE, state.values(), flags=int(flags), stamp=now)
            ep.wait(lambda: ep.answered >= ep.state_seq, tick_start + 0.9 * dt)
            out = ep.guard.output(now, q=q, dq=dq, base=np.zeros(3), other_base=None)
            body.write(out.command)
            stop.wait(max(0.0, tick_start + dt - time.monotonic()))
    finally:
        body.write(ep.guard.facts.damping(np.zeros(n)))
        ep.bridge.close()
    return 0


def _main(args: argparse.Namespace) -> int:
    env = load(RunConfig, args.config).env if args.config else RunConfig().env
    return _run_sim(args, env) if args.backend == "sim" else _run_unitree(args, env)


def main(argv: Sequence[str] | None = None) -> int:
    return run(lambda: _main(_parser().parse_args(argv)))


if __name__ == "__main__":
    sys.exit(main())
