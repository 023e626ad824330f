"""Match workers for the reproduction protocols: a scripted initiator against a scripted estimator responder.

A :class:`MatchWorker` owns one :class:`~actors.env.PenaltyEnv` per β (built lazily) carrying the frozen
intent estimator, and plays :class:`MatchJob` episodes:

- the initiator is :class:`actors.scripted.ScriptedInitiator` (``nominal``: one aim for the episode;
  ``feint``: one late switch to the other region) or :class:`actors.scripted.ReactiveInitiator`
  (``reactive``: revises away from the keeper's observed early motion). A feint's switch is placed
  ``feint_lead_s`` before the contact time of a nominal pre-pass of the *same* seed and aim (same start, same
  run-up), so every feint switches at the intended lead of its own episode;
  A job may instead name a learned initiator the worker was given (``initiators``: a league pool member's
  :class:`learners.model.PolicySpec` and weights), which samples its aim from its own policy every decision;
- the responder is :class:`actors.responders.Responder` with the job's spec, reading the ŷ of the job's
  estimator (``base``, or another name the worker was given, e.g. the DAgger estimator of responder F).

With ``keep_histories`` the record also carries the responder's observation histories (base columns, no ŷ)
at every decision before contact, the samples of a DAgger round.

It returns a :class:`MatchRecord`: the physics-scored outcome and side ``Y``, the responder's read and when it
was made, and the estimator's read at every decision before contact (for readability vs lead). The worker
runs in-process or remotely through :class:`actors.workers.WorkerGroup` (``serial``, ``process``, ``ray``)::

    group = WorkerGroup(WorkerSpec(MatchWorker, (env_cfg, {"base": base_dir, "dagger": dagger_dir})), 2, "process")
    records = group.map("run_batch", [jobs[0:8], jobs[8:16]])    # lists of MatchRecord, in order
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, replace

import numpy as np

from actors.env import RESP_FRAME_BASE_DIM, PenaltyEnv
from actors.responders import SPECS, Responder
from actors.scripted import FEINT_LEAD_S, ReactiveInitiator, ScriptedInitiator, feint_decision
from configs.schema import EnvConfig
from learners.ppo import TorchPolicy
from swbc.core import ShooterCommand


@dataclass(frozen=True)
class MatchJob:
    """One episode: ``initiator`` (nominal | feint) vs responder spec ``responder`` (a key of
    :data:`actors.responders.SPECS`) at launch scale ``beta``; ``protocol`` labels the set it belongs to."""

    protocol: str
    index: int
    seed: int
    initiator: str
    responder: str
    beta: float
    feint_lead_s: float = FEINT_LEAD_S
    estimator: str = "base"
    keep_histories: bool = False


@dataclass(frozen=True, eq=False)
class MatchRecord:
    """What one match measured. Times are env seconds (NaN when absent); ``read`` is the responder's committed
    region (-1: it never committed); ``read_how``: what triggered the read (``confidence``, ``deadline``,
    ``flight`` or empty; :class:`actors.responders.Responder`);
    ``estimator_reads``: ``(lead_s, argmax ŷ, max ŷ)`` at every decision before contact;
    ``switch_lead_s``: for a feint, the nominal contact time minus the switch time (NaN otherwise);
    ``decoy_side``: the region a decoy responder (E) leaned toward until its read (-1: no decoy);
    ``keeper_y_end``: the keeper base's lateral position (m, world y) when the episode ended;
    ``aim_changes``: env times of the initiator's effective aim changes (decisions after the first where the
    command its body accepted changed); ``ball_path``: the ball's (x, y) at every decision from the last one
    before contact on, then its goal-plane crossing when the ball did cross (a goal or a miss; a save's crossing
    is the pre-block flight's, where the ball never went); ``lateral_reads``: ``(lead_s, predicted crossing
    y)`` of the job's estimator's lateral head at every decision before contact (empty without the head)."""

    protocol: str
    index: int
    seed: int
    initiator: str
    responder: str
    beta: float
    region: int
    outcome: str
    side: int
    crossing_y: float
    t_contact: float
    t_cross: float
    keeper_fell: bool
    read: int
    read_how: str
    t_commit: float
    switch_lead_s: float
    estimator_reads: tuple[tuple[float, int, float], ...]
    wall_s: float
    estimator: str = "base"
    revisions: int = 0
    histories: np.ndarray | None = None
    decoy_side: int = -1
    keeper_y_end: float = math.nan
    aim_changes: tuple[float, ...] = ()
    ball_path: tuple[tuple[float, float], ...] = ()
    lateral_reads: tuple[tuple[float, float], ...] = ()

    @property
    def committed_before_contact(self) -> bool:
        """True iff the responder committed at a decision before the first foot–ball contact."""
        return self.read >= 0 and math.isfinite(self.t_contact) and self.t_commit < self.t_contact


class MatchWorker:
    """Plays :class:`MatchJob` episodes (module docstring)."""

    def __init__(self, env_cfg: EnvConfig, estimators: str | dict[str, str],
                 initiators: dict[str, tuple[str, dict[str, np.ndarray]]] | None = None) -> None:
        """``estimators``: name -> estimator directory; ``initiators``: name -> (PolicySpec JSON, weights) of
        learned initiators jobs may name (the names must not be nominal, feint or reactive)."""
        from learners.estimator import EstimatorModel

        if isinstance(estimators, str):
            estimators = {"base": estimators}
        self.learned = {name: _learned_initiator(name, spec, w, env_cfg) for name, (spec, w) in (initiators or {}).items()}
        self.env_cfg = env_cfg
        self.dirs = dict(estimators)
        self.models = {name: EstimatorModel.load(d) for name, d in self.dirs.items()}
        self._envs: dict[tuple[float, str], PenaltyEnv] = {}
        self.k = env_cfg.pitch.num_regions
        self.centers = tuple(float(c) for c in env_cfg.pitch.region_centers)

    def env(self, beta: float, estimator: str = "base") -> PenaltyEnv:
        """The env at launch scale ``beta`` carrying estimator ``estimator`` (built once per pair)."""
        key = (float(beta), estimator)
        if estimator not in self.models:
            raise ValueError(f"unknown estimator {estimator!r}; this worker has {sorted(self.models)}")
        if key not in self._envs:
            cfg = replace(self.env_cfg, launch=replace(self.env_cfg.launch, beta=key[0]),
                          estimator=self.dirs[estimator])
            self._envs[key] = PenaltyEnv(cfg, estimator=self.models[estimator])
        return self._envs[key]

    def ready(self) -> bool:
        return True

    def run_batch(self, jobs: list[MatchJob]) -> list[MatchRecord]:
        """Run ``jobs`` in order."""
        return [self.run(j) for j in jobs]

    def run(self, job: MatchJob) -> MatchRecord:
        """Play one match and return its record."""
        t0 = time.perf_counter()
        if job.responder not in SPECS:
            raise ValueError(f"unknown responder {job.responder!r}; choose one of {sorted(SPECS)}")
        env = self.env(job.beta, job.estimator)
        region = int(np.random.default_rng([job.seed, 1]).integers(self.k))
        switch_lead = math.nan
        initiator: ScriptedInitiator | ReactiveInitiator | TorchPolicy = ScriptedInitiator("nominal", self.k)
        if job.initiator == "reactive":
            initiator = ReactiveInitiator(self.k, self.centers)
        elif job.initiator == "feint":
            t_nominal = self._contact_time(env, job.seed, region)
            hz = env.cfg.timing.decision_hz
            switch = feint_decision(t_nominal, hz, job.feint_lead_s)
            switch_lead = t_nominal - switch / hz
            initiator = ScriptedInitiator("feint", self.k, switch_decision=switch)
        elif job.initiator in self.learned:
            initiator = self.learned[job.initiator]
        elif job.initiator != "nominal":
            raise ValueError(f"unknown initiator {job.initiator!r}; choose nominal, feint, reactive or one of "
                             f"{sorted(self.learned)}")
        policy_rng = np.random.default_rng([job.seed, 3])         # a learned initiator's stream (scripted: unused)
        if not isinstance(initiator, TorchPolicy):
            initiator.region = region
        if isinstance(initiator, ScriptedInitiator):
            initiator.decision = 0
        responder = Responder(SPECS[job.responder], self.centers, env.cfg.pitch.goal_distance)
        responder.begin(decoy_side=int(np.random.default_rng([job.seed, 2]).integers(self.k)))
        obs, _ = env.reset(seed=job.seed)
        hist: list[np.ndarray] = []
        lateral = self.models[job.estimator] if self.models[job.estimator].has_lateral else None
        lat: list[float] = []
        while env.agents:
            if job.keep_histories:
                hist.append(np.array(obs["responder"][:, :RESP_FRAME_BASE_DIM], np.float32))
            if lateral is not None and not math.isfinite(env.state.t_contact):
                lat.append(float(lateral.predict_lateral(obs["responder"][None, :, :RESP_FRAME_BASE_DIM])[0]))
            aim = int(initiator.act(obs["initiator"][None], policy_rng)[0][0])
            keeper = responder.decide(obs["responder"][-1], float(env.data.time))
            obs, *_ = env.step_commands(ShooterCommand(self.centers[aim]), keeper)
        res = env.result()
        histories = None
        if job.keep_histories:
            pre = [h for h, rec in zip(hist, env.state.log, strict=False) if rec.t < res.t_contact]
            histories = np.stack(pre) if pre else np.zeros((0, *hist[0].shape), np.float32)
        reads = tuple((float(res.t_contact - rec.t), int(np.argmax(rec.y_hat)), float(np.max(rec.y_hat)))
                      for rec in env.state.log
                      if rec.y_hat is not None and math.isfinite(res.t_contact) and rec.t < res.t_contact)
        return MatchRecord(job.protocol, job.index, job.seed, job.initiator, job.responder, float(job.beta),
                           region, res.outcome, int(res.side), float(res.crossing_y), float(res.t_contact),
                           float(res.t_cross), bool(res.keeper_fell), responder.read, responder.how,
                           responder.t_commit, switch_lead, reads, time.perf_counter() - t0, job.estimator,
                           int(res.switches), histories, responder.decoy_side,
                           float(env.data.qpos[env.scene.go2.qpos_adr[1]]), _aim_changes(env.state.log),
                           _ball_path(env.state.log, res.t_contact, env.cfg.pitch.goal_distance,
                                      res.crossing_y if res.outcome in ("goal", "miss") else math.nan),
                           tuple((float(res.t_contact - rec.t), y) for rec, y in zip(env.state.log, lat, strict=False)
                                 if math.isfinite(res.t_contact) and rec.t < res.t_contact))

    def _contact_time(self, env: PenaltyEnv, seed: int, region: int) -> float:
        """First-contact time of the nominal episode of ``seed`` aiming at ``region`` (keeper deferring)."""
        env.reset(seed=seed)
        cmd = ShooterCommand(self.centers[region])
        while env.agents and not math.isfinite(env.state.t_contact):
            env.step_commands(cmd, None)
        return float(env.state.t_contact)


def _learned_initiator(name: str, spec_json: str, tensors: dict[str, np.ndarray], env_cfg: EnvConfig) -> TorchPolicy:
    """A league initiator for the matches; refused when its observation layout is not this env's."""
    from actors.env import INIT_FRAME_DIM
    from learners.core import Weights
    from learners.model import PolicySpec

    if name in ("nominal", "feint", "reactive"):
        raise ValueError(f"learned initiator name {name!r} is a scripted initiator's")
    spec = PolicySpec.from_json(spec_json)
    want = (env_cfg.timing.history_len, INIT_FRAME_DIM)
    if tuple(spec.obs_shape) != want or spec.n_actions != env_cfg.pitch.num_regions:
        raise ValueError(f"learned initiator {name!r} reads {tuple(spec.obs_shape)} frames with {spec.n_actions} "
                         f"actions; this env gives {want} and {env_cfg.pitch.num_regions} regions")
    return TorchPolicy(spec, Weights(version=0, tensors=dict(tensors)))


