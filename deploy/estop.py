"""E-stop persisted on disk, and the operator's tool to engage it, re-arm a robot, or release it.

An :class:`EStopStore` is ``STATE_DIR/estop.json``. Engaging writes it (atomically) before anything else
happens, so a robot process or runner that restarts comes back e-stopped; only :meth:`EStopStore.release`,
run on the robot's own machine (``python -m deploy.estop release --state-dir DIR``), clears it: it cannot be
released over the network. Re-arming (after a watchdog or separation stop) is refused while it is engaged.

    python -m deploy.estop engage  --robot go2|g1|all [--zenoh-config F] [--connect EP]
    python -m deploy.estop arm     --robot go2|g1     [--zenoh-config F] [--connect EP]
    python -m deploy.estop release --state-dir DIR
    python -m deploy.estop status  --state-dir DIR

Calling loop (robot process and runner)::

    estop = EStopStore(state_dir)              # reads what a previous run left
    bridge.subscribe(robot, Channel.ESTOP, lambda d: estop.engage("zenoh"))
    if estop.engaged: ...                      # damping (robot) / safe commands (runner)
"""

from __future__ import annotations

import argparse
import json
import sys
import threading
import time
from collections.abc import Sequence
from pathlib import Path

from common.files import atomic_write_json
from deploy.cli import CliError, Parser, positive, run
from deploy.zenoh_config import ZenohOptions, add_zenoh_args, build_config

ESTOP_FILE = "estop.json"


class EStopStore:
    """A latching e-stop whose engaged state lives in ``state_dir/estop.json``."""

    def __init__(self, state_dir: str | Path) -> None:
        self.path = Path(state_dir) / ESTOP_FILE
        self._lock = threading.Lock()
        self._engaged = self._read()

    def _read(self) -> bool:
        if not self.path.exists():
            return False
        try:
            return bool(json.loads(self.path.read_text(encoding="utf-8")).get("engaged", True))
        except (OSError, ValueError, AttributeError):
            return True          # an unreadable e-stop file counts as engaged (fail safe)

    @property
    def engaged(self) -> bool:
        return self._engaged

    def engage(self, source: str) -> None:
        """Engage and persist (idempotent); the in-memory latch is set even if the disk write fails."""
        with self._lock:
            already = self._engaged
            self._engaged = True
            if not already:
                atomic_write_json(self.path, {"engaged": True, "time": time.time(), "source": source})

    def release(self) -> bool:
        """Clear the e-stop on disk and in memory; False if it was not engaged."""
        with self._lock:
            was = self._engaged or self._read()
            if self.path.exists():
                self.path.unlink()
            self._engaged = False
            return was


def _parser() -> argparse.ArgumentParser:
    p = Parser(prog="python -m deploy.estop", description="Engage, re-arm, release or show a robot's e-stop.")
    sub = p.add_subparsers(dest="cmd", required=True, parser_class=Parser)
    for name, text, robots in (("engage", "e-stop one robot or all (over Zenoh)", ("g1", "go2", "all")),
                               ("arm", "re-arm a robot after a watchdog or separation stop", ("g1", "go2"))):
        s = sub.add_parser(name, help=text)
        s.add_argument("--robot", required=True, choices=robots)
        s.add_argument("--wait", type=positive(), default=2.0, help="seconds to wait for a peer (default 2)")
        add_zenoh_args(s)
    for name in ("release", "status"):
        s = sub.add_parser(name, help=f"{name} the e-stop file of a robot on this machine")
        s.add_argument("--state-dir", required=True)
    return p


def _main(args: argparse.Namespace) -> int:
    if args.cmd in ("release", "status"):
        store = EStopStore(args.state_dir)
        if args.cmd == "status":
            print(f"e-stop {'ENGAGED' if store.engaged else 'released'} ({store.path})")
        else:
            print(f"e-stop released ({store.path})" if store.release() else f"e-stop was not engaged ({store.path})")
        return 0
    from deploy.bridge import ZenohBridge
    from deploy.messages import Channel

    options = ZenohOptions.from_args(args)
    if not options.connect and not (options.config_file and options.config_file.exists()):
        raise CliError("give --connect ENDPOINT (or a --zenoh-config naming the robots' endpoints)")
    with ZenohBridge(build_config(options, default_listen=())) as bridge:
        channel = Channel.ESTOP if args.cmd == "engage" else Channel.ARM
        if not bridge.wait_for_subscriber(args.robot, channel, args.wait):
            raise CliError(f"no peer subscribes to {args.robot}'s {channel.value} within {args.wait} s")
        bridge.send(args.robot, channel, [1.0])
        time.sleep(0.2)
        print(f"{args.cmd} sent to {args.robot}")
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    return run(lambda: _main(_parser().parse_args(argv)))


if __name__ == "__main__":
    sys.exit(main())
