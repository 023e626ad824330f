"""league.workers: the Ray connect is bounded in time (a head that stops mid-join would hang it for good)."""

import subprocess
import sys
import textwrap
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]

# A connect that takes `hang` s, under `workers.connect_timeout_s=timeout`; afterwards the process lives on for
# `after` s and prints "alive", so a deadline that fires late or after a finished connect shows too.
SCRIPT = textwrap.dedent("""
    import sys, time
    from configs.loader import load
    from configs.schema import RunConfig
    from league import workers
    hang, timeout, after = map(float, sys.argv[1:4])
    cfg = load(RunConfig, "configs/smoke.yaml", [f"workers.connect_timeout_s={timeout}"])
    workers._connect_ray = lambda cfg: (time.sleep(hang), "ray: fake")[1]
    print(workers.connect_ray(cfg), flush=True)
    time.sleep(after)
    print("alive", flush=True)
""")


def _run(hang: float, timeout: float, after: float) -> tuple[subprocess.CompletedProcess, float]:
    t0 = time.perf_counter()
    proc = subprocess.run([sys.executable, "-c", SCRIPT, str(hang), str(timeout), str(after)], cwd=ROOT,
                          capture_output=True, text=True, timeout=60)
    return proc, time.perf_counter() - t0


def test_a_connect_that_does_not_finish_ends_the_program_with_one_line() -> None:
    proc, wall = _run(hang=30, timeout=1, after=0)
    assert proc.returncode == 3, proc
    assert wall < 20                                    # the deadline, not the 30 s hang, ended it
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "connect_timeout_s" in lines[0] and "within 1 s" in lines[0]
    assert "ray: fake" not in proc.stdout


def test_a_finished_connect_is_not_ended_later() -> None:
    proc, _ = _run(hang=0.2, timeout=1, after=2)
    assert proc.returncode == 0, proc
    assert proc.stdout.split() == ["ray:", "fake", "alive"] and proc.stderr == ""
