"""What every deploy CLI shares: usage errors and bad input as one line on stderr with exit code 2.

Calling loop (each ``python -m deploy.<tool>``)::

    def main(argv=None) -> int:
        return run(lambda: _main(_parser().parse_args(argv)))    # _main returns 0, raises CliError & co.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable

from configs.loader import ConfigError
from deploy.manifest import BundleError

EXIT_BAD_INPUT = 2


class CliError(ValueError):
    """Bad input to a CLI: printed as ``error: <message>``, exit 2."""


class Parser(argparse.ArgumentParser):
    """argparse that reports usage errors as :class:`CliError` (one line, exit 2) instead of printing usage."""

    def error(self, message: str) -> None:  # type: ignore[override]
        raise CliError(f"{self.prog}: {message}")


def one_line(exc: BaseException) -> str:
    """The exception's message on one line."""
    text = " ".join(str(exc).split())
    if isinstance(exc, OSError) and not text:
        text = f"{exc.filename or ''} {exc.strerror or ''}".strip()
    return text or type(exc).__name__


def run(body: Callable[[], int]) -> int:
    """Run a CLI body; bad input (CliError, BundleError, ConfigError, ValueError, OSError) → one line, exit 2."""
    try:
        return body()
    except (CliError, BundleError, ConfigError, ValueError, OSError) as exc:
        print(f"error: {one_line(exc)}", file=sys.stderr, flush=True)
        return EXIT_BAD_INPUT


def positive(kind: type = float) -> Callable[[str], float]:
    """An argparse type: a finite number > 0."""
    def parse(text: str) -> float:
        try:
            v = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
        if not (v > 0 and v < float("inf")):
            raise argparse.ArgumentTypeError(f"must be > 0, got {text}")
        return v
    return parse


__all__ = ["CliError", "EXIT_BAD_INPUT", "Parser", "one_line", "positive", "run"]
