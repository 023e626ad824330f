"""The league training-dynamics figure renders from synthetic metrics, with gaps and missing keys."""

import json
import math
import struct
from pathlib import Path

import numpy as np

from league.figures import load_metrics, main, series, training_dynamics_figure

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def synthetic_metrics(n: int = 50, seed: int = 0) -> list[dict]:
    rng = np.random.default_rng(seed)
    rows = []
    for it in range(1, n + 1):
        rows.append({
            "iteration": it,
            "live_save_rate": float(np.clip(0.35 + 0.2 * (1 - math.exp(-it / 15)) + rng.normal(0, 0.05), 0, 1)),
            "switches_per_episode": float(1.5 * (1 - math.exp(-it / 20)) + abs(rng.normal(0, 0.1))),
            "responder_action_std": 0.2 + 0.8 * math.exp(-it / 30),
            "save_rate_vs_archive": 0.4 + 0.004 * it if it % 10 == 0 else None,
            "initiator/entropy": 0.69 * math.exp(-it / 50),
            "responder/entropy": 1.09 * math.exp(-it / 40),
            "trace_save_rate": {"value": 0.5, "lo": 0.3, "hi": 0.7, "k": 6, "n": 12} if it % 2 else None,
            "revisions_per_episode": 3.0 * math.exp(-it / 20),
            "responder_wait": 0.33 + 0.6 * (1 - math.exp(-it / 20)),
            "responder_read": 0.3 + 0.5 * (1 - math.exp(-it / 30)),
            "concentration_m": 0.5 + 0.1 * math.exp(-it / 10),
        })
    rows[6]["live_save_rate"] = None
    rows[7]["switches_per_episode"] = float("nan")
    del rows[8]["responder_action_std"]
    return rows


def write_runs(root, names: list[str]) -> list[str]:
    """A run directory per name under ``root``, each with 12 synthetic metrics lines (seed = its position)."""
    for k, name in enumerate(names):
        (root / name).mkdir()
        (root / name / "metrics.jsonl").write_text("\n".join(json.dumps(r) for r in synthetic_metrics(12, seed=k)))
    return [str(root / name) for name in names]


def png_size(path) -> tuple[int, int]:
    data = path.read_bytes()
    assert data[:8] == PNG_MAGIC and data[12:16] == b"IHDR"
    return struct.unpack(">II", data[16:24])


def test_full_figure(tmp_path):
    out = training_dynamics_figure(synthetic_metrics(), tmp_path / "figures" / "dyn.png")
    assert out == tmp_path / "figures" / "dyn.png" and out.is_file()
    w, h = png_size(out)
    assert 1000 < w < 3000 and 500 < h < 2000 and w > h          # 3 x 2 panels
    assert out.stat().st_size > 30_000
    assert [p.name for p in out.parent.iterdir()] == ["dyn.png"]  # no temp file left


def test_minimal_and_empty_metrics(tmp_path):
    only_some = [{"iteration": i, "live_save_rate": 0.5} for i in range(3)] + [{"live_save_rate": None}]
    w, h = png_size(training_dynamics_figure(only_some, tmp_path / "min.png"))
    w_empty, _ = png_size(training_dynamics_figure([], tmp_path / "empty.png"))
    assert w_empty == w and w > h                                # the same 3 x 2 layout, gaps say so


def test_payoff_figure_shows_every_cell(tmp_path):
    from league.figures import payoff_figure

    payoff = {"save_rate": [[0.5, None], [1.0, 0.25]], "lo": [[0.2, None], [0.8, 0.1]],
              "hi": [[0.8, None], [1.0, 0.5]], "episodes": [[8, 0], [8, 16]]}
    out = payoff_figure(payoff, tmp_path / "p.png", {"initiator": [0.5, 0.5], "responder": [1.0, 0.0]})
    w, h = png_size(out)
    assert w > 400 and h > 400 and out.stat().st_size > 10_000


def test_series_sorts_and_fills_gaps():
    rows = [{"iteration": 3, "x": 1.0}, {"iteration": 1, "x": None}, {"iteration": 2, "x": True}, {"x": 4}]
    x, y = series(rows, "x")
    assert list(x) == [1, 2, 3, 4]
    assert np.isnan(y[0]) and np.isnan(y[1]) and list(y[2:]) == [1.0, 4.0]


def test_cli_reads_metrics_jsonl(tmp_path, capsys):
    lines = [json.dumps(r) for r in synthetic_metrics(12)]
    (tmp_path / "metrics.jsonl").write_text("\n".join(lines) + '\n{"iteration": 13, "live_sa')   # torn last line
    assert len(load_metrics(tmp_path / "metrics.jsonl")) == 12
    assert main([str(tmp_path)]) == 0
    out = tmp_path / "figures" / "training_dynamics.png"
    assert capsys.readouterr().out.strip() == str(out)
    assert png_size(out)[0] > 1000


def test_compare_styles_colour_by_seed_and_style_by_config():
    from league.figures import compare_styles

    look = compare_styles(["sc50-s0", "sc50-s1", "sc50rf-s0", "league-d2", "run-s1x"])
    assert look["sc50-s0"][0] == look["sc50rf-s0"][0] != look["sc50-s1"][0]      # one colour per seed
    assert look["sc50-s0"][1] == look["sc50-s1"][1] != look["sc50rf-s0"][1]      # one style per config
    assert look["league-d2"][0] == "C3" and look["run-s1x"][0] == "C4"          # no seed suffix: its position


def test_cli_refuses_an_out_that_is_not_a_png(tmp_path, usage_error):
    """``--out RUN/metrics.jsonl`` (a slip for the run's own file) is refused: the PNG would replace it."""
    run = write_runs(tmp_path, ["cfg-s0"])[0]
    metrics = Path(run) / "metrics.jsonl"
    before = metrics.read_bytes()
    line = usage_error(main, [run, "--out", str(metrics)], "python -m league.figures")
    assert str(metrics) in line and metrics.read_bytes() == before


def test_cli_compares_runs(tmp_path, capsys):
    import pytest

    runs = write_runs(tmp_path, ["cfg-s0", "cfg-s1"])
    out = tmp_path / "cmp.png"
    assert main([*runs, "--out", str(out)]) == 0
    assert capsys.readouterr().out.strip() == str(out)
    w, h = png_size(out)
    assert w > 1500 and w > 2 * h                                   # three panels side by side
    for bad in ([*runs], [runs[0], str(tmp_path / "missing"), "--out", str(tmp_path / "x.png")]):
        with pytest.raises(SystemExit) as exc:
            main(bad)
        assert exc.value.code == 2
    assert not (tmp_path / "x.png").exists()


def test_cli_labels_compared_runs(tmp_path, capsys, monkeypatch):
    import pytest

    import league.figures as figures

    runs = write_runs(tmp_path, ["a", "b"])
    drawn = {}
    monkeypatch.setattr(figures, "compare_figure", lambda runs, out: drawn.setdefault("labels", list(runs)) and out)
    out = str(tmp_path / "cmp.png")
    assert main([*runs, "--out", out, "--label", "default-s0", "--label", "nobonus-s0"]) == 0
    assert drawn["labels"] == ["default-s0", "nobonus-s0"]          # in RUN_DIR order, not the directory names
    for bad in ([*runs, "--out", out, "--label", "x-s0"],                         # one label for two runs
                [*runs, "--out", out, "--label", "x-s0", "--label", "x-s0"],      # two runs, one label twice
                [runs[0], "--label", "x-s0"]):                                    # nothing compared
        with pytest.raises(SystemExit) as exc:
            main(bad)
        assert exc.value.code == 2
    assert "--label" in capsys.readouterr().err
