"""The actors.check CLI's own logic: argument errors, the commitment-lead read-out, the revision figure.

The measurements themselves are exercised by the skills' tests at small N; the N = 100 numbers are in
docs/swbc_check.json.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from actors import check
from actors.check_shooter import commitment_lead


def test_bad_episode_count_is_one_line_and_exit_2(capsys) -> None:
    assert check.main(["--episodes", "0"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--episodes" in err[0]


@pytest.mark.parametrize(("prog", "argv", "needle"), [
    ("actors.check", ["--episodes", "many"], "--episodes"),
    ("actors.check", ["--shooter", "nobody"], "--shooter"),
    ("actors.check_shooter", ["--seed", "x"], "--seed"),
    ("actors.check_keeper", ["--episodes", "many"], "--episodes"),
    ("actors.check_keeper", ["--betas", "0.9,fast"], "--betas"),         # its own ap.error after parsing
    ("actors.check_keeper", ["--episodes", "0"], "--episodes"),
])
def test_a_bad_argument_is_one_error_line_not_the_usage(usage_error, prog, argv, needle) -> None:
    import importlib

    line = usage_error(importlib.import_module(prog).main, argv, f"python -m {prog}")
    assert needle in line


def test_bad_override_exits_2_before_simulating() -> None:
    with pytest.raises(SystemExit) as e:
        check.main(["--episodes", "1", "env.launch.beta=-1"])
    assert e.value.code == 2


@pytest.mark.parametrize("flag", ["--figure", "--body-figure"])
def test_an_existing_figure_is_refused_before_simulating(tmp_path, monkeypatch, capsys, flag) -> None:
    """A figure drawn from minutes of episodes is not replaced by the next check: one line naming it, exit 2."""
    import actors.check_keeper
    import actors.check_shooter

    def simulate(*args, **kwargs):
        raise AssertionError("simulated for a figure it must refuse")

    for module, name in ((actors.check_shooter, "shooter_metrics"), (actors.check_shooter, "body_sweep"),
                         (actors.check_keeper, "keeper_metrics")):
        monkeypatch.setattr(module, name, simulate)
    figure = tmp_path / "figure.png"
    figure.write_bytes(b"an earlier check's figure")
    assert check.main(["--episodes", "1", "--body-sweep", "1", flag, str(figure)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: ") and f"{flag} {figure}" in err[0], err
    assert figure.read_bytes() == b"an earlier check's figure"


def test_commitment_lead_interpolates_the_first_drop_below_half() -> None:
    curve = {1.0: 1.0, 0.4: 1.0, 0.3: 0.75, 0.2: 0.25, 0.1: 0.0}
    assert commitment_lead(curve) == pytest.approx(0.25)
    assert math.isnan(commitment_lead({0.6: 0.3, 0.05: 0.0}))       # never reaches 0.5
    assert commitment_lead({0.6: 1.0, 0.05: 0.9}) == 0.05            # never drops below it


def test_revision_figure_is_a_png(tmp_path) -> None:
    shooter = {"revision_success": {"1": 1.0, "0.6": 1.0, "0.3": 0.7, "0.2": 0.1, "0.05": 0.0, "0.1": None},
               "commitment_lead_s": 0.26}
    path = tmp_path / "rev.png"
    check.revision_figure(shooter, str(path))
    data = path.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 5000
    assert np.frombuffer(data[16:24], dtype=">u4").tolist() == [720, 432]     # 6 × 3.6 in at 120 dpi
