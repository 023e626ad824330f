"""The PSRO oracles (one PPO learner per role) and the match evaluator, over a worker group.

:class:`LeagueTrainer` is the :class:`league.psro.OracleTrainer`: each iteration both roles collect whole
episodes against opponents drawn from the meta-strategy, then each learner makes one PPO update on its
role's batches (:func:`train_iteration`, which :mod:`league.exploit` also uses to train best responses).
:class:`LeagueEvaluator` is the :class:`league.psro.MatchEvaluator`: it plays payoff-matrix cells on the
workers, counts their outcomes and writes the first evaluation episodes of each cell to MCAP.
:class:`Policies` turns pool members into :class:`actors.rollout.PolicyRef` whose weights are put in the
object store once per member.
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from actors.rollout import (
    ROLES,
    CollectRequest,
    CollectStats,
    EpisodeStats,
    EvalRequest,
    EvalResult,
    Mixture,
    PolicyRef,
    RolePart,
    other,
)
from actors.scoring import OUTCOMES
from actors.scripted import feint_decision
from actors.workers import Lost, WorkerGroup
from configs.schema import RunConfig
from league.learner_host import LearnerHandle
from league.meta import MetaStrategy
from league.metrics import outcome_counts
from league.pool import PolicyPool
from league.psro import OracleSnapshot
from learners.model import PolicySpec
from learners.ppo import scheduled_exploration

MIN_PROB = 1e-6


def derive_seed(*parts: int) -> int:
    """A deterministic 63-bit seed from integers (run seed, iteration, role index, worker, ...)."""
    return int(np.random.SeedSequence([int(p) for p in parts]).generate_state(2, np.uint64)[0] >> np.uint64(1))


def feint_switch(group: WorkerGroup, decision_hz: float, seed: int) -> int:
    """The decision at which the scripted feint switches: :data:`actors.scripted.FEINT_LEAD_S` before the
    contact time of a nominal episode played first (its seed derived from ``seed``)."""
    return feint_decision(float(group.map("nominal_contact", [derive_seed(seed, 9)])[0]), decision_hz)


def scripted_initiator(kind: str, group: WorkerGroup, decision_hz: float, seed: int) -> PolicyRef:
    """The scripted initiator ``kind`` as a policy reference (a feint with its :func:`feint_switch`)."""
    switch = feint_switch(group, decision_hz, seed) if kind == "feint" else None
    return PolicyRef("initiator", scripted=kind, switch_decision=switch)


@dataclass
class Counters:
    """Run-level totals (checkpointed)."""

    env_steps: int = 0
    episodes: int = 0
    lost_episodes: int = 0
    eval_episodes: int = 0
    trace_episodes: int = 0
    exploit_episodes: int = 0
    outcomes_train: dict[str, int] = field(default_factory=lambda: dict.fromkeys(OUTCOMES, 0))
    outcomes_eval: dict[str, int] = field(default_factory=lambda: dict.fromkeys(OUTCOMES, 0))

    def count(self, which: dict[str, int], episodes: Sequence[EpisodeStats]) -> None:
        for k, v in outcome_counts(episodes).items():
            which[k] = which.get(k, 0) + v

    def to_dict(self) -> dict[str, Any]:
        return {"env_steps": self.env_steps, "episodes": self.episodes, "lost_episodes": self.lost_episodes,
                "eval_episodes": self.eval_episodes, "trace_episodes": self.trace_episodes,
                "exploit_episodes": self.exploit_episodes, "outcomes_train": dict(self.outcomes_train),
                "outcomes_eval": dict(self.outcomes_eval)}

    def load(self, data: Mapping[str, Any]) -> None:
        self.env_steps, self.episodes = int(data["env_steps"]), int(data["episodes"])
        self.lost_episodes, self.eval_episodes = int(data["lost_episodes"]), int(data["eval_episodes"])
        self.trace_episodes, self.exploit_episodes = int(data["trace_episodes"]), int(data["exploit_episodes"])
        self.outcomes_train = {k: int(v) for k, v in data["outcomes_train"].items()}
        self.outcomes_eval = {k: int(v) for k, v in data["outcomes_eval"].items()}


@dataclass
class IterationReport:
    """What one training iteration measured (becomes part of a metrics.jsonl line)."""

    learner: dict[str, dict[str, float]] = field(default_factory=dict)
    live_save_rate: float = math.nan
    scripted_save_rate: float = math.nan
    """Save rate of the responder's training episodes against the scripted initiators (league.scripted_share)."""
    strike_branches: int = 0
    strike_branch_save_rate: float = math.nan
    """Strike branches the responder played (league.strike_branches), and the share of them saved."""
    switches_per_episode: float = math.nan
    responder_action_std: float = math.nan
    episodes: int = 0
    env_steps: int = 0
    lost_episodes: int = 0
    collect_s: float = 0.0
    update_s: float = 0.0
    trace: dict[str, Any] = field(default_factory=dict)


