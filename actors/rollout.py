"""RolloutWorker: owns several PenaltyEnvs, runs whole episodes, returns trajectory batches and episode facts.

The same class runs in-process (``--local``) and as a Ray actor, inside an :class:`actors.workers.WorkerGroup`.

Calling loop (what the league trainer does each learner iteration)::

    worker = RolloutWorker(env_cfg, learner_cfg, worker_index, num_envs)
    head, batch = worker.collect(CollectRequest(role, episodes, seed, live, opponents))
    #   ``role`` learns with the ``live`` policy; each episode's opponent is drawn from the ``opponents``
    #   mixture (pool members with meta-strategy probabilities), swapped only between episodes; all envs
    #   step in lockstep so the policies act on batches. ``head`` (CollectStats) is small and goes to the
    #   driver; ``batch`` (a TrajectoryBatch of hundreds of steps) goes to the learner.
    result = worker.evaluate(EvalRequest(initiator, responder, episodes, seed, record))

Policies travel as :class:`PolicyRef` (a pool member, the live learner policy or a scripted initiator) whose
weights are an :class:`actors.workers.Stored`: a worker fetches each (role, member, version) once and keeps
it. Every episode's seed is derived from the request seed and the episode index, and each env slot samples
from its own episode's random stream, so a request gives the same episodes wherever and whenever it runs,
whatever ``envs_per_worker`` is (split-run equivalence rests on this); episodes are returned in index order.

Decisions that could not act on the body (``infos[role]["can_act"]`` False: the shooter after contact, a
keeper in a committed dive) are marked ``mask = False`` in the batch; the learner leaves them out of the
policy loss.
"""

from __future__ import annotations

import copy
import math
import os
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from actors.env import CRITIC_STATE_DIM, DecisionRecord, EnvSnapshot, EpisodeResult, PenaltyEnv
from actors.scripted import INITIATORS, ReactiveInitiator, ScriptedInitiator
from actors.workers import Stored
from configs.schema import EnvConfig, LearnerConfig, PitchConfig
from learners.core import GamePolicy, Weights
from learners.model import policy_spec
from learners.ppo import TorchPolicy
from learners.storage import TrajectoryBatch

ROLES = ("initiator", "responder")
KEEPER_CLASSES = ("matched", "other", "ready")
#: The keeper counts as committed at contact when its base is this far (m) off centre or moves this fast
#: (m/s) sideways; its side is the region nearest to where the base will be KEEPER_LOOKAHEAD_S later.
KEEPER_READY_Y, KEEPER_READY_VY, KEEPER_LOOKAHEAD_S = 0.1, 0.3, 0.4


def other(role: str) -> str:
    return "responder" if role == "initiator" else "initiator"


def episode_seed(seed: int, index: int) -> int:
    """Seed of episode ``index`` of a request (a deterministic mix, independent of where it runs)."""
    return int(np.random.SeedSequence([seed, index]).generate_state(1)[0])


@dataclass(frozen=True)
class PolicyRef:
    """A policy a worker can run: weights of ``role`` (``member`` id in the pool, or -1 and the name of the
    ``learner`` that is training it: the live league learner, a best response) at ``version``, or a scripted
    initiator (``scripted`` names it; no weights). Workers cache policies by :attr:`key`."""

    role: str
    member: int = -1
    version: int = 0
    weights: Stored | None = None
    learner: str = ""
    scripted: str = ""
    switch_decision: int | None = None           # feint only

    def __post_init__(self) -> None:
        if self.role not in ROLES:
            raise ValueError(f"PolicyRef.role must be one of {ROLES}, got {self.role!r}")
        if self.scripted:
            if self.scripted not in INITIATORS or self.role != "initiator":
                raise ValueError(f"scripted policies are initiators {list(INITIATORS)}, got {self.role} "
                                 f"{self.scripted!r}")
        elif self.weights is None:
            raise ValueError("a learned PolicyRef needs weights")

    @property
    def key(self) -> tuple:
        return (self.role, self.member, self.learner, self.version, self.scripted, self.switch_decision)


