"""Match workers for the reproduction protocols: a scripted initiator against a scripted estimator responder.

A :class:`MatchWorker` owns one :class:`~actors.env.PenaltyEnv` per β (built lazily) carrying the frozen
intent estimator, and plays :class:`MatchJob` episodes:

- the initiator is :class:`actors.scripted.ScriptedInitiator` (``nominal``: one aim for the episode;
  ``feint``: one late switch to the other region). A feint's switch is placed ``feint_lead_s`` before the
  contact time of a nominal pre-pass of the *same* seed and aim (same start, same run-up), so every feint
  switches at the intended lead of its own episode;
- the responder is :class:`actors.responders.Responder` with the job's spec.

It returns a :class:`MatchRecord`: the physics-scored outcome and side ``Y``, the responder's read and when it
was made, and the estimator's read at every decision before contact (for readability vs lead). The worker
runs in-process or remotely through :class:`actors.workers.WorkerGroup` (``serial``, ``process``, ``ray``)::

    group = WorkerGroup(WorkerSpec(MatchWorker, (env_cfg, estimator_dir)), 2, "process")
    records = group.map("run_batch", [jobs[0:8], jobs[8:16]])    # lists of MatchRecord, in order
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, replace

import numpy as np

from actors.env import PenaltyEnv
from actors.responders import SPECS, Responder
from actors.scripted import FEINT_LEAD_S, ScriptedInitiator, feint_decision
from configs.schema import EnvConfig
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


@dataclass(frozen=True)
class MatchRecord:
    """What one match measured. Times are env seconds (NaN when absent); ``read`` is the responder's committed
    region (-1: it never committed); ``read_how``: what triggered the read (``confidence``, ``deadline``,
    ``flight`` or empty; :class:`actors.responders.Responder`);
    ``estimator_reads``: ``(lead_s, argmax ŷ, max ŷ)`` at every decision before contact;
    ``switch_lead_s``: for a feint, the nominal contact time minus the switch time (NaN otherwise)."""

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

    @property
    def committed_before_contact(self) -> bool:
        """True iff the responder committed at a decision before the first foot–ball contact."""
        return self.read >= 0 and math.isfinite(self.t_contact) and self.t_commit < self.t_contact


class MatchWorker:
    """Plays :class:`MatchJob` episodes (module docstring)."""

    def __init__(self, env_cfg: EnvConfig, estimator_dir: str) -> None:
        from learners.estimator import EstimatorModel

        self.env_cfg = replace(env_cfg, estimator=str(estimator_dir))
        self.model = EstimatorModel.load(estimator_dir)
        self._envs: dict[float, PenaltyEnv] = {}
        self.k = env_cfg.pitch.num_regions
        self.centers = tuple(float(c) for c in env_cfg.pitch.region_centers)

    def env(self, beta: float) -> PenaltyEnv:
        """The env at launch scale ``beta`` (built once per β)."""
        key = float(beta)
        if key not in self._envs:
            cfg = replace(self.env_cfg, launch=replace(self.env_cfg.launch, beta=key))
            self._envs[key] = PenaltyEnv(cfg, estimator=self.model)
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
        env = self.env(job.beta)
        region = int(np.random.default_rng([job.seed, 1]).integers(self.k))
        switch_lead = math.nan
        initiator = ScriptedInitiator("nominal", self.k)
        if job.initiator == "feint":
            t_nominal = self._contact_time(env, job.seed, region)
            hz = env.cfg.timing.decision_hz
            switch = feint_decision(t_nominal, hz, job.feint_lead_s)
            switch_lead = t_nominal - switch / hz
            initiator = ScriptedInitiator("feint", self.k, switch_decision=switch)
        elif job.initiator != "nominal":
            raise ValueError(f"unknown initiator {job.initiator!r}; choose nominal or feint")
        initiator.region, initiator.decision = region, 0
        responder = Responder(SPECS[job.responder], self.centers, env.cfg.pitch.goal_distance)
        obs, _ = env.reset(seed=job.seed)
        while env.agents:
            aim = int(initiator.act(obs["initiator"][None], np.random.default_rng(0))[0][0])
            keeper = responder.decide(obs["responder"][-1], float(env.data.time))
            obs, *_ = env.step_commands(ShooterCommand(self.centers[aim]), keeper)
        res = env.result()
        reads = tuple((float(res.t_contact - rec.t), int(np.argmax(rec.y_hat)), float(np.max(rec.y_hat)))
                      for rec in env.state.log
                      if rec.y_hat is not None and math.isfinite(res.t_contact) and rec.t < res.t_contact)
        return MatchRecord(job.protocol, job.index, job.seed, job.initiator, job.responder, float(job.beta),
                           region, res.outcome, int(res.side), float(res.crossing_y), float(res.t_contact),
                           float(res.t_cross), bool(res.keeper_fell), responder.read, responder.how,
                           responder.t_commit, switch_lead, reads, time.perf_counter() - t0)

    def _contact_time(self, env: PenaltyEnv, seed: int, region: int) -> float:
        """First-contact time of the nominal episode of ``seed`` aiming at ``region`` (keeper deferring)."""
        env.reset(seed=seed)
        cmd = ShooterCommand(self.centers[region])
        while env.agents and not math.isfinite(env.state.t_contact):
            env.step_commands(cmd, None)
        return float(env.state.t_contact)


__all__ = ["MatchJob", "MatchRecord", "MatchWorker"]
