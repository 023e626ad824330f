"""league.evaluate and league.exploit on a tiny finished run: JSON output, bad input is one line and exit 2."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

FAST = ["env.skills.shooter=hold", "env.skills.keeper=hold", "env.timing.max_episode_s=1.0",
        "league.record_eval=0", "league.exploit_iterations=0"]


def _run(module: str, *args: str, timeout: int = 300) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", module, *args], capture_output=True, text=True, timeout=timeout)


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    d = tmp_path_factory.mktemp("cli") / "run"
    proc = _run("league.run", "--config", "configs/smoke.yaml", "--local", "--run-dir", str(d), *FAST)
    assert proc.returncode == 0, proc.stderr
    return d


@pytest.mark.parametrize("responder,initiator", [("latest", "nominal"), ("meta", "latest"), ("0", "meta"),
                                                ("latest", "reactive")])
def test_evaluate_prints_the_save_rate_with_its_interval(run_dir, responder, initiator):
    proc = _run("league.evaluate", str(run_dir), "--responder", responder, "--initiator", initiator,
                "--episodes", "4", "--seed", "3", "--local", "--json")
    assert proc.returncode == 0, proc.stderr
    out = json.loads(proc.stdout)
    s = out["save_rate"]
    assert s["n"] == 4 and s["lo"] <= s["value"] and s["lo"] < s["hi"]
    assert sum(out["outcomes"].values()) == 4 and out["outcomes"]["timeout"] == 4     # hold skills never kick
    assert "concentration_m" in out and out["revisions_per_episode"] >= 0
    assert set(out["coverage_cells"]) == {"p1", "p2", "pC"}
    assert (out["feint_switch_decision"] is None) == (initiator != "feint")
    again = _run("league.evaluate", str(run_dir), "--responder", responder, "--initiator", initiator,
                 "--episodes", "4", "--seed", "3", "--local", "--json")
    assert json.loads(again.stdout) == out                       # same seed, same episodes


def test_evaluate_all_sweeps_every_member_and_draws_the_curve(run_dir, tmp_path):
    """--responder all: one row per pool member, each equal to that member evaluated alone (same episodes);
    the PNG is written once and never overwritten."""
    fig = tmp_path / "curve.png"
    proc = _run("league.evaluate", str(run_dir), "--responder", "all", "--initiator", "nominal", "--episodes", "3",
                "--seed", "1", "--local", "--json", "--figure", str(fig))
    assert proc.returncode == 0, proc.stderr
    out = json.loads(proc.stdout)
    members = sorted(int(p.stem.split("-")[1]) for p in (run_dir / "pool").glob("responder-*.json"))
    assert out["swept"] == "responder" and [r["member"] for r in out["curve"]] == members and len(members) > 1
    assert [r["learner_iteration"] for r in out["curve"]] == sorted(r["learner_iteration"] for r in out["curve"])
    one = _run("league.evaluate", str(run_dir), "--responder", str(members[-1]), "--initiator", "nominal",
               "--episodes", "3", "--seed", "1", "--local", "--json")
    alone = json.loads(one.stdout)
    assert out["curve"][-1]["save_rate"] == alone["save_rate"] and out["curve"][-1]["outcomes"] == alone["outcomes"]
    assert fig.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    before = fig.read_bytes()
    again = _run("league.evaluate", str(run_dir), "--responder", "all", "--episodes", "1", "--local",
                 "--figure", str(fig))
    assert again.returncode == 2 and "exists" in again.stderr and fig.read_bytes() == before


@pytest.mark.parametrize("args,needle", [
    (["--responder", "all", "--initiator", "all"], "one role at a time"),
    (["--figure", "x.png"], "capability curve"),
    (["--responder", "99"], "--responder '99'"),
    (["--responder", "nominal"], "--responder 'nominal'"),
    (["--initiator", "sideways"], "--initiator 'sideways'"),
    (["--initiator", "feint"], "nominal contact time"),          # the hold shooter never kicks
])
def test_evaluate_bad_choices_exit_2(run_dir, args, needle):
    proc = _run("league.evaluate", str(run_dir), *args, "--episodes", "2", "--local")
    assert proc.returncode == 2 and needle in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1


def test_evaluate_and_exploit_refuse_a_directory_that_is_no_run(tmp_path):
    for module in ("league.evaluate", "league.exploit"):
        proc = _run(module, str(tmp_path), "--local")
        assert proc.returncode == 2 and "not a run directory" in proc.stderr
        assert len(proc.stderr.strip().splitlines()) == 1


def test_exploit_reports_first_gains_and_intervals(run_dir):
    proc = _run("league.exploit", str(run_dir), "--iterations", "1", "--episodes", "4", "--local", "--json")
    assert proc.returncode == 0, proc.stderr
    out = json.loads(proc.stdout)
    e = out["exploitability"]
    # hold skills: every episode is a timeout, saved whoever plays; nobody can gain
    assert e["value"] == 0.0 and e["lo"] < 0 < e["hi"]
    assert e["br_responder_save_rate"]["n"] == 4 and e["meta_save_rate"]["k"] == 4
    assert out["iterations"] == 1 and len(e["br_curves"]["initiator"]) == 1
    bad = _run("league.exploit", str(run_dir), "--iterations", "0", "--local")
    assert bad.returncode == 2 and len(bad.stderr.strip().splitlines()) == 1


def test_exploit_re_solves_the_final_payoffs_with_another_meta_solver(run_dir):
    """--meta-solver: the same pool and cells, the mixture of the named solver (uniform here, where the run's
    Nash on its all-timeout cells is pure)."""
    sizes = {r: len(list((run_dir / "pool").glob(f"{r}-*.json"))) for r in ("initiator", "responder")}
    outs = {}
    for solver in ("nash", "uniform"):
        proc = _run("league.exploit", str(run_dir), "--meta-solver", solver, "--iterations", "1", "--episodes", "2",
                    "--local", "--json")
        assert proc.returncode == 0, proc.stderr
        outs[solver] = json.loads(proc.stdout)
        assert outs[solver]["meta_solver"] == solver
    assert all(n > 1 for n in sizes.values())
    for role, n in sizes.items():
        assert outs["uniform"]["meta_strategy"][role] == pytest.approx([1.0 / n] * n)
        assert outs["nash"]["meta_strategy"][role] != outs["uniform"]["meta_strategy"][role]
    bad = _run("league.exploit", str(run_dir), "--meta-solver", "alpharank", "--local")
    assert bad.returncode == 2 and "invalid choice" in bad.stderr and len(bad.stderr.strip().splitlines()) == 1


def test_exploit_against_a_scripted_shooter_trains_only_a_keeper(run_dir):
    proc = _run("league.exploit", str(run_dir), "--against", "nominal", "--init", "latest", "--iterations", "2",
                "--episodes", "4", "--local", "--json")
    assert proc.returncode == 0, proc.stderr
    out = json.loads(proc.stdout)
    b = out["best_response"]
    assert out["init"] == "latest" and b["against"] == "nominal" and len(b["curve"]) == 2
    # hold skills: every episode is a timeout, saved whatever the keeper does
    assert b["save_rate"]["n"] == 4 and b["save_rate"]["k"] == 4 and b["outcomes"]["timeout"] == 4
    assert "exploitability" not in out
    best = _run("league.exploit", str(run_dir), "--against", "nominal", "--init", "best", "--iterations", "1",
                "--episodes", "2", "--local", "--json")
    assert best.returncode == 0, best.stderr
    assert json.loads(best.stdout)["init"] == "latest"        # no payoff cells against a scripted shooter
    for args, needle in ((["--against", "lob"], "invalid choice"), (["--against", "feint"], "error:")):
        bad = _run("league.exploit", str(run_dir), *args, "--iterations", "1", "--episodes", "2", "--local")
        assert bad.returncode == 2 and needle in bad.stderr, bad.stderr
        assert len(bad.stderr.strip().splitlines()) == 1
