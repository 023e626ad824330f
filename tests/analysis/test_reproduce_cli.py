"""``python -m analysis.reproduce``: argument errors, the output-directory guard, and one tiny run end to end."""

from __future__ import annotations

import contextlib
import json
import signal
from pathlib import Path
from types import SimpleNamespace

import pytest

from analysis import reproduce


@pytest.mark.parametrize("argv", [
    ["--budget", "huge", "--out", "X"],
    ["--out", "X"],
    ["--budget", "tiny", "--out", "X", "--workers", "0"],
    ["--budget", "tiny", "--out", "X", "env.launch.beta=-1"],
])
def test_bad_arguments_are_one_line_and_exit_2(argv, tmp_path, capsys) -> None:
    argv = [str(tmp_path / a) if a == "X" else a for a in argv]
    assert reproduce.main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error:") and len(err.splitlines()) == 1
    assert not (tmp_path / "X").exists()


def test_a_non_empty_out_is_refused_without_force(tmp_path, capsys) -> None:
    (tmp_path / "keep.txt").write_text("x")
    assert reproduce.main(["--budget", "tiny", "--out", str(tmp_path)]) == 2
    assert "--force" in capsys.readouterr().err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["keep.txt"]


@pytest.mark.slow
def test_tiny_budget_end_to_end(tmp_path, capsys) -> None:
    out = tmp_path / "rep"
    code = reproduce.main(["--budget", "tiny", "--out", str(out), "--estimator", str(tmp_path / "no-estimator"),
                           "logging.progress_every_s=60"])
    assert code == 0
    r = json.loads((out / "results.json").read_text())
    assert r["estimator"]["trained_here"] is True and (out / "estimator" / "estimator.json").is_file()
    assert r["run"]["budget"] == "tiny" and r["beta_replay"]["betas"] == [0.8, 1.0]
    assert r["run"]["host"]["machine"] in r["run"]["machine"]       # the CPU model beside the wall time
    assert set(r["responders"]) == {"A/nominal", "A/feint", "D/nominal", "D/feint", "early/feint", "A/reactive",
                                    "D/reactive", "E/reactive", "F/reactive"}
    assert set(r["reactive"]) == {"A", "D", "E", "F"} and len(r["reactive"]["E"]["cumulative_save"]) == 1
    assert len(r["dagger"]["rounds"]) == 1
    assert all(row["episodes"] == 1 for row in r["responders"].values())
    assert {c["status"] for c in r["checks"].values()} <= {"pass", "fail", "not measured"}
    md = (out / "report.md").read_text()
    assert "## Mechanism checks" in md and r["run"]["commit"] in md
    assert {"figures/cumulative_save.png", "figures/terminal_position.png", "figures/state_recording.png"} <= set(
        r["figures"])
    for fig in r["figures"]:
        assert (out / fig).is_file() and Path(fig).suffix == ".png"
    assert len((out / "matches.jsonl").read_text().splitlines()) == 11   # readability + 9 cells + 1 replay
    before = json.loads((out / "results.json").read_text())
    assert reproduce.main(["--rerender", str(out)]) == 0          # text and figures again, same numbers
    after = json.loads((out / "results.json").read_text())
    assert after["responders"] == before["responders"] and after["run"]["rendered_by"]
    assert "rendered from its results.json" in (out / "report.md").read_text()
    # Table II from a league run's own traces (hand-made metrics rows: the counts must come through as given)
    league = tmp_path / "league"
    league.mkdir()
    rows = [{"iteration": i, "coverage_cells": {"p1": {"k": 3, "n": 4}, "p2": {"k": 0, "n": 2}, "pC": {"k": 5, "n": 6}},
             "side_counts": [8, 4], "concentration_m": 8 / 12, "trace_outcomes": {"goal": 4, "save": 8}} for i in (1, 2)]
    (league / "metrics.jsonl").write_text("\n".join(json.dumps(r) for r in rows) + "\n")
    assert reproduce.main(["--league-table", str(out), str(league)]) == 0
    t = json.loads((out / "results.json").read_text())["league_table_ii"]
    assert (t["p1"], t["p2"], t["runs"]["v1"]["pC"]) == ("6/8", "0/4", "10/12")
    assert t["runs"]["v1"]["m"] == pytest.approx(16 / 24) and (out / t["figure"]).is_file()
    md = (out / "report.md").read_text()
    assert "## League runs: Table II from their own traces" in md and "| v1 |" in md and "v2 not run here" in md
    assert json.loads((out / "results.json").read_text())["responders"] == before["responders"]
    assert reproduce.main(["--league-table", str(out), str(league), str(league)]) == 0     # v1 and v2
    r2 = json.loads((out / "results.json").read_text())
    assert set(r2["league_table_ii"]["runs"]) == {"v1", "v2"} and r2["league_table_ii"]["p1"] == "12/16"
    assert not any("league run v2" in x for x in r2["not_built"])
    assert "v2 not run here" not in (out / "report.md").read_text()
    # a league run's policies under the protocols: a hand-made run directory (the report's estimator, fresh
    # policies in the pool), one episode per cell
    run = _league_run(tmp_path / "run", out / "estimator")
    assert reproduce.main(["--league-protocols", str(out), str(run), "1"]) == 0
    r3 = json.loads((out / "results.json").read_text())
    lp = r3["league_protocols"]
    assert set(lp["keeper"]) == {"nominal", "feint", "reactive"} and set(lp["shooter"]) == {"A", "D", "E", "F"}
    assert all(row["save_rate"]["n"] == 1 for row in lp["keeper"].values())
    assert all(row["episodes"] == 1 for row in lp["shooter"].values()) and "not_played" not in lp
    assert not any("--league-protocols" in x for x in r3["not_built"])
    md = (out / "report.md").read_text()
    assert "## Learned league policies under the protocols" in md and "| nominal | league keeper |" in md
    assert "| league shooter | F |" in md
    assert r3["responders"] == before["responders"] and r3["league_table_ii"] == r2["league_table_ii"]
    # without the report's DAgger estimator F is not played, and the report says so
    dagger = Path(r3["dagger"]["dir"])
    dagger.rename(dagger.with_name("moved"))
    assert reproduce.main(["--league-protocols", str(out), str(run), "1"]) == 0
    lp = json.loads((out / "results.json").read_text())["league_protocols"]
    assert set(lp["shooter"]) == {"A", "D", "E"} and "DAgger" in lp["not_played"]["F"]
    assert "| league shooter | F | not played:" in (out / "report.md").read_text()


