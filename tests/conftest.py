"""Suite-wide settings: keep every Ray process on the loopback interface, render offscreen."""

import os

import pytest

# Ray replaces 127.0.0.1 with the machine's outward address unless cluster mode is off; tests must only
# ever talk over loopback, so turn that resolution off for this process and every child it starts.
os.environ["RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER"] = "0"
os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("WANDB_MODE", "offline")
os.environ.setdefault("WANDB_SILENT", "true")


@pytest.fixture
def usage_error(capsys):
    """``usage_error(main, argv, prog)``: call a CLI's ``main(argv)`` with a bad argument and check what the user
    sees: exit 2 and one stderr line, ``error: <prog>: ...`` (common.cli.OneLineParser), not argparse's usage
    text plus an error. Returns the line."""
    def check(main, argv: list[str], prog: str) -> str:
        with pytest.raises(SystemExit) as exc:
            main(argv)
        err = capsys.readouterr().err
        lines = [ln for ln in err.splitlines() if ln.strip()]
        assert exc.value.code == 2, (exc.value.code, err)
        assert len(lines) == 1 and lines[0].startswith(f"error: {prog}: "), err
        return lines[0]
    return check
