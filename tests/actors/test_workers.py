"""The one worker framework: the same worker class on every backend, results in request order, payloads by
reference, lost requests and restarts on Ray, and Ray workers importing the driver's checkout."""

from __future__ import annotations

import os
import signal
import time

import pytest

from actors.workers import CODE_ROOT, Lost, Stored, WorkerFailure, WorkerGroup, WorkerSpec


class Echo:
    """A tiny worker: answers requests with its index, sleeps a little to mix completion orders."""

    def __init__(self, scale: int, worker_index: int = -1) -> None:
        self.scale, self.index, self.calls = scale, worker_index, 0

    def work(self, x: int) -> int:
        self.calls += 1
        time.sleep(0.01 * (x % 3))
        return x * self.scale

    def pair(self, x: int) -> tuple[int, list[int]]:
        return x, [x] * 3

    def fetch(self, stored: Stored) -> int:
        return sum(stored.get())

    def count(self) -> int:
        return self.calls

    def pid(self) -> int:
        return os.getpid()

    def root(self) -> str:
        import actors

        return os.path.dirname(os.path.dirname(os.path.abspath(actors.__file__)))


SPEC = WorkerSpec(Echo, (10,), index_kw="worker_index")


@pytest.mark.parametrize("backend", ["serial", "thread", "process"])
def test_backends_answer_in_request_order(backend):
    with WorkerGroup(SPEC, 2, backend) as group:
        assert group.map("work", list(range(9))) == [10 * i for i in range(9)]
        split = group.map("pair", [1, 2], split=True)
        assert [h for h, _ in split] == [1, 2] and [p.get() for _, p in split] == [[1] * 3, [2] * 3]
        assert group.map("fetch", [group.put([1, 2, 3])]) == [6]
        counts = group.call_all("count")
        assert len(counts) == 2
        seen = []
        group.map("work", [0, 1, 2], progress=lambda d, t: seen.append((d, t)))
        assert seen == [(0, 3), (1, 3), (2, 3), (3, 3)]


def test_serial_workers_know_their_index():
    group = WorkerGroup(SPEC, 3, "serial")
    assert [w.index for w in group._local] == [0, 1, 2]
    with pytest.raises(ValueError, match="backend"):
        WorkerGroup(SPEC, 1, "cluster")


@pytest.fixture(scope="module")
def ray_up():
    import ray

    from actors.workers import ensure_ray

    started = ensure_ray(2)
    yield ray
    if started:
        ray.shutdown()


@pytest.mark.slow
def test_ray_workers_payloads_stay_in_the_store_and_import_this_checkout(ray_up):
    ray = ray_up
    with WorkerGroup(SPEC, 2, "ray", cpus=0.5) as group:
        assert group.map("work", list(range(6))) == [10 * i for i in range(6)]
        head, payload = group.map("pair", [4], split=True)[0]
        assert head == 4 and payload.ref is not None and ray.get(payload.ref) == [4] * 3
        stored = group.put(list(range(5)))
        assert stored.ref is not None and group.map("fetch", [stored, stored]) == [10, 10]
        assert set(group.call_all("root")) == {CODE_ROOT}


@pytest.mark.slow
def test_a_killed_ray_worker_is_lost_and_replaced(ray_up):
    with WorkerGroup(SPEC, 2, "ray", cpus=0.5, max_restarts=1) as group:
        pids = group.call_all("pid")
        os.kill(pids[0], signal.SIGKILL)
        time.sleep(0.5)
        out = group.map("work", list(range(6)))
        lost = [r for r in out if isinstance(r, Lost)]
        assert lost and all(r.worker == 0 for r in lost)
        assert all(r == 10 * i for i, r in enumerate(out) if not isinstance(r, Lost))
        assert group.restarts == 1 and group.call_all("pid")[0] != pids[0]
        os.kill(group.call_all("pid")[0], signal.SIGKILL)
        time.sleep(0.5)
        with pytest.raises(WorkerFailure, match="max_restarts"):
            group.map("work", list(range(6)))
