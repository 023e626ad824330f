"""common.cli: one-line usage errors (exit 2) and one-line Ctrl-C (exit 130)."""

import pytest

from common.cli import EXIT_INTERRUPTED, OneLineParser, run_cli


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
