"""Probe workers: branch rollouts from stored episode states, the continuation probe of DIC-Map.

A :class:`ProbeWorker` owns one :class:`~actors.env.PenaltyEnv` and runs two kinds of job:

* :class:`NominalJob` — reset with a seed, command one aim region's centre at every decision while the
  responder follows the fixed probe policy, snapshot the state at every decision, and return a
  :class:`NominalEpisode` that keeps only the snapshots at the requested leads before (and delays after)
  the episode's first foot–ball contact;
* :class:`BranchJob` — restore a stored :class:`~actors.env.EnvSnapshot` (bit-exact), follow a command
  :class:`Plan` for each robot from there to the end of the episode and return the realised outcome
  (:class:`BranchOutcome`: the body-grounded side ``Y``, outcome, crossing, and a digest of the final
  physical state).

Calling loop (what :class:`ProbePool` does, in-process or remotely)::

    worker = ProbeWorker(env_cfg, dicmap_cfg)          # or ray.remote(ProbeWorker).remote(...)
    episode = worker.run(NominalJob(0, seed, region, before_leads=(0.3, 0.2)))
    state = episode.before(0.3)                         # StoredState or None
    job = BranchJob(key, state.snapshot, Plan.constant(ShooterCommand(-0.85)), probe_plan(cfg))
    outcome = worker.run(job)                           # restore, continue to the end, score

The same class runs in-process and as a Ray actor; :class:`ProbePool` fans job lists out over ``serial``,
``thread``, ``process`` (spawned) or ``ray`` workers of the one worker framework
(:class:`actors.workers.WorkerGroup`, which the league's rollout workers use too) and returns results in
job order.

With ``dicmap.kick: scripted`` (for plumbing checks with a ``hold`` shooter) the worker itself launches
the ball with :meth:`PenaltyEnv.launch_ball` at the first decision at or after ``scripted_contact_s``,
toward the target that was commanded ``scripted_commit_lead_s`` before the launch (:class:`ScriptedKick`),
so that the branches see a known commitment lead.
"""

from __future__ import annotations

import hashlib
import math
import time
from collections.abc import Callable, Hashable, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from actors.env import EnvSnapshot, EpisodeResult, PenaltyEnv
from actors.scoring import GRAVITY
from configs.schema import DicMapConfig, EnvConfig
from swbc.core import KeeperCommand, ShooterCommand

Command = ShooterCommand | KeeperCommand
EnvFactory = Callable[[EnvConfig], PenaltyEnv]
Progress = Callable[[int, int], None]
_EPS = 1e-9

__all__ = [
    "BranchJob",
    "BranchOutcome",
    "NominalEpisode",
    "NominalJob",
    "Plan",
    "ProbePool",
    "ProbeWorker",
    "ScriptedKick",
    "StoredState",
    "WorkerStats",
    "decision_for_lead",
    "probe_plan",
    "state_digest",
    "step_decision",
]


# ----------------------------------------------------------------------------------------------- plans
@dataclass(frozen=True)
class Plan:
    """A command schedule relative to the branch start: ``pieces`` are ``(offset_s, command)`` in ascending
    offset; at each decision the latest piece with ``offset <= elapsed`` is issued. A ``None`` command (and
    any time before the first piece) keeps the robot's current command."""

    pieces: tuple[tuple[float, Command | None], ...] = ()
    name: str = field(default="", compare=False)

    def __post_init__(self) -> None:
        offsets = [o for o, _ in self.pieces]
        if offsets != sorted(offsets) or any(o < 0 for o in offsets):
            raise ValueError(f"plan offsets must be ascending and >= 0, got {offsets}")

    @classmethod
    def constant(cls, command: Command | None, name: str = "") -> Plan:
        """Issue ``command`` at every decision (``None``: keep the current command)."""
        return cls(((0.0, command),), name)

    def at(self, elapsed: float) -> Command | None:
        """The command to issue ``elapsed`` seconds after the branch start."""
        current: Command | None = None
        for offset, command in self.pieces:
            if offset <= elapsed + _EPS:
                current = command
            else:
                break
        return current


def probe_plan(cfg: DicMapConfig) -> Plan:
    """The fixed responder probe policy π_G^probe: ``defer`` at every decision, or ``hold`` (keep)."""
    if cfg.probe_policy == "defer":
        return Plan.constant(KeeperCommand("defer"), "probe-defer")
    return Plan.constant(None, "probe-hold")


