"""The PSRO loop (Lanctot et al. 2017) as three named steps over a :class:`~league.pool.PolicyPool`.

One iteration (:meth:`PSROLoop.step`):

1. :meth:`PSROLoop.train_oracles` — both learners train one iteration against opponents drawn from the
   current meta-strategy; every ``snapshot_every`` iterations their weights enter the pool as new members.
2. :meth:`PSROLoop.update_empirical_game` — every payoff cell the new members opened is played for
   ``eval_episodes`` evaluation episodes, and every cell whose Jeffreys interval is still wider than
   ``max_cell_halfwidth`` (half-width) is played ``eval_episodes`` more, until none is (or it has
   ``max_cell_episodes``).
3. :meth:`PSROLoop.solve_meta_game` — the configured meta-solver maps the payoff matrix to a new meta-strategy,
   whose NashConv on the restricted (empirical) game is tracked. That number is 0 by construction for an
   exact solver (the LP has just solved that very matrix); the exploitability of the meta-strategy in the
   full game is what :mod:`league.exploit` measures with RL best responses.

Training and evaluation are injected (:class:`OracleTrainer`, :class:`MatchEvaluator`), so the same loop runs
in-process and over Ray workers. Calling loop (the league driver)::

    loop = PSROLoop(config.league, pool, trainer, evaluator)
    if resuming:
        loop.load_state_dict(state)                   # the dict state_dict() returned, from a checkpoint
    else:
        metrics.write(loop.initialize().to_dict())    # iteration 0: initial policies, evaluated and archived
    while loop.iteration < config.league.iterations:
        stats = loop.step()                           # IterationStats
        metrics.write(stats.to_dict())
        if stats.iteration % config.league.checkpoint_every == 0:
            save_checkpoint(run_dir, stats.iteration, {"psro.json": encode(loop.state_dict())})
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol, runtime_checkable

import numpy as np

from configs.schema import LeagueConfig
from league.meta import MetaSolver, MetaStrategy, game_value, make_meta_solver, nashconv
from league.payoff import ROLES, Role
from league.pool import MemberInfo, PolicyPool


@dataclass(frozen=True, eq=False)
class OracleSnapshot:
    """One role's current policy as the trainer hands it to the pool (the pool copies the weights)."""

    weights: Mapping[str, np.ndarray]
    weights_version: int
    obs_shape: tuple[int, ...]
    action_shape: tuple[int, ...]
    head: str = "categorical"          # the policy's action head (learners.model.PolicySpec.head)
    hazard_step: float = 0.0


@runtime_checkable
class OracleTrainer(Protocol):
    """Both roles' learners (the PSRO oracles).

    Calling loop (in :meth:`PSROLoop.train_oracles`)::

        trainer.train(iteration, meta_strategy)   # one learner iteration per role; opponents for the rollouts
                                                  # come from pool.sample(role, meta_strategy.<role>, rng)
        if iteration % snapshot_every == 0:
            snaps = trainer.snapshot()            # {"initiator": OracleSnapshot, "responder": OracleSnapshot}
    """

    def train(self, iteration: int, meta_strategy: MetaStrategy) -> None:
        """Run learner iteration ``iteration`` of both roles against the opponent mixture ``meta_strategy``."""
        ...

    def snapshot(self) -> Mapping[Role, OracleSnapshot]:
        """The current policy of each role (both roles must be present)."""
        ...


@runtime_checkable
class MatchEvaluator(Protocol):
    """Plays pool members against each other.

    Calling loop (in :meth:`PSROLoop.update_empirical_game`)::

        for i, j in pool.payoffs.missing_cells():
            saved, n = evaluator.evaluate(i, j, eval_episodes)
            pool.record_match(i, j, saved, n)
    """

    def evaluate(self, initiator_id: int, responder_id: int, n: int) -> tuple[int, int]:
        """Play ``n`` episodes of initiator member vs responder member; return (saves, episodes played)."""
        ...


def _opt_float(v: float | None) -> float | None:
    return None if v is None or not math.isfinite(v) else float(v)


