"""Where the PPO learners run: in the league driver or as Ray actors (``learner.placement: driver|actor``).

:class:`LearnerHost` wraps one role's :class:`learners.ppo.PPOLearner`. It is a plain class: the driver holds
one directly (placement ``driver``, and always with ``--local``), or Ray runs it as an actor (placement
``actor``). :class:`LearnerHandle` calls either the same way, so the league has one code path.

Calling loop (one learner iteration of :class:`league.trainer.LeagueTrainer`)::

    handle = make_learner(spec, cfg, total_updates, seed, placement)
    live = handle.call("weights")               # Stored: put once per version (object store for actors)
    heads = group.map("collect", requests_with(live), split=True)
    pending = handle.submit("update", [payload for _, payload in heads])   # chunks go worker -> learner
    metrics = handle.result(pending)            # both roles' updates run at once when they are actors
    blob = handle.call("state_bytes")           # checkpoint; handle.call("load_state_bytes", blob) resumes

With placement ``actor`` the trajectory batches go from the rollout workers to the learner through Ray's
object store (the driver only passes references), and the weights a learner puts once per version are
fetched by the workers by reference; the driver fetches tensors only to snapshot a member into the pool.
"""

from __future__ import annotations

import tempfile
from pathlib import Path
from typing import Any

from actors.workers import Stored, ray_runtime_env, store
from configs.schema import LearnerConfig
from learners.core import Weights
from learners.io import load_learner_state, save_learner_state
from learners.model import PolicySpec
from learners.ppo import PPOLearner
from learners.storage import TrajectoryBatch


class LearnerHost:
    """One role's PPO learner with the calls the league makes (see the module docstring)."""

    def __init__(self, spec: PolicySpec, cfg: LearnerConfig, total_updates: int, seed: int) -> None:
        import torch

        torch.set_num_threads(1)
        self.learner = PPOLearner(spec, cfg, total_updates=total_updates, seed=seed, device=cfg.device)
        self._stored: tuple[int, Stored] | None = None

    def update(self, batches: list[Stored]) -> dict[str, float]:
        """One PPO update on the concatenated batches (fetched here, wherever they were produced; a
        :class:`actors.rollout.RolePart` fetches this role's batch out of a self-play payload)."""
        parts: list[TrajectoryBatch] = [b.get() for b in batches]
        return self.learner.update(TrajectoryBatch.concatenate(parts))

    def start_from(self, weights: Weights) -> None:
        """Warm-start from a pool member's weights (:meth:`learners.ppo.PPOLearner.start_from`)."""
        self.learner.start_from(weights)

    def weights(self) -> Stored:
        """The current weights as workers receive them, put in the object store once per version."""
        version = self.learner.version
        if self._stored is None or self._stored[0] != version:
            self._stored = (version, store(self.learner.weights()))
        return self._stored[1]

    def tensors(self) -> Weights:
        """The current weights themselves (pool snapshots)."""
        return self.learner.weights()

    def version(self) -> int:
        return self.learner.version

    def state_bytes(self) -> bytes:
        """The whole learner state as safetensors bytes (:mod:`learners.io`): bitwise resume."""
        with tempfile.TemporaryDirectory() as tmp:
            path = Path(tmp) / "state.safetensors"
            save_learner_state(path, self.learner.state_dict())
            return path.read_bytes()

    def load_state_bytes(self, data: bytes) -> None:
        with tempfile.TemporaryDirectory() as tmp:
            path = Path(tmp) / "state.safetensors"
            path.write_bytes(data)
            self.learner.load_state_dict(load_learner_state(path))

    def pid(self) -> int:
        import os

        return os.getpid()


class LearnerHandle:
    """Calls a :class:`LearnerHost` in this process or as a Ray actor, with one interface."""

    def __init__(self, host: Any, remote: bool) -> None:
        self.host, self.remote = host, remote

    def submit(self, method: str, *args: Any) -> Any:
        """Start ``method(*args)``; in-process it runs now. Pass the return value to :meth:`result`."""
        if self.remote:
            return getattr(self.host, method).remote(*args)
        return getattr(self.host, method)(*args)

    def result(self, pending: Any) -> Any:
        if self.remote:
            import ray

            return ray.get(pending)
        return pending

    def call(self, method: str, *args: Any) -> Any:
        return self.result(self.submit(method, *args))

    def close(self) -> None:
        if self.remote:
            import ray

            ray.kill(self.host)


def make_learner(spec: PolicySpec, cfg: LearnerConfig, total_updates: int, seed: int,
                 remote: bool) -> LearnerHandle:
    """A learner in this process, or (``remote``) a Ray actor: no CPU reserved (it works while the rollout
    workers wait for it), one GPU when ``cfg.device`` is a CUDA device."""
    if not remote:
        return LearnerHandle(LearnerHost(spec, cfg, total_updates, seed), remote=False)
    import ray

    gpus = 1 if cfg.device.startswith("cuda") else 0
    actor = ray.remote(num_cpus=0, num_gpus=gpus, runtime_env=ray_runtime_env())(LearnerHost)
    return LearnerHandle(actor.remote(spec, cfg, total_updates, seed), remote=True)


__all__ = ["LearnerHandle", "LearnerHost", "make_learner"]
