"""league.run end to end on tiny configs: run directory, split-run equivalence, bad input."""

import json
import os
import subprocess
import sys

import numpy as np
import pytest

from league.checkpoint import run_arrays

FAST = ["env.skills.shooter=hold", "env.skills.keeper=hold", "env.timing.max_episode_s=1.0",
        "league.record_eval=0"]


def run(*args, timeout=300):
    return subprocess.run([sys.executable, "-m", "league.run", *args], capture_output=True, text=True,
                          timeout=timeout)


def test_local_run_writes_the_run_directory(tmp_path):
    """The smoke config as shipped: real skills, real kicks, MCAP recordings and the figure."""
    d = tmp_path / "run"
    proc = run("--config", "configs/smoke.yaml", "--local", "--run-dir", str(d))
    assert proc.returncode == 0, proc.stderr
    for name in ("config.yaml", "metrics.jsonl", "summary.json", "pool", "checkpoints"):
        assert (d / name).exists(), name
    summary = json.loads((d / "summary.json").read_text())
    for key in ("iterations", "env_steps", "episodes", "lost_episodes", "pool_size", "payoff",
                "meta_strategy", "restricted_nashconv", "save_rate_vs_archive", "outcomes", "trace",
                "exploitability"):
        assert key in summary
    assert summary["iterations"] == 3 and summary["lost_episodes"] == 0
    assert summary["pool_size"] == {"initiator": 4, "responder": 4}
    lines = [json.loads(s) for s in (d / "metrics.jsonl").read_text().splitlines()]
    assert [x["iteration"] for x in lines] == [1, 2, 3]
    assert "[league] it 3/3" in proc.stdout
    assert summary["episodes"] == 24 and summary["env_steps"] > 0
    payoff = summary["payoff"]
    assert sum(sum(row) for row in payoff["episodes"]) == summary["eval_episodes"]
    assert all(lo <= hi for rl, rh in zip(payoff["lo"], payoff["hi"], strict=True)
               for lo, hi in zip(rl, rh, strict=True))
    assert max(max(row) for row in payoff["episodes"]) == 4            # wide cells were re-played (2 -> 4)
    assert sum(summary["outcomes"]["eval"].values()) == summary["eval_episodes"]
    assert sum(summary["outcomes"]["train"].values()) == summary["episodes"]
    assert set(summary["outcomes"]["eval"]) == {"goal", "save", "miss", "fall", "timeout"}
    for line in lines:                                                 # physical traces every iteration
        assert line["trace_save_rate"]["n"] == 2 and "concentration_m" in line
        assert line["trace_s"] > 0 and line["payoff_s"] > 0               # payoff cells are played every iteration
        parts = line["collect_s"] + line["update_s"] + line["trace_s"] + line["payoff_s"]
        assert parts == pytest.approx(line["iteration_s"], abs=0.01)
        assert set(line["coverage_cells"]) == {"p1", "p2", "pC"} and line["revisions_per_episode"] >= 0
    split = summary["time_s"]                                          # where the wall time went
    assert split["collect"] == pytest.approx(sum(x["collect_s"] for x in lines), abs=0.2)
    assert split["exploit"] > 0 and sum(split.values()) <= summary["wall_s"]
    assert summary["host"]["cpu_count"] == os.cpu_count() and summary["host"]["machine"]   # wall time's hardware
    exploit = summary["exploitability"]
    for which in ("first", "last"):
        e = exploit[which]
        assert e["lo"] <= e["value"] <= e["hi"] and len(e["br_curves"]["responder"]) == 1
    assert (d / "figures" / "payoff_matrix.png").read_bytes()[:4] == b"\x89PNG"
    recordings = sorted((d / "recordings").glob("*.mcap"))
    assert recordings, "evaluation episodes are recorded"
    from league.recording import read_episode_mcap

    records, episode = read_episode_mcap(recordings[0])
    assert records and episode["outcome"] in ("goal", "save", "miss", "fall", "timeout")
    png = (d / "figures" / "training_dynamics.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n"




def test_self_play_episodes_train_both_roles_and_count_once(tmp_path):
    """league.self_play_episodes: each iteration adds live-vs-live episodes that both learners train on (so
    they count once in the episode totals), and best responses warm-started from the newest members."""
    d = tmp_path / "sp"
    proc = run("--config", "configs/smoke.yaml", "--local", "--run-dir", str(d), *FAST,
               "league.self_play_episodes=3", "league.exploit_init=latest")
    assert proc.returncode == 0, proc.stderr
    summary = json.loads((d / "summary.json").read_text())
    assert summary["episodes"] == 3 * (4 * 2 + 3) and summary["lost_episodes"] == 0
    assert sum(summary["outcomes"]["train"].values()) == summary["episodes"]
    assert summary["exploitability"]["init"] == "latest"
    assert summary["exploitability"]["first"]["start_members"] == {"initiator": 3, "responder": 3}
    again = subprocess.run([sys.executable, "-m", "league.exploit", str(d), "--local", "--snapshot", "both",
                            "--json"], capture_output=True, text=True, timeout=300)
    assert again.returncode == 0, again.stderr
    again = json.loads(again.stdout)                                   # the CLI repeats what the run measured
    assert again["init"] == "latest" and again["first"] == summary["exploitability"]["first"]
    assert again["last"] == summary["exploitability"]["last"]
    p = summary["exploitability"]["p_last_le_half_first"]
    assert 0.0 <= p <= 1.0 and again["p_last_le_half_first"] == p
    plain = tmp_path / "plain"
    assert run("--config", "configs/smoke.yaml", "--local", "--run-dir", str(plain), *FAST).returncode == 0
    for role in ("initiator", "responder"):                            # the self-play steps joined both
        steps = {k: [json.loads(s)[f"{role}/num_steps"] for s in (k / "metrics.jsonl").read_text().splitlines()]
                 for k in (d, plain)}
        assert all(a > b for a, b in zip(steps[d], steps[plain], strict=True)), (role, steps)


def test_strike_branches_reach_the_responders_training_and_its_metrics(tmp_path):
    """league.strike_branches: the keeper's training episodes that reach the strike with it still ready are
    replayed from there; the replays are logged per iteration and join the responder's batch only."""
    d = tmp_path / "sb"                                               # real skills: the hold shooter never kicks
    proc = run("--config", "configs/smoke.yaml", "--local", "--run-dir", str(d), "league.record_eval=0",
               "league.iterations=1", "league.exploit_iterations=0", "league.strike_branches=2")
    assert proc.returncode == 0, proc.stderr
    (line,) = [json.loads(s) for s in (d / "metrics.jsonl").read_text().splitlines()]
    assert line["strike_branches"] > 0 and line["strike_branches"] % 2 == 0, line
    assert 0.0 <= line["strike_branch_save_rate"] <= 1.0
    summary = json.loads((d / "summary.json").read_text())
    assert summary["episodes"] == 4 * 2                                # replays are not episodes


def test_the_responder_learns_with_its_own_entropy_coefficient(tmp_path):
    """learner.responder_entropy_scale reaches the league's responder learner and only it."""
    d = tmp_path / "ent"
    proc = run("--config", "configs/smoke.yaml", "--local", "--run-dir", str(d), *FAST, "league.iterations=2",
               "learner.entropy_coef=0.02", "learner.entropy_coef_end=null", "learner.responder_entropy_scale=0")
    assert proc.returncode == 0, proc.stderr
    lines = [json.loads(s) for s in (d / "metrics.jsonl").read_text().splitlines()]
    assert [(x["initiator/entropy_coef"], x["responder/entropy_coef"]) for x in lines] == [(0.02, 0.0)] * 2


@pytest.mark.parametrize("critic", ["history", "privileged"])
def test_split_run_is_bitwise_identical(tmp_path, critic):
    a, b = tmp_path / "a", tmp_path / "b"
    fast = [*FAST, f"learner.critic={critic}"]
    assert run("--config", "configs/smoke.yaml", "--local", "--run-dir", str(a), *fast).returncode == 0
    p1 = run("--config", "configs/smoke.yaml", "--local", "--run-dir", str(b), "--stop-after", "1", *fast)
    assert p1.returncode == 0, p1.stderr
    p2 = run("--resume", str(b), "--local")
    assert p2.returncode == 0, p2.stderr
    sa, sb = run_arrays(a), run_arrays(b)
    assert sa.keys() == sb.keys()
    for k in sa:
        assert np.array_equal(sa[k], sb[k]), k
    pa = json.loads((a / "pool" / "payoffs.json").read_text())
    pb = json.loads((b / "pool" / "payoffs.json").read_text())
    assert pa == pb
    la = [json.loads(s) for s in (a / "metrics.jsonl").read_text().splitlines()]
    lb = [json.loads(s) for s in (b / "metrics.jsonl").read_text().splitlines()]
    assert [x["iteration"] for x in lb] == [1, 2, 3]
    assert [x["initiator/policy_loss"] for x in la] == [x["initiator/policy_loss"] for x in lb]
    if critic == "privileged":                     # the critic state's statistics are checkpointed too
        assert any("critic_norm" in k for k in sa)


def test_ctrl_c_stops_with_one_line_and_the_run_resumes(tmp_path):
    """SIGINT (Ctrl-C) mid-run: exit 130 with one line that says how to continue, no traceback; --resume then
    finishes the run from its last complete checkpoint without repeating a metrics line."""
    import signal
    import time

    d = tmp_path / "r"
    def start(*args):                                  # SIGINT at its default, as a terminal starts programs
        return subprocess.Popen([sys.executable, "-m", *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                text=True, preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))

    proc = start("league.run", "--config", "configs/smoke.yaml", "--local", "--run-dir", str(d), *FAST)
    try:
        deadline = time.monotonic() + 240
        while not ((d / "metrics.jsonl").exists() and (d / "metrics.jsonl").read_text().strip()):
            assert proc.poll() is None and time.monotonic() < deadline, "the run ended before its first iteration"
            time.sleep(0.1)
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=60)
    finally:
        proc.kill()
    assert proc.returncode == 130, err
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1
    assert f"--resume {d}" in err
    resumed = run("--resume", str(d), "--local")
    assert resumed.returncode == 0, resumed.stderr
    lines = [json.loads(s) for s in (d / "metrics.jsonl").read_text().splitlines()]
    assert [x["iteration"] for x in lines] == [1, 2, 3]
    assert json.loads((d / "summary.json").read_text())["iterations"] == 3
    before = {p: p.read_bytes() for p in d.rglob("*") if p.is_file()}
    exploit = start("league.exploit", str(d), "--local", "--iterations", "200")
    try:
        line = exploit.stdout.readline()               # its first progress line: inside the best-response loop
        while line and not line.startswith("[exploit]"):
            line = exploit.stdout.readline()
        assert line and exploit.poll() is None, "league.exploit ended before it could be interrupted"
        exploit.send_signal(signal.SIGINT)
        _, err = exploit.communicate(timeout=60)
    finally:
        exploit.kill()
    assert exploit.returncode == 130 and err.strip().splitlines() == ["python -m league.exploit: interrupted"]
    assert {p: p.read_bytes() for p in d.rglob("*") if p.is_file()} == before    # the run is untouched


