"""Chaos on a tiny league: rollout workers SIGKILLed on real Ray while the run goes on, and the whole run
SIGKILLed at random moments and resumed each time.

The moments are drawn from ``random.Random(CHAOS_SEED)`` (environment variable, default 13) and named in
every failure message, so a failing draw can be replayed.
"""

from __future__ import annotations

import json
import os
import random
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from league.checkpoint import run_arrays

pytestmark = [pytest.mark.chaos, pytest.mark.timeout(540)]   # minutes longer on a loaded machine
REPO = Path(__file__).resolve().parents[2]
SEED = int(os.environ.get("CHAOS_SEED", "13"))
FAST = ["env.skills.shooter=hold", "env.skills.keeper=hold", "env.timing.max_episode_s=1.0",
        "league.record_eval=0", "league.exploit_iterations=0", "league.trace_episodes=0"]


def _league(*args: str, **kw) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "league.run", *args], cwd=REPO, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, **kw)


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except OSError:
        return False
    return True


def test_rollout_workers_killed_on_ray_are_replaced_and_their_episodes_counted(tmp_path):
    rng = random.Random(SEED)
    d = tmp_path / "run"
    per_iter, workers, iterations, kills_wanted = 8, 2, 6, 3
    proc = _league("--config", "configs/smoke.yaml", "--run-dir", str(d), f"league.iterations={iterations}",
                   f"league.episodes_per_iter={per_iter}", f"workers.num_workers={workers}",
                   "workers.envs_per_worker=1", "workers.max_restarts=5", *FAST)
    killed: list[int] = []
    try:
        deadline = time.time() + 150                      # kills only in the first 150 s
        next_kill = None
        while proc.poll() is None and len(killed) < kills_wanted and time.time() < deadline:
            pids = {}
            for p in (d / "workers").glob("worker-*.pid") if (d / "workers").is_dir() else ():
                try:
                    pids[p.name] = int(p.read_text())
                except ValueError:
                    continue                              # being written
            live = [pid for pid in pids.values() if pid not in killed and _alive(pid)]
            started = (d / "metrics.jsonl").is_file() or (d / "checkpoints").is_dir()
            if live and started:
                if next_kill is None:
                    next_kill = time.time() + rng.uniform(0.5, 3.0)
                elif time.time() >= next_kill:
                    victim = rng.choice(sorted(live))
                    os.kill(victim, signal.SIGKILL)
                    killed.append(victim)
                    next_kill = None
            time.sleep(0.1)
        out, err = proc.communicate(timeout=300)          # a loaded machine: stop killing, let it finish
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == 0, f"seed {SEED}, killed {killed}: {err[-3000:]}"
    assert len(killed) >= 2, f"seed {SEED}: the run ended after only {len(killed)} kills"
    summary = json.loads((d / "summary.json").read_text())
    assert summary["iterations"] == iterations                      # the run completed
    assert summary["lost_episodes"] > 0                             # lost episodes are counted ...
    lines = [json.loads(s) for s in (d / "metrics.jsonl").read_text().splitlines()]
    assert [x["iteration"] for x in lines] == list(range(1, iterations + 1))
    assert lines[-1]["lost_episodes"] == summary["lost_episodes"]   # ... in the run's metrics too
    share = per_iter // workers
    prev_eps = prev_lost = 0
    for x in lines:
        trained, lost = x["episodes"] - prev_eps, x["lost_episodes"] - prev_lost
        prev_eps, prev_lost = x["episodes"], x["lost_episodes"]
        # a chunk is applied whole or not at all: the episodes an iteration trained on are whole requests
        assert trained % share == 0 and 0 <= trained <= 2 * per_iter, (SEED, x)
        # every episode missing from an iteration's training is counted as lost in that iteration (lost
        # evaluation episodes, replayed, are counted too, so the count may be larger)
        assert trained + lost >= 2 * per_iter, (SEED, x)
        for role in ("initiator", "responder"):                     # the learners kept learning, finitely
            for k, v in x.items():
                if k.startswith(f"{role}/") and isinstance(v, float):
                    assert np.isfinite(v), (SEED, k, v)
    assert lines[-1]["episodes"] + summary["lost_episodes"] >= iterations * 2 * per_iter
    now = {int(p.read_text()) for p in (d / "workers").glob("worker-*.pid")}
    assert not now & set(killed)                                    # fresh workers took over