@dataclass(frozen=True)
class Mixture:
    """Policies of one role with probabilities; each episode draws one from its own random stream."""

    entries: tuple[tuple[float, PolicyRef], ...]

    def __post_init__(self) -> None:
        if not self.entries:
            raise ValueError("a Mixture needs at least one policy")
        roles = {p.role for _, p in self.entries}
        if len(roles) != 1:
            raise ValueError(f"a Mixture holds policies of one role, got {sorted(roles)}")
        probs = np.array([w for w, _ in self.entries], dtype=float)
        if not np.all(np.isfinite(probs)) or np.any(probs < 0) or probs.sum() <= 0:
            raise ValueError(f"Mixture probabilities must be non-negative with a positive sum, got {probs}")

    @classmethod
    def of(cls, policy: PolicyRef) -> Mixture:
        return cls(((1.0, policy),))

    @property
    def role(self) -> str:
        return self.entries[0][1].role

    def draw(self, rng: np.random.Generator) -> PolicyRef:
        if len(self.entries) == 1:
            return self.entries[0][1]
        p = np.array([w for w, _ in self.entries], dtype=float)
        return self.entries[int(rng.choice(len(p), p=p / p.sum()))][1]


@dataclass(frozen=True)
class CollectRequest:
    role: str                               # the learning role
    episodes: int
    seed: int
    live: PolicyRef
    opponents: Mixture
    explore_std: float = 0.0                # std of the live policies' per-episode logit offsets
    opponent_learns: bool = False
    """Self-play: ``opponents`` is the other role's live learner policy (one learned entry), and its steps
    come back too; the payload is then ``{role: TrajectoryBatch}`` for both roles (see :class:`RolePart`)."""
    strike_branches: int = 0
    """Responder requests only: in each episode whose keeper is still ready when the shooter's body can no
    longer change the strike, snapshot the env there and, after the episode, replay its rest this many more
    times from the snapshot, the keeper sampling anew (:meth:`RolloutWorker.collect`)."""


@dataclass(frozen=True)
class RolePart:
    """One role's batch out of a stored self-play payload (``{role: TrajectoryBatch}``); like
    :class:`actors.workers.Stored`, :meth:`get` fetches it where it is needed (on the learner)."""

    stored: Stored
    role: str

    def get(self) -> TrajectoryBatch:
        return self.stored.get()[self.role]


@dataclass(frozen=True)
class EpisodeStats:
    """Per-episode facts the league logs (training dynamics and physical-trace metrics)."""

    outcome: str
    side: int
    initiator_member: int                  # pool member ids of the two policies (-1: live, best response or
    responder_member: int                  # scripted)
    switches: int                          # aim revisions the shooter's body could still act on
    decisions: int
    sim_steps: int
    responder_actions: tuple[int, ...]     # the keeper's decision at every step (0 wait, 1 + k cover k)
    responder_acting: tuple[bool, ...]     # ... and whether it could act on the keeper's body
    keeper: str                            # body at contact: matched / other / ready (KEEPER_CLASSES) or ""
    t_contact: float = math.nan            # first foot–ball contact (s; NaN without)
    decision_hz: float = 10.0
    wait_keeps: bool = False               # env.wait_action keep: action 0 leaves the command in force

    def responder_in_force(self) -> tuple[int, ...]:
        """The keeper's command in force after each decision, as an action index (0 ready, 1 + k cover k):
        a decision its body could not act on changes nothing, nor does a keeping wait."""
        out, cur = [], 0
        for a, ok in zip(self.responder_actions, self.responder_acting, strict=True):
            if ok and (a or not self.wait_keeps):
                cur = a
            out.append(cur)
        return tuple(out)

    @property
    def saved(self) -> bool:
        return self.outcome != "goal"