def _league_run(run: Path, estimator: Path) -> Path:
    """A league run directory as league.evaluate opens it: config.yaml and one fresh member per role."""
    from configs.loader import dump, load
    from configs.schema import RunConfig
    from league.pool import LocalPolicyPool
    from league.run import policy_specs
    from learners.ppo import PPOLearner

    cfg = load(RunConfig, "configs/default.yaml", [f"env.estimator={estimator}", "workers.num_workers=1",
                                                    "workers.envs_per_worker=1"])
    run.mkdir(parents=True)
    dump(cfg, run / "config.yaml")
    pool = LocalPolicyPool(run / "pool")
    for i, (role, spec) in enumerate(policy_specs(cfg).items()):
        w = PPOLearner(spec, cfg.learner, total_updates=1, seed=i).weights()
        pool.add(role, w.tensors, parent_id=None, learner_iteration=0, weights_version=0, obs_shape=spec.obs_shape,
                 action_shape=(spec.n_actions,), head=spec.head, hazard_step=spec.hazard_step)
    return run


def test_league_table_refuses_runs_without_traces(tmp_path, capsys) -> None:
    (tmp_path / "rep").mkdir()
    (tmp_path / "rep" / "results.json").write_text("{}")
    (tmp_path / "run").mkdir()
    (tmp_path / "run" / "metrics.jsonl").write_text('{"iteration": 1}\n')
    assert reproduce.main(["--league-table", str(tmp_path / "rep"), str(tmp_path / "run")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "no iteration with a trace" in err[0]
    assert (tmp_path / "rep" / "results.json").read_text() == "{}"           # nothing written
    assert reproduce.main(["--league-table", str(tmp_path / "rep")]) == 2


def test_league_protocols_refuses_bad_arguments_in_one_line(tmp_path, capsys) -> None:
    (tmp_path / "rep").mkdir()
    (tmp_path / "rep" / "results.json").write_text("{}")
    for argv in (["--league-protocols", str(tmp_path / "rep")],
                 ["--league-protocols", str(tmp_path / "rep"), str(tmp_path / "run"), "many"],
                 ["--league-protocols", str(tmp_path / "rep"), str(tmp_path / "no-run")],
                 ["--league-protocols", str(tmp_path / "none"), str(tmp_path / "run")]):
        assert reproduce.main(argv) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith("error:")
    assert (tmp_path / "rep" / "results.json").read_text() == "{}"           # nothing written


def test_rerender_needs_a_results_file(tmp_path, capsys) -> None:
    assert reproduce.main(["--rerender", str(tmp_path)]) == 2
    assert capsys.readouterr().err.startswith("error:")


@contextlib.contextmanager
def _disk_full_after(limit: int):
    """Every file write of this process past ``limit`` bytes fails (EFBIG), as on a full disk: a plain
    ``write_text`` has then already truncated its file, an atomic write has only lost its temp file."""
    resource = pytest.importorskip("resource")
    before = resource.getrlimit(resource.RLIMIT_FSIZE)
    sigxfsz = signal.signal(signal.SIGXFSZ, signal.SIG_IGN)     # the write fails instead of killing the process
    resource.setrlimit(resource.RLIMIT_FSIZE, (limit, before[1]))
    try:
        yield
    finally:
        resource.setrlimit(resource.RLIMIT_FSIZE, before)
        signal.signal(signal.SIGXFSZ, sigxfsz)


@pytest.mark.parametrize("command", ["--rerender", "--league-table", "--league-protocols"])
def test_a_write_cut_short_leaves_the_finished_results_as_they_were(tmp_path, monkeypatch, command) -> None:
    """--rerender, --league-table and --league-protocols replace a finished reproduction's results.json: a write
    that fails midway (here: the disk fills up) must leave the old file byte for byte, not a torn one."""
    import analysis.dicmap_figures
    import analysis.repro_figures
    import league.run

    rep = tmp_path / "rep"
    rep.mkdir()
    old = json.dumps({"run": {"budget": "tiny"}, "responders": {f"cell{i}": {"save": i} for i in range(100)}},
                     indent=2).encode()
    (rep / "results.json").write_bytes(old)
    (rep / "report.md").write_bytes(b"# the finished report\n")
    # no simulation, git or figures: only the results.json write is left to fail
    monkeypatch.setattr(reproduce, "_commit", lambda: "abc")
    monkeypatch.setattr(reproduce.rr, "differences", lambda results: [])
    monkeypatch.setattr(analysis.repro_figures, "write_figures", lambda results, where: [])
    monkeypatch.setattr(analysis.dicmap_figures, "_posterior_figure", lambda *a: rep / "figures" / "league" / "x.png")
    argv = [command, str(rep)]
    if command == "--league-table":
        league_dir = tmp_path / "league"
        league_dir.mkdir()
        row = {"coverage_cells": {"p1": {"k": 3, "n": 4}, "p2": {"k": 0, "n": 2}, "pC": {"k": 5, "n": 6}},
               "side_counts": [8, 4], "concentration_m": 8 / 12, "trace_outcomes": {"goal": 4, "save": 8}}
        (league_dir / "metrics.jsonl").write_text(json.dumps({"iteration": 1, **row}) + "\n")
        argv.append(str(league_dir))
    elif command == "--league-protocols":
        member = SimpleNamespace(member_id=1, info=SimpleNamespace(member_id=1))
        pool = SimpleNamespace(latest=lambda role: member, get=lambda role, member_id: member)
        cfg = SimpleNamespace(env=SimpleNamespace(estimator="est", launch=SimpleNamespace(beta=0.8)))
        monkeypatch.setattr(league.run, "open_run", lambda run: (cfg, pool))
        monkeypatch.setattr(reproduce, "_league_cells", lambda *a, **k: None)
        argv += [str(tmp_path / "run"), "1"]
    with _disk_full_after(len(old) // 2), pytest.raises(OSError):
        reproduce.main(argv)
    assert (rep / "results.json").read_bytes() == old
    assert (rep / "report.md").read_bytes() == b"# the finished report\n"
    assert sorted(p.name for p in rep.iterdir() if p.is_file()) == ["report.md", "results.json"]   # no temp file