# ----------------------------------------------------------------------------------------------- jobs
@dataclass(frozen=True)
class NominalJob:
    """One nominal episode: seed ``seed``, the shooter commands region ``region``'s centre throughout.

    Snapshots are kept at the decisions realising ``before_leads`` (s before contact, ``>= 0``) and
    ``after_delays`` (s after contact, ``>= 0``) within one decision period; see
    :func:`decision_for_lead`."""

    episode: int
    seed: int
    region: int
    before_leads: tuple[float, ...] = ()
    after_delays: tuple[float, ...] = ()


@dataclass(frozen=True)
class BranchJob:
    """Continue ``snapshot`` to the end with ``shooter`` and ``keeper`` plans. ``repeat >= 1`` perturbs the
    shooter's joint velocities by ``dicmap.branch_qvel_noise`` drawn from ``noise_seed`` (repeat 0 is exact).
    ``key`` is the caller's label, returned unchanged."""

    key: Hashable
    snapshot: EnvSnapshot
    shooter: Plan
    keeper: Plan
    repeat: int = 0
    noise_seed: int = 0


Job = NominalJob | BranchJob


# ----------------------------------------------------------------------------------------------- results
@dataclass(frozen=True, eq=False)
class StoredState:
    """The episode state at decision ``decision`` (time ``t``): ``lead = t_contact − t`` (negative after
    contact), the kick-foot–ball centre distance ``separation`` (m), the responder's observation frame
    ``features`` at ``t`` and the snapshot taken before that decision's commands were issued."""

    decision: int
    t: float
    lead: float
    separation: float
    features: np.ndarray
    snapshot: EnvSnapshot


@dataclass(frozen=True, eq=False)
class NominalEpisode:
    """A finished nominal episode and its kept states.

    ``before_index`` / ``after_index`` map each requested lead / delay to a decision in ``states`` (absent
    when the episode has no such decision, e.g. no contact or it ended first)."""

    episode: int
    seed: int
    region: int
    target_y: float
    result: EpisodeResult
    states: tuple[StoredState, ...]
    before_index: tuple[tuple[float, int], ...]
    after_index: tuple[tuple[float, int], ...]

    def _state(self, decision: int) -> StoredState:
        for s in self.states:
            if s.decision == decision:
                return s
        raise KeyError(decision)

    def before(self, lead: float) -> StoredState | None:
        """The stored state realising ``lead`` s before contact, or None."""
        for value, decision in self.before_index:
            if math.isclose(value, lead, abs_tol=_EPS):
                return self._state(decision)
        return None

    def after(self, delay: float) -> StoredState | None:
        """The stored state realising ``delay`` s after contact, or None."""
        for value, decision in self.after_index:
            if math.isclose(value, delay, abs_tol=_EPS):
                return self._state(decision)
        return None

    @property
    def contacted(self) -> bool:
        """True iff the episode had a foot–ball contact (or a scripted launch)."""
        return math.isfinite(self.result.t_contact)


@dataclass(frozen=True)
class BranchOutcome:
    """The realised end of a branch: ``side`` is Y (region index, CENTRE or OUTSIDE), scored from physics;
    ``sim_steps`` counts the physics steps of this branch only; ``digest`` hashes the final time, qpos and qvel
    (equal digests: identical final physical state). Absent times and crossings are ``None`` (not NaN, so that
    equal outcomes compare equal)."""

    key: Hashable
    outcome: str
    side: int
    crossing_y: float | None
    t_contact: float | None
    t_cross: float | None
    t_end: float
    sim_steps: int
    digest: str

    @property
    def saved(self) -> bool:
        """True iff the responder saved."""
        return self.outcome == "save"


@dataclass(frozen=True)
class WorkerStats:
    """Work done by one worker: jobs run, physics steps taken and seconds spent in jobs."""

    jobs: int
    sim_steps: int
    busy_s: float