class Policies:
    """Pool members as :class:`PolicyRef` (weights put in the worker group's store once per member)."""

    def __init__(self, pool: PolicyPool, group: WorkerGroup) -> None:
        self.pool, self.group = pool, group
        self._cache: dict[tuple[str, int], PolicyRef] = {}

    def member(self, role: str, member_id: int) -> PolicyRef:
        key = (role, member_id)
        if key not in self._cache:
            m = self.pool.get(role, member_id)
            from learners.core import Weights

            w = Weights(version=m.info.weights_version, tensors=m.weights)
            self._cache[key] = PolicyRef(role, member_id, m.info.weights_version, self.group.put(w))
        return self._cache[key]

    def mixture(self, role: str, probs: Sequence[float]) -> Mixture:
        """The members of ``role`` with probability > MIN_PROB, weighted by ``probs``."""
        return Mixture(tuple((float(p), self.member(role, m)) for m, p in enumerate(probs) if p > MIN_PROB))


@dataclass
class RoleResult:
    """One role's part of a training iteration."""

    heads: list[CollectStats] = field(default_factory=list)
    metrics: dict[str, float] = field(default_factory=dict)
    lost: int = 0


def learner_policy(role: str, handle: LearnerHandle, name: str) -> PolicyRef:
    """The current policy of a learner (weights put once per version where the learner runs)."""
    return PolicyRef(role, -1, int(handle.call("version")), handle.call("weights"), learner=name)


