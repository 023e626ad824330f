"""The one typed config tree. Every field carries its help text; ``__post_init__`` checks ranges.

Sections by layer: :class:`RobotParams` and :class:`SkillsConfig` (body), :class:`PitchConfig`,
:class:`TimingConfig`, :class:`LaunchConfig`, :class:`EnvConfig` (game), :class:`LearnerConfig` (learning),
:class:`LeagueConfig`, :class:`WorkersConfig`, :class:`LoggingConfig` and :class:`RunConfig` (league),
:class:`DicMapConfig` (analysis). YAML files in this folder fill a :class:`RunConfig`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Literal

from configs.loader import ConfigError, check

EXPLOIT_INITS = ("fresh", "latest", "best")     # league.exploit_init: where a best response starts (league.exploit)


def _f(default, help: str):  # noqa: A002 - "help" reads best in field declarations
    return field(default=default, metadata={"help": help})


def _fl(factory, help: str):  # noqa: A002
    return field(default_factory=factory, metadata={"help": help})


# ----------------------------------------------------------------------------------------------- body
@dataclass(frozen=True)
class RobotParams:
    """Physical parameters θ of both robots (scale factors on the facts in swbc.robots)."""

    source: Literal["builtin", "menagerie"] = _f(
        "builtin", "builtin: primitive models built in code; menagerie: MuJoCo Menagerie models (needs the cache)")
    torque_scale: float = _f(1.0, "scale on every actuator torque limit")
    mass_scale: float = _f(1.0, "scale on every body mass and inertia")
    foot_friction_scale: float = _f(1.0, "scale on the sliding friction of the feet")

    def __post_init__(self) -> None:
        check(self.source == "builtin", "source",
              "menagerie models are not wired into the scene in this version (their actuators, foot geoms and "
              "names differ from the built-in models); use source: builtin")
        for name in ("torque_scale", "mass_scale", "foot_friction_scale"):
            v = getattr(self, name)
            check(0.1 <= v <= 10.0, name, f"must be in [0.1, 10], got {v}")


@dataclass(frozen=True)
class SkillsConfig:
    """Which S-WBC drives each robot."""

    shooter: Literal["hold", "reference", "policy"] = _f(
        "reference", "G1 skill: hold (PD stand), reference (model-based ShootingSWBC) or policy (PolicySWBC)")
    keeper: Literal["hold", "reference", "policy"] = _f(
        "reference", "Go2 skill: hold (PD stand), reference (model-based SavingSWBC) or policy (PolicySWBC)")
    shooter_policy: str = _f("", "manifest path of a frozen shooter network (skills.shooter: policy)")
    keeper_policy: str = _f("", "manifest path of a frozen keeper network (skills.keeper: policy)")
    start_jitter: float = _f(0.02, "std of the start-pose jitter (m and rad) applied at reset")

    def __post_init__(self) -> None:
        check(0.0 <= self.start_jitter <= 0.2, "start_jitter", "must be in [0, 0.2]")
        if self.shooter == "policy":
            check(bool(self.shooter_policy), "shooter_policy", "required when shooter is 'policy'")
        if self.keeper == "policy":
            check(bool(self.keeper_policy), "keeper_policy", "required when keeper is 'policy'")


# ----------------------------------------------------------------------------------------------- game
@dataclass(frozen=True)
class PitchConfig:
    """Penalty geometry. x points from the ball to the goal, y is lateral, z up; the ball starts at x = 0."""

    goal_distance: float = _f(7.5, "distance from the ball spot to the goal plane (m)")
    goal_width: float = _f(2.6, "goal mouth width between the inner post faces (m)")
    goal_height: float = _f(1.0, "goal mouth height under the crossbar (m)")
    post_radius: float = _f(0.05, "radius of posts and crossbar (m)")
    num_regions: int = _f(2, "K: number of terminal aim regions")
    region_centers: tuple[float, ...] = _f((-0.85, 0.85), "lateral centres of the K aim regions (m), ascending")
    region_half_width: float = _f(0.35, "half-width of each aim region (m)")
    ball_radius: float = _f(0.11, "ball radius (m)")
    ball_mass: float = _f(0.43, "ball mass (kg)")
    ball_rolling_friction: float = _f(0.003, "ball rolling friction (MuJoCo condim-6 rolling coefficient, m)")
    ball_sliding_friction: float = _f(0.5, "ball sliding friction coefficient")
    keeper_x_offset: float = _f(0.35, "keeper start distance in front of the goal plane (m)")
    keeper_yaw: float = _f(math.pi, "keeper start heading (rad); pi faces the shooter")
    shooter_distance: tuple[float, float] = _f(
        (1.5, 1.8), "range of the shooter's start distance behind the ball (m; uniform per episode)")
    shooter_bearing: float = _f(
        0.17, "the shooter starts at a bearing from the ball uniform in ±this (rad; 0 = straight behind)")
    shooter_heading: float = _f(0.1, "the shooter's start heading is uniform in ±this about the goal direction (rad)")
    shooter_lateral: float = _f(
        0.1, "lateral offset of the shooter's pelvis from the ball line at bearing 0 (m; puts the kicking "
        "right foot near the line)")

    def __post_init__(self) -> None:
        check(self.num_regions >= 2, "num_regions", f"K must be >= 2, got {self.num_regions}")
        check(len(self.region_centers) == self.num_regions, "region_centers",
              f"needs K = {self.num_regions} entries, got {len(self.region_centers)}")
        check(list(self.region_centers) == sorted(self.region_centers), "region_centers", "must be ascending")
        for name in ("goal_distance", "goal_width", "goal_height", "post_radius", "region_half_width",
                     "ball_radius", "ball_mass"):
            check(getattr(self, name) > 0, name, f"must be > 0, got {getattr(self, name)}")
        check(self.goal_distance >= 2.0, "goal_distance", "must be >= 2 m")
        lo, hi = self.shooter_distance
        check(1.0 <= lo <= hi <= 5.0, "shooter_distance", f"needs 1 <= low <= high <= 5 m, got {self.shooter_distance}")
        check(0.0 <= self.shooter_bearing <= 0.6, "shooter_bearing", "must be in [0, 0.6] rad")
        check(0.0 <= self.shooter_heading <= 0.5, "shooter_heading", "must be in [0, 0.5] rad")
        check(abs(self.shooter_lateral) <= 0.5, "shooter_lateral", "must be within ±0.5 m")
        check(0 < self.keeper_x_offset < self.goal_distance - 1.0, "keeper_x_offset", "must put the keeper in front of the goal")
        half = self.goal_width / 2
        for c in self.region_centers:
            check(abs(c) + self.region_half_width <= half + 1e-9, "region_centers",
                  f"region at {c} ± {self.region_half_width} lies outside the goal mouth (±{half})")
        for a, b in zip(self.region_centers, self.region_centers[1:], strict=False):
            check(b - a >= 2 * self.region_half_width - 1e-9, "region_centers", "regions overlap")


@dataclass(frozen=True)
class TimingConfig:
    """Rates and horizons. The physics timestep must divide the control period, which must divide the decision period."""

    physics_dt: float = _f(0.002, "physics timestep (s); 500 Hz by default")
    control_hz: float = _f(50.0, "S-WBC rate (Hz)")
    decision_hz: float = _f(10.0, "strategic decision rate (Hz)")
    max_episode_s: float = _f(6.0, "episode time limit (s) before it ends as a miss/timeout")
    initiator_delay_s: float = _f(0.1, "ℓ: initiator observation/actuation delay (s)")
    history_len: int = _f(8, "number of past decision-rate observations in each observation history")

    def __post_init__(self) -> None:
        check(0 < self.physics_dt <= 0.01, "physics_dt", f"must be in (0, 0.01], got {self.physics_dt}")
        check(self.control_hz > 0, "control_hz", "must be > 0")
        check(self.decision_hz > 0, "decision_hz", "must be > 0")
        check(self.control_hz >= self.decision_hz, "control_hz", "must be >= decision_hz")
        sub = (1.0 / self.control_hz) / self.physics_dt
        check(abs(sub - round(sub)) < 1e-6 and round(sub) >= 1, "physics_dt",
              f"timestep {self.physics_dt} does not divide the control period {1.0 / self.control_hz:g} s")
        dec = self.control_hz / self.decision_hz
        check(abs(dec - round(dec)) < 1e-6, "decision_hz",
              f"decision period {1.0 / self.decision_hz:g} s is not a whole number of control periods")
        check(self.max_episode_s > 0, "max_episode_s", "must be > 0")
        check(0 <= self.initiator_delay_s < 1.0, "initiator_delay_s", "must be in [0, 1)")
        check(1 <= self.history_len <= 256, "history_len", "must be in [1, 256]")

    @property
    def substeps(self) -> int:
        """Physics steps per control step."""
        return round((1.0 / self.control_hz) / self.physics_dt)

    @property
    def controls_per_decision(self) -> int:
        """Control steps per strategic decision."""
        return round(self.control_hz / self.decision_hz)

    @property
    def max_decisions(self) -> int:
        return math.ceil(self.max_episode_s * self.decision_hz)


@dataclass(frozen=True)
class LaunchConfig:
    """How the kick's launch speed is set (the paper's β)."""

    mode: Literal["scaled", "contact"] = _f(
        "scaled", "scaled: at the end of the first foot-ball contact the speed becomes beta*nominal_speed, "
        "direction kept; contact: leave the ball as the contact made it")
    beta: float = _f(0.8, "β: launch-speed scale (scaled mode)")
    nominal_speed: float = _f(10.0, "nominal launch speed (m/s) that β scales")
    spin: Literal["rolling", "contact"] = _f(
        "rolling", "scaled mode: rolling gives the rescaled ball the spin of rolling without slip along its "
        "horizontal velocity (it leaves the foot rolling, so the speed β sets is the speed it travels at); "
        "contact keeps the spin the contact made (a skidding ball then loses ~40 % of its speed)")

    def __post_init__(self) -> None:
        check(self.beta > 0, "beta", f"must be > 0, got {self.beta}")
        check(self.beta <= 3.0, "beta", f"must be <= 3, got {self.beta}")
        check(self.nominal_speed > 0, "nominal_speed", "must be > 0")


@dataclass(frozen=True)
class EnvConfig:
    """The two-agent penalty game."""

    pitch: PitchConfig = _fl(PitchConfig, "penalty geometry")
    timing: TimingConfig = _fl(TimingConfig, "rates and horizons")
    launch: LaunchConfig = _fl(LaunchConfig, "launch-speed protocol (β)")
    robots: RobotParams = _fl(RobotParams, "physical parameters θ")
    skills: SkillsConfig = _fl(SkillsConfig, "which S-WBC drives each robot")
    estimator: str = _f("", "path of a frozen intent-estimator directory; empty: no ŷ in the responder observation")
    wait_action: Literal["defer", "keep"] = _f(
        "defer", "what the responder's action 0 does: defer (return to the ready stance, so a dive still on the "
        "ground is aborted unless its cover is repeated) or keep (leave the command in force: stay ready until "
        "a cover, carry a started dive on; a cover of the other side still switches while on the ground)")


# ----------------------------------------------------------------------------------------------- learning
@dataclass(frozen=True)
class LearnerConfig:
    """Game-level PPO (one learner per role)."""

    lr: float = _f(3e-4, "Adam learning rate at the start")
    lr_schedule: Literal["constant", "linear", "adaptive"] = _f(
        "linear", "learning-rate schedule over the run: constant, linear (to 0 at the last update) or adaptive "
        "(held near desired_kl: learners.ppo.adapted_lr)")
    desired_kl: float = _f(0.003, "adaptive schedule: the KL between the behaviour and the updated policy wanted per "
                                  "update; after an update whose mean approx KL is under half of it the lr is "
                                  "multiplied by 1.5, over twice it divided by 1.5, within lr_range")
    lr_range: tuple[float, float] = _f((1e-5, 1e-2), "adaptive schedule: the lowest and highest learning rate")
    gamma: float = _f(0.99, "discount")
    gae_lambda: float = _f(0.95, "GAE λ")
    clip: float = _f(0.2, "PPO surrogate clip ε")
    value_clip: float = _f(0.2, "value-function clip (0 disables)")
    entropy_coef: float = _f(0.01, "entropy bonus coefficient")
    value_coef: float = _f(0.5, "value-loss coefficient")
    max_grad_norm: float = _f(0.5, "gradient-norm clip")
    epochs: int = _f(4, "optimisation epochs per batch")
    minibatches: int = _f(4, "minibatches per epoch")
    hidden: tuple[int, ...] = _f((64, 64), "MLP hidden sizes")
    normalize_obs: bool = _f(True, "running observation normalisation")
    normalize_adv: bool = _f(True, "per-batch advantage normalisation")
    estimator_hidden: tuple[int, ...] = _f((64, 64), "intent-estimator f_ω MLP hidden sizes")
    estimator_epochs: int = _f(30, "intent-estimator training epochs (supervised cross-entropy)")
    estimator_lr: float = _f(1e-3, "intent-estimator Adam learning rate")
    estimator_batch_size: int = _f(256, "intent-estimator minibatch size")
    estimator_val_fraction: float = _f(
        0.2, "fraction of the estimator data (whole episodes when grouped) held out for validation accuracy")
    estimator_episodes: int = _f(
        200, "nominal initiator episodes collected for the base estimator (python -m learners.estimator "
        "without --data); episodes whose ball ends outside every aim region are dropped")
    estimator_revision_prob: float = _f(
        0.0, "per-decision probability that the nominal shooter re-draws its aim region before ball contact "
        "(0: one region per episode)")
    estimator_samples: Literal["pre_contact", "all"] = _f(
        "pre_contact", "which decisions give estimator samples: pre_contact (decided before the first "
        "foot-ball contact) or all (every decision until the episode ends)")
    # --- value scale, entropy schedule, where the learners run (issue 10)
    value_norm: bool = _f(True, "normalise value targets by the running return statistics, keeping the critic's "
                                "outputs through each change (PopArt); value_clip is then a fraction of the "
                                "return std instead of an absolute amount against ±5 returns")
    entropy_coef_end: float | None = _f(None, "entropy coefficient at the last update, reached linearly from "
                                              "entropy_coef (null: constant)")
    responder_entropy_scale: float = _f(
        1.0, "factor on the responder's entropy coefficients (entropy_coef and entropy_coef_end); under the hazard "
             "head the per-decision entropy rises with the commitment rate, so its bonus pays the keeper for "
             "committing early (0: no bonus for the responder; docs/RESULTS.md, league)")
    explore_logit_std: float = _f(0.0, "temporally consistent exploration: std of a random offset added to each "
                                       "action's logit of the learning policy, drawn once per training episode "
                                       "(so some episodes are patient, some eager) and stored with the batch; it "
                                       "decays linearly to 0 over the run (0: per-step sampling only)")
    responder_head: Literal["categorical", "hazard"] = _f(
        "categorical", "the responder's action head: categorical (one logit per action) or hazard (a commitment "
        "rate per second and a side choice, neutral in continuous time: learners.model; needs "
        "env.wait_action keep)")
    critic: Literal["history", "privileged"] = _f(
        "history", "what the critic reads: history (the policy's own observation history) or privileged (the "
        "history plus the simulator's current state, both roles' undelayed frames: an asymmetric actor-critic; "
        "the actor and the exported bundles still see only the history)")
    placement: Literal["driver", "actor"] = _f(
        "driver", "where the two PPO learners run: driver (in the league process) or actor (one Ray actor per "
        "role, fed trajectory chunks straight from the workers; with --local they stay in-process)")
    device: str = _f("cpu", "torch device of the learner updates: cpu, cuda or cuda:N")

    def __post_init__(self) -> None:
        check(0 < self.lr < 1, "lr", "must be in (0, 1)")
        check(self.desired_kl > 0, "desired_kl", "must be > 0")
        check(len(self.lr_range) == 2 and 0 < self.lr_range[0] <= self.lr_range[1] < 1, "lr_range",
              f"must be (low, high) with 0 < low <= high < 1, got {self.lr_range}")
        check(self.lr_schedule != "adaptive" or self.lr_range[0] <= self.lr <= self.lr_range[1], "lr",
              f"the adaptive schedule starts at lr, which must lie in lr_range {self.lr_range}, got {self.lr}")
        check(0 < self.gamma <= 1, "gamma", "must be in (0, 1]")
        check(0 <= self.gae_lambda <= 1, "gae_lambda", "must be in [0, 1]")
        check(0 < self.clip < 1, "clip", "must be in (0, 1)")
        check(self.value_clip >= 0, "value_clip", "must be >= 0")
        check(self.entropy_coef >= 0, "entropy_coef", "must be >= 0")
        check(0 <= self.explore_logit_std <= 10, "explore_logit_std", "must be in [0, 10]")
        check(self.entropy_coef_end is None or self.entropy_coef_end >= 0, "entropy_coef_end", "must be >= 0")
        check(self.responder_entropy_scale >= 0, "responder_entropy_scale", "must be >= 0")
        check(self.device == "cpu" or self.device == "cuda" or (self.device.startswith("cuda:")
                                                               and self.device[5:].isdigit()),
              "device", f"must be cpu, cuda or cuda:N, got {self.device!r}")
        check(self.epochs >= 1, "epochs", "must be >= 1")
        check(self.minibatches >= 1, "minibatches", "must be >= 1")
        check(len(self.hidden) >= 1 and all(h > 0 for h in self.hidden), "hidden", "needs positive sizes")
        check(len(self.estimator_hidden) >= 1 and all(h > 0 for h in self.estimator_hidden), "estimator_hidden",
              "needs positive sizes")
        check(self.estimator_epochs >= 1, "estimator_epochs", "must be >= 1")
        check(0 < self.estimator_lr < 1, "estimator_lr", "must be in (0, 1)")
        check(self.estimator_batch_size >= 1, "estimator_batch_size", "must be >= 1")
        check(0 < self.estimator_val_fraction < 1, "estimator_val_fraction", "must be in (0, 1)")
        check(self.estimator_episodes >= 2, "estimator_episodes", "must be >= 2 (train and validation episodes)")
        check(0.0 <= self.estimator_revision_prob <= 1.0, "estimator_revision_prob", "must be in [0, 1]")

    def for_role(self, role: str) -> LearnerConfig:
        """The hyper-parameters of ``role``'s learner: the responder's entropy coefficients are scaled by
        ``responder_entropy_scale``; everything else is shared."""
        if role not in ("initiator", "responder"):
            raise ValueError(f"role must be 'initiator' or 'responder', got {role!r}")
        if role == "initiator" or self.responder_entropy_scale == 1.0:
            return self
        k = self.responder_entropy_scale
        return replace(self, entropy_coef=self.entropy_coef * k,
                       entropy_coef_end=None if self.entropy_coef_end is None else self.entropy_coef_end * k)


# ----------------------------------------------------------------------------------------------- league
@dataclass(frozen=True)
class LeagueConfig:
    """PSRO-style league over a shared policy pool."""

    iterations: int = _f(20, "learner iterations (each: collect, update both roles)")
    snapshot_every: int = _f(5, "add both roles' current policies to the pool every N iterations")
    meta_solver: Literal["uniform", "nash", "replicator"] = _f("nash", "meta-solver over the payoff matrix")
    eval_episodes: int = _f(8, "evaluation episodes per new payoff-matrix cell")
    archive_every: int = _f(10, "freeze a member into the archive every N iterations")
    replicator_steps: int = _f(2000, "projected replicator dynamics steps")
    replicator_lr: float = _f(0.1, "projected replicator dynamics step size")
    record_eval: int = _f(2, "evaluation episodes per snapshot to record as MCAP")
    checkpoint_every: int = _f(1, "write a checkpoint every N iterations")
    episodes_per_iter: int = _f(16, "training episodes per role per iteration, split over the workers "
                                "(each worker streams its share as one chunk of whole episodes)")
    responder_episodes_per_iter: int | None = _f(
        None, "training episodes of the responder per iteration, when they should differ from the initiator's "
              "episodes_per_iter (null: episodes_per_iter for both); e.g. 48 with episodes_per_iter 16 spends the "
              "same simulation on a keeper that learns against a shooter that changes more slowly")
    self_play_episodes: int = _f(0, "episodes per iteration of the live learners against each other (zero-sum "
                                    "self-play), split over the workers; both learners train on each, beside "
                                    "their episodes_per_iter against the meta-strategy")
    keep_checkpoints: int = _f(3, "complete checkpoints kept in checkpoints/")
    scripted_share: float = _f(0.0, "share of the responder's training episodes played against the scripted "
                                    "initiators in scripted_initiators (fixed opponents beside the "
                                    "meta-strategy, outside the payoff matrix; 0: none)")
    scripted_initiators: tuple[Literal["nominal", "feint", "reactive"], ...] = _f(
        ("reactive",), "the scripted initiators (actors.scripted) that scripted_share is spread over, evenly")
    strike_branches: int = _f(0, "in each responder training episode whose keeper is still ready when the "
                                 "shooter's body can no longer change the strike, replay the rest this many "
                                 "more times from a snapshot there, the keeper sampling anew (more samples of "
                                 "the post-strike choice; 0: none; actors.rollout.RolloutWorker.collect)")
    # --- payoff uncertainty, physical traces, exploitability (issue 10)
    max_cell_halfwidth: float = _f(0.2, "a payoff cell whose Jeffreys 95 % interval is wider than this "
                                        "(half-width, save-rate units) is played eval_episodes more before "
                                        "the meta-solve, until none is (1 turns re-play off)")
    max_cell_episodes: int = _f(64, "no payoff cell is played more than this many episodes by re-play")
    trace_episodes: int = _f(12, "evaluation episodes of the newest initiator against the newest responder "
                                 "each iteration, for the physical-trace metrics (0: none)")
    exploit_iterations: int = _f(8, "PPO iterations of each best response when the run measures the "
                                    "exploitability of its first and last meta-strategy (0: not measured)")
    exploit_init: str = _f("fresh", "where each best response starts, then trained against the frozen "
                                    "meta-strategy: fresh (a new network), latest (the pool's newest member "
                                    "of its role) or best (the member of its role with the best payoff-table "
                                    "value against the frozen opponent mixture, the newest among equals); "
                                    "a warm start is a tighter lower bound for the same budget")
    exploit_episodes: int = _f(48, "evaluation episodes of each best response against the frozen "
                                   "meta-strategy (and of the meta-strategy against itself)")

    def __post_init__(self) -> None:
        check(self.iterations >= 1, "iterations", "must be >= 1")
        check(self.snapshot_every >= 1, "snapshot_every", "must be >= 1")
        check(self.eval_episodes >= 1, "eval_episodes", "must be >= 1")
        check(self.archive_every >= 1, "archive_every", "must be >= 1")
        check(self.checkpoint_every >= 1, "checkpoint_every", "must be >= 1")
        check(self.record_eval >= 0, "record_eval", "must be >= 0")
        check(self.episodes_per_iter >= 1, "episodes_per_iter", "must be >= 1")
        check(self.responder_episodes_per_iter is None or self.responder_episodes_per_iter >= 1,
              "responder_episodes_per_iter", "must be >= 1 (or null)")
        check(self.self_play_episodes >= 0, "self_play_episodes", "must be >= 0")
        check(self.strike_branches >= 0, "strike_branches", "must be >= 0")
        check(self.keep_checkpoints >= 1, "keep_checkpoints", "must be >= 1")
        check(0.0 <= self.scripted_share < 1.0, "scripted_share", "must be in [0, 1)")
        check(len(self.scripted_initiators) >= 1 and len(set(self.scripted_initiators)) == len(self.scripted_initiators),
              "scripted_initiators", "must name at least one scripted initiator, each once")
        check(0 < self.max_cell_halfwidth <= 1, "max_cell_halfwidth", "must be in (0, 1]")
        check(self.max_cell_episodes >= self.eval_episodes, "max_cell_episodes", "must be >= eval_episodes")
        check(self.trace_episodes >= 0, "trace_episodes", "must be >= 0")
        check(self.exploit_iterations >= 0, "exploit_iterations", "must be >= 0")
        check(self.exploit_episodes >= 1, "exploit_episodes", "must be >= 1")
        check(self.exploit_init in EXPLOIT_INITS, "exploit_init", f"must be one of {list(EXPLOIT_INITS)}")

    def episodes_of(self, role: str) -> int:
        """Training episodes of ``role`` per iteration against the meta-strategy."""
        if role == "responder" and self.responder_episodes_per_iter is not None:
            return self.responder_episodes_per_iter
        return self.episodes_per_iter


@dataclass(frozen=True)
class WorkersConfig:
    """Rollout workers: how many, envs each, CPUs each."""

    num_workers: int = _f(1, "rollout workers")
    envs_per_worker: int = _f(1, "PenaltyEnv instances per worker")
    cpus_per_worker: float = _f(1.0, "Ray CPUs reserved per worker")
    ray_address: str = _f("auto", "Ray address: auto (connect if a cluster is up, else start local), local (always a "
                          "private instance, never joining a cluster already on this machine) or host:port")
    max_restarts: int = _f(3, "restarts allowed per worker before the run fails")
    connect_timeout_s: float = _f(180.0, "seconds the Ray connect (or local start) may take before the program "
                                  "exits with one line; Ray retries a cluster that went away mid-connect without end")

    def __post_init__(self) -> None:
        check(self.num_workers >= 1, "num_workers", "must be >= 1")
        check(self.connect_timeout_s > 0, "connect_timeout_s", "must be > 0")
        check(self.envs_per_worker >= 1, "envs_per_worker", "must be >= 1")
        check(self.cpus_per_worker > 0, "cpus_per_worker", "must be > 0")
        check(self.max_restarts >= 0, "max_restarts", "must be >= 0")


@dataclass(frozen=True)
class LoggingConfig:
    """Where metrics go."""

    wandb: Literal["offline", "online", "disabled"] = _f("offline", "wandb mode; offline writes under the run dir")
    project: str = _f("penalty-league", "wandb project name")
    progress_every_s: float = _f(5.0, "seconds between terminal progress lines")


# ----------------------------------------------------------------------------------------------- analysis
@dataclass(frozen=True)
class DicMapConfig:
    """DIC-Map (Algorithm 1) settings: nominal rollouts, the continuation probe, responder timing and coverage.

    Leads are seconds before the nominal episode's first foot–ball contact; a negative lead is after contact.
    Every lead is realised at the strategic decision grid (10 Hz by default): the nearest decision strictly
    before contact for leads >= 0, the nearest one strictly after contact for leads < 0, if it lies within
    one decision period (so lead 0 is the last decision before contact).
    """

    nominal_episodes: int = _f(40, "nominal initiator rollouts to branch from (fixed command, regions in turn)")
    branch_leads_s: tuple[float, ...] = _f(
        (1.0, 0.9, 0.8, 0.7, 0.6, 0.5, 0.4, 0.3, 0.2, 0.1, 0.05),
        "leads before nominal contact where snapshots are stored and branched (s, > 0)")
    branches_per_target: int = _f(1, "branch rollouts per (snapshot, continuation); repeats r >= 1 add branch_qvel_noise")
    branch_qvel_noise: float = _f(
        0.0, "std (rad/s) of shooter joint-velocity noise added at the start of repeat branches r >= 1 (r = 0 is exact)")
    feint_delays_s: tuple[float, ...] = _f(
        (), "extra continuations in Π̂: switch to another region's centre first, then to y after each delay (s)")
    eta: float = _f(0.5, "η: reachability threshold")
    eta_range: tuple[float, float] = _f((0.3, 0.7), "η interval of the commitment-lead sensitivity (9 values)")
    probe_policy: Literal["defer", "hold"] = _f(
        "defer", "fixed responder probe policy in nominal and branch rollouts: defer, or hold its current command")
    defer_leads_s: tuple[float, ...] = _f(
        (0.4, 0.3, 0.2, 0.1, 0.0, -0.1, -0.2, -0.3, -0.4, -0.5, -0.6),
        "leads where a deferring keeper switches to cover the true side (τ^d; negative: after contact)")
    commit_lead_s: float = _f(0.0, "lead at which a committing keeper covers a region (p1 matched, p2 mismatched)")
    react_delay_s: float = _f(0.1, "pC: the deferring keeper covers the true side this long after contact (s)")
    follow_lead_s: float = _f(0.0, "lead at which the estimator-following keeper commits to its read Ŷ (Q, g)")
    readability_folds: int = _f(5, "cross-validation folds (by episode) of the readability classifier")
    readability_l2: float = _f(1.0, "L2 penalty of the readability logistic regression (standardised features)")
    posterior_draws: int = _f(20000, "Monte Carlo draws of the Jeffreys coverage posterior (Fig. 6)")
    channel_resolution: float = _f(0.05, "Fisher p at or above which g_y counts as equal (estimator-mediated)")
    num_probe_workers: int = _f(2, "probe workers (threads, processes or Ray actors)")
    probe_backend: Literal["serial", "thread", "process", "ray"] = _f(
        "process", "how branch jobs fan out: serial (this process), thread, process (spawned) or ray (actors)")
    jobs_per_batch: int = _f(8, "branch jobs sent to a worker per message")
    kick: Literal["skill", "scripted"] = _f(
        "skill", "skill: the shooter S-WBC kicks; scripted: a launch at scripted_contact_s toward the target "
        "commanded scripted_commit_lead_s earlier (plumbing checks with env.skills.shooter: hold)")
    scripted_contact_s: float = _f(1.0, "scripted kick: launch time (s), a whole number of decision periods")
    scripted_commit_lead_s: float = _f(
        0.3, "scripted kick: the launch follows the command in force this long before it (s)")
    scripted_aim_z: float = _f(0.3, "scripted kick: height (m) at which the launch crosses the goal plane")

    def __post_init__(self) -> None:
        check(self.nominal_episodes >= 2, "nominal_episodes", "must be >= 2")
        check(0 < self.eta < 1, "eta", "must be in (0, 1)")
        check(len(self.branch_leads_s) >= 2, "branch_leads_s", "needs at least 2 leads")
        check(all(v > 0 for v in self.branch_leads_s), "branch_leads_s", "leads must be > 0")
        check(len(set(self.branch_leads_s)) == len(self.branch_leads_s), "branch_leads_s", "leads must be distinct")
        check(self.branches_per_target >= 1, "branches_per_target", "must be >= 1")
        check(self.branch_qvel_noise >= 0, "branch_qvel_noise", "must be >= 0")
        check(all(d > 0 for d in self.feint_delays_s), "feint_delays_s", "delays must be > 0")
        lo, hi = self.eta_range
        check(0 < lo < hi < 1, "eta_range", f"needs 0 < lo < hi < 1, got {self.eta_range}")
        check(len(self.defer_leads_s) >= 1, "defer_leads_s", "needs at least 1 lead")
        check(len(set(self.defer_leads_s)) == len(self.defer_leads_s), "defer_leads_s", "leads must be distinct")
        check(self.commit_lead_s >= 0, "commit_lead_s", "must be >= 0 (a commitment at or before contact)")
        check(self.react_delay_s >= 0, "react_delay_s", "must be >= 0")
        check(self.follow_lead_s >= 0, "follow_lead_s", "must be >= 0")
        check(self.readability_folds >= 2, "readability_folds", "must be >= 2")
        check(self.readability_l2 > 0, "readability_l2", "must be > 0")
        check(self.posterior_draws >= 100, "posterior_draws", "must be >= 100")
        check(0 < self.channel_resolution < 1, "channel_resolution", "must be in (0, 1)")
        check(self.num_probe_workers >= 1, "num_probe_workers", "must be >= 1")
        check(self.jobs_per_batch >= 1, "jobs_per_batch", "must be >= 1")
        check(self.scripted_contact_s > 0, "scripted_contact_s", "must be > 0")
        check(self.scripted_commit_lead_s >= 0, "scripted_commit_lead_s", "must be >= 0")
        check(0 < self.scripted_aim_z < 3, "scripted_aim_z", "must be in (0, 3) m")


# ----------------------------------------------------------------------------------------------- run
@dataclass(frozen=True)
class RunConfig:
    """A whole run: `python -m league.run --config FILE` reads one of these."""

    seed: int = _f(0, "master seed")
    env: EnvConfig = _fl(EnvConfig, "the penalty game")
    learner: LearnerConfig = _fl(LearnerConfig, "game-level PPO")
    league: LeagueConfig = _fl(LeagueConfig, "PSRO league")
    workers: WorkersConfig = _fl(WorkersConfig, "rollout workers")
    logging: LoggingConfig = _fl(LoggingConfig, "logging")
    dicmap: DicMapConfig = _fl(DicMapConfig, "DIC-Map analysis")

    def __post_init__(self) -> None:
        check(self.learner.responder_head == "categorical" or self.env.wait_action == "keep",
              "learner.responder_head", "hazard needs env.wait_action: keep (a commitment must stay in force)")


__all__ = [
    "ConfigError", "DicMapConfig", "EnvConfig", "LaunchConfig", "LearnerConfig", "LeagueConfig",
    "LoggingConfig", "PitchConfig", "RobotParams", "RunConfig", "SkillsConfig", "TimingConfig", "WorkersConfig",
]
