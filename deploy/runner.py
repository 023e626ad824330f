"""The robot-side runner: the bundle's game policy (event-driven) and its S-WBC (50 Hz) over Zenoh.

``python -m deploy.runner --robot go2 --pubkey P --store DIR [--bundle B] [--zenoh-config F]
[--listen EP] [--connect EP] [--state-dir DIR] [--max-seconds S]`` loads the installed bundle from the
robot's store (``--bundle`` installs one first: refused unless newer), and then works on what arrives:

* every observation frame (``penalty/<robot>/obs``) is checked (size, finite, column ranges, robot-time
  order, rate) and decided on at once: the strategic command leaves on ``penalty/<robot>/cmd`` carrying the
  frame's sequence number and stamp, and becomes the skill's command for the next tick;
* every robot state (``penalty/<robot>/state``) runs one skill tick on the runner's mirror of the body; the
  clamped joint command leaves on ``penalty/<robot>/joint_cmd`` carrying the state's sequence and stamp;
  when the frames stop (robot time) the skill gets the safe command;
* the e-stop (``penalty/<robot>/estop``, ``penalty/all/estop``) is persisted in ``--state-dir``: safe
  commands from then on, also after a restart;
* bundles pushed to ``penalty/<robot>/bundle`` are verified and installed (:mod:`deploy.bundle_topic`) and
  swapped in only at a safe state (the robot not armed, or no robot state for a second).

Bad input is one line on stderr and exit 2. The runner stops on SIGINT/SIGTERM or ``--max-seconds``; the
last thing it sends is the safe strategic command (defer / stand), and no joint command after it, so the
robot's watchdog puts the robot in damping within two control periods.

Calling loop (what :func:`main` does)::

    runner = Runner("go2", store.load_installed(pub), ZenohBridge(cfg), state_dir=dir)
    runner.start()                      # subscriptions: everything happens in the callbacks
    stop.wait(); runner.close()
"""

from __future__ import annotations

import argparse
import signal
import sys
import threading
import time
from collections.abc import Sequence
from pathlib import Path
from typing import TextIO

import numpy as np

from deploy.bridge import Bridge, Delivery
from deploy.cli import CliError, Parser, positive, run
from deploy.decider import Decider
from deploy.estop import EStopStore
from deploy.install import BundleStore
from deploy.keys import load_public_key
from deploy.manifest import ROBOTS
from deploy.messages import Channel, Command, CommandFlag, Heartbeat, RobotState, StateFlag
from deploy.policy_runtime import policy_from_bundle
from deploy.safety import SafetyConfig
from deploy.skill_host import SkillHost
from deploy.verify import Bundle
from deploy.wire import DecodeError
from deploy.zenoh_config import ZenohOptions, add_zenoh_args, build_config

#: No robot state for this long (runner clock) counts as idle: a safe moment to swap bundles.
IDLE_S = 1.0


