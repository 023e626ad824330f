"""league.run on Ray: a worker killed mid-run is replaced and its episodes counted; a started cluster is used."""

import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from league.checkpoint import run_arrays

pytestmark = pytest.mark.slow
FAST = ["env.skills.shooter=hold", "env.skills.keeper=hold", "env.timing.max_episode_s=1.0",
        "league.record_eval=0"]
RAY = str(Path(sys.executable).with_name("ray"))


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _wait_for_a_metrics_line(proc: subprocess.Popen, run_dir: Path, timeout_s: float) -> None:
    """Until the run has logged its first iteration (it must not end before)."""
    deadline = time.time() + timeout_s
    while not (run_dir / "metrics.jsonl").exists() or not (run_dir / "metrics.jsonl").read_text().strip():
        assert proc.poll() is None, proc.communicate()
        assert time.time() < deadline
        time.sleep(0.1)


def test_sigkill_of_a_worker_is_survived_and_counted(tmp_path):
    d = tmp_path / "run"
    proc = subprocess.Popen(
        [sys.executable, "-m", "league.run", "--config", "configs/smoke.yaml", "--run-dir", str(d),
         "league.iterations=6", "league.episodes_per_iter=8", *FAST],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    pid_file = d / "workers" / "worker-0.pid"
    try:
        _wait_for_a_metrics_line(proc, d, 180)
        victim = int(pid_file.read_text())
        os.kill(victim, signal.SIGKILL)
        out, err = proc.communicate(timeout=300)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, err
    assert "died" in err
    summary = json.loads((d / "summary.json").read_text())
    assert summary["iterations"] == 6
    assert summary["lost_episodes"] > 0
    assert int(pid_file.read_text()) != victim          # a fresh worker took over


def test_sigterm_on_ray_stops_with_one_line_and_the_run_resumes(tmp_path):
    """SIGTERM (a scheduler's stop) of a run on its own Ray instance: exit 143 with the one line that says how
    to continue, not Ray's fatal-signal dump; the newest checkpoint resumes to the end."""
    d = tmp_path / "r"
    proc = subprocess.Popen([sys.executable, "-m", "league.run", "--config", "configs/smoke.yaml", "--run-dir", str(d),
                             "workers.ray_address=local", *FAST],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        _wait_for_a_metrics_line(proc, d, 240)
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 143, err
    assert "SIGTERM received" not in err and "Traceback" not in err
    assert len(err.strip().splitlines()) == 1 and "terminated at iteration" in err and f"--resume {d}" in err
    resumed = subprocess.run([sys.executable, "-m", "league.run", "--resume", str(d), "--local"],
                             capture_output=True, text=True, timeout=300)
    assert resumed.returncode == 0, resumed.stderr
    assert [json.loads(s)["iteration"] for s in (d / "metrics.jsonl").read_text().splitlines()] == [1, 2, 3]


def test_connects_to_a_running_cluster(tmp_path):
    """A cluster started elsewhere (another directory, no PYTHONPATH) still runs this checkout's code on its
    workers: league.run checks that they import the project from where the driver does. ``auto`` joins it;
    ``local`` starts a private instance beside it."""
    port = _free_port()
    env = {**os.environ, "RAY_ADDRESS": ""}
    env.pop("PYTHONPATH", None)
    start = subprocess.run([RAY, "start", "--head", "--num-cpus", "2", "--node-ip-address", "127.0.0.1",
                            f"--port={port}", "--include-dashboard=false", "--disable-usage-stats"],
                           capture_output=True, text=True, timeout=120, env=env, cwd=tmp_path)
    assert start.returncode == 0, start.stderr
    try:
        proc = subprocess.run([sys.executable, "-m", "league.run", "--config", "configs/smoke.yaml",
                               "--run-dir", str(tmp_path / "r"), "league.iterations=1",
                               f"workers.ray_address=127.0.0.1:{port}", *FAST],
                              capture_output=True, text=True, timeout=300, env=env)
        assert proc.returncode == 0, proc.stderr
        assert f"connected to 127.0.0.1:{port}" in proc.stdout
        auto = subprocess.run([sys.executable, "-m", "league.run", "--config", "configs/smoke.yaml",
                               "--run-dir", str(tmp_path / "auto"), "league.iterations=1",
                               "workers.ray_address=auto", *FAST],
                              capture_output=True, text=True, timeout=300, env=env)
        assert auto.returncode == 0, auto.stderr
        assert "connected to the running cluster" in auto.stdout
        # `local` (the smoke config's, so tests never land on someone's cluster) ignores the running one
        private = subprocess.run([sys.executable, "-m", "league.run", "--config", "configs/smoke.yaml",
                                  "--run-dir", str(tmp_path / "private"), "league.iterations=1", *FAST],
                                 capture_output=True, text=True, timeout=300, env=env)
        assert private.returncode == 0, private.stderr
        assert "started a local instance" in private.stdout and "connected" not in private.stdout
    finally:
        _stop_cluster(port)


def test_auto_starts_its_own_instance_beside_another_jobs_private_one(tmp_path):
    """With no `ray start` cluster, a job's driver starts a private Ray that ends with the driver. A second job
    with ``auto`` must start its own, not join that one (Ray's own ``address="auto"`` joins any GCS it finds,
    and the second job's workers then die when the first job ends)."""
    from league.workers import _started_cluster

    env = {**os.environ, "RAY_ADDRESS": ""}
    if _started_cluster():
        pytest.skip("a `ray start` cluster is recorded on this machine; auto joins it by design")
    holder = subprocess.Popen(
        [sys.executable, "-c", "import ray, sys; ray.init(address='local', num_cpus=1, include_dashboard=False, "
         "_node_ip_address='127.0.0.1'); print('up', flush=True); sys.stdin.read(); ray.shutdown()"],
        stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True, env=env)
    try:
        assert holder.stdout.readline().strip() == "up"
        auto = subprocess.run([sys.executable, "-m", "league.run", "--config", "configs/smoke.yaml",
                               "--run-dir", str(tmp_path / "auto"), "league.iterations=1",
                               "workers.ray_address=auto", *FAST],
                              capture_output=True, text=True, timeout=300, env=env)
        assert auto.returncode == 0, auto.stderr
        assert "started a local instance" in auto.stdout and "connected" not in auto.stdout
    finally:
        holder.stdin.close()
        holder.wait(timeout=60)


def _stop_cluster(port: int) -> None:
    """Stop the cluster this test started, and only it: ``ray stop`` would kill every Ray instance on the
    machine, other people's runs included. Its processes name its GCS port on their command lines."""
    marks = (f"127.0.0.1:{port}", f"--gcs_server_port={port}", f"--port={port}")
    for _ in range(3):
        victims = []
        for proc in Path("/proc").iterdir():
            if not proc.name.isdigit() or int(proc.name) == os.getpid():
                continue
            try:
                cmd = (proc / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
            except OSError:
                continue
            if any(m in cmd for m in marks):
                victims.append(int(proc.name))
        for pid in victims:
            try:
                os.kill(pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
        if not victims:
            break
        time.sleep(0.5)
    # ray stop's other half: the address file `ray.init(address="auto")` reads must not name a dead cluster.
    current = Path("/tmp/ray/ray_current_cluster")
    try:
        if current.read_text().strip().endswith(f":{port}"):
            current.unlink()
    except OSError:
        pass




def test_learners_as_actors_resume_bitwise_and_match_the_driver_placement(tmp_path):
    """learner.placement=actor: a run stopped after iteration 1 and resumed ends bitwise where an uninterrupted
    one does, and both end where the same run with the learners in the driver (and --local) does."""
    import numpy as np

    common = [*FAST, "league.exploit_iterations=0", "league.trace_episodes=0"]
    a, b, c = tmp_path / "a", tmp_path / "b", tmp_path / "c"

    def league(*args):
        proc = subprocess.run([sys.executable, "-m", "league.run", *args], capture_output=True, text=True,
                              timeout=300)
        assert proc.returncode == 0, proc.stderr
        return proc

    smoke = ("--config", "configs/smoke.yaml")
    league(*smoke, "--run-dir", str(a), *common, "learner.placement=actor")
    league(*smoke, "--run-dir", str(b), "--stop-after", "1", *common, "learner.placement=actor")
    league("--resume", str(b))
    league(*smoke, "--run-dir", str(c), "--local", *common)
    sa, sb, sc = run_arrays(a), run_arrays(b), run_arrays(c)
    assert sa.keys() == sb.keys() == sc.keys()
    for k in sa:
        assert np.array_equal(sa[k], sb[k]), k
        assert np.array_equal(sa[k], sc[k]), k
    assert json.loads((a / "summary.json").read_text())["learner_placement"] == "actor"
    assert json.loads((c / "summary.json").read_text())["learner_placement"] == "driver"
    pa = json.loads((a / "pool" / "payoffs.json").read_text())
    assert pa == json.loads((b / "pool" / "payoffs.json").read_text())