def test_run_killed_at_random_moments_resumes_from_complete_checkpoints_to_the_uninterrupted_pool(tmp_path):
    """SIGKILL the whole run a random moment after each new checkpoint (mid-iteration, mid-save or during the
    final summary), resume each time. Every resume starts from the newest checkpoint that verifies (so the
    resumes move strictly forward), and the final pool, payoffs, learner weights and metrics equal those of
    an uninterrupted run (local mode: the same draws, bit for bit)."""
    from league.checkpoint import latest_checkpoint

    rng = random.Random(SEED + 1)
    a, b = tmp_path / "a", tmp_path / "b"
    ref = _league("--config", "configs/smoke.yaml", "--local", "--run-dir", str(a), *FAST)
    _, err = ref.communicate(timeout=200)
    assert ref.returncode == 0, err[-3000:]

    resumes: list[str] = []                                  # the checkpoint each resume had to start from
    moments: list[float] = []
    args: tuple[str, ...] = ("--config", "configs/smoke.yaml", "--local", "--run-dir", str(b), *FAST)
    while True:
        before = latest_checkpoint(b)
        proc = _league(*args)
        try:
            deadline = time.time() + 150
            while proc.poll() is None and latest_checkpoint(b) == before:     # wait for progress
                assert time.time() < deadline, f"seed {SEED + 1}, moments {moments}: no new checkpoint"
                time.sleep(0.05)
            moments.append(round(rng.uniform(0.0, 4.0), 2))
            end = time.time() + moments[-1]
            while proc.poll() is None and time.time() < end:
                time.sleep(0.02)
            if proc.poll() is None:
                proc.send_signal(signal.SIGKILL)
            out, err = proc.communicate(timeout=200)
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.communicate()
        if resumes:
            m = re.search(r"resumed from (ckpt-\d+)", out)
            assert m and m.group(1) == resumes[-1], (out[-1500:], resumes, SEED + 1, moments)
        if proc.returncode != -signal.SIGKILL:
            break
        ckpt = latest_checkpoint(b)
        assert ckpt is not None, f"seed {SEED + 1}, moments {moments}"
        assert not resumes or ckpt.name > resumes[-1], (ckpt.name, resumes)
        resumes.append(ckpt.name)
        args = ("--resume", str(b), "--local")
    assert proc.returncode == 0, f"seed {SEED + 1}, moments {moments}: {err[-3000:]}"
    assert len(resumes) >= 2, f"seed {SEED + 1}, moments {moments}: the run finished before the kills"
    sa, sb = run_arrays(a), run_arrays(b)
    assert sa.keys() == sb.keys()
    for k in sa:
        assert np.array_equal(sa[k], sb[k]), (k, SEED + 1, moments)
    assert json.loads((a / "pool" / "payoffs.json").read_text()) == json.loads((b / "pool" / "payoffs.json").read_text())
    la = [json.loads(s) for s in (a / "metrics.jsonl").read_text().splitlines()]
    lb = [json.loads(s) for s in (b / "metrics.jsonl").read_text().splitlines()]
    assert [x["iteration"] for x in lb] == [x["iteration"] for x in la]
    assert [x["initiator/policy_loss"] for x in la] == [x["initiator/policy_loss"] for x in lb]
    sum_a, sum_b = (json.loads((d / "summary.json").read_text()) for d in (a, b))
    assert sum_b["pool_size"] == sum_a["pool_size"] and sum_b["payoff"] == sum_a["payoff"]
