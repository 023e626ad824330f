"""One worker framework for every kind of worker: rollout workers, probe workers, any class with methods.

A :class:`WorkerGroup` holds ``num_workers`` instances of one worker class and runs method calls on them, in
this process (``serial``, ``thread``), in spawned processes (``process``) or as Ray actors (``ray``). The
worker classes know nothing of this: :class:`actors.rollout.RolloutWorker` and :class:`actors.probe.ProbeWorker`
are plain classes, and the same objects run in-process (``--local``) and remotely.

Calling loop (the league driver; DIC-Map's probe pool is the same with ``"run_batch"``)::

    group = WorkerGroup(WorkerSpec(RolloutWorker, (env_cfg, learner_cfg)), num_workers=2, backend="ray")
    weights = group.put(learner_weights)              # once per version; workers fetch it by reference
    results = group.map("evaluate", requests)         # results in request order, Lost where a worker died
    split = group.map("collect", requests, split=True)
    for r in split:                                   # (head, Stored payload): the payload (a trajectory
        if isinstance(r, Lost): ...                   # batch) stays in the object store until a learner
        head, payload = r                             # fetches it, so it never passes through the driver
    for i, result in group.imap("run_batch", jobs):    # answers as they arrive (request index, result)
        ...
    group.call_all("stats")                           # one call on every worker
    group.close()

Requests go to whichever worker is free (at most ``inflight`` outstanding per worker), so a worker's answer
must not depend on which worker gives it (rollout requests carry their own seeds). A Ray worker that dies
(killed, OOM, node lost) is replaced by a fresh actor before :meth:`WorkerGroup.map` returns; its
outstanding requests come back as :class:`Lost`. After ``max_restarts`` restarts of one worker slot the
group raises :class:`WorkerFailure`.

Ray workers import this checkout's packages: :func:`ray_runtime_env` puts the directory that holds them on
the workers' ``PYTHONPATH``, whatever directory the driver was started from.
"""

from __future__ import annotations

import os
import queue
import sys
import time
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ThreadPoolExecutor, wait
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

Backend = Literal["serial", "thread", "process", "ray"]
BACKENDS: tuple[str, ...] = ("serial", "thread", "process", "ray")
Progress = Callable[[int, int], None]

#: The directory that holds this checkout's packages (actors/, league/, ...).
CODE_ROOT = str(Path(__file__).resolve().parents[1])


@dataclass(frozen=True)
class WorkerSpec:
    """How to build worker ``i``: ``cls(*args, **kwargs)``, plus ``index_kw=i`` when ``index_kw`` is set."""

    cls: type
    args: tuple = ()
    kwargs: dict[str, Any] = field(default_factory=dict)
    index_kw: str | None = None

    def build(self, index: int | None) -> Any:
        kw = dict(self.kwargs)
        if self.index_kw is not None and index is not None:
            kw[self.index_kw] = index
        return self.cls(*self.args, **kw)


@dataclass(frozen=True)
class Stored:
    """A value held in this process (``value``) or put once in Ray's object store (``ref``).

    Pass it inside requests: pickling a ``Stored`` ships the reference, not the value, and :meth:`get`
    fetches the value where it is needed (cache what you fetch: see :class:`actors.rollout.RolloutWorker`).
    """

    value: Any = None
    ref: Any = None

    def get(self) -> Any:
        if self.ref is None:
            return self.value
        import ray

        return ray.get(self.ref)


def store(value: Any) -> Stored:
    """``value`` put in Ray's object store when called inside a Ray worker or a driver with Ray up, else held."""
    if "ray" in sys.modules:
        import ray

        if ray.is_initialized():
            return Stored(ref=ray.put(value))
    return Stored(value=value)


@dataclass(frozen=True)
class Lost:
    """A request whose worker died before answering."""

    worker: int
    request: int
    reason: str


class WorkerFailure(RuntimeError):
    """A worker slot died more often than ``max_restarts`` allows."""


def ray_runtime_env() -> dict[str, Any]:
    """Ray ``runtime_env`` that makes workers import this checkout (its root first on ``PYTHONPATH``)."""
    paths = [CODE_ROOT] + [p for p in os.environ.get("PYTHONPATH", "").split(os.pathsep) if p and p != CODE_ROOT]
    return {"env_vars": {"PYTHONPATH": os.pathsep.join(paths)}}


def ensure_ray(num_cpus: int) -> bool:
    """Start a local Ray bound to 127.0.0.1 with ``num_cpus`` CPUs unless one is up; True if started here.

    ``address="local"``: never attach to some other ``ray start`` cluster found on this machine.
    """
    import ray

    if ray.is_initialized():
        return False
    ray.init(address="local", num_cpus=num_cpus, include_dashboard=False, log_to_driver=False,
             _node_ip_address="127.0.0.1", configure_logging=False, runtime_env=ray_runtime_env())
    return True


