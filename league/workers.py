"""Worker groups: the same RolloutWorker in-process or as Ray actors, behind one small interface.

Calling loop (the league trainer and evaluator)::

    group = make_worker_group(cfg, local=args.local, run_dir=run_dir)
    results = group.collect([CollectRequest(...), ...])    # request i goes to worker i % num_workers
    for r in results:
        if isinstance(r, Lost): count r.episodes as lost  # the worker died; it has been restarted
        else: use the Chunk
    evals = group.evaluate([EvalRequest(...), ...])       # same contract
    group.close()

A dead Ray worker (killed, OOM, node lost) is replaced by a fresh actor before the call returns; the episodes
it was running are reported as :class:`Lost`, and the learner goes on with the chunks that arrived. After
``workers.max_restarts`` restarts of one worker slot the run fails with :class:`WorkerFailure`.
"""

from __future__ import annotations

import os
import socket
import sys
import time
from abc import ABC, abstractmethod
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from actors.rollout import Chunk, CollectRequest, EvalRequest, EvalResult, RolloutWorker
from configs.loader import ConfigError
from configs.schema import RunConfig


@dataclass(frozen=True)
class Lost:
    """A request whose worker died before answering."""

    worker: int
    episodes: int
    reason: str


class WorkerFailure(RuntimeError):
    """A worker slot died more often than ``workers.max_restarts`` allows."""


class Progress:
    """A status line every ``every_s`` seconds while a batch of requests is outstanding (long iterations)."""

    def __init__(self, every_s: float, what: str, total: int) -> None:
        self.every_s, self.what, self.total = every_s, what, total
        self.t0 = self.last = time.perf_counter()

    def done(self, n: int) -> None:
        now = time.perf_counter()
        if self.every_s > 0 and now - self.last >= self.every_s and n < self.total:
            print(f"[league]   {self.what}: {n}/{self.total} requests done ({now - self.t0:.0f} s)", flush=True)
            self.last = now


class WorkerGroup(ABC):
    """A fixed number of rollout workers; see the module docstring."""

    num_workers: int
    restarts: int = 0

    @abstractmethod
    def collect(self, requests: Sequence[CollectRequest]) -> list[Chunk | Lost]: ...

    @abstractmethod
    def evaluate(self, requests: Sequence[EvalRequest]) -> list[EvalResult | Lost]: ...

    def close(self) -> None:  # noqa: B027 - optional hook; local workers hold nothing to release
        """Release the workers."""

    def pids(self) -> list[int]:
        """Process ids of the workers (tests kill one)."""
        return []


class LocalWorkerGroup(WorkerGroup):
    """All workers in this process; requests run one after another (``--local``)."""

    def __init__(self, cfg: RunConfig) -> None:
        self.num_workers = cfg.workers.num_workers
        self.progress_s = cfg.logging.progress_every_s
        self.workers = [RolloutWorker(cfg.env, cfg.learner, i, cfg.workers.envs_per_worker)
                        for i in range(self.num_workers)]

    def _run(self, method: str, requests: Sequence[Any]) -> list[Any]:
        progress = Progress(self.progress_s, method, len(requests))
        out = []
        for i, r in enumerate(requests):
            out.append(getattr(self.workers[i % self.num_workers], method)(r))
            progress.done(i + 1)
        return out

    def collect(self, requests: Sequence[CollectRequest]) -> list[Chunk | Lost]:
        return self._run("collect", requests)

    def evaluate(self, requests: Sequence[EvalRequest]) -> list[EvalResult | Lost]:
        return self._run("evaluate", requests)


