"""The learning-layer boundaries: :class:`Learner`, :class:`GamePolicy`, :class:`Estimator`, :class:`Weights`.

Nothing here knows about Ray or MuJoCo: the league drives these objects in-process (``--local``) or
wraps them as Ray actors, and the game layer only ever sees numpy arrays.

Calling loop of one role (what ``league.run`` does; Acme style)::

    learner = PPOLearner(spec, cfg.learner, total_updates=cfg.league.iterations, seed=seed)
    policy = TorchPolicy(spec, learner.weights())            # a rollout worker holds one of these
    for it in range(iterations):
        weights = learner.weights()                          # Weights(version, tensors), read-only numpy
        batches = [worker.collect(request_with(weights))[1] for worker in workers]   # pulled by version
        batch = TrajectoryBatch.concatenate(batches)         # learners.storage
        metrics = learner.update(batch)                      # dict[str, float]; version += 1
        save_learner_state(ckpt_path, learner.state_dict())  # learners.io; bitwise-identical resume
    learner.load_state_dict(load_learner_state(ckpt_path))   # on restart

Inside a rollout worker (one decision step, 10 Hz)::

    policy.load(weights)                                     # no-op when the version is unchanged
    actions, logp, values = policy.act(obs_histories, rng)   # obs_histories: [B, history_len, obs_dim]

and on the responder side, before its policy acts::

    probs = estimator.predict(obs_histories)                 # [B, K], rows sum to 1: ŷ_t = f_ω(h_t^G)
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from learners.storage import TrajectoryBatch


@dataclass(frozen=True)
class Weights:
    """A versioned, read-only snapshot of a policy's parameters (and its observation-normaliser state).

    ``version`` counts learner updates (0 = freshly initialised). ``tensors`` maps parameter names to numpy
    arrays; the arrays are private copies marked read-only, so a snapshot can be shared between threads or
    shipped to workers without anyone mutating it.
    """

    version: int
    tensors: Mapping[str, np.ndarray]

    def __post_init__(self) -> None:
        if not isinstance(self.version, (int, np.integer)) or self.version < 0:
            raise ValueError(f"Weights.version must be a non-negative integer, got {self.version!r}")
        frozen: dict[str, np.ndarray] = {}
        for name, value in self.tensors.items():
            if not isinstance(name, str):
                raise ValueError(f"Weights tensor names must be strings, got {name!r}")
            arr = np.array(value, copy=True, order="C")
            arr.flags.writeable = False
            frozen[name] = arr
        object.__setattr__(self, "version", int(self.version))
        object.__setattr__(self, "tensors", frozen)


class Learner(ABC):
    """Something that improves a policy from trajectory batches. See the module docstring for the loop."""

    @abstractmethod
    def update(self, batch: TrajectoryBatch) -> dict[str, float]:
        """Run one learning iteration on ``batch``; return scalar metrics. Increments the weights version."""

    @abstractmethod
    def weights(self) -> Weights:
        """The current policy snapshot (what workers and pool members run)."""

    @abstractmethod
    def state_dict(self) -> dict[str, Any]:
        """Everything needed to resume bitwise: parameters, optimiser, normaliser, counters, RNG state.

        Plain nested data (dicts, lists, tuples, numbers, strings, None) with torch tensors or numpy arrays as
        leaves, so :func:`learners.io.save_learner_state` can store it without pickle.
        """

    @abstractmethod
    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore a state produced by :meth:`state_dict` (on a learner built with the same spec)."""


class GamePolicy(ABC):
    """A game-level policy π^game(c | h): maps batched observation histories to discrete strategic actions.

    Learned policies (:class:`learners.ppo.TorchPolicy`) and scripted ones implement the same call; a
    scripted policy returns zeros for ``logp`` and ``value`` where it has none. A policy with per-episode
    state (a scripted shooter's aim) resets it in :meth:`begin_episode`, called at every episode start.
    """

    def begin_episode(self, rng: np.random.Generator) -> None:  # noqa: B027 - optional hook, stateless default
        """Start an episode (draws from ``rng`` only if the policy has per-episode state)."""

    @abstractmethod
    def act(self, obs_history: np.ndarray, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Sample actions for a batch.

        Args:
            obs_history: float array [B, history_len, obs_dim].
            rng: the caller's generator; the only source of sampling randomness.

        Returns:
            ``(actions int64 [B], logp float32 [B], value float32 [B])``.
        """


class Estimator(ABC):
    """The frozen intent estimator f_ω: predicts the initiator's final side Y ∈ {0..K−1}."""

    @property
    @abstractmethod
    def num_sides(self) -> int:
        """K, the number of terminal aim regions."""

    @abstractmethod
    def predict(self, obs_history: np.ndarray) -> np.ndarray:
        """Class probabilities float32 [B, K] (rows sum to 1) for responder histories [B, history_len, obs_dim]."""


__all__ = ["Estimator", "GamePolicy", "Learner", "Weights"]