def _shares(episodes: int, workers: int) -> list[int]:
    """``episodes`` split over ``workers`` as evenly as whole episodes allow (the first ones get one more)."""
    return [episodes // workers + (1 if i < episodes % workers else 0) for i in range(workers)]


def train_iteration(group: WorkerGroup, learners: Mapping[str, LearnerHandle], opponents: Mapping[str, Mixture],
                    episodes: int | Mapping[str, int], seed: Sequence[int], progress: Any = None,
                    names: Mapping[str, str] | None = None, explore_std: float = 0.0, self_play: int = 0,
                    strike_branches: int = 0) -> tuple[dict[str, RoleResult], float]:
    """One learner iteration of every role in ``learners``: collect ``episodes`` whole episodes (or
    ``episodes[role]``) against the role's ``opponents`` (split over the workers, one request per worker and role) and ``self_play``
    episodes of the live learners against each other (both roles learn from each of those), then one PPO
    update per role on its batches (the updates run at the same time when the learners are actors).
    ``seed`` parts and the role and worker index seed each request; ``names`` name the learners for the
    workers' caches (default ``live``); ``explore_std`` is the std of the live policies' per-episode logit
    offsets; the responder's requests play ``strike_branches`` (:class:`actors.rollout.CollectRequest`).
    Returns per-role results (a self-play head is in both roles' ``heads``: the same object) and the
    collection seconds."""
    names = names or {}
    w = group.num_workers
    if self_play and set(learners) != set(ROLES):
        raise ValueError("self-play episodes need a learner for both roles")
    lives = {role: learner_policy(role, learners[role], names.get(role, "live")) for role in ROLES if role in learners}
    reqs: list[CollectRequest] = []
    for r, role in enumerate(ROLES):
        n_role = episodes[role] if isinstance(episodes, Mapping) else episodes
        if role not in learners or n_role == 0:
            continue
        for i, n in enumerate(_shares(n_role, w)):
            if n > 0:
                reqs.append(CollectRequest(role=role, episodes=n, seed=derive_seed(*seed, r, i), live=lives[role],
                                           opponents=opponents[role], explore_std=explore_std,
                                           strike_branches=strike_branches if role == "responder" else 0))
    for i, n in enumerate(_shares(self_play, w)):
        if n > 0:
            reqs.append(CollectRequest(role=ROLES[0], episodes=n, seed=derive_seed(*seed, len(ROLES), i),
                                       live=lives[ROLES[0]], opponents=Mixture.of(lives[ROLES[1]]),
                                       explore_std=explore_std, opponent_learns=True))
    t0 = time.perf_counter()
    answers = group.map("collect", reqs, split=True, progress=progress)
    collect_s = time.perf_counter() - t0
    out = {role: RoleResult() for role in learners}
    payloads: dict[str, list] = {role: [] for role in learners}
    for req, ans in zip(reqs, answers, strict=True):
        roles = ROLES if req.opponent_learns else (req.role,)
        if isinstance(ans, Lost):
            for role in roles:
                out[role].lost += req.episodes
            continue
        head, payload = ans
        for role in roles:
            out[role].heads.append(head)
            payloads[role].append(RolePart(payload, role) if req.opponent_learns else payload)
    pending = {role: learners[role].submit("update", payloads[role]) for role in learners if payloads[role]}
    for role, p in pending.items():
        out[role].metrics = learners[role].result(p)
    return out, collect_s


def scripted_save_rate(heads: Sequence[CollectStats]) -> float:
    """Save rate of the responder's own training episodes against scripted initiators (pool member id -1
    there; a self-play answer, whose initiator is the live learner, is the initiator's request and is left out);
    NaN without any."""
    eps = [e for h in heads if h.role == "responder" for e in h.episodes if e.initiator_member < 0]
    return float(np.mean([e.saved for e in eps])) if eps else math.nan


def unique_heads(results: Mapping[str, RoleResult]) -> list[CollectStats]:
    """Every collect answer of an iteration once (a self-play answer is in both roles' results)."""
    seen: dict[int, CollectStats] = {}
    for res in results.values():
        for h in res.heads:
            seen.setdefault(id(h), h)
    return list(seen.values())


class LeagueTrainer:
    """Both roles' PPO learners; implements :class:`league.psro.OracleTrainer`."""

    def __init__(self, cfg: RunConfig, specs: Mapping[str, PolicySpec], pool: PolicyPool, group: WorkerGroup,
                 counters: Counters, learners: Mapping[str, LearnerHandle], progress: Any = None) -> None:
        self.cfg = cfg
        self.specs = dict(specs)
        self.pool = pool
        self.group = group
        self.counters = counters
        self.learners = dict(learners)
        self.policies = Policies(pool, group)
        self.progress = progress
        self.report = IterationReport()
        self._scripted: tuple[PolicyRef, ...] = ()

    def responder_opponents(self, meta: Mixture) -> Mixture:
        """The responder's training opponents: the meta-strategy's initiators, and with
        ``league.scripted_share`` > 0 that share of the episodes spread evenly over the scripted initiators of
        ``league.scripted_initiators`` (fixed opponents outside the payoff matrix)."""
        league = self.cfg.league
        share = league.scripted_share
        if share <= 0:
            return meta
        if not self._scripted:                           # built once: a feint plays a nominal episode first
            hz = self.cfg.env.timing.decision_hz
            self._scripted = tuple(scripted_initiator(k, self.group, hz, self.cfg.seed)
                                   for k in league.scripted_initiators)
        total = sum(p for p, _ in meta.entries)
        entries = [((1.0 - share) * p / total, ref) for p, ref in meta.entries]
        entries += [(share / len(self._scripted), ref) for ref in self._scripted]
        return Mixture(tuple(entries))

    def train(self, iteration: int, meta_strategy: MetaStrategy) -> None:
        t0 = time.perf_counter()
        opponents = {role: self.policies.mixture(other(role), getattr(meta_strategy, other(role))) for role in ROLES}
        opponents["responder"] = self.responder_opponents(opponents["responder"])
        explore = scheduled_exploration(self.cfg.learner, iteration - 1, self.cfg.league.iterations)
        league = self.cfg.league
        per_role = {role: league.episodes_of(role) for role in ROLES}
        results, collect_s = train_iteration(self.group, self.learners, opponents, per_role,
                                             (self.cfg.seed, 2, iteration), self.progress, explore_std=explore,
                                             self_play=league.self_play_episodes,
                                             strike_branches=league.strike_branches)
        rep = IterationReport(collect_s=collect_s, update_s=time.perf_counter() - t0 - collect_s)
        rep.learner = {role: res.metrics for role, res in results.items() if res.metrics}
        heads = unique_heads(results)
        eps = [e for h in heads for e in h.episodes]
        planned = sum(per_role.values()) + league.self_play_episodes
        rep.lost_episodes = planned - len(eps)          # a lost self-play request counts once, not per role
        rep.episodes = len(eps)
        rep.env_steps = sum(h.sim_steps for h in heads)
        if eps:
            rep.live_save_rate = float(np.mean([e.saved for e in eps]))
        rep.strike_branches = sum(h.branches for h in results["responder"].heads)
        if rep.strike_branches:
            rep.strike_branch_save_rate = sum(h.branch_saves for h in results["responder"].heads) / rep.strike_branches
        if league.scripted_share > 0:
            rep.scripted_save_rate = scripted_save_rate(results["responder"].heads)
        init_eps = [e for h in results["initiator"].heads for e in h.episodes]
        if init_eps:
            rep.switches_per_episode = float(np.mean([e.switches for e in init_eps]))
        resp_targets = [_cover_target(a, self.cfg) for h in results["responder"].heads
                        for e in h.episodes for a, ok in zip(e.responder_actions, e.responder_acting, strict=True)
                        if ok]
        if resp_targets:
            rep.responder_action_std = float(np.std(resp_targets))
        self.counters.env_steps += rep.env_steps
        self.counters.episodes += rep.episodes
        self.counters.lost_episodes += rep.lost_episodes
        self.counters.count(self.counters.outcomes_train, eps)
        self.report = rep

    def live_policy(self, role: str) -> PolicyRef:
        """The learner's current policy of ``role`` (for trace evaluations)."""
        return learner_policy(role, self.learners[role], "live")

    def snapshot(self) -> Mapping[str, OracleSnapshot]:
        out = {}
        for role in ROLES:
            w = self.learners[role].call("tensors")
            out[role] = OracleSnapshot(weights=dict(w.tensors), weights_version=w.version,
                                       obs_shape=self.specs[role].obs_shape,
                                       action_shape=(self.specs[role].n_actions,),
                                       head=self.specs[role].head, hazard_step=self.specs[role].hazard_step)
        return out


def _cover_target(action: int, cfg: RunConfig) -> float:
    """Lateral target of a responder action (defer = 0 m, the centre), for the action-std metric."""
    return 0.0 if action == 0 else float(cfg.env.pitch.region_centers[action - 1])


class LeagueEvaluator:
    """Plays payoff cells on the workers; implements :class:`league.psro.MatchEvaluator` (+ a batched form)."""

    def __init__(self, cfg: RunConfig, group: WorkerGroup, policies: Policies, counters: Counters,
                 recordings: Path | None = None, progress: Any = None) -> None:
        self.cfg = cfg
        self.group = group
        self.policies = policies
        self.counters = counters
        self.recordings = recordings
        self.progress = progress

    def evaluate(self, initiator_id: int, responder_id: int, n: int) -> tuple[int, int]:
        return self.evaluate_many([(initiator_id, responder_id)], n)[0]

    def _request(self, i: int, j: int, n: int, attempt: int) -> EvalRequest:
        p = self.policies
        played = int(p.pool.payoffs.episodes()[i, j])          # re-plays of a cell get fresh seeds
        record = self.cfg.league.record_eval if self.recordings and played == 0 else 0
        return EvalRequest(initiator=Mixture.of(p.member("initiator", i)), responder=Mixture.of(p.member("responder", j)),
                           episodes=n, seed=derive_seed(self.cfg.seed, 3, i, j, played, attempt), record=record)

    def play(self, requests: Sequence[EvalRequest], kind: str = "eval") -> list[EvalResult | Lost]:
        """Evaluation requests on the workers; a request lost with a worker is replayed once. ``kind``
        (``eval``: payoff cells, ``trace``, ``exploit``) says which counter the episodes go to."""
        results = self.group.map("evaluate", requests, progress=self.progress)
        lost = [i for i, r in enumerate(results) if isinstance(r, Lost)]
        if lost:
            self.counters.lost_episodes += sum(requests[i].episodes for i in lost)
            again = self.group.map("evaluate", [requests[i] for i in lost])
            for i, r in zip(lost, again, strict=True):
                results[i] = r
                if isinstance(r, Lost):
                    self.counters.lost_episodes += requests[i].episodes
        c = self.counters
        for r in results:
            if isinstance(r, EvalResult):
                c.env_steps += sum(e.sim_steps for e in r.episodes)
                if kind == "eval":
                    c.eval_episodes += r.n
                    c.count(c.outcomes_eval, r.episodes)
                elif kind == "trace":
                    c.trace_episodes += r.n
                else:
                    c.exploit_episodes += r.n
        return results

    def play_split(self, initiator: Mixture, responder: Mixture, episodes: int, seed: int,
                   kind: str) -> list[EpisodeStats]:
        """``episodes`` episodes of the pair split over the workers; the episodes that came back."""
        shares = _shares(episodes, self.group.num_workers)
        reqs = [EvalRequest(initiator, responder, n, derive_seed(seed, i)) for i, n in enumerate(shares) if n]
        return [e for r in self.play(reqs, kind) if isinstance(r, EvalResult) for e in r.episodes]

    def evaluate_many(self, cells: Sequence[tuple[int, int]], n: int) -> list[tuple[int, int]]:
        """Evaluate cells in parallel over the workers (a cell lost with a dead worker is replayed once)."""
        results = self.play([self._request(i, j, n, 0) for i, j in cells])
        out: list[tuple[int, int]] = []
        for (i, j), res in zip(cells, results, strict=True):
            if isinstance(res, Lost):
                out.append((0, 0))
                continue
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
            "responder_member": j, "switches": stats.switches, "decisions": stats.decisions,
            "keeper_at_contact": stats.keeper}
