"""The robot runner: a verified bundle's policy at 10 Hz between the robot's observations and its skill.

``python -m deploy.runner --bundle B --pubkey P --robot g1|go2 [--zenoh-listen tcp/127.0.0.1:PORT]
[--connect ENDPOINT] [--max-seconds S]`` verifies the bundle (exit 2 with one line on stderr if it fails),
subscribes to ``penalty/<robot>/obs`` and ``penalty/<robot>/estop``, keeps the last ``history_len`` frames,
and every decision tick publishes a :class:`~deploy.bridge.Command` on ``penalty/<robot>/cmd`` (through the
:mod:`deploy.safety` gate) and, twice a second, a heartbeat on ``penalty/<robot>/heartbeat``. A status line
goes to stdout every second. On exit (``--max-seconds``, SIGINT or SIGTERM) it publishes one last safe command.

History: frames are pushed in arrival order; until ``history_len`` have arrived the oldest one is repeated
(as the training environment pads its histories). After a watchdog trip the window restarts empty, so the
policy never sees a history that spans the gap.

Calling loop (what :func:`main` does)::

    bundle = load_bundle(path, load_public_key(pubkey))
    with ZenohBridge(robot, RUNNER_CHANNELS, listen=listen, connect=connect, frame_dim=D) as bridge:
        runner = PolicyRunner(MlpPolicy(bundle), bridge, safety=SafetyConfig(watchdog_ms=300))
        runner.run(max_seconds=60.0, stop=stop_event)    # calls runner.tick() at rate_hz
"""

from __future__ import annotations

import argparse
import signal
import sys
import threading
import time
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import TextIO

import numpy as np

from deploy.bridge import (
    FLAG_ESTOP,
    FLAG_HELD,
    FLAG_INVALID,
    FLAG_WATCHDOG,
    RUNNER_CHANNELS,
    STATE_ESTOP,
    STATE_NAMES,
    STATE_RUNNING,
    STATE_WAITING,
    STATE_WATCHDOG,
    Bridge,
    Command,
    Heartbeat,
)
from deploy.bundle import BundleError, load_bundle, load_public_key
from deploy.policy_runtime import MlpPolicy, policy_from_bundle
from deploy.safety import SafetyConfig, SafetyGate


class HistoryWindow:
    """The last ``history_len`` observation frames, oldest first, padded with the oldest until full."""

    def __init__(self, history_len: int, frame_dim: int) -> None:
        if history_len < 1 or frame_dim < 1:
            raise ValueError(f"history window needs history_len, frame_dim >= 1, got {history_len}, {frame_dim}")
        self.history_len = history_len
        self.frame_dim = frame_dim
        self._frames: deque[np.ndarray] = deque(maxlen=history_len)

    def __len__(self) -> int:
        return len(self._frames)

    def push(self, values: np.ndarray) -> None:
        """Append one frame (``ValueError`` if it has the wrong size or non-finite values)."""
        v = np.asarray(values, dtype=np.float32).reshape(-1)
        if v.size != self.frame_dim:
            raise ValueError(f"frame has {v.size} values, expected {self.frame_dim}")
        if not np.all(np.isfinite(v)):
            raise ValueError("frame has non-finite values")
        self._frames.append(v.copy())

    def clear(self) -> None:
        """Forget every frame."""
        self._frames.clear()

    def array(self) -> np.ndarray:
        """The history ``[history_len, frame_dim]`` (``ValueError`` while empty)."""
        if not self._frames:
            raise ValueError("history window is empty")
        pad = [self._frames[0]] * (self.history_len - len(self._frames))
        return np.stack([*pad, *self._frames])


@dataclass
class RunnerCounters:
    """What the runner has done so far."""

    ticks: int = 0
    frames: int = 0
    bad_frames: int = 0
    commands: int = 0
    safe_commands: int = 0
    overruns: int = 0


