"""RolloutWorker: owns several PenaltyEnvs, runs whole episodes, returns trajectory chunks.

The same class runs in-process (``--local``) and as a Ray actor (``ray.remote(RolloutWorker)``).

Calling loop (what :mod:`league.workers` does each learner iteration)::

    worker = RolloutWorker(env_cfg, learner_cfg, worker_index)
    chunk = worker.collect(CollectRequest(role, episodes, seed, live, opponents))
    #   role learns; ``live`` is its newest Weights (loaded only when the version changed);
    #   each episode's opponent is drawn from ``opponents`` (pool members with meta-strategy
    #   probabilities), swapped only between episodes; all envs step in lockstep so the policies
    #   act on batches; returns one TrajectoryBatch of hundreds of steps plus episode stats.
    result = worker.evaluate(EvalRequest(initiator, responder, episodes, seed, record))

Every episode's seed is derived from the request seed and the episode index, so a request gives the same
chunk wherever and whenever it runs (split-run equivalence rests on this).
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from actors.env import DecisionRecord, PenaltyEnv
from configs.schema import EnvConfig, LearnerConfig
from learners.core import Weights
from learners.model import PolicySpec
from learners.ppo import TorchPolicy
from learners.storage import TrajectoryBatch

ROLES = ("initiator", "responder")


def other(role: str) -> str:
    return "responder" if role == "initiator" else "initiator"


def episode_seed(seed: int, index: int) -> int:
    """Seed of episode ``index`` of a request (a deterministic mix, independent of where it runs)."""
    return int(np.random.SeedSequence([seed, index]).generate_state(1)[0])


@dataclass(frozen=True)
class Opponent:
    """A pool member the learning role may face, with its meta-strategy probability."""

    member_id: int
    prob: float
    weights: Weights


@dataclass(frozen=True)
class CollectRequest:
    role: str                               # the learning role
    episodes: int
    seed: int
    live: Weights
    opponents: tuple[Opponent, ...]


@dataclass(frozen=True)
class EpisodeStats:
    """Per-episode facts the league logs (training-dynamics metrics)."""

    outcome: str
    side: int
    opponent: int
    switches: int
    decisions: int
    sim_steps: int
    responder_actions: tuple[int, ...]


@dataclass(frozen=True)
class Chunk:
    """What a worker streams to the learner for one request."""

    role: str
    batch: TrajectoryBatch
    episodes: tuple[EpisodeStats, ...]
    worker: int
    wall_s: float

    @property
    def sim_steps(self) -> int:
        return sum(e.sim_steps for e in self.episodes)


@dataclass(frozen=True)
class EvalRequest:
    initiator: Weights
    responder: Weights
    episodes: int
    seed: int
    record: int = 0                         # how many of the episodes to return with their decision logs


@dataclass(frozen=True)
class EvalResult:
    saves: int
    episodes: tuple[EpisodeStats, ...]
    recordings: tuple[tuple[DecisionRecord, ...], ...] = field(default=())

    @property
    def n(self) -> int:
        return len(self.episodes)


class _Slot:
    """One env with its current episode's policies and per-step storage."""

    def __init__(self, env: PenaltyEnv) -> None:
        self.env = env
        self.obs: dict[str, np.ndarray] = {}
        self.opponent = -1
        self.opp_policy: TorchPolicy | None = None
        self.rng = np.random.default_rng(0)
        self.steps: list[tuple] = []
        self.resp_actions: list[int] = []