# ----------------------------------------------------------------------------------------------- helpers
def decision_for_lead(times: Sequence[float], t_contact: float, lead: float, after: bool,
                      tolerance: float = math.inf) -> int | None:
    """Index of the decision realising a lead (``after=False``: ``lead`` s before contact, among decisions
    strictly before contact) or a delay (``after=True``: ``lead`` s after contact, among decisions strictly
    after it): the candidate nearest ``t_contact ∓ lead``, ties to the earlier one. None without contact,
    without candidates, or when the nearest candidate misses the goal time by more than ``tolerance``."""
    if not math.isfinite(t_contact):
        return None
    t = np.asarray(times, dtype=float)
    if after:
        cand = np.flatnonzero(t > t_contact + _EPS)
        goal = t_contact + lead
    else:
        cand = np.flatnonzero(t < t_contact - _EPS)
        goal = t_contact - lead
    if cand.size == 0:
        return None
    best = int(cand[np.argmin(np.abs(t[cand] - goal))])
    return best if abs(t[best] - goal) <= tolerance + _EPS else None


def _finite(v: float) -> float | None:
    return float(v) if math.isfinite(v) else None


def state_digest(env: PenaltyEnv) -> str:
    """SHA-1 of the env's time, qpos and qvel (equal digests: identical physical state)."""
    d = env.data
    h = hashlib.sha1()
    for arr in (np.array([d.time]), d.qpos, d.qvel):
        h.update(np.ascontiguousarray(arr).tobytes())
    return h.hexdigest()


@dataclass(frozen=True)
class ScriptedKick:
    """A scripted launch for plumbing checks: at the first decision at or after ``contact_s`` the ball gets a
    ballistic velocity with forward speed ``speed`` toward ``(goal_x, y, aim_z)``, where ``y`` is the shooter
    target in force ``commit_lead_s`` before the launch (so branches lose their alternatives exactly
    ``commit_lead_s`` before contact, up to the decision grid)."""

    contact_s: float
    commit_lead_s: float
    speed: float
    aim_z: float
    goal_x: float
    ball_radius: float

    @classmethod
    def from_config(cls, env_cfg: EnvConfig, cfg: DicMapConfig) -> ScriptedKick | None:
        """The configured kick script, or None for ``dicmap.kick: skill``."""
        if cfg.kick != "scripted":
            return None
        launch = env_cfg.launch
        return cls(cfg.scripted_contact_s, cfg.scripted_commit_lead_s, launch.beta * launch.nominal_speed,
                   cfg.scripted_aim_z, env_cfg.pitch.goal_distance, env_cfg.pitch.ball_radius)

    def due(self, env: PenaltyEnv) -> bool:
        """True when the ball is still unlaunched and the launch time has come."""
        return not env.state.launched and env.data.time >= self.contact_s - _EPS

    def target(self, env: PenaltyEnv, issuing: ShooterCommand | None) -> float:
        """The shooter target in force ``commit_lead_s`` before now (``issuing``: this decision's command)."""
        now = float(env.data.time)
        if self.commit_lead_s <= _EPS:
            return (issuing or env.state.shooter_cmd).target_y
        cutoff = now - self.commit_lead_s + _EPS
        log = env.state.log
        past = [rec.shooter_target for rec in log if rec.t <= cutoff]
        if past:
            return past[-1]
        return log[0].shooter_target if log else (issuing or env.state.shooter_cmd).target_y

    def velocity(self, y: float, ball_pos: np.ndarray) -> np.ndarray:
        """Ballistic launch velocity from ``ball_pos`` crossing the goal plane at ``(y, aim_z)``."""
        dt = (self.goal_x - float(ball_pos[0])) / self.speed
        vy = (y - float(ball_pos[1])) / dt
        vz = (self.aim_z - float(ball_pos[2]) + 0.5 * GRAVITY * dt * dt) / dt
        return np.array([self.speed, vy, vz])


def step_decision(env: PenaltyEnv, shooter: ShooterCommand | None, keeper: KeeperCommand | None,
                  kick: ScriptedKick | None = None) -> None:
    """One strategic decision: the scripted launch when it is due, then ``env.step_commands``."""
    if kick is not None and kick.due(env):
        ball = env.data.qpos[env.scene.ball_qpos:env.scene.ball_qpos + 3]
        env.launch_ball(kick.velocity(kick.target(env, shooter), ball))
    env.step_commands(shooter, keeper)