@dataclass(frozen=True)
class CollectStats:
    """The small head of a collect answer (goes to the driver; the batch goes to the learner)."""

    role: str
    episodes: tuple[EpisodeStats, ...]
    steps: int                              # decision steps in the batch
    worker: int
    wall_s: float
    branches: int = 0                       # strike branches played (CollectRequest.strike_branches)
    branch_saves: int = 0                   # ... of them saved
    branch_sim_steps: int = 0               # physics steps they took (after their snapshots)

    @property
    def sim_steps(self) -> int:
        return sum(e.sim_steps for e in self.episodes) + self.branch_sim_steps


@dataclass(frozen=True)
class EvalRequest:
    initiator: Mixture
    responder: Mixture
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


def keeper_class(res: EpisodeResult, pitch: PitchConfig) -> str:
    """The keeper's realized body behaviour at the first foot–ball contact, against the ball's side:
    ``ready`` (base near centre and still), ``matched`` (moving or moved toward the ball's side), ``other``;
    ``""`` without contact or when the ball ended outside every region."""
    if not math.isfinite(res.keeper_contact_y) or not 0 <= res.side < pitch.num_regions:
        return ""
    y, vy = res.keeper_contact_y, res.keeper_contact_vy
    if abs(y) < KEEPER_READY_Y and abs(vy) < KEEPER_READY_VY:
        return "ready"
    ahead = y + KEEPER_LOOKAHEAD_S * vy
    side = int(np.argmin(np.abs(np.asarray(pitch.region_centers) - ahead)))
    return "matched" if side == res.side else "other"


class _Slot:
    """One env with its current episode's policies, random stream and per-step storage."""

    def __init__(self, env: PenaltyEnv) -> None:
        self.env = env
        self.index = -1
        self.obs: dict[str, np.ndarray] = {}
        self.can_act: dict[str, bool] = {}
        self.policies: dict[str, tuple[PolicyRef, GamePolicy]] = {}
        self.rng = np.random.default_rng(0)
        self.steps: dict[str, list[tuple]] = {}
        self.resp_actions: list[int] = []
        self.resp_acting: list[bool] = []
        self.offsets: dict[str, np.ndarray | None] = {}
        self.branch = -1                   # -1: a whole episode; b >= 0: strike branch b of episode ``index``
        self.branch_from = 0               # a branch's physics steps before its snapshot
        self.strike: _Strike | None = None


@dataclass
class _Strike:
    """An episode's state when the shooter's body could first no longer act, its keeper still ready: what a
    strike branch restores (scripted policies copied, they keep per-episode state)."""

    snap: EnvSnapshot
    obs: dict[str, np.ndarray]
    can_act: dict[str, bool]
    policies: dict[str, tuple[PolicyRef, GamePolicy]]
    offsets: dict[str, np.ndarray | None]
    resp_actions: list[int]
    resp_acting: list[bool]