def test_unknown_key_exits_2(tmp_path):
    proc = run("--config", "configs/smoke.yaml", "--local", "--run-dir", str(tmp_path / "r"), "league.bogus=1")
    assert proc.returncode == 2
    assert "league.bogus" in proc.stderr and len(proc.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "r").exists()


def test_unusable_learner_device_exits_2(tmp_path):
    import torch

    if torch.cuda.is_available():
        pytest.skip("a CUDA device is present")
    proc = run("--config", "configs/smoke.yaml", "--local", "--run-dir", str(tmp_path / "r"), "learner.device=cuda")
    assert proc.returncode == 2 and "learner.device" in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1 and not (tmp_path / "r").exists()


def test_unanswering_ray_address_exits_2(tmp_path):
    proc = run("--config", "configs/smoke.yaml", "--run-dir", str(tmp_path / "r"),
               "workers.ray_address=127.0.0.1:1", *FAST, timeout=60)
    assert proc.returncode == 2
    assert "workers.ray_address" in proc.stderr and len(proc.stderr.strip().splitlines()) == 1


@pytest.mark.parametrize("data, override, needle", [
    ({"source": "collection", "samples": "pre_contact", "revision_prob": 0.0}, "learner.estimator_samples=all",
     "was trained with learner.estimator_samples='pre_contact'"),
    ({"source": "collection", "samples": "pre_contact", "revision_prob": 0.0}, "learner.estimator_revision_prob=0.1",
     "estimator_revision_prob=0.0"),
    (None, "learner.estimator_samples=all", "records no training data"),
])
def test_an_estimator_trained_otherwise_than_the_config_says_exits_2(tmp_path, data, override, needle):
    """The run's config.yaml must say how its frozen estimator was trained: a mismatch is one line, exit 2,
    and no run directory; the same estimator with the matching setting starts the run."""
    from actors.env import RESP_FRAME_BASE_DIM
    from learners.estimator import EstimatorModel

    est = tmp_path / "est"
    EstimatorModel((4, RESP_FRAME_BASE_DIM), 2, (8,), seed=1).save(est, data=data)
    args = ("--config", "configs/smoke.yaml", "--local", f"env.estimator={est}", "league.iterations=1",
            "league.exploit_iterations=0", *FAST)
    proc = run("--run-dir", str(tmp_path / "r"), *args, override)
    assert proc.returncode == 2, proc.stderr
    assert needle in proc.stderr and "retrain" in proc.stderr and len(proc.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "r").exists()
    if data is not None:        # the config that matches the record runs
        match = [f"learner.estimator_samples={data['samples']}", f"learner.estimator_revision_prob={data['revision_prob']}"]
        proc = run("--run-dir", str(tmp_path / "ok"), *args, *match)
        assert proc.returncode == 0, proc.stderr