class RayWorkerGroup(WorkerGroup):
    """Workers as Ray actors (one CPU share each); dead actors are replaced."""

    def __init__(self, cfg: RunConfig, pid_dir: str | None = None) -> None:
        import ray

        self._ray = ray
        self.cfg = cfg
        self.num_workers = cfg.workers.num_workers
        self.pid_dir = pid_dir
        self._remote = ray.remote(num_cpus=cfg.workers.cpus_per_worker, max_restarts=0)(RolloutWorker)
        self._restarts = [0] * self.num_workers
        self.actors = [self._spawn(i) for i in range(self.num_workers)]
        ray.get([a.pid.remote() for a in self.actors])

    @property
    def restarts(self) -> int:  # type: ignore[override]
        return sum(self._restarts)

    def _spawn(self, i: int) -> Any:
        c = self.cfg
        return self._remote.remote(c.env, c.learner, i, c.workers.envs_per_worker, self.pid_dir)

    def _replace(self, i: int, reason: str) -> None:
        self._restarts[i] += 1
        if self._restarts[i] > self.cfg.workers.max_restarts:
            raise WorkerFailure(f"worker {i} died {self._restarts[i]} times (last: {reason}); "
                                f"workers.max_restarts = {self.cfg.workers.max_restarts}")
        print(f"[league] worker {i} died ({reason}); restarting it ({self._restarts[i]}/"
              f"{self.cfg.workers.max_restarts})", file=sys.stderr, flush=True)
        try:
            self._ray.kill(self.actors[i])
        except Exception:  # noqa: BLE001 - the actor is already gone
            pass
        self.actors[i] = self._spawn(i)

    def _run(self, method: str, requests: Sequence[Any]) -> list[Any]:
        ray = self._ray
        refs = [getattr(self.actors[i % self.num_workers], method).remote(r) for i, r in enumerate(requests)]
        pending = {ref: i for i, ref in enumerate(refs)}
        out: list[Any] = [None] * len(refs)
        dead: set[int] = set()
        progress = Progress(self.cfg.logging.progress_every_s, method, len(refs))
        timeout = self.cfg.logging.progress_every_s if self.cfg.logging.progress_every_s > 0 else None
        while pending:
            ready, _ = ray.wait(list(pending), num_returns=1, timeout=timeout)
            for ref in ready:
                i = pending.pop(ref)
                w = i % self.num_workers
                try:
                    out[i] = ray.get(ref)
                except (ray.exceptions.RayActorError, ray.exceptions.WorkerCrashedError) as err:
                    reason = type(err).__name__
                    out[i] = Lost(worker=w, episodes=requests[i].episodes, reason=reason)
                    if w not in dead:
                        dead.add(w)
                        self._replace(w, reason)
            progress.done(len(refs) - len(pending))
        return out

    def collect(self, requests: Sequence[CollectRequest]) -> list[Chunk | Lost]:
        return self._run("collect", requests)

    def evaluate(self, requests: Sequence[EvalRequest]) -> list[EvalResult | Lost]:
        return self._run("evaluate", requests)

    def pids(self) -> list[int]:
        return list(self._ray.get([a.pid.remote() for a in self.actors]))

    def close(self) -> None:
        for a in self.actors:
            try:
                self._ray.kill(a)
            except Exception:  # noqa: BLE001
                pass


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


def connect_ray(cfg: RunConfig) -> str:
    """Connect to the configured Ray cluster (``auto``: a running one if any, else start a local one).

    Returns a one-line description. An explicit address that does not answer is a :class:`ConfigError`.
    """
    _use_cluster_token()                     # must precede the first `import ray` (read at import)
    import ray

    address = cfg.workers.ray_address
    if ray.is_initialized():
        return "ray: already initialised"
    if address != "auto":
        target = address.removeprefix("ray://")
        if ":" not in target or not _answers(target):
            raise ConfigError("workers.ray_address", f"no Ray cluster answers at {address!r}", "<run>")
        ray.init(address=address, log_to_driver=False, configure_logging=False)
        return f"ray: connected to {address}"
    try:
        ray.init(address="auto", log_to_driver=False, configure_logging=False)
        return "ray: connected to the running cluster"
    except (ConnectionError, RuntimeError, ValueError):
        pass
    cpus = max(2, int(cfg.workers.num_workers * cfg.workers.cpus_per_worker) + 1)
    ray.init(num_cpus=cpus, include_dashboard=False, log_to_driver=False, configure_logging=False,
             _node_ip_address="127.0.0.1")
    return f"ray: started a local instance with {cpus} CPUs"


def make_worker_group(cfg: RunConfig, local: bool, run_dir: Path | None = None) -> WorkerGroup:
    if local:
        return LocalWorkerGroup(cfg)
    return RayWorkerGroup(cfg, pid_dir=str(run_dir / "workers") if run_dir else None)
