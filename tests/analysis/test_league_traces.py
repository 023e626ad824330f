"""Table II from league traces: cells pooled over iterations, the concentration from pooled side counts, p1/p2
shared across two runs, and one-line errors for runs that cannot give a table."""

import json

import pytest

from analysis.league_traces import pooled_cells, read_trace_rows, table_ii
from analysis.reduced_game import main, posterior
from analysis.stats import Count


def _row(it, p1, p2, pc, sides=None, m=None):
    cell = lambda kn: {"k": kn[0], "n": kn[1]}          # noqa: E731
    row = {"iteration": it, "coverage_cells": {"p1": cell(p1), "p2": cell(p2), "pC": cell(pc)},
           "trace_outcomes": {"goal": p1[1] + p2[1] + pc[1] - p1[0] - p2[0] - pc[0], "save": p1[0] + p2[0] + pc[0]}}
    if sides is not None:
        row["side_counts"] = sides
    row["concentration_m"] = m if m is not None else (max(sides) / sum(sides) if sides else None)
    return row


def test_cells_are_summed_and_the_concentration_pooled_from_side_counts():
    rows = [_row(1, (1, 2), (0, 3), (2, 3), sides=[6, 2]), _row(2, (3, 4), (1, 2), (0, 1), sides=[1, 6])]
    r = pooled_cells(rows)
    assert (r.p1, r.p2, r.pc) == ((4, 6), (1, 5), (2, 4))
    assert r.m == pytest.approx(8 / 15) and r.m_from == "pooled side counts"    # not the mean of 0.75 and 0.857
    assert r.iterations == 2 and r.episodes == 15
    last = pooled_cells(rows, last=1)
    assert (last.p1, last.m) == ((3, 4), pytest.approx(6 / 7))


def test_older_runs_without_side_counts_use_the_weighted_mean_and_say_so():
    rows = [_row(1, (1, 2), (0, 2), (0, 0), m=0.5), _row(2, (0, 0), (0, 4), (1, 4), m=1.0)]
    r = pooled_cells(rows)
    assert r.m == pytest.approx((0.5 * 4 + 1.0 * 8) / 12) and "no side counts" in r.m_from


def test_two_runs_share_p1_and_p2_and_keep_their_own_pc_and_m():
    a = pooled_cells([_row(1, (5, 6), (1, 4), (8, 10), sides=[7, 13])], name="a")
    b = pooled_cells([_row(1, (3, 4), (0, 3), (2, 10), sides=[3, 14])], name="b")
    got = table_ii([a, b], draws=2000, seed=3)
    want = posterior(Count(8, 10), Count(8, 10), Count(1, 7), 13 / 20, draws=2000, seed=3,
                     pc_b=Count(2, 10), m_b=14 / 17)
    assert (got.p1, got.p2) == (Count(8, 10), Count(1, 7))
    assert got.run_a.mu_bar == want.run_a.mu_bar and got.run_b.gain == want.run_b.gain
    assert got.compare.p_pc_lower > 0.9                      # b's deferral cell is clearly lower


def test_runs_that_cannot_give_a_table_are_refused(tmp_path):
    with pytest.raises(ValueError, match="cell pC"):
        table_ii([pooled_cells([_row(1, (1, 2), (0, 3), (0, 0), sides=[3, 2])])])
    with pytest.raises(ValueError, match="no metrics.jsonl"):
        read_trace_rows(tmp_path)
    (tmp_path / "metrics.jsonl").write_text(json.dumps({"iteration": 1}) + "\n")
    with pytest.raises(ValueError, match="no iteration with a trace"):
        read_trace_rows(tmp_path)
    (tmp_path / "metrics.jsonl").write_text("{not json\n")
    with pytest.raises(ValueError, match="not JSON"):
        read_trace_rows(tmp_path)
    with pytest.raises(ValueError, match="last must be"):
        pooled_cells([_row(1, (1, 2), (0, 3), (1, 1), sides=[1, 1])], last=0)


def test_the_cli_reads_a_run_directory(tmp_path, capsys):
    run = tmp_path / "run"
    run.mkdir()
    rows = [_row(1, (4, 5), (0, 6), (3, 4), sides=[9, 6]), {"iteration": 2}]
    (run / "metrics.jsonl").write_text("\n".join(json.dumps(r) for r in rows) + "\n")
    assert main(["from-runs", str(run), "--draws", "500", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["cells"][0]["p1"] == [4, 5] and out["cells"][0]["m"] == pytest.approx(0.6)
    assert "mu_bar" in out and "gain" in out
    assert main(["from-runs", str(tmp_path / "missing")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error:")