class PolicyRunner:
    """Runs a :class:`~deploy.policy_runtime.MlpPolicy` over a :class:`~deploy.bridge.Bridge` at ``rate_hz``."""

    def __init__(self, policy: MlpPolicy, bridge: Bridge, *, safety: SafetyConfig | None = None,
                 rate_hz: float = 10.0, greedy: bool = True, rng: np.random.Generator | None = None,
                 heartbeat_period_s: float = 0.5, status_period_s: float = 1.0,
                 status_out: TextIO | None = None, clock: Callable[[], float] = time.monotonic) -> None:
        if not rate_hz > 0:
            raise ValueError(f"rate_hz must be > 0, got {rate_hz}")
        self.policy = policy
        self.bridge = bridge
        self.period_s = 1.0 / rate_hz
        self.greedy = greedy
        self.rng = rng if rng is not None else np.random.default_rng()
        self.gate = SafetyGate(policy.n_actions, safe_action=policy.manifest.safe_action, config=safety)
        self.window = HistoryWindow(policy.history_len, policy.frame_dim)
        self.counters = RunnerCounters()
        self.heartbeat_period_s = heartbeat_period_s
        self.status_period_s = status_period_s
        self.status_out = status_out
        self._clock = clock
        self._started = clock()
        self._next_heartbeat = self._started
        self._next_status = self._started
        self._restart_window = False
        self.last_command: Command | None = None
        self.state = STATE_WAITING

    def _name(self, command: Command) -> str:
        if command.safe or command.action < 0:
            return "stand" if command.action < 0 else f"{self.policy.actions[command.action]}(safe)"
        return self.policy.actions[command.action]

    def tick(self) -> Command:
        """One decision: take new frames, ask the policy, pass the safety gate, publish the command."""
        now = self._clock()
        frames = self.bridge.poll_frames()
        if self._restart_window and frames:
            self.window.clear()
            self._restart_window = False
        for frame in frames:
            try:
                self.window.push(frame.values)
            except ValueError:
                self.counters.bad_frames += 1
                continue
            self.gate.observe(frame.received)
            self.counters.frames += 1
        estop = self.bridge.estop_engaged
        proposal: int | None = None
        confidence = 1.0
        if not estop and len(self.window):
            try:
                decision = self.policy.act(self.window.array(), greedy=self.greedy, rng=self.rng)
                proposal, confidence = decision.action, float(decision.probs[decision.action])
            except ValueError:
                proposal = None
        command = self.gate.decide(now, proposal, confidence, estop=estop)
        if command.flags & FLAG_WATCHDOG:
            self._restart_window = True
        self.state = (STATE_ESTOP if command.flags & FLAG_ESTOP else STATE_WATCHDOG if command.flags & FLAG_WATCHDOG
                      else STATE_RUNNING if self.counters.frames else STATE_WAITING)
        self.bridge.send_command(command)
        self.last_command = command
        self.counters.ticks += 1
        self.counters.commands += 1
        self.counters.safe_commands += int(command.safe)
        if now >= self._next_heartbeat:
            self.bridge.send_heartbeat(self.heartbeat(now))
            self._next_heartbeat = now + self.heartbeat_period_s
        if self.status_out is not None and now >= self._next_status:
            print(self.status_line(now), file=self.status_out, flush=True)
            self._next_status = now + self.status_period_s
        return command

    def heartbeat(self, now: float) -> Heartbeat:
        """The runner's heartbeat at ``now``."""
        return Heartbeat(uptime_s=now - self._started, state=self.state, frames=self.counters.frames,
                         rejected=self.bridge.rejected_total + self.counters.bad_frames,
                         commands=self.counters.commands, watchdog_trips=self.gate.watchdog.trips)

    def status_line(self, now: float) -> str:
        """One human-readable progress line."""
        c = self.counters
        cmd = self.last_command
        what = "none" if cmd is None else self._name(cmd)
        flags = [] if cmd is None else [n for bit, n in ((FLAG_WATCHDOG, "watchdog"), (FLAG_ESTOP, "estop"),
                                                          (FLAG_INVALID, "invalid"), (FLAG_HELD, "held"))
                                        if cmd.flags & bit]
        return (f"runner {self.bridge.robot}: t={now - self._started:.1f}s state={STATE_NAMES[self.state]} "
                f"frames={c.frames} rejected={self.bridge.rejected_total + c.bad_frames} ticks={c.ticks} "
                f"safe={c.safe_commands} trips={self.gate.watchdog.trips} overruns={c.overruns} "
                f"cmd={what}{'[' + ','.join(flags) + ']' if flags else ''}")

    def run(self, max_seconds: float | None = None, stop: threading.Event | None = None) -> int:
        """Tick at ``rate_hz`` until ``max_seconds`` pass or ``stop`` is set; returns the number of ticks.

        The last thing sent is a safe command, so the robot is left standing / deferring.
        """
        start = self._clock()
        deadline = None if max_seconds is None else start + max_seconds
        next_tick = start
        ticks = 0
        try:
            while not (stop is not None and stop.is_set()):
                now = self._clock()
                if deadline is not None and now >= deadline:
                    break
                if now < next_tick:
                    wait = next_tick - now
                    if stop is not None:
                        stop.wait(wait)
                    else:
                        time.sleep(wait)
                    continue
                self.tick()
                ticks += 1
                next_tick += self.period_s
                if self._clock() > next_tick:       # fell behind: skip the missed slots
                    self.counters.overruns += 1
                    next_tick = self._clock()
        finally:
            final = self.gate.safe_command(0)
            self.bridge.send_command(final)
            self.last_command = final
        return ticks