def _own_copies(policies: dict[str, tuple[PolicyRef, GamePolicy]]) -> dict[str, tuple[PolicyRef, GamePolicy]]:
    """``policies`` with each scripted one copied (they keep per-episode state); learned ones are shared."""
    return {r: (ref, copy.deepcopy(pol) if ref.scripted else pol) for r, (ref, pol) in policies.items()}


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
        self.cfg = env_cfg
        self.index = worker_index
        self.k = env_cfg.pitch.num_regions
        self.specs = {role: policy_spec(role, self.envs[0].observation_space(role).shape, env_cfg, learner_cfg,
                                        CRITIC_STATE_DIM) for role in ROLES}
        self.privileged = any(spec.critic_dim for spec in self.specs.values())
        self._weights: dict[tuple, Weights] = {}
        self._policies: dict[tuple, TorchPolicy] = {}
        if pid_dir:
            Path(pid_dir).mkdir(parents=True, exist_ok=True)
            (Path(pid_dir) / f"worker-{worker_index}.pid").write_text(str(os.getpid()))

    # ------------------------------------------------------------------ policies by version
    def pid(self) -> int:
        return os.getpid()

    def code_root(self) -> str:
        """Where this worker imports the project from (must be the driver's checkout)."""
        import actors

        return str(Path(actors.__file__).resolve().parents[1])

    def _learned(self, ref: PolicyRef) -> TorchPolicy:
        """The TorchPolicy of ``ref``, its weights fetched once per (role, member, version)."""
        pol = self._policies.get(ref.key)
        if pol is None:
            assert ref.weights is not None
            if ref.member == -1:                             # older versions of a learner are not needed again
                for k in [k for k in self._policies if k[:3] == ref.key[:3]]:
                    del self._policies[k]
            pol = self._policies[ref.key] = TorchPolicy(self.specs[ref.role], ref.weights.get())
        return pol

    def _policy(self, ref: PolicyRef) -> GamePolicy:
        """A policy object for one episode in one slot (scripted ones keep per-episode state)."""
        if ref.scripted == "reactive":
            return ReactiveInitiator(self.k, self.cfg.pitch.region_centers)
        if ref.scripted:
            return ScriptedInitiator(ref.scripted, self.k, ref.switch_decision)
        return self._learned(ref)

    def _begin(self, slot: _Slot, index: int, seed: int, mixtures: dict[str, Mixture]) -> None:
        s = episode_seed(seed, index)
        slot.index = index
        slot.rng = np.random.default_rng(s)
        slot.policies = {}
        for role in ROLES:
            ref = mixtures[role].draw(slot.rng)
            pol = self._policy(ref)
            pol.begin_episode(slot.rng)
            slot.policies[role] = (ref, pol)
        slot.obs, infos = slot.env.reset(seed=s)
        slot.can_act = {r: bool(infos[r]["can_act"]) for r in ROLES}
        slot.steps, slot.resp_actions, slot.resp_acting = {}, [], []

    def _stats(self, slot: _Slot) -> EpisodeStats:
        res = slot.env.result()
        return EpisodeStats(res.outcome, res.side, slot.policies["initiator"][0].member,
                            slot.policies["responder"][0].member, res.switches, res.decisions, res.sim_steps,
                            tuple(slot.resp_actions), tuple(slot.resp_acting), keeper_class(res, self.cfg.pitch),
                            res.t_contact, self.cfg.timing.decision_hz, self.cfg.wait_action == "keep")

    # ------------------------------------------------------------------ training rollouts
    def collect(self, req: CollectRequest) -> tuple[CollectStats, TrajectoryBatch | dict[str, TrajectoryBatch]]:
        """Run ``req.episodes`` whole episodes with ``req.role`` learning (and, with ``req.opponent_learns``,
        the other role's live policy learning too); return (stats, batch or ``{role: batch}``).

        With ``req.strike_branches`` B > 0 (responder requests): an episode in which the shooter's body can
        no longer act (swing committed or ball struck) while the keeper still holds its ready stance, and
        that is not over, is snapshotted at that decision; after it ends, B *strike branches* restore the
        snapshot and play the rest again, the keeper sampling from branch b's own stream (a mix of the
        episode seed and b, so nothing depends on where or beside what it runs). A branch adds only its
        own steps from the strike on (one more segment; GAE never crosses into the shared run-up) and no
        episode to the stats: the post-strike choice, which a waiting keeper makes once per episode, is
        sampled 1 + B times."""
        if req.episodes < 1:
            raise ValueError("CollectRequest.episodes must be >= 1")
        if req.live.role != req.role or req.opponents.role != other(req.role):
            raise ValueError("CollectRequest: live must be the learning role's policy, opponents the other's")
        if req.strike_branches < 0 or (req.strike_branches and (req.role != "responder" or req.opponent_learns)):
            raise ValueError("CollectRequest: strike_branches must be >= 0, and only for responder requests")
        t0 = time.perf_counter()
        role, opp_role = req.role, other(req.role)
        lives = {role: self._learned(req.live)}
        if req.opponent_learns:
            opp = req.opponents.entries[0][1]
            if len(req.opponents.entries) != 1 or opp.scripted:
                raise ValueError("CollectRequest: a learning opponent is one learned policy, not a mixture")
            lives[opp_role] = self._learned(opp)
        mixtures = {role: Mixture.of(req.live), opp_role: req.opponents}
        started = 0
        active: list[_Slot] = []
        branches: list[tuple[int, int, _Strike]] = []      # (episode index, branch, strike) still to play
        done: list[tuple[tuple[int, int], dict[str, list[tuple]], EpisodeStats | None]] = []
        branch_saves = branch_sim = 0

        def start(slot: _Slot) -> None:
            nonlocal started
            if branches:
                self._begin_branch(slot, *branches.pop(0), req.seed)
            else:
                self._begin(slot, started, req.seed, mixtures)
                slot.branch, slot.strike = -1, None
                slot.offsets = {r: slot.rng.normal(0.0, req.explore_std, self.specs[r].n_actions)
                                if req.explore_std > 0 else None for r in lives}
                started += 1
            slot.steps = {r: [] for r in lives}
            active.append(slot)

        for env in self.envs[: min(len(self.envs), req.episodes)]:
            start(_Slot(env))
        while active:
            crit = np.stack([s.env.critic_state() for s in active]) if self.privileged else None
            acted = {r: self._act_live(pol, r, active, crit) for r, pol in lives.items()}
            for i, slot in enumerate(active):
                actions = {r: int(acted[r][0][i]) for r in lives}
                if not req.opponent_learns:
                    actions[opp_role] = int(slot.policies[opp_role][1].act(slot.obs[opp_role][None], slot.rng)[0][0])
                slot.resp_actions.append(actions["responder"])
                slot.resp_acting.append(slot.can_act["responder"])
                shooter_could = slot.can_act["initiator"]
                next_obs, rew, term, trunc, infos = slot.env.step(actions)
                next_crit = slot.env.critic_state() if crit is not None else None
                for r in lives:
                    slot.steps[r].append((slot.obs[r], actions[r], acted[r][1][i], acted[r][2][i], rew[r],
                                          term[r] or trunc[r], trunc[r], next_obs[r], slot.can_act[r],
                                          slot.offsets[r], None if crit is None else crit[i], next_crit))
                slot.obs = next_obs
                slot.can_act = {r: bool(infos[r]["can_act"]) for r in ROLES}
                if req.strike_branches and slot.branch < 0 and shooter_could and self._at_strike(slot):
                    slot.strike = self._strike(slot)
            for slot in [s for s in active if not s.env.agents]:
                active.remove(slot)
                if slot.branch < 0:
                    done.append(((slot.index, 0), slot.steps, self._stats(slot)))
                    if slot.strike is not None:
                        branches.extend((slot.index, b, slot.strike) for b in range(req.strike_branches))
                        slot.strike = None
                else:
                    done.append(((slot.index, 1 + slot.branch), slot.steps, None))
                    res = slot.env.result()
                    branch_saves += res.outcome != "goal"
                    branch_sim += res.sim_steps - slot.branch_from
                if branches or started < req.episodes:
                    start(slot)
        done.sort(key=lambda d: d[0])
        batches = {r: self._to_batch([d[1][r] for d in done], pol) for r, pol in lives.items()}
        stats = tuple(d[2] for d in done if d[2] is not None)
        head = CollectStats(role=role, episodes=stats, steps=len(batches[role]), worker=self.index,
                            wall_s=time.perf_counter() - t0, branches=len(done) - len(stats),
                            branch_saves=branch_saves, branch_sim_steps=branch_sim)
        return head, batches if req.opponent_learns else batches[role]

    @staticmethod
    def _at_strike(slot: _Slot) -> bool:
        """The decision just taken was the shooter's last that could act, the episode goes on, and the keeper
        can act and still holds its ready stance (no cover in force)."""
        env = slot.env
        return (bool(env.agents) and not slot.can_act["initiator"] and slot.can_act["responder"]
                and env.state.keeper_cmd.mode == "defer")

    @staticmethod
    def _strike(slot: _Slot) -> _Strike:
        return _Strike(slot.env.snapshot(), dict(slot.obs), dict(slot.can_act), _own_copies(slot.policies), dict(slot.offsets),
                       list(slot.resp_actions), list(slot.resp_acting))

    @staticmethod
    def _begin_branch(slot: _Slot, index: int, branch: int, strike: _Strike, seed: int) -> None:
        """Continue episode ``index`` of a request from its strike, as branch ``branch`` (see :meth:`collect`)."""
        slot.index, slot.branch, slot.strike = index, branch, None
        slot.rng = np.random.default_rng(np.random.SeedSequence([episode_seed(seed, index), 1 + branch]))
        slot.env.restore(strike.snap)
        slot.branch_from = strike.snap.episode.sim_steps
        slot.policies = _own_copies(strike.policies)
        slot.obs, slot.can_act, slot.offsets = dict(strike.obs), dict(strike.can_act), dict(strike.offsets)
        slot.resp_actions, slot.resp_acting = list(strike.resp_actions), list(strike.resp_acting)

    @staticmethod
    def _act_live(live: TorchPolicy, role: str, active: list[_Slot], crit: np.ndarray | None
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """One batched forward pass of a live policy over the active slots (each samples from its own stream);
        ``crit`` holds the slots' simulator states for a privileged critic."""
        offsets = [s.offsets[role] for s in active]
        return live.act(np.stack([s.obs[role] for s in active]), [s.rng for s in active],
                        None if offsets[0] is None else np.stack(offsets),
                        crit if live.spec.critic_dim else None)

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
        privileged = bool(live.spec.critic_dim)
        if truncated.any():
            cut = [r for r, t in zip(rows, truncated, strict=True) if t]
            boot[truncated] = live.value(np.stack([r[7] for r in cut]),
                                         np.stack([r[11] for r in cut]) if privileged else None)
        return TrajectoryBatch(
            obs=np.stack([r[0] for r in rows]), actions=np.array([r[1] for r in rows]),
            logp=np.array([r[2] for r in rows]), values=np.array([r[3] for r in rows]),
            rewards=np.array([r[4] for r in rows]), dones=np.array([r[5] for r in rows]),
            truncated=truncated, segment_ends=ends, bootstrap_values=boot,
            mask=np.array([r[8] for r in rows], dtype=bool),
            logit_offsets=None if rows[0][9] is None else np.stack([r[9] for r in rows]),
            critic_obs=np.stack([r[10] for r in rows]) if privileged else None)

    # ------------------------------------------------------------------ evaluation matches
    def evaluate(self, req: EvalRequest) -> EvalResult:
        """Play ``req.episodes`` episodes between the two mixtures (sampled actions, one policy of each
        drawn per episode); count saves (every outcome but a goal)."""
        if req.initiator.role != "initiator" or req.responder.role != "responder":
            raise ValueError("EvalRequest: initiator and responder mixtures are swapped")
        mixtures = {"initiator": req.initiator, "responder": req.responder}
        slot = _Slot(self.envs[0])
        stats, recs = [], []
        for e in range(req.episodes):
            self._begin(slot, e, req.seed, mixtures)
            env = slot.env
            while env.agents:
                actions = {r: int(slot.policies[r][1].act(slot.obs[r][None], slot.rng)[0][0]) for r in ROLES}
                slot.resp_actions.append(actions["responder"])
                slot.resp_acting.append(slot.can_act["responder"])
                slot.obs, _, _, _, infos = env.step(actions)
                slot.can_act = {r: bool(infos[r]["can_act"]) for r in ROLES}
            stats.append(self._stats(slot))
            if e < req.record:
                recs.append(tuple(env.state.log))
        return EvalResult(saves=sum(s.saved for s in stats), episodes=tuple(stats), recordings=tuple(recs))

    def nominal_contact(self, seed: int) -> float:
        """Contact time of one nominal episode (region 0, keeper deferring): where a feint's switch goes."""
        env = self.envs[0]
        env.reset(seed=seed)
        while env.agents:
            env.step({"initiator": 0, "responder": 0})
        return float(env.result().t_contact)


__all__ = ["KEEPER_CLASSES", "ROLES", "CollectRequest", "CollectStats", "EpisodeStats", "EvalRequest",
           "EvalResult", "Mixture", "PolicyRef", "RolePart", "RolloutWorker", "episode_seed", "keeper_class", "other"]