def test_existing_run_dir_is_not_overwritten(tmp_path):
    d = tmp_path / "r"
    d.mkdir()
    (d / "precious.txt").write_text("keep")
    proc = run("--config", "configs/smoke.yaml", "--local", "--run-dir", str(d), *FAST)
    assert proc.returncode == 2 and "already holds a run" in proc.stderr
    assert sorted(p.name for p in d.iterdir()) == ["precious.txt"]


@pytest.mark.parametrize("damage", ["corrupt", "partial", "none"])
def test_bad_checkpoint_on_resume_exits_2(tmp_path, damage):
    d = tmp_path / "r"
    assert run("--config", "configs/smoke.yaml", "--local", "--run-dir", str(d), "--stop-after", "1",
               *FAST).returncode == 0
    ckpts = sorted((d / "checkpoints").iterdir())
    if damage == "corrupt":
        for c in ckpts:
            f = c / "psro.json"
            f.write_bytes(f.read_bytes()[:-5] + b"xxxxx")
    elif damage == "partial":
        for c in ckpts:
            (c / "MANIFEST.json").unlink()
    else:
        for c in ckpts:
            for f in c.iterdir():
                f.unlink()
            c.rmdir()
    before = {p: p.read_bytes() for p in d.rglob("*") if p.is_file()}
    proc = run("--resume", str(d), "--local")
    assert proc.returncode == 2, proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1
    after = {p: p.read_bytes() for p in d.rglob("*") if p.is_file()}
    assert before == after