# ------------------------------------------------------------------------------------------- CLI
class _Parser(argparse.ArgumentParser):
    """argparse that reports usage errors as one line (exit 2)."""

    def error(self, message: str) -> None:  # type: ignore[override]
        raise BundleError(f"{self.prog}: {message}")


def _parser() -> argparse.ArgumentParser:
    p = _Parser(prog="python -m deploy.runner", description="Run a signed policy bundle on a robot over Zenoh.")
    p.add_argument("--bundle", required=True, help="bundle directory or .tar")
    p.add_argument("--pubkey", required=True, help="public key PEM (or key directory)")
    p.add_argument("--robot", required=True, choices=("g1", "go2"))
    p.add_argument("--zenoh-listen", action="append", default=[], metavar="ENDPOINT",
                   help="Zenoh listen endpoint (repeatable; default tcp/127.0.0.1:7447 when no --connect)")
    p.add_argument("--connect", action="append", default=[], metavar="ENDPOINT",
                   help="Zenoh endpoint of a peer to connect to (repeatable)")
    p.add_argument("--max-seconds", type=float, help="stop after this long (default: run until SIGINT/SIGTERM)")
    p.add_argument("--rate-hz", type=float, default=10.0, help="decision rate (default 10)")
    p.add_argument("--watchdog-ms", type=float, default=300.0, help="observation timeout (default 300 ms)")
    p.add_argument("--min-change-interval", type=float, default=0.0, metavar="S",
                   help="least seconds between changes of the commanded action (default 0: off)")
    p.add_argument("--sample", action="store_true", help="sample actions instead of taking the most probable")
    p.add_argument("--seed", type=int, help="seed for --sample")
    p.add_argument("--status-period", type=float, default=1.0, help="seconds between status lines (default 1)")
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """CLI entry point; 0 after a clean stop, 2 for bad input (one line on stderr)."""
    try:
        args = _parser().parse_args(argv)
        if args.max_seconds is not None and not args.max_seconds > 0:
            raise BundleError("--max-seconds must be > 0")
        safety = SafetyConfig(watchdog_ms=args.watchdog_ms, min_change_interval_s=args.min_change_interval)
        bundle = load_bundle(args.bundle, load_public_key(args.pubkey))
        if bundle.manifest.robot != args.robot:
            raise BundleError(f"bundle {args.bundle} is for robot {bundle.manifest.robot}, not {args.robot}")
        policy = policy_from_bundle(bundle)
    except (BundleError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2

    from deploy.bridge import ZenohBridge

    listen = args.zenoh_listen or ([] if args.connect else ["tcp/127.0.0.1:7447"])
    try:
        bridge = ZenohBridge(args.robot, RUNNER_CHANNELS, listen=listen, connect=args.connect,
                             frame_dim=policy.frame_dim)
    except Exception as exc:  # zenoh.ZError and endpoint errors: report in one line
        print(f"error: cannot open Zenoh session ({' '.join(str(exc).split())})", file=sys.stderr)
        return 2
    stop = threading.Event()
    previous = {sig: signal.signal(sig, lambda *_: stop.set()) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        runner = PolicyRunner(policy, bridge, safety=safety, rate_hz=args.rate_hz, greedy=not args.sample,
                              rng=np.random.default_rng(args.seed), status_period_s=args.status_period,
                              status_out=sys.stdout)
        m = bundle.manifest
        print(f"runner {args.robot}: ready, {m.role} policy from {m.source.member} (key {bundle.key_id}), "
              f"obs {bridge.key(RUNNER_CHANNELS[0])} [{m.obs.history_len}x{m.obs.frame_dim}], "
              f"listen {listen or '-'} connect {args.connect or '-'}", flush=True)
        ticks = runner.run(max_seconds=args.max_seconds, stop=stop)
        print(runner.status_line(time.monotonic()) + f" (stopped after {ticks} ticks)", flush=True)
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
        bridge.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
