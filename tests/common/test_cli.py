"""common.cli: one-line usage errors (exit 2), one-line Ctrl-C (exit 130) and SIGTERM (exit 143)."""

import os
import signal

import pytest

from common.cli import EXIT_INTERRUPTED, EXIT_TERMINATED, OneLineParser, run_cli


def test_usage_error_is_one_line_and_exit_2(capsys):
    ap = OneLineParser(prog="python -m x")
    ap.add_argument("--n", type=int, required=True)
    with pytest.raises(SystemExit) as exc:
        ap.parse_args(["--n", "many"])
    err = capsys.readouterr().err
    assert exc.value.code == 2 and err.startswith("error: python -m x: ") and len(err.strip().splitlines()) == 1


def test_ctrl_c_is_one_line_and_exit_130(capsys):
    def interrupted() -> int:
        raise KeyboardInterrupt

    assert run_cli("python -m x", interrupted) == EXIT_INTERRUPTED == 130
    assert capsys.readouterr().err == "python -m x: interrupted\n"
    assert run_cli("python -m x", lambda: 3) == 3 and run_cli("python -m x", lambda: None) == 0


def test_other_errors_are_not_swallowed():
    def broken() -> int:
        raise ValueError("a real bug")

    with pytest.raises(ValueError, match="a real bug"):
        run_cli("python -m x", broken)


def test_sigterm_is_one_line_and_exit_143(capsys):
    """run_cli takes SIGTERM (a scheduler's stop) and ends the program as Ctrl-C does, with the shell's 143."""
    class NotTaken(Exception):
        pass

    def not_taken(signum, frame):                          # what fires if run_cli leaves SIGTERM alone
        raise NotTaken

    before = signal.signal(signal.SIGTERM, not_taken)
    cleaned = []

    def terminated() -> int:
        try:
            os.kill(os.getpid(), signal.SIGTERM)
            return 0                                       # not reached: the handler raises first
        finally:
            cleaned.append(True)                           # clean-up paths run, as for Ctrl-C

    def interrupted() -> int:
        raise KeyboardInterrupt

    try:
        assert run_cli("python -m x", terminated) == EXIT_TERMINATED == 143
        assert capsys.readouterr().err == "python -m x: terminated\n" and cleaned == [True]
        assert run_cli("python -m x", interrupted) == EXIT_INTERRUPTED     # the next program starts afresh
        assert capsys.readouterr().err == "python -m x: interrupted\n"
    finally:
        signal.signal(signal.SIGTERM, before)


def test_a_sigterm_that_ray_re_raised_as_a_plain_keyboard_interrupt_still_reads_as_sigterm():
    """ray.get turns an exception raised by a signal handler into a plain KeyboardInterrupt; once SIGTERM has
    arrived, that one is still a termination (143), and the next program's Ctrl-C is an interrupt again."""
    from common.cli import Terminated, interrupted_exit, stop_on_sigterm

    before = signal.getsignal(signal.SIGTERM)
    try:
        stop_on_sigterm()
        assert interrupted_exit(KeyboardInterrupt()) == (EXIT_INTERRUPTED, "interrupted")
        with pytest.raises(Terminated):
            os.kill(os.getpid(), signal.SIGTERM)
        assert interrupted_exit(KeyboardInterrupt()) == (EXIT_TERMINATED, "terminated")
        stop_on_sigterm()
        assert interrupted_exit(KeyboardInterrupt()) == (EXIT_INTERRUPTED, "interrupted")
    finally:
        signal.signal(signal.SIGTERM, before)