# ----------------------------------------------------------------------------------------------- process backend
_PROCESS_WORKER: Any = None


def _process_init(spec: WorkerSpec) -> None:
    global _PROCESS_WORKER
    _PROCESS_WORKER = spec.build(None)


def _process_pid(linger_s: float) -> int:
    time.sleep(linger_s)       # keep this process busy so that the next warm-up task goes to another one
    return os.getpid()


def _process_call(method: str, request: Any) -> Any:
    assert _PROCESS_WORKER is not None, "process worker not initialised"
    return getattr(_PROCESS_WORKER, method)(request)


def _process_call_all(method: str) -> Any:
    assert _PROCESS_WORKER is not None, "process worker not initialised"
    return getattr(_PROCESS_WORKER, method)()


# ----------------------------------------------------------------------------------------------- the group
class WorkerGroup:
    """``num_workers`` workers built from ``spec`` on ``backend``; see the module docstring.

    Args:
        spec: the worker class and its constructor arguments.
        num_workers: how many workers (``serial`` still builds them all and runs requests in turn).
        backend: ``serial`` | ``thread`` | ``process`` (spawned) | ``ray`` (actors; Ray must be initialised).
        cpus: Ray CPUs reserved per actor.
        max_restarts: Ray only: restarts allowed per worker slot before :class:`WorkerFailure`.
        inflight: outstanding requests per worker (two hide a remote round trip).
    """

    def __init__(self, spec: WorkerSpec, num_workers: int, backend: str = "serial", *, cpus: float = 1.0,
                 max_restarts: int = 0, inflight: int = 2) -> None:
        if backend not in BACKENDS:
            raise ValueError(f"unknown worker backend {backend!r}; choose one of {list(BACKENDS)}")
        if num_workers < 1:
            raise ValueError(f"a worker group needs num_workers >= 1, got {num_workers}")
        self.spec, self.num_workers, self.backend = spec, int(num_workers), backend
        self.cpus, self.max_restarts, self.inflight = cpus, max_restarts, max(1, inflight)
        self._restarts = [0] * self.num_workers
        self._local: list[Any] = []
        self._executor: Any = None
        self._actors: list[Any] = []
        if backend in ("serial", "thread"):
            self._local = [spec.build(i) for i in range(self.num_workers)]
            if backend == "thread":
                self._executor = ThreadPoolExecutor(max_workers=self.num_workers)
        elif backend == "process":
            import multiprocessing as mp
            from concurrent.futures import ProcessPoolExecutor

            self._executor = ProcessPoolExecutor(max_workers=self.num_workers, mp_context=mp.get_context("spawn"),
                                                 initializer=_process_init, initargs=(spec,))
            self._warm_processes()
        else:
            import ray

            self._ray = ray
            self._remote = ray.remote(num_cpus=cpus, max_restarts=0)(spec.cls)
            self._actors = [self._spawn(i) for i in range(self.num_workers)]
            ray.get([a.__ray_ready__.remote() for a in self._actors])

    # ------------------------------------------------------------------ lifecycle
    @property
    def restarts(self) -> int:
        """Ray workers replaced so far."""
        return sum(self._restarts)

    def _warm_processes(self) -> None:
        """Wait until every process has built its worker (so that later timings exclude start-up)."""
        seen: set[int] = set()
        for _ in range(20):
            seen |= set(self._executor.map(_process_pid, [0.2] * self.num_workers))
            if len(seen) >= self.num_workers:
                return

    def _spawn(self, i: int) -> Any:
        spec = self.spec
        kw = dict(spec.kwargs)
        if spec.index_kw is not None:
            kw[spec.index_kw] = i
        return self._remote.remote(*spec.args, **kw)

    def _replace(self, i: int, reason: str) -> None:
        self._restarts[i] += 1
        if self._restarts[i] > self.max_restarts:
            raise WorkerFailure(f"worker {i} died {self._restarts[i]} times (last: {reason}); "
                                f"max_restarts = {self.max_restarts}")
        print(f"[workers] worker {i} died ({reason}); restarting it ({self._restarts[i]}/{self.max_restarts})",
              file=sys.stderr, flush=True)
        try:
            self._ray.kill(self._actors[i])
        except Exception:  # noqa: BLE001 - the actor is already gone
            pass
        self._actors[i] = self._spawn(i)

    def close(self) -> None:
        """Stop the workers (processes, threads or actors)."""
        if self._executor is not None:
            self._executor.shutdown(wait=True, cancel_futures=True)
            self._executor = None
        for a in self._actors:
            try:
                self._ray.kill(a)
            except Exception:  # noqa: BLE001
                pass
        self._actors = []
        self._local = []

    def __enter__(self) -> WorkerGroup:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ------------------------------------------------------------------ data
    def put(self, value: Any) -> Stored:
        """``value`` as the workers should receive it: in the object store once (Ray) or held (else)."""
        if self.backend == "ray":
            return Stored(ref=self._ray.put(value))
        return Stored(value=value)

    # ------------------------------------------------------------------ calls
    def call_all(self, method: str) -> list[Any]:
        """Call ``method()`` once on every worker; results by worker (process workers: one per process)."""
        if self.backend in ("serial", "thread"):
            return [getattr(w, method)() for w in self._local]
        if self.backend == "process":
            return list(self._executor.map(_process_call_all, [method] * self.num_workers))
        return list(self._ray.get([getattr(a, method).remote() for a in self._actors]))

    def map(self, method: str, requests: Sequence[Any], *, split: bool = False,
            progress: Progress | None = None) -> list[Any]:
        """``worker.method(request)`` for every request, results in request order.

        With ``split`` the method returns ``(head, payload)`` and the result is ``(head, Stored(payload))``;
        on Ray the payload stays in the object store. A request whose Ray worker died is :class:`Lost`.
        ``progress(done, total)`` is called with 0 first and after every answer.
        """
        out: list[Any] = [None] * len(requests)
        done = 0
        if progress is not None:
            progress(0, len(requests))
        for i, result in self.imap(method, requests, split=split):
            out[i] = result
            done += 1
            if progress is not None:
                progress(done, len(requests))
        return out

    def imap(self, method: str, requests: Sequence[Any], *, split: bool = False) -> Iterator[tuple[int, Any]]:
        """Like :meth:`map`, but yields ``(request index, result)`` as the answers arrive."""
        yield from self._dispatch(method, list(requests), split)

    def _dispatch(self, method: str, requests: list[Any], split: bool) -> Iterator[tuple[int, Any]]:
        if self.backend == "serial":
            for i, r in enumerate(requests):
                yield i, _wrap(getattr(self._local[i % self.num_workers], method)(r), split)
        elif self.backend == "thread":
            yield from self._dispatch_threads(method, requests, split)
        elif self.backend == "process":
            futs = {self._executor.submit(_process_call, method, r): i for i, r in enumerate(requests)}
            for fut, i in _as_done(futs):
                yield i, _wrap(fut.result(), split)
        else:
            yield from self._dispatch_ray(method, requests, split)

    def _dispatch_threads(self, method: str, requests: list[Any], split: bool) -> Iterator[tuple[int, Any]]:
        idle: queue.Queue[Any] = queue.Queue()
        for w in self._local:
            idle.put(w)

        def run(r: Any) -> Any:
            w = idle.get()
            try:
                return getattr(w, method)(r)
            finally:
                idle.put(w)

        futs = {self._executor.submit(run, r): i for i, r in enumerate(requests)}
        for fut, i in _as_done(futs):
            yield i, _wrap(fut.result(), split)

    def _dispatch_ray(self, method: str, requests: list[Any], split: bool) -> Iterator[tuple[int, Any]]:
        ray = self._ray
        pending = list(range(len(requests)))
        inflight: dict[Any, tuple[int, int, Any]] = {}       # head ref -> (request, worker, payload ref)
        busy = [0] * self.num_workers

        def submit(w: int) -> None:
            i = pending.pop(0)
            call = getattr(self._actors[w], method)
            if split:
                head, payload = call.options(num_returns=2).remote(requests[i])
            else:
                head, payload = call.remote(requests[i]), None
            inflight[head] = (i, w, payload)
            busy[w] += 1

        for _ in range(self.inflight):
            for w in range(self.num_workers):
                if pending:
                    submit(w)
        while inflight:
            ready, _ = ray.wait(list(inflight), num_returns=1)
            i, w, payload = inflight.pop(ready[0])
            busy[w] -= 1
            try:
                head = ray.get(ready[0])
            except (ray.exceptions.RayActorError, ray.exceptions.WorkerCrashedError) as err:
                reason = type(err).__name__
                lost = [(j, p) for ref, (j, ww, p) in inflight.items() if ww == w]
                for ref in [ref for ref, (_, ww, _) in inflight.items() if ww == w]:
                    del inflight[ref]
                busy[w] = 0
                yield i, Lost(worker=w, request=i, reason=reason)
                for j, _ in lost:
                    yield j, Lost(worker=w, request=j, reason=reason)
                self._replace(w, reason)
            else:
                yield i, (head, Stored(ref=payload)) if split else head
            while pending and busy[w] < self.inflight:
                submit(w)


def _wrap(result: Any, split: bool) -> Any:
    if not split:
        return result
    head, payload = result
    return head, Stored(value=payload)


def _as_done(futs: dict[Future, int]) -> Iterator[tuple[Future, int]]:
    pending = set(futs)
    while pending:
        finished, pending = wait(pending, return_when=FIRST_COMPLETED)
        for f in finished:
            yield f, futs[f]


__all__ = ["BACKENDS", "CODE_ROOT", "Lost", "Stored", "WorkerFailure", "WorkerGroup", "WorkerSpec",
           "ensure_ray", "ray_runtime_env", "store"]
