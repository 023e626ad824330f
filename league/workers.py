"""The league's rollout workers (an :class:`actors.workers.WorkerGroup` of RolloutWorkers) and Ray set-up.

Calling loop (the league driver)::

    mode = connect_ray(cfg)                                      # unless --local
    group = make_rollout_group(cfg, local=args.local, run_dir=run_dir)
    answers = group.map("collect", requests, split=True)         # see league.trainer.train_iteration
    results = group.map("evaluate", eval_requests)
    group.close()

With ``--local`` the workers live in this process (``serial``); otherwise they are Ray actors (one CPU share
each) that are replaced when they die (``workers.max_restarts`` times per slot); the episodes they were
running come back as :class:`actors.workers.Lost` and are counted.
"""

from __future__ import annotations

import os
import socket
import sys
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from actors.rollout import RolloutWorker
from actors.workers import CODE_ROOT, Lost, WorkerFailure, WorkerGroup, WorkerSpec, ray_runtime_env
from common.cli import EXIT_NO_CLUSTER, stop_on_sigterm
from configs.loader import ConfigError
from configs.schema import RunConfig


class Progress:
    """A status line every ``every_s`` seconds while a batch of requests is outstanding (long iterations)."""

    def __init__(self, every_s: float) -> None:
        self.every_s = every_s
        self.t0 = self.last = time.perf_counter()

    def __call__(self, done: int, total: int) -> None:
        now = time.perf_counter()
        if done == 0:
            self.t0 = self.last = now
            return
        if self.every_s > 0 and now - self.last >= self.every_s and done < total:
            print(f"[league]   {done}/{total} requests done ({now - self.t0:.0f} s)", flush=True)
            self.last = now


def make_rollout_group(cfg: RunConfig, local: bool, run_dir: Path | None = None) -> WorkerGroup:
    """``workers.num_workers`` RolloutWorkers with ``envs_per_worker`` envs each, in-process or as Ray actors."""
    w = cfg.workers
    pid_dir = str(run_dir / "workers") if run_dir and not local else None
    spec = WorkerSpec(RolloutWorker, (cfg.env, cfg.learner), {"num_envs": w.envs_per_worker, "pid_dir": pid_dir},
                      index_kw="worker_index")
    group = WorkerGroup(spec, w.num_workers, "serial" if local else "ray", cpus=w.cpus_per_worker,
                        max_restarts=w.max_restarts)
    if not local:
        roots = set(group.call_all("code_root"))
        if roots != {CODE_ROOT}:
            group.close()
            raise WorkerFailure(f"the Ray workers import the project from {sorted(roots)}, this driver from "
                                f"{CODE_ROOT}; start the cluster with PYTHONPATH={CODE_ROOT}")
    return group


def _answers(address: str, timeout: float = 3.0) -> bool:
    host, _, port = address.rpartition(":")
    try:
        with socket.create_connection((host or "127.0.0.1", int(port)), timeout=timeout):
            return True
    except (OSError, ValueError):
        return False


def _use_cluster_token() -> None:
    """`ray start` enables token auth and writes ~/.ray/auth_token; make this driver present it too."""
    if "RAY_AUTH_MODE" not in os.environ and (Path.home() / ".ray" / "auth_token").is_file():
        os.environ["RAY_AUTH_MODE"] = "token"


def _started_cluster() -> str | None:
    """The cluster ``auto`` joins: ``RAY_ADDRESS``, else the head that ``ray start`` recorded on this machine,
    if it answers. Ray's own ``address="auto"`` also joins any GCS process it finds, such as the private
    instance another job's driver started — which ends with that driver and takes this job's workers with it."""
    env = os.environ.get("RAY_ADDRESS", "").strip()
    if env:
        return env
    from ray._private.utils import read_ray_address

    try:
        recorded = (read_ray_address() or "").strip()
    except OSError:
        return None
    return recorded if recorded and _answers(recorded) else None


def connect_ray(cfg: RunConfig) -> str:
    """Connect to the configured Ray cluster (``auto``: one started with ``ray start`` if any, else start a
    local one;
    ``local``: always a private instance, whatever else runs on this machine).

    Returns a one-line description. An explicit address that does not answer is a :class:`ConfigError`; a
    connect still unfinished after ``workers.connect_timeout_s`` ends the process (:func:`_deadline`).
    SIGTERM stays the program's (:func:`common.cli.stop_on_sigterm`), not Ray's fatal-signal handler.
    """
    _use_cluster_token()                     # must precede the first `import ray` (read at import)
    try:
        with _deadline(cfg.workers.connect_timeout_s, cfg.workers.ray_address):
            return _connect_ray(cfg)
    finally:
        stop_on_sigterm()


@contextmanager
def _deadline(seconds: float, address: str) -> Iterator[None]:
    """End the process with one line if the body has not finished within ``seconds``.

    ``ray.init`` joining a cluster whose head stops during the join retries it without end, and Ray's own
    SIGTERM handler is installed by then, so neither the user's ``kill`` nor this program can stop it from the
    main thread. A watcher thread can: ``os._exit`` leaves files as they are (a run directory being resumed
    keeps its checkpoints; nothing is written after the last one).
    """
    done = threading.Event()

    def watch() -> None:
        if not done.wait(seconds):
            print(f"error: workers.ray_address={address!r}: Ray did not finish connecting within {seconds:g} s "
                  "(workers.connect_timeout_s); is the cluster still up?", file=sys.stderr, flush=True)
            os._exit(EXIT_NO_CLUSTER)

    threading.Thread(target=watch, name="ray-connect-deadline", daemon=True).start()
    try:
        yield
    finally:
        done.set()


def _connect_ray(cfg: RunConfig) -> str:
    import ray

    address = cfg.workers.ray_address
    if ray.is_initialized():
        return "ray: already initialised"
    if address not in ("auto", "local"):
        target = address.removeprefix("ray://")
        if ":" not in target or not _answers(target):
            raise ConfigError("workers.ray_address", f"no Ray cluster answers at {address!r}", "<run>")
        ray.init(address=address, log_to_driver=False, configure_logging=False, runtime_env=ray_runtime_env())
        return f"ray: connected to {address}"
    head = _started_cluster() if address == "auto" else None
    if head:
        try:
            ray.init(address=head, log_to_driver=False, configure_logging=False, runtime_env=ray_runtime_env())
            return "ray: connected to the running cluster"
        except (ConnectionError, RuntimeError, ValueError):
            pass
    cpus = max(2, int(cfg.workers.num_workers * cfg.workers.cpus_per_worker) + 1)
    ray.init(address="local", num_cpus=cpus, include_dashboard=False, log_to_driver=False, configure_logging=False,
             _node_ip_address="127.0.0.1", runtime_env=ray_runtime_env())
    return f"ray: started a local instance with {cpus} CPUs"


__all__ = ["Lost", "Progress", "WorkerFailure", "connect_ray", "make_rollout_group"]