# ----------------------------------------------------------------------------------------------- worker
class ProbeWorker:
    """Runs nominal and branch jobs on one reused env (see the module docstring)."""

    def __init__(self, env_cfg: EnvConfig, cfg: DicMapConfig, env_factory: EnvFactory | None = None) -> None:
        self.env_cfg = env_cfg
        self.cfg = cfg
        self.env = (env_factory or PenaltyEnv)(env_cfg)
        # one reset before any restore: a skill may build caches in reset() that set_state() assumes
        self.env.reset(seed=0)
        self.kick = ScriptedKick.from_config(env_cfg, cfg)
        self._probe = probe_plan(cfg)
        self._centers = tuple(float(c) for c in env_cfg.pitch.region_centers)
        self._jobs = 0
        self._busy = 0.0
        self._steps = 0

    # ------------------------------------------------------------------ public API
    def run(self, job: Job) -> NominalEpisode | BranchOutcome:
        """Run one job (nominal or branch) and return its result."""
        t0 = time.perf_counter()
        try:
            if isinstance(job, NominalJob):
                return self._nominal(job)
            if isinstance(job, BranchJob):
                return self._branch(job)
            raise TypeError(f"unknown probe job {type(job).__name__}")
        finally:
            self._jobs += 1
            self._busy += time.perf_counter() - t0

    def run_batch(self, jobs: Sequence[Job]) -> list[NominalEpisode | BranchOutcome]:
        """Run ``jobs`` in order (one message per batch for remote workers)."""
        return [self.run(j) for j in jobs]

    def stats(self) -> WorkerStats:
        """Jobs run, physics steps taken in them and busy seconds so far."""
        return WorkerStats(self._jobs, self._steps, self._busy)

    def ready(self) -> bool:
        """True once constructed (lets a pool wait for remote workers to finish building their envs)."""
        return True

    # ------------------------------------------------------------------ jobs
    def _nominal(self, job: NominalJob) -> NominalEpisode:
        env = self.env
        if not 0 <= job.region < len(self._centers):
            raise ValueError(f"region {job.region} outside 0..{len(self._centers) - 1}")
        target = self._centers[job.region]
        env.reset(seed=job.seed)
        shooter = Plan.constant(ShooterCommand(target), f"nominal-{job.region}")
        snaps: list[EnvSnapshot] = []
        times: list[float] = []
        while env.agents:
            snaps.append(env.snapshot())
            times.append(float(env.data.time))
            self._decide(shooter, self._probe, 0.0)
        res = env.result()
        self._steps += res.sim_steps
        before = self._index(times, res.t_contact, job.before_leads, after=False)
        after = self._index(times, res.t_contact, job.after_delays, after=True)
        kept = sorted({i for _, i in before} | {i for _, i in after})
        states = tuple(self._stored(i, times[i], res.t_contact, snaps[i]) for i in kept)
        return NominalEpisode(job.episode, job.seed, job.region, target, res, states, before, after)

    def _branch(self, job: BranchJob) -> BranchOutcome:
        env = self.env
        env.restore(job.snapshot)
        if job.repeat > 0 and self.cfg.branch_qvel_noise > 0:
            rng = np.random.default_rng(job.noise_seed)
            dofs = env.scene.g1.dof_adr[6:]
            env.data.qvel[dofs] += rng.normal(0.0, self.cfg.branch_qvel_noise, dofs.size)
        t0 = float(env.data.time)
        steps0 = env.state.sim_steps
        while env.agents:
            self._decide(job.shooter, job.keeper, float(env.data.time) - t0)
        st = env.state
        self._steps += st.sim_steps - steps0
        cy = float(st.crossing[0]) if st.crossing is not None else None
        return BranchOutcome(job.key, st.outcome, st.side, cy, _finite(st.t_contact), _finite(st.t_cross),
                             float(env.data.time), st.sim_steps - steps0, state_digest(env))

    # ------------------------------------------------------------------ internals
    def _decide(self, shooter: Plan, keeper: Plan, elapsed: float) -> None:
        """One strategic decision with the plans' commands."""
        step_decision(self.env, shooter.at(elapsed), keeper.at(elapsed), self.kick)  # type: ignore[arg-type]

    def _index(self, times: list[float], t_contact: float, leads: tuple[float, ...],
               after: bool) -> tuple[tuple[float, int], ...]:
        tol = 1.0 / self.env_cfg.timing.decision_hz + 1e-6
        out = []
        for lead in leads:
            i = decision_for_lead(times, t_contact, lead, after, tol)
            if i is not None:
                out.append((float(lead), i))
        return tuple(out)

    def _stored(self, i: int, t: float, t_contact: float, snap: EnvSnapshot) -> StoredState:
        rec = self.env.state.log[i]
        sep = float(np.linalg.norm(rec.kick_foot - rec.ball_pos))
        features = np.array(self.env.state.resp_frames[i], dtype=float)
        return StoredState(i, t, float(t_contact - t), sep, features, snap)


