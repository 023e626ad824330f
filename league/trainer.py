"""The PSRO oracles (one PPO learner per role) and the match evaluator, over a worker group.

:class:`LeagueTrainer` is the :class:`league.psro.OracleTrainer`: each iteration both roles collect whole
episodes against opponents drawn from the meta-strategy over the pool, then each learner makes one PPO
update on its role's chunks. :class:`LeagueEvaluator` is the :class:`league.psro.MatchEvaluator`: it plays
payoff-matrix cells on the workers and writes the first evaluation episodes of each cell to MCAP.
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from actors.rollout import (
    ROLES,
    Chunk,
    CollectRequest,
    EpisodeStats,
    EvalRequest,
    EvalResult,
    Opponent,
    other,
)
from configs.schema import RunConfig
from league.meta import MetaStrategy
from league.pool import PolicyPool
from league.psro import OracleSnapshot
from league.workers import Lost, WorkerGroup
from learners.core import Weights
from learners.model import PolicySpec
from learners.ppo import PPOLearner
from learners.storage import TrajectoryBatch

MIN_PROB = 1e-6


def derive_seed(*parts: int) -> int:
    """A deterministic 63-bit seed from integers (run seed, iteration, role index, worker, ...)."""
    return int(np.random.SeedSequence([int(p) for p in parts]).generate_state(2, np.uint64)[0] >> np.uint64(1))


@dataclass
class Counters:
    """Run-level totals (checkpointed)."""

    env_steps: int = 0
    episodes: int = 0
    lost_episodes: int = 0
    eval_episodes: int = 0

    def to_dict(self) -> dict[str, int]:
        return {"env_steps": self.env_steps, "episodes": self.episodes, "lost_episodes": self.lost_episodes,
                "eval_episodes": self.eval_episodes}


@dataclass
class IterationReport:
    """What one training iteration measured (becomes part of a metrics.jsonl line)."""

    learner: dict[str, dict[str, float]] = field(default_factory=dict)
    live_save_rate: float = math.nan
    switches_per_episode: float = math.nan
    responder_action_std: float = math.nan
    episodes: int = 0
    env_steps: int = 0
    lost_episodes: int = 0
    collect_s: float = 0.0
    update_s: float = 0.0


def pool_weights(pool: PolicyPool, role: str, member_id: int) -> Weights:
    member = pool.get(role, member_id)
    return Weights(version=member.info.weights_version, tensors=member.weights)


class LeagueTrainer:
    """Both roles' PPO learners; implements :class:`league.psro.OracleTrainer`."""

    def __init__(self, cfg: RunConfig, specs: Mapping[str, PolicySpec], pool: PolicyPool,
                 group: WorkerGroup, counters: Counters) -> None:
        self.cfg = cfg
        self.specs = dict(specs)
        self.pool = pool
        self.group = group
        self.counters = counters
        self.learners = {role: PPOLearner(specs[role], cfg.learner, total_updates=cfg.league.iterations,
                                          seed=derive_seed(cfg.seed, 1, i)) for i, role in enumerate(ROLES)}
        if cfg.learner.responder_defer_bias:
            self.learners["responder"].bias_action(0, cfg.learner.responder_defer_bias)     # 0 = defer
        self._cache: dict[tuple[str, int], Weights] = {}
        self.report = IterationReport()

    def member_weights(self, role: str, member_id: int) -> Weights:
        key = (role, member_id)
        if key not in self._cache:
            self._cache[key] = pool_weights(self.pool, role, member_id)
        return self._cache[key]

    def _requests(self, iteration: int, meta: MetaStrategy) -> list[CollectRequest]:
        w = self.group.num_workers
        total = self.cfg.league.episodes_per_iter
        shares = [total // w + (1 if i < total % w else 0) for i in range(w)]
        reqs = []
        for r, role in enumerate(ROLES):
            opp_role = other(role)
            mixture = np.asarray(getattr(meta, opp_role), dtype=float)
            opponents = tuple(Opponent(int(m), float(p), self.member_weights(opp_role, int(m)))
                              for m, p in enumerate(mixture) if p > MIN_PROB)
            live = self.learners[role].weights()
            for i, n in enumerate(shares):
                if n > 0:
                    reqs.append(CollectRequest(role=role, episodes=n, seed=derive_seed(self.cfg.seed, 2, iteration, r, i),
                                               live=live, opponents=opponents))
        return reqs

    def train(self, iteration: int, meta_strategy: MetaStrategy) -> None:
        t0 = time.perf_counter()
        results = self.group.collect(self._requests(iteration, meta_strategy))
        t1 = time.perf_counter()
        rep = IterationReport(collect_s=t1 - t0)
        chunks = [r for r in results if isinstance(r, Chunk)]
        rep.lost_episodes = sum(r.episodes for r in results if isinstance(r, Lost))
        for role in ROLES:
            mine = [c for c in chunks if c.role == role]
            if not mine:
                continue
            batch = TrajectoryBatch.concatenate([c.batch for c in mine])
            rep.learner[role] = self.learners[role].update(batch)
        rep.update_s = time.perf_counter() - t1
        eps = [e for c in chunks for e in c.episodes]
        rep.episodes = len(eps)
        rep.env_steps = sum(c.sim_steps for c in chunks)
        if eps:
            rep.live_save_rate = float(np.mean([e.outcome != "goal" for e in eps]))
        init_eps = [e for c in chunks if c.role == "initiator" for e in c.episodes]
        if init_eps:
            rep.switches_per_episode = float(np.mean([e.switches for e in init_eps]))
        resp_targets = [_cover_target(a, self.cfg) for c in chunks if c.role == "responder"
                        for e in c.episodes for a in e.responder_actions]
        if resp_targets:
            rep.responder_action_std = float(np.std(resp_targets))
        self.counters.env_steps += rep.env_steps
        self.counters.episodes += rep.episodes
        self.counters.lost_episodes += rep.lost_episodes
        self.report = rep

    def snapshot(self) -> Mapping[str, OracleSnapshot]:
        out = {}
        for role in ROLES:
            w = self.learners[role].weights()
            out[role] = OracleSnapshot(weights=dict(w.tensors), weights_version=w.version,
                                       obs_shape=self.specs[role].obs_shape,
                                       action_shape=(self.specs[role].n_actions,))
        return out


def _cover_target(action: int, cfg: RunConfig) -> float:
    """Lateral target of a responder action (defer = 0 m, the centre), for the action-std metric."""
    return 0.0 if action == 0 else float(cfg.env.pitch.region_centers[action - 1])


class LeagueEvaluator:
    """Plays payoff cells on the workers; implements :class:`league.psro.MatchEvaluator` (+ a batched form)."""

    def __init__(self, cfg: RunConfig, trainer: LeagueTrainer, counters: Counters,
                 recordings: Path | None = None) -> None:
        self.cfg = cfg
        self.trainer = trainer
        self.counters = counters
        self.recordings = recordings

    def evaluate(self, initiator_id: int, responder_id: int, n: int) -> tuple[int, int]:
        return self.evaluate_many([(initiator_id, responder_id)], n)[0]

    def _request(self, i: int, j: int, n: int, attempt: int) -> EvalRequest:
        t = self.trainer
        return EvalRequest(initiator=t.member_weights("initiator", i), responder=t.member_weights("responder", j),
                           episodes=n, seed=derive_seed(self.cfg.seed, 3, i, j, attempt),
                           record=self.cfg.league.record_eval if self.recordings else 0)

    def evaluate_many(self, cells: Sequence[tuple[int, int]], n: int) -> list[tuple[int, int]]:
        """Evaluate cells in parallel over the workers; a cell lost with a dead worker is replayed once."""
        results = self.trainer.group.evaluate([self._request(i, j, n, 0) for i, j in cells])
        out: list[tuple[int, int]] = []
        for (i, j), res in zip(cells, results, strict=True):
            if isinstance(res, Lost):
                self.counters.lost_episodes += res.episodes
                res = self.trainer.group.evaluate([self._request(i, j, n, 1)])[0]
                if isinstance(res, Lost):
                    self.counters.lost_episodes += res.episodes
                    out.append((0, 0))
                    continue
            assert isinstance(res, EvalResult)
            self.counters.eval_episodes += res.n
            self.counters.env_steps += sum(e.sim_steps for e in res.episodes)
            self._record(i, j, res)
            out.append((res.saves, res.n))
        return out

    def _record(self, i: int, j: int, res: EvalResult) -> None:
        if not self.recordings or not res.recordings:
            return
        from league.recording import write_episode_mcap

        self.recordings.mkdir(parents=True, exist_ok=True)
        for e, (records, stats) in enumerate(zip(res.recordings, res.episodes, strict=False)):
            summary = _summary(stats, i, j, e)
            write_episode_mcap(self.recordings / f"eval-i{i:03d}-r{j:03d}-{e}.mcap", records, summary,
                               pitch=self.cfg.env.pitch)


def _summary(stats: EpisodeStats, i: int, j: int, e: int) -> dict[str, object]:
    return {"outcome": stats.outcome, "side": stats.side, "episode": e, "initiator_member": i,
            "responder_member": j, "switches": stats.switches, "decisions": stats.decisions}