class RolloutWorker:
    """See the module docstring."""

    def __init__(self, env_cfg: EnvConfig, learner_cfg: LearnerConfig, worker_index: int = 0,
                 num_envs: int = 1, pid_dir: str | None = None) -> None:
        import torch

        torch.set_num_threads(1)
        estimator = None
        if env_cfg.estimator:
            from learners.estimator import EstimatorModel

            estimator = EstimatorModel.load(env_cfg.estimator)
        self.envs = [PenaltyEnv(env_cfg, estimator=estimator) for _ in range(num_envs)]
        self.index = worker_index
        self.k = env_cfg.pitch.num_regions
        self.specs = {role: PolicySpec.for_role(role, self.envs[0].observation_space(role).shape, self.k,
                                                learner_cfg.hidden) for role in ROLES}
        self._live: dict[str, TorchPolicy] = {}
        self._members: dict[tuple[str, int, int], TorchPolicy] = {}
        if pid_dir:
            Path(pid_dir).mkdir(parents=True, exist_ok=True)
            (Path(pid_dir) / f"worker-{worker_index}.pid").write_text(str(os.getpid()))

    # ------------------------------------------------------------------ policies by version
    def pid(self) -> int:
        return os.getpid()

    def _live_policy(self, role: str, weights: Weights) -> TorchPolicy:
        pol = self._live.get(role)
        if pol is None:
            pol = self._live[role] = TorchPolicy(self.specs[role], weights)
        elif pol.version != weights.version:
            pol.load(weights)
        return pol

    def _member_policy(self, role: str, member_id: int, weights: Weights) -> TorchPolicy:
        key = (role, member_id, weights.version)
        pol = self._members.get(key)
        if pol is None:
            pol = self._members[key] = TorchPolicy(self.specs[role], weights)
        return pol

    # ------------------------------------------------------------------ training rollouts
    def collect(self, req: CollectRequest) -> Chunk:
        """Run ``req.episodes`` whole episodes with ``req.role`` learning; return one chunk."""
        if req.episodes < 1:
            raise ValueError("CollectRequest.episodes must be >= 1")
        if not req.opponents:
            raise ValueError("CollectRequest needs at least one opponent")
        t0 = time.perf_counter()
        role, opp_role = req.role, other(req.role)
        live = self._live_policy(role, req.live)
        probs = np.array([o.prob for o in req.opponents], dtype=float)
        probs = probs / probs.sum()
        started = 0
        slots = [_Slot(env) for env in self.envs]
        active: list[_Slot] = []
        segments: list[list[tuple]] = []
        stats: list[EpisodeStats] = []

        def start(slot: _Slot) -> None:
            nonlocal started
            s = episode_seed(req.seed, started)
            slot.rng = np.random.default_rng(s)
            opp = req.opponents[int(slot.rng.choice(len(probs), p=probs))]
            slot.opponent = opp.member_id
            slot.opp_policy = self._member_policy(opp_role, opp.member_id, opp.weights)
            slot.obs, _ = slot.env.reset(seed=s)
            slot.steps, slot.resp_actions = [], []
            started += 1
            active.append(slot)

        for slot in slots[: min(len(slots), req.episodes)]:
            start(slot)
        while active:
            obs_live = np.stack([s.obs[role] for s in active])
            a_live, logp, val = live.act(obs_live, active[0].rng)
            for i, slot in enumerate(active):
                a_opp, _, _ = slot.opp_policy.act(slot.obs[opp_role][None], slot.rng)
                actions = {role: int(a_live[i]), opp_role: int(a_opp[0])}
                slot.resp_actions.append(actions["responder"])
                next_obs, rew, term, trunc, _ = slot.env.step(actions)
                slot.steps.append((slot.obs[role], actions[role], logp[i], val[i], rew[role],
                                   term[role] or trunc[role], trunc[role], next_obs[role]))
                slot.obs = next_obs
            finished = [s for s in active if not s.env.agents]
            for slot in finished:
                active.remove(slot)
                res = slot.env.result()
                stats.append(EpisodeStats(res.outcome, res.side, slot.opponent, res.switches, res.decisions,
                                          res.sim_steps, tuple(slot.resp_actions)))
                segments.append(slot.steps)
                if started < req.episodes:
                    start(slot)
        batch = self._to_batch(segments, live)
        return Chunk(role=role, batch=batch, episodes=tuple(stats), worker=self.index,
                     wall_s=time.perf_counter() - t0)

    @staticmethod
    def _to_batch(segments: list[list[tuple]], live: TorchPolicy) -> TrajectoryBatch:
        rows = [step for seg in segments for step in seg]
        ends = np.zeros(len(rows), dtype=bool)
        pos = 0
        for seg in segments:
            pos += len(seg)
            ends[pos - 1] = True
        truncated = np.array([r[6] for r in rows], dtype=bool)
        boot = np.zeros(len(rows), dtype=np.float32)
        if truncated.any():
            boot[truncated] = live.value(np.stack([r[7] for r, t in zip(rows, truncated, strict=True) if t]))
        return TrajectoryBatch(
            obs=np.stack([r[0] for r in rows]), actions=np.array([r[1] for r in rows]),
            logp=np.array([r[2] for r in rows]), values=np.array([r[3] for r in rows]),
            rewards=np.array([r[4] for r in rows]), dones=np.array([r[5] for r in rows]),
            truncated=truncated, segment_ends=ends, bootstrap_values=boot)

    # ------------------------------------------------------------------ evaluation matches
    def evaluate(self, req: EvalRequest) -> EvalResult:
        """Play ``req.episodes`` episodes between two fixed policies (sampled actions); count saves."""
        init = TorchPolicy(self.specs["initiator"], req.initiator)
        resp = TorchPolicy(self.specs["responder"], req.responder)
        env = self.envs[0]
        stats, recs, saves = [], [], 0
        for e in range(req.episodes):
            s = episode_seed(req.seed, e)
            rng = np.random.default_rng(s)
            obs, _ = env.reset(seed=s)
            resp_actions = []
            while env.agents:
                a_i, _, _ = init.act(obs["initiator"][None], rng)
                a_r, _, _ = resp.act(obs["responder"][None], rng)
                resp_actions.append(int(a_r[0]))
                obs, *_ = env.step({"initiator": int(a_i[0]), "responder": int(a_r[0])})
            res = env.result()
            saves += res.outcome != "goal"
            stats.append(EpisodeStats(res.outcome, res.side, -1, res.switches, res.decisions, res.sim_steps,
                                      tuple(resp_actions)))
            if e < req.record:
                recs.append(tuple(env.state.log))
        return EvalResult(saves=saves, episodes=tuple(stats), recordings=tuple(recs))