def _aim_changes(log) -> tuple[float, ...]:
    """Env times at which the logged (effective) shooter target differs from the decision before."""
    return tuple(float(b.t) for a, b in zip(log, log[1:], strict=False) if b.shooter_target != a.shooter_target)


def _ball_path(log, t_contact: float, goal_x: float, crossing_y: float) -> tuple[tuple[float, float], ...]:
    """Ball (x, y) at the decisions from the last one before contact on, plus the crossing point (NaN: none)."""
    if not math.isfinite(t_contact):
        return ()
    before = [i for i, rec in enumerate(log) if rec.t < t_contact]
    start = before[-1] if before else 0
    path = [(float(rec.ball_pos[0]), float(rec.ball_pos[1])) for rec in log[start:]]
    if math.isfinite(crossing_y):
        path.append((float(goal_x), float(crossing_y)))
    return tuple(path)


def dagger_data(records: list[MatchRecord], k: int):
    """Aggregate the kept histories of ``records`` that end in an aim region into estimator training data
    (labels: the realised final side; groups: one per record; crossings: the ball's lateral goal-plane crossing
    point), or None with fewer than two such records."""
    from learners.estimator import EstimatorData

    rows = [r for r in records if r.histories is not None and len(r.histories) and 0 <= r.side < k]
    if len(rows) < 2:
        return None
    h = np.concatenate([r.histories for r in rows])
    y = np.concatenate([np.full(len(r.histories), r.side, np.int64) for r in rows])
    g = np.concatenate([np.full(len(r.histories), i, np.int64) for i, r in enumerate(rows)])
    c = np.concatenate([np.full(len(r.histories), r.crossing_y, np.float64) for r in rows])
    return EstimatorData(h, y, g, c)


__all__ = ["MatchJob", "MatchRecord", "MatchWorker", "dagger_data"]