# ----------------------------------------------------------------------------------------------- pool
def _batches(n: int, size: int) -> list[range]:
    return [range(i, min(i + size, n)) for i in range(0, n, size)]


class ProbePool:
    """Fans probe jobs out over ``workers`` :class:`ProbeWorker` of kind ``backend`` (the one worker framework,
    :class:`actors.workers.WorkerGroup`) and returns results in job order.

    ``serial`` runs one worker in this process; ``thread`` keeps one env per thread (the skills' Python holds
    the GIL, so threads barely speed up); ``process`` spawns processes (each builds its env once); ``ray``
    starts actors (initialising a local Ray bound to 127.0.0.1 with ``num_cpus = workers`` when Ray is not yet
    up; an initialised Ray is used as is). Use as a context manager, or call :meth:`close`. ``env_factory``
    (serial/thread, or a module-level function for process/ray) replaces ``PenaltyEnv`` as the env
    constructor."""

    def __init__(self, env_cfg: EnvConfig, cfg: DicMapConfig, workers: int | None = None,
                 backend: str | None = None, env_factory: EnvFactory | None = None) -> None:
        from actors.workers import BACKENDS, WorkerGroup, WorkerSpec, ensure_ray

        self.env_cfg = env_cfg
        self.cfg = cfg
        self.workers = int(workers or cfg.num_probe_workers)
        self.backend = backend or cfg.probe_backend
        if self.backend not in BACKENDS:
            raise ValueError(f"unknown probe backend {self.backend!r}")
        self.batch = cfg.jobs_per_batch
        self._started_ray = False
        if self.backend == "ray":
            import ray

            self._started_ray = ensure_ray(self.workers)
            free = ray.available_resources().get("CPU", 0.0)
            if free < self.workers:
                self.close()
                raise RuntimeError(f"Ray has {free:g} free CPUs; the probe pool needs {self.workers} (one per actor)")
        n = 1 if self.backend == "serial" else self.workers
        self.group = WorkerGroup(WorkerSpec(ProbeWorker, (env_cfg, cfg, env_factory)), n, self.backend)

    def close(self) -> None:
        """Stop the workers (and a Ray runtime this pool started)."""
        group = getattr(self, "group", None)
        if group is not None:
            group.close()
            self.group = None
        if self._started_ray:
            import ray

            ray.shutdown()
            self._started_ray = False

    def __enter__(self) -> ProbePool:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def map(self, jobs: Sequence[Job], progress: Progress | None = None) -> list[Any]:
        """Run ``jobs``; results come back in job order. ``progress(done, total)`` is called per batch."""
        jobs = list(jobs)
        out: list[Any] = [None] * len(jobs)
        # small job lists still spread over every worker: at least two batches per worker when possible
        size = max(1, min(self.batch, math.ceil(len(jobs) / (2 * self.workers))))
        chunks = _batches(len(jobs), size)
        done = 0
        for c, results in self.group.imap("run_batch", [[jobs[i] for i in r] for r in chunks]):
            for i, res in zip(chunks[c], results, strict=True):
                out[i] = res
            done += len(chunks[c])
            if progress is not None:
                progress(done, len(jobs))
        return out

    def stats(self) -> list[WorkerStats]:
        """Per-worker statistics (one entry per process for process workers)."""
        return list(self.group.call_all("stats"))


def with_backend(cfg: DicMapConfig, backend: str, workers: int) -> DicMapConfig:
    """``cfg`` with another probe backend and worker count (benchmarks, tests)."""
    return replace(cfg, probe_backend=backend, num_probe_workers=workers)  # type: ignore[arg-type]