@dataclass(frozen=True, eq=False)
class IterationStats:
    """What one PSRO iteration did and where the empirical game stands after it."""

    iteration: int
    num_initiators: int
    num_responders: int
    added: tuple[str, ...]
    """Keys (``<role>-<id>``) of the members this iteration added to the pool."""
    cells_evaluated: int
    meta_strategy: MetaStrategy
    meta_value: float
    """Expected save rate when both roles play the meta-strategy."""
    restricted_nashconv: float
    """NashConv of the meta-strategy on the restricted (empirical) game: 0 at its Nash equilibrium, so 0 by
    construction for the ``nash`` solver; not the exploitability in the full game (see league.exploit)."""
    responder_vs_archive: float | None
    """Mean save rate of the newest responder member against the archived initiators (None: empty archive)."""
    initiator_vs_archive: float | None
    """Mean save rate the newest initiator member concedes against the archived responders."""

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON-able form (for metrics.jsonl and checkpoints)."""
        return {
            "iteration": self.iteration,
            "num_initiators": self.num_initiators,
            "num_responders": self.num_responders,
            "added": list(self.added),
            "cells_evaluated": self.cells_evaluated,
            "meta_strategy": self.meta_strategy.to_dict(),
            "meta_value": self.meta_value,
            "restricted_nashconv": self.restricted_nashconv,
            "responder_vs_archive": self.responder_vs_archive,
            "initiator_vs_archive": self.initiator_vs_archive,
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> IterationStats:
        """Inverse of :meth:`to_dict`."""
        return cls(
            iteration=int(data["iteration"]),
            num_initiators=int(data["num_initiators"]),
            num_responders=int(data["num_responders"]),
            added=tuple(data["added"]),
            cells_evaluated=int(data["cells_evaluated"]),
            meta_strategy=MetaStrategy.from_dict(data["meta_strategy"]),
            meta_value=float(data["meta_value"]),
            restricted_nashconv=float(data["restricted_nashconv"]),
            responder_vs_archive=_opt_float(data["responder_vs_archive"]),
            initiator_vs_archive=_opt_float(data["initiator_vs_archive"]),
        )


@dataclass
class _State:
    iteration: int = -1
    history: list[IterationStats] = field(default_factory=list)
    strategy: MetaStrategy | None = None
    restricted_nashconv: float = math.nan


class PSROLoop:
    """PSRO over a pool: ``step()`` = :meth:`train_oracles`, :meth:`update_empirical_game`,
    :meth:`solve_meta_game`, then archiving and stats.

    Iteration 0 is the initialisation: the trainer's initial policies become member 0 of each role (when the
    pool has none yet), are evaluated and archived. Iterations ``1..config.iterations`` follow. Members are
    archived at every iteration divisible by ``archive_every`` (the newest member of each role).
    """

    def __init__(self, config: LeagueConfig, pool: PolicyPool, trainer: OracleTrainer, evaluator: MatchEvaluator,
                 solver: MetaSolver | None = None) -> None:
        self.config = config
        self.pool = pool
        self.trainer = trainer
        self.evaluator = evaluator
        self.solver: MetaSolver = solver if solver is not None else make_meta_solver(config)
        self._state = _State()

    # ------------------------------------------------------------------ read-only views
    @property
    def iteration(self) -> int:
        """The last completed iteration (-1 before :meth:`initialize`, 0 right after it)."""
        return self._state.iteration

    @property
    def meta_strategy(self) -> MetaStrategy:
        """The current meta-strategy (``RuntimeError`` before the first solve)."""
        if self._state.strategy is None:
            raise RuntimeError("no meta-strategy yet: call initialize() or step() first")
        return self._state.strategy

    @property
    def restricted_nashconv(self) -> float:
        """NashConv of the current meta-strategy on the current restricted game (NaN before the first solve)."""
        return self._state.restricted_nashconv

    @property
    def history(self) -> tuple[IterationStats, ...]:
        """Stats of every iteration so far, iteration 0 first."""
        return tuple(self._state.history)

    # ------------------------------------------------------------------ the three steps
    def train_oracles(self, iteration: int) -> tuple[MemberInfo, ...]:
        """Train both oracles one iteration against the meta-strategy; snapshot them into the pool every
        ``snapshot_every`` iterations. Returns the members added."""
        self.trainer.train(iteration, self.meta_strategy)
        if iteration % self.config.snapshot_every == 0:
            return self._snapshot_into_pool(iteration, ROLES)
        return ()

    def update_empirical_game(self) -> int:
        """Play every unplayed payoff cell for ``eval_episodes`` episodes, then every cell whose Jeffreys
        interval half-width exceeds ``max_cell_halfwidth`` for ``eval_episodes`` more, round after round,
        until none does or it has ``max_cell_episodes``; return how many cell evaluations were played."""
        cfg = self.config
        played = self._play(self.pool.payoffs.missing_cells())
        while True:
            table = self.pool.payoffs
            n = table.episodes()
            wide = [(i, j) for i, j in table.wide_cells(cfg.max_cell_halfwidth) if n[i, j] < cfg.max_cell_episodes]
            if not wide:
                return played
            more = self._play(wide)
            if more == 0:                                # every replay was lost with a worker: next iteration
                return played
            played += more

    def _play(self, cells: list[tuple[int, int]]) -> int:
        n_eval = self.config.eval_episodes
        batched = getattr(self.evaluator, "evaluate_many", None)
        if callable(batched):
            results = list(batched(cells, n_eval))       # evaluators that fan cells out over workers
        else:
            results = [self.evaluator.evaluate(i, j, n_eval) for i, j in cells]
        played = 0
        for (i, j), result in zip(cells, results, strict=True):
            try:
                saved, n = (int(v) for v in result)
            except (TypeError, ValueError):
                raise TypeError(f"MatchEvaluator.evaluate({i}, {j}) must return (saves, n), got {result!r}") from None
            if n > 0:                                    # n = 0: lost with a worker; retried next iteration
                self.pool.record_match(i, j, saved, n)
                played += 1
        return played

    def solve_meta_game(self) -> MetaStrategy:
        """Solve the empirical game with the configured meta-solver; store and return the meta-strategy."""
        rates = self.pool.payoffs.rates()
        strategy = self.solver(rates)
        if strategy.shape != rates.shape:
            raise ValueError(f"meta-solver returned a {strategy.shape} strategy for a {rates.shape} game")
        self._state.strategy = strategy
        self._state.restricted_nashconv = nashconv(rates, strategy)
        return strategy

    # ------------------------------------------------------------------ driving
    def initialize(self) -> IterationStats | None:
        """Iteration 0: put the trainer's initial policies into an empty pool, evaluate, solve, archive.

        On a pool that already has members of both roles (a resumed run) this only fills unplayed cells and
        re-solves, and returns ``None``.
        """
        missing_roles = tuple(role for role in ROLES if self.pool.size(role) == 0)
        added = self._snapshot_into_pool(0, missing_roles) if missing_roles else ()
        cells = self.update_empirical_game()
        self.solve_meta_game()
        if self._state.iteration >= 0 or not added:
            self._state.iteration = max(self._state.iteration, 0)
            return None
        self._archive(0)
        return self._finish(0, added, cells)

    def step(self) -> IterationStats:
        """Run the next PSRO iteration and return its stats (calls :meth:`initialize` first if nobody has;
        its iteration-0 stats are then only in :attr:`history`)."""
        if self._state.strategy is None:
            self.initialize()
        iteration = self._state.iteration + 1
        added = self.train_oracles(iteration)
        cells = self.update_empirical_game()
        self.solve_meta_game()
        if iteration % self.config.archive_every == 0:
            self._archive(iteration)
        return self._finish(iteration, added, cells)

    def run(self, on_step: Callable[[IterationStats], None] | None = None) -> tuple[IterationStats, ...]:
        """Step until ``config.iterations`` iterations are done; call ``on_step`` after each. Returns history."""
        while self._state.iteration < self.config.iterations:
            stats = self.step()
            if on_step is not None:
                on_step(stats)
        return self.history

    # ------------------------------------------------------------------ checkpointing
    def state_dict(self) -> dict[str, Any]:
        """JSON-able loop state. The pool persists itself; the meta-strategy is re-solved on load."""
        return {"iteration": self._state.iteration, "history": [s.to_dict() for s in self._state.history]}

    def load_state_dict(self, state: Mapping[str, Any]) -> None:
        """Restore :meth:`state_dict` output and re-solve the meta-game on the pool's current payoffs."""
        self._state = _State(iteration=int(state["iteration"]),
                             history=[IterationStats.from_dict(s) for s in state["history"]])
        if all(self.pool.size(role) > 0 for role in ROLES):
            self.update_empirical_game()
            self.solve_meta_game()

    # ------------------------------------------------------------------ internals
    def _snapshot_into_pool(self, iteration: int, roles: Sequence[Role]) -> tuple[MemberInfo, ...]:
        snaps = self.trainer.snapshot()
        added = []
        for role in roles:
            if role not in snaps:
                raise KeyError(f"OracleTrainer.snapshot() returned no {role} policy")
            snap = snaps[role]
            parent = self.pool.latest(role).member_id if self.pool.size(role) else None
            added.append(self.pool.add(
                role, snap.weights, parent_id=parent, learner_iteration=iteration,
                weights_version=snap.weights_version, obs_shape=snap.obs_shape, action_shape=snap.action_shape,
                head=snap.head, hazard_step=snap.hazard_step,
            ))
        return tuple(added)

    def _archive(self, iteration: int) -> None:
        for role in ROLES:
            self.pool.archive_member(role, self.pool.latest(role).member_id, iteration)

    def _vs_archive(self, rates: np.ndarray) -> tuple[float | None, float | None]:
        archived_init = list(self.pool.archive("initiator"))
        archived_resp = list(self.pool.archive("responder"))
        newest_init = self.pool.latest("initiator").member_id
        newest_resp = self.pool.latest("responder").member_id
        resp = rates[archived_init, newest_resp] if archived_init else np.array([])
        init = rates[newest_init, archived_resp] if archived_resp else np.array([])

        def mean(v: np.ndarray) -> float | None:
            v = v[np.isfinite(v)]
            return float(v.mean()) if v.size else None

        return mean(resp), mean(init)

    def _finish(self, iteration: int, added: Sequence[MemberInfo], cells: int) -> IterationStats:
        rates = self.pool.payoffs.rates()
        strategy = self.meta_strategy
        resp_vs, init_vs = self._vs_archive(rates)
        stats = IterationStats(
            iteration=iteration,
            num_initiators=self.pool.size("initiator"),
            num_responders=self.pool.size("responder"),
            added=tuple(m.key for m in added),
            cells_evaluated=cells,
            meta_strategy=strategy,
            meta_value=game_value(rates, strategy),
            restricted_nashconv=self._state.restricted_nashconv,
            responder_vs_archive=resp_vs,
            initiator_vs_archive=init_vs,
        )
        self._state.iteration = iteration
        self._state.history.append(stats)
        return stats


__all__ = ["IterationStats", "MatchEvaluator", "OracleSnapshot", "OracleTrainer", "PSROLoop"]