class Runner:
    """One robot's policy and skill over a :class:`~deploy.bridge.Bridge` (see the module docstring)."""

    def __init__(self, robot: str, bundle: Bundle, bridge: Bridge, *, state_dir: str | Path,
                 greedy: bool = True, seed: int | None = None, status_out: TextIO | None = None) -> None:
        self.robot = robot
        self.bridge = bridge
        self.estop = EStopStore(state_dir)
        self.status_out = status_out
        self._lock = threading.RLock()
        self._greedy, self._seed = greedy, seed
        self._pending: Bundle | None = None
        self.started = time.monotonic()
        self.last_state_at = -float("inf")
        self.robot_flags = StateFlag(0)
        self.commands = 0
        self.joint_commands = 0
        self.clamped = 0
        self.bad_states = 0
        self.latency_s: list[float] = []
        self.stopped = False
        self._last_frame = (0, 0.0, 0)
        self._load(bundle)

    # ---------------------------------------------------------------- bundles
    def _load(self, bundle: Bundle) -> None:
        m = bundle.manifest
        if m.robot != self.robot:
            raise CliError(f"{bundle.source} is for robot {m.robot}, not {self.robot}")
        self.bundle = bundle
        self.policy = policy_from_bundle(bundle)
        safety = SafetyConfig(decision_period_s=1.0 / m.env.timing.decision_hz)
        self.decider = Decider(self.policy, safety, greedy=self._greedy, rng=np.random.default_rng(self._seed))
        self.host = SkillHost(self.robot, m.env)
        self.num_joints = self.host.facts.num_joints

    def safe_to_swap(self) -> bool:
        """The robot is not armed, or it has sent no state for :data:`IDLE_S`."""
        return not (self.robot_flags & StateFlag.ARMED) or time.monotonic() - self.last_state_at > IDLE_S

    def offer_bundle(self, bundle: Bundle) -> bool:
        """Swap to ``bundle`` now if safe (True), else at the next safe state (False)."""
        with self._lock:
            if self.safe_to_swap():
                self._load(bundle)
                self._pending = None
                return True
            self._pending = bundle
            return False

    # ---------------------------------------------------------------- wiring
    def start(self) -> None:
        b = self.bridge
        b.subscribe(self.robot, Channel.ESTOP, self._on_estop)
        b.subscribe(self.robot, Channel.OBS, self._on_frame)
        b.subscribe(self.robot, Channel.STATE, self._on_state)

    def _on_estop(self, _: Delivery) -> None:
        self.estop.engage("zenoh")

    @property
    def estop_engaged(self) -> bool:
        return self.estop.engaged or self.bridge.estop_engaged

    def _send_command(self, command: Command, ref_seq: int, ref_stamp: float, episode: int) -> None:
        self.host.decide(command.action)
        self.bridge.send(self.robot, Channel.CMD, command.values(), flags=int(command.flags), ref_seq=ref_seq,
                         ref_stamp=ref_stamp, episode=episode)
        self.commands += 1

    def _on_frame(self, d: Delivery) -> None:
        with self._lock:
            if self.stopped:
                return
            if self.estop_engaged and not self.estop.engaged:
                self.estop.engage("zenoh")
            msg = d.msg
            decision = self.decider.on_frame(msg.values, stamp=msg.stamp, episode=msg.episode,
                                             estop=self.estop_engaged)
            if decision is None:
                return
            self._send_command(decision.command, msg.seq, msg.stamp, msg.episode)
            self._last_frame = (msg.seq, msg.stamp, msg.episode)
            self.latency_s.append(time.monotonic() - d.received)
            if len(self.latency_s) > 10000:
                del self.latency_s[:5000]

    def _on_state(self, d: Delivery) -> None:
        with self._lock:
            if self.stopped:
                return
            try:
                state = RobotState.from_message(d.msg, self.num_joints)
            except DecodeError:
                self.bad_states += 1
                return
            self.last_state_at = time.monotonic()
            self.robot_flags = state.flags
            if self._pending is not None and self.safe_to_swap():
                self._load(self._pending)
                self._pending = None
            safe = self.decider.on_robot_time(state.stamp, estop=self.estop_engaged)
            if safe is not None:
                self._send_command(safe, state.frame_seq, state.stamp, state.episode)
            command, changed = self.host.tick(state)
            self.clamped += changed
            self.bridge.send(self.robot, Channel.JOINT_CMD, command.values(), ref_seq=state.seq,
                             ref_stamp=state.stamp, episode=state.episode)
            self.joint_commands += 1

    def stop(self) -> Command:
        """Stop on purpose: the safe strategic command goes out last, and no joint command after it (the
        robot's watchdog then damps within two control periods). Returns the command sent."""
        with self._lock:
            self.stopped = True
            command = self.decider.gate.safe_command(CommandFlag(0))
            seq, stamp, episode = self._last_frame
            self.bridge.send(self.robot, Channel.CMD, command.values(), flags=int(command.flags), ref_seq=seq,
                             ref_stamp=stamp, episode=episode)
            self.commands += 1
            return command

    def heartbeat(self) -> Heartbeat:
        state = 3 if self.estop_engaged else (2 if self.decider.watchdog_safe_sent else int(self.commands > 0))
        return Heartbeat(uptime_s=time.monotonic() - self.started, state=state, frames=self.decider.accepted,
                         rejected=self.bridge.rejected_total + sum(self.decider.refused.values()),
                         commands=self.commands, watchdog_trips=self.decider.gate.watchdog.trips,
                         bundle_version=self.bundle.manifest.version)

    def status_line(self) -> str:
        lat = np.percentile(self.latency_s, [50, 99]) * 1e3 if self.latency_s else (float("nan"),) * 2
        return (f"runner {self.robot}: v{self.bundle.manifest.version} estop={self.estop_engaged} "
                f"frames={self.decider.accepted} refused={dict(self.decider.refused)} cmds={self.commands} "
                f"joint_cmds={self.joint_commands} clamped={self.clamped} trips={self.decider.gate.watchdog.trips} "
                f"decide_ms p50={lat[0]:.3f} p99={lat[1]:.3f}")

    def serve(self, stop: threading.Event, max_seconds: float | None, heartbeat_s: float = 0.5,
              status_s: float = 1.0) -> None:
        """Heartbeats and status lines until ``stop`` or ``max_seconds``; the work happens in callbacks."""
        end = None if max_seconds is None else time.monotonic() + max_seconds
        next_status = time.monotonic()
        while not stop.is_set() and (end is None or time.monotonic() < end):
            with self._lock:
                self.bridge.send(self.robot, Channel.HEARTBEAT, self.heartbeat().values())
                if self.status_out is not None and time.monotonic() >= next_status:
                    print(self.status_line(), file=self.status_out, flush=True)
                    next_status = time.monotonic() + status_s
            stop.wait(heartbeat_s)


