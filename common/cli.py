"""argparse for every project CLI: a usage error is one line on stderr and exit code 2.

    ap = OneLineParser(prog="python -m league.run", description=...)
    args = ap.parse_args(argv)          # a bad argument: "error: python -m league.run: <message>", exit 2

``--help`` still prints the full usage; only errors are kept to the one line the rest of the program's
refusals use (bad configs, checkpoints, pool members, bundles).
"""

from __future__ import annotations

import argparse
import sys
from typing import NoReturn

EXIT_USAGE = 2


class OneLineParser(argparse.ArgumentParser):
    """An ``ArgumentParser`` whose errors are one line (``error: <prog>: <message>``) and exit 2."""

    def error(self, message: str) -> NoReturn:  # type: ignore[override]
        print(f"error: {self.prog}: {' '.join(message.split())}", file=sys.stderr, flush=True)
        sys.exit(EXIT_USAGE)


__all__ = ["EXIT_USAGE", "OneLineParser"]
