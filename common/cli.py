"""argparse for every project CLI: a usage error is one line on stderr and exit code 2.

    ap = OneLineParser(prog="python -m league.run", description=...)
    args = ap.parse_args(argv)          # a bad argument: "error: python -m league.run: <message>", exit 2

``--help`` still prints the full usage; only errors are kept to the one line the rest of the program's
refusals use (bad configs, checkpoints, pool members, bundles).

    if __name__ == "__main__":
        raise SystemExit(run_cli("python -m league.exploit", main))   # Ctrl-C: one line, exit 130

SIGTERM (what a cluster scheduler or ``kill`` sends) ends a program the same way, with exit code 143:
:func:`stop_on_sigterm` turns it into :class:`Terminated`, a ``KeyboardInterrupt``, so every clean-up path that
Ctrl-C takes runs for it too. Ray's core worker installs its own SIGTERM handler (a stack dump and an
immediate exit) when ``ray.init`` runs, so :func:`league.workers.connect_ray` takes the signal back.
"""

from __future__ import annotations

import argparse
import signal
import sys
import threading
from collections.abc import Callable
from typing import NoReturn

EXIT_USAGE = 2
#: A program whose Ray connect ran past ``workers.connect_timeout_s`` (:func:`league.workers.connect_ray`).
EXIT_NO_CLUSTER = 3
#: The shell's code for a program stopped by SIGINT (128 + 2).
EXIT_INTERRUPTED = 130
#: The shell's code for a program stopped by SIGTERM (128 + 15).
EXIT_TERMINATED = 143


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised in the main thread by the handler :func:`stop_on_sigterm` installs."""


_sigterm_seen = threading.Event()


def _raise_terminated(signum: int, frame: object) -> None:
    _sigterm_seen.set()                 # Ray's ray.get re-raises a handler's exception as a plain KeyboardInterrupt
    raise Terminated()


def stop_on_sigterm() -> None:
    """Make SIGTERM raise :class:`Terminated` in the main thread (a no-op elsewhere: Python lets only the main
    thread set handlers)."""
    if threading.current_thread() is threading.main_thread():
        _sigterm_seen.clear()
        signal.signal(signal.SIGTERM, _raise_terminated)


def interrupted_exit(err: KeyboardInterrupt) -> tuple[int, str]:
    """(exit code, word) for a stop by Ctrl-C (130, ``interrupted``) or by SIGTERM (143, ``terminated``)."""
    if isinstance(err, Terminated) or _sigterm_seen.is_set():
        return EXIT_TERMINATED, "terminated"
    return EXIT_INTERRUPTED, "interrupted"


class OneLineParser(argparse.ArgumentParser):
    """An ``ArgumentParser`` whose errors are one line (``error: <prog>: <message>``) and exit 2."""

    def error(self, message: str) -> NoReturn:  # type: ignore[override]
        print(f"error: {self.prog}: {' '.join(message.split())}", file=sys.stderr, flush=True)
        sys.exit(EXIT_USAGE)


def run_cli(prog: str, main: Callable[[], int | None]) -> int:
    """``main()``'s exit code; a Ctrl-C (KeyboardInterrupt) is one line on stderr and :data:`EXIT_INTERRUPTED`
    instead of a traceback, a SIGTERM the same with :data:`EXIT_TERMINATED`. Files the program already wrote
    stay as they are (every writer here is atomic)."""
    stop_on_sigterm()
    try:
        return int(main() or 0)
    except KeyboardInterrupt as err:
        code, word = interrupted_exit(err)
        print(f"{prog}: {word}", file=sys.stderr, flush=True)
        return code


__all__ = ["EXIT_INTERRUPTED", "EXIT_NO_CLUSTER", "EXIT_TERMINATED", "EXIT_USAGE", "OneLineParser", "Terminated", "interrupted_exit",
           "run_cli", "stop_on_sigterm"]