# ------------------------------------------------------------------------------------------- CLI
def _parser() -> argparse.ArgumentParser:
    p = Parser(prog="python -m deploy.runner", description="Run a robot's installed policy bundle over Zenoh.")
    p.add_argument("--robot", required=True, choices=ROBOTS)
    p.add_argument("--pubkey", required=True, help="public key PEM of the bundle signer (or key directory)")
    p.add_argument("--store", required=True, help="the robot's bundle store (deploy.bundle install)")
    p.add_argument("--bundle", help="install this bundle into the store first (refused unless newer)")
    p.add_argument("--state-dir", help="where the e-stop is persisted (default: the store)")
    p.add_argument("--max-seconds", type=positive(), help="stop after this long (default: until SIGINT/SIGTERM)")
    p.add_argument("--sample", action="store_true", help="sample actions instead of taking the most probable")
    p.add_argument("--seed", type=int, help="seed for --sample")
    p.add_argument("--status-period", type=positive(), default=1.0, help="seconds between status lines")
    add_zenoh_args(p)
    return p


def _main(args: argparse.Namespace) -> int:
    pub = load_public_key(args.pubkey)
    store = BundleStore(args.store, robot=args.robot)
    if args.bundle:
        record = store.installed()
        from deploy.verify import load_bundle

        offered = load_bundle(args.bundle, pub, robot=args.robot)
        if record is None or (offered.manifest.version, offered.manifest.weights_sha256) != \
                (record.version, record.weights_sha256):
            store.install(args.bundle, pub)
    bundle = store.load_installed(pub)
    options = ZenohOptions.from_args(args)
    config = build_config(options, default_listen=("tcp/127.0.0.1:7457",))
    from deploy.bridge import ZenohBridge
    from deploy.bundle_topic import serve_bundles

    try:
        bridge = ZenohBridge(config)
    except Exception as exc:  # zenoh.ZError: endpoints, TLS files
        raise CliError(f"cannot open Zenoh session ({' '.join(str(exc).split())})") from None
    bridge.declare_alive(f"runner-{args.robot}")          # peers see it vanish however this process ends
    stop = threading.Event()
    previous = {sig: signal.signal(sig, lambda *_: stop.set()) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        runner = Runner(args.robot, bundle, bridge, state_dir=args.state_dir or args.store, greedy=not args.sample,
                        seed=args.seed, status_out=sys.stdout)
        runner.start()
        queryable = serve_bundles(bridge, args.robot, store, pub, runner)
        m = bundle.manifest
        print(f"runner {args.robot}: ready, {m.role} v{m.version} from {m.source.member} (key {bundle.key_id}), "
              f"skill {m.env.skills.shooter if args.robot == 'g1' else m.env.skills.keeper}, "
              f"estop {'ENGAGED' if runner.estop_engaged else 'clear'}", flush=True)
        runner.serve(stop, args.max_seconds, status_s=args.status_period)
        last = runner.stop()
        print(runner.status_line() + f" (stopped; last command {last.action} safe={last.safe})", flush=True)
        queryable.undeclare()
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
        bridge.close()
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """CLI entry point; 0 after a clean stop, 2 for bad input (one line on stderr)."""
    return run(lambda: _main(_parser().parse_args(argv)))


__all__ = ["Runner", "main"]

if __name__ == "__main__":
    sys.exit(main())
