"""argparse for every project CLI: a usage error is one line on stderr and exit code 2.

    ap = OneLineParser(prog="python -m league.run", description=...)
    args = ap.parse_args(argv)          # a bad argument: "error: python -m league.run: <message>", exit 2

``--help`` still prints the full usage; only errors are kept to the one line the rest of the program's
refusals use (bad configs, checkpoints, pool members, bundles).

    if __name__ == "__main__":
        raise SystemExit(run_cli("python -m league.exploit", main))   # Ctrl-C: one line, exit 130
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable
from typing import NoReturn

EXIT_USAGE = 2
#: The shell's code for a program stopped by SIGINT (128 + 2).
EXIT_INTERRUPTED = 130


class OneLineParser(argparse.ArgumentParser):
    """An ``ArgumentParser`` whose errors are one line (``error: <prog>: <message>``) and exit 2."""

    def error(self, message: str) -> NoReturn:  # type: ignore[override]
        print(f"error: {self.prog}: {' '.join(message.split())}", file=sys.stderr, flush=True)
        sys.exit(EXIT_USAGE)


def run_cli(prog: str, main: Callable[[], int | None]) -> int:
    """``main()``'s exit code; a Ctrl-C (KeyboardInterrupt) is one line on stderr and :data:`EXIT_INTERRUPTED`
    instead of a traceback. Files the program already wrote stay as they are (every writer here is atomic)."""
    try:
        return int(main() or 0)
    except KeyboardInterrupt:
        print(f"{prog}: interrupted", file=sys.stderr, flush=True)
        return EXIT_INTERRUPTED


__all__ = ["EXIT_INTERRUPTED", "EXIT_USAGE", "OneLineParser", "run_cli"]
