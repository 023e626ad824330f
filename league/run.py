"""Train a league: ``python -m league.run --config FILE [--local] [--run-dir DIR] [--resume DIR] [key=value ...]``.

Without ``--local`` it connects to a running Ray cluster (``ray start --head`` first) or starts a local Ray
instance, and runs the rollout workers as Ray actors; with ``--local`` everything runs in this process. Both
paths drive the same classes. The loop, top to bottom:

1. load the config (strict; overrides as dotted ``key=value``), open or resume the run directory;
2. build the worker group, the pool, both PPO learners (the PSRO oracles; in this process or as Ray actors,
   ``learner.placement``) and the evaluator;
3. iteration 0 puts the initial policies in the pool and plays their payoff cell;
4. each iteration: train the oracles against the meta-strategy, update the empirical game (play the new
   payoff cells, re-play the wide ones), solve the meta-game; play ``league.trace_episodes`` episodes of
   the newest initiator against the newest responder for the physical-trace metrics; log a metrics line,
   a progress line, and write a checkpoint;
5. measure the exploitability of the first and the last meta-strategy with RL best responses
   (:mod:`league.exploit`, ``league.exploit_iterations``, starting as ``league.exploit_init`` says);
6. write ``summary.json`` and the figures (training dynamics, payoff matrix with intervals).

Run directory: ``config.yaml``, ``metrics.jsonl``, ``summary.json``, ``pool/``, ``checkpoints/``,
``recordings/*.mcap``, ``figures/*.png``, ``wandb/``.
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from actors.env import CRITIC_STATE_DIM, INIT_FRAME_DIM, RESP_FRAME_BASE_DIM
from actors.rollout import ROLES, Mixture
from actors.workers import WorkerFailure, WorkerGroup
from common.cli import OneLineParser, interrupted_exit, stop_on_sigterm
from common.host import host
from configs.loader import ConfigError, dump, exit_on_config_error, load, to_dict
from configs.schema import LearnerConfig, RunConfig
from league.checkpoint import (
    CheckpointError,
    atomic_write_bytes,
    atomic_write_json,
    latest_checkpoint,
    load_checkpoint,
    save_checkpoint,
)
from league.exploit import first_meta_strategy, measure_snapshots, run_seed
from league.learner_host import LearnerHandle, make_learner
from league.metrics import episode_metrics
from league.payoff import PayoffTable
from league.pool import ARCHIVE_FILE, PAYOFFS_FILE, LocalPolicyPool, PoolError, member_key
from league.psro import IterationStats, PSROLoop
from league.trainer import Counters, LeagueEvaluator, LeagueTrainer, derive_seed
from league.workers import Progress, connect_ray, make_rollout_group
from learners.io import WeightsFileError
from learners.model import PolicySpec, policy_spec


class RunError(RuntimeError):
    """A problem with the run directory or a checkpoint: one line, exit 2."""


# ----------------------------------------------------------------------------------------------- setup
def policy_specs(cfg: RunConfig) -> dict[str, PolicySpec]:
    """Observation/action layout of both roles for ``cfg`` (no MuJoCo needed)."""
    h, k = cfg.env.timing.history_len, cfg.env.pitch.num_regions
    resp_dim = RESP_FRAME_BASE_DIM + (k if cfg.env.estimator else 0)
    shapes = {"initiator": (h, INIT_FRAME_DIM), "responder": (h, resp_dim)}
    return {role: policy_spec(role, shapes[role], cfg.env, cfg.learner, CRITIC_STATE_DIM) for role in ROLES}


def new_run_dir(path: str | None) -> Path:
    run_dir = Path(path) if path else Path("runs") / time.strftime("league-%Y%m%d-%H%M%S")
    if run_dir.exists() and any(run_dir.iterdir()):
        raise RunError(f"run directory {run_dir} already holds a run; use --resume {run_dir} or another --run-dir")
    run_dir.mkdir(parents=True, exist_ok=True)
    return run_dir


def check_estimator(cfg: RunConfig) -> None:
    path = cfg.env.estimator
    if not path:
        return
    meta = Path(path) / "estimator.json"
    train = f"`python -m learners.estimator --config FILE --out {path}`"
    retrain = f"move {path} aside and retrain it with {train}"     # the command refuses to replace an estimator
    if not meta.is_file():
        raise ConfigError("env.estimator", f"no trained estimator in {path!r}; train one with {train}", "<run>")
    try:
        info = json.loads(meta.read_text())
        shape = tuple(info["obs_shape"])
    except (OSError, ValueError, KeyError, TypeError):
        raise ConfigError("env.estimator", f"{meta} is unreadable; {retrain}", "<run>") from None
    want = (cfg.env.timing.history_len, RESP_FRAME_BASE_DIM)
    if shape != want:
        raise ConfigError("env.estimator", f"the estimator in {path!r} reads histories {shape}, this env gives "
                          f"{want}; {retrain}", "<run>")
    stale = estimator_mismatch(info.get("data"), cfg.learner)
    if stale:
        raise ConfigError("env.estimator", f"the estimator in {path!r} {stale}; {retrain} "
                          "(or point env.estimator at one trained with this config)", "<run>")


#: What an estimator.json without a ``data`` record (written before it was kept) was trained with: the
#: schema's defaults, the only collection the project's commands used then.
LEGACY_ESTIMATOR_DATA = {"samples": "pre_contact", "revision_prob": 0.0}


def estimator_mismatch(data: Any, learner: LearnerConfig) -> str | None:
    """How the estimator's recorded training data (:func:`learners.estimator.data_provenance`) differs from
    the collection ``learner`` asks for. None when it does not, or when the data did not come from that
    collection (a ``--data`` file, DAgger rounds), which the config then does not describe."""
    recorded = isinstance(data, dict)
    if recorded and data.get("source") != "collection":
        return None
    rec = data if recorded else LEGACY_ESTIMATOR_DATA
    for key, want in (("samples", learner.estimator_samples), ("revision_prob", learner.estimator_revision_prob)):
        if rec.get(key) != want:
            got = f"learner.estimator_{key}={rec.get(key)!r}"
            said = f"was trained with {got}" if recorded else f"records no training data (taken as trained with {got})"
            return f"{said}, this config asks for {want!r}"
    return None


def check_device(cfg: RunConfig) -> None:
    """A CUDA learner device needs a PyTorch that sees a GPU (the project pins the CPU build)."""
    if cfg.learner.device != "cpu":
        import torch

        if not torch.cuda.is_available():
            raise ConfigError("learner.device", f"{cfg.learner.device!r} requested but this PyTorch sees no CUDA "
                              "device (CPU build or no GPU); use cpu", "<run>")


def open_run(run_dir: Path) -> tuple[RunConfig, LocalPolicyPool]:
    """The config and pool of an existing run directory (for ``league.evaluate`` and ``league.exploit``)."""
    if not (run_dir / "config.yaml").is_file():
        raise RunError(f"{run_dir}: not a run directory (no config.yaml)")
    cfg = load(RunConfig, run_dir / "config.yaml")
    check_estimator(cfg)
    if not (run_dir / "pool").is_dir():
        raise RunError(f"{run_dir}: no pool/ (the run never added a member)")
    pool = LocalPolicyPool(run_dir / "pool")
    if not all(pool.size(role) for role in ROLES):
        raise RunError(f"{run_dir}: the pool has no members of both roles yet")
    return cfg, pool


# ----------------------------------------------------------------------------------------------- checkpoints
@dataclass
class League:
    """Everything the loop needs, built once."""

    cfg: RunConfig
    run_dir: Path
    pool: LocalPolicyPool
    group: WorkerGroup
    learners: dict[str, LearnerHandle]
    trainer: LeagueTrainer
    evaluator: LeagueEvaluator
    loop: PSROLoop
    counters: Counters
    remote_learners: bool
    metrics_lines: int = 0
    trace: dict[str, Any] | None = None


def write_checkpoint(lg: League) -> Path:
    pool_dir = lg.pool.root
    files = {f"learner-{role}.safetensors": lg.learners[role].call("state_bytes") for role in ROLES}
    files["psro.json"] = json.dumps(lg.loop.state_dict()).encode()
    files[PAYOFFS_FILE] = (pool_dir / PAYOFFS_FILE).read_bytes()
    if (pool_dir / ARCHIVE_FILE).exists():
        files[ARCHIVE_FILE] = (pool_dir / ARCHIVE_FILE).read_bytes()
    files["run.json"] = json.dumps({
        "iteration": lg.loop.iteration, "counters": lg.counters.to_dict(), "metrics_lines": lg.metrics_lines,
        "pool_size": {role: lg.pool.size(role) for role in ROLES},
    }).encode()
    return save_checkpoint(lg.run_dir, lg.loop.iteration, files, keep_last=lg.cfg.league.keep_checkpoints)


def read_checkpoint(run_dir: Path) -> tuple[Path, dict[str, bytes], dict[str, Any]]:
    if not (run_dir / "config.yaml").is_file():
        raise RunError(f"--resume {run_dir}: not a run directory (no config.yaml)")
    ckpt = latest_checkpoint(run_dir)
    if ckpt is None:
        raise RunError(f"--resume {run_dir}: no complete checkpoint in {run_dir / 'checkpoints'}")
    files = load_checkpoint(ckpt)
    skipped = [p.name for p in sorted((run_dir / "checkpoints").iterdir()) if p.name > ckpt.name]
    if skipped:
        print(f"[league] skipping incomplete or corrupt checkpoints: {', '.join(skipped)}", flush=True)
    try:
        info = json.loads(files["run.json"])
        for name in ("psro.json", PAYOFFS_FILE, *(f"learner-{r}.safetensors" for r in ROLES)):
            files[name]  # noqa: B018 - presence check
    except (KeyError, ValueError) as err:
        raise RunError(f"checkpoint {ckpt} is incomplete or corrupt ({err})") from None
    return ckpt, files, info


def rewind_pool(pool_dir: Path, files: dict[str, bytes], info: dict[str, Any]) -> None:
    """Make the pool directory match the checkpoint: drop members added after it, restore payoffs/archive."""
    for role in ROLES:
        keep = int(info["pool_size"][role])
        for path in pool_dir.glob(f"{role}-*.json"):
            stem = path.stem
            if stem.startswith(f"{role}-") and stem[len(role) + 1:].isdigit() and int(stem[len(role) + 1:]) >= keep:
                path.unlink()
                (pool_dir / f"{stem}.safetensors").unlink(missing_ok=True)
        for i in range(keep):
            if not (pool_dir / f"{member_key(role, i)}.json").is_file():
                raise RunError(f"pool member {member_key(role, i)} from the checkpoint is missing in {pool_dir}")
    atomic_write_bytes(pool_dir / PAYOFFS_FILE, files[PAYOFFS_FILE])
    if ARCHIVE_FILE in files:
        atomic_write_bytes(pool_dir / ARCHIVE_FILE, files[ARCHIVE_FILE])
    else:
        (pool_dir / ARCHIVE_FILE).unlink(missing_ok=True)


def truncate_lines(path: Path, n: int) -> None:
    lines = path.read_text().splitlines(keepends=True) if path.exists() else []
    atomic_write_bytes(path, "".join(lines[:n]).encode())


def restore(lg: League, files: dict[str, bytes], info: dict[str, Any]) -> None:
    for role in ROLES:
        try:
            lg.learners[role].call("load_state_bytes", files[f"learner-{role}.safetensors"])
        except (WeightsFileError, KeyError, ValueError) as err:
            raise RunError(f"checkpoint learner state for {role} is unusable: {err}") from None
        except Exception as err:  # noqa: BLE001 - a learner actor re-raises the same errors wrapped by Ray
            cause = getattr(err, "cause", None)
            if isinstance(cause, (WeightsFileError, KeyError, ValueError)):
                raise RunError(f"checkpoint learner state for {role} is unusable: {cause}") from None
            raise
    try:
        lg.counters.load(info["counters"])
    except (KeyError, TypeError, ValueError) as err:
        raise RunError(f"checkpoint run.json has unusable counters ({err})") from None
    lg.metrics_lines = int(info["metrics_lines"])
    truncate_lines(lg.run_dir / "metrics.jsonl", lg.metrics_lines)
    lg.loop.load_state_dict(json.loads(files["psro.json"]))


# ----------------------------------------------------------------------------------------------- logging
def _num(v: Any) -> Any:
    if isinstance(v, (float, np.floating)):
        return None if not math.isfinite(float(v)) else float(v)
    return v


def metrics_line(lg: League, stats: IterationStats, wall: float, it_wall: float, trace_wall: float = 0.0
                 ) -> dict[str, Any]:
    """One ``metrics.jsonl`` line. Of the iteration's ``iteration_s``: ``collect_s`` (training episodes),
    ``update_s`` (PPO), ``trace_s`` (the trace episodes) and ``payoff_s`` (the rest: payoff cells, meta-solve,
    pool writes)."""
    rep = lg.trainer.report
    line: dict[str, Any] = {
        "iteration": stats.iteration, "wall_s": round(wall, 3), "iteration_s": round(it_wall, 3),
        "env_steps": lg.counters.env_steps, "episodes": lg.counters.episodes,
        "lost_episodes": lg.counters.lost_episodes,
        "env_steps_per_s": _num(rep.env_steps / rep.collect_s if rep.collect_s > 0 else math.nan),
        "live_save_rate": _num(rep.live_save_rate), "switches_per_episode": _num(rep.switches_per_episode),
        "scripted_save_rate": _num(rep.scripted_save_rate),
        "strike_branches": rep.strike_branches, "strike_branch_save_rate": _num(rep.strike_branch_save_rate),
        "responder_action_std": _num(rep.responder_action_std),
        "save_rate_vs_archive": _num(stats.responder_vs_archive),
        "initiator_vs_archive": _num(stats.initiator_vs_archive),
        "restricted_nashconv": _num(stats.restricted_nashconv), "meta_value": _num(stats.meta_value),
        "pool_initiator": stats.num_initiators, "pool_responder": stats.num_responders,
        "meta_initiator": [round(float(x), 4) for x in stats.meta_strategy.initiator],
        "meta_responder": [round(float(x), 4) for x in stats.meta_strategy.responder],
        "collect_s": round(rep.collect_s, 3), "update_s": round(rep.update_s, 3), "trace_s": round(trace_wall, 3),
        "payoff_s": round(max(0.0, it_wall - rep.collect_s - rep.update_s - trace_wall), 3),
    }
    if lg.trace:
        t = lg.trace
        line.update({"trace_save_rate": t["save_rate"], "trace_outcomes": t["outcomes"],
                     "concentration_m": t["concentration_m"], "side_counts": t.get("side_counts"),
                     "revisions_per_episode": t["revisions_per_episode"],
                     "coverage_cells": t["coverage_cells"], "centre_balls": t.get("centre_balls"),
                     "responder_wait": t["responder_wait"],
                     "responder_read": t["responder_read"]})
    for role, metrics in rep.learner.items():
        for k, v in metrics.items():
            line[f"{role}/{k}"] = _num(v)
    return line


def progress(line: dict[str, Any], total: int) -> str:
    def f(v: Any, fmt: str) -> str:
        return "-" if v is None else format(v, fmt)

    return (f"[league] it {line['iteration']}/{total}  env steps {line['env_steps']:,} "
            f"({f(line['env_steps_per_s'], ',.0f')}/s)  save rate {f(line['live_save_rate'], '.2f')}  "
            f"vs archive {f(line['save_rate_vs_archive'], '.2f')}  "
            f"live vs live {f((line.get('trace_save_rate') or {}).get('value'), '.2f')}  "
            f"m {f(line.get('concentration_m'), '.2f')}  revisions {f(line.get('revisions_per_episode'), '.1f')}  "
            f"pool {line['pool_initiator']}/{line['pool_responder']}  lost {line['lost_episodes']}")


class Wandb:
    """wandb logging (offline by default, under the run directory); never fatal."""

    def __init__(self, cfg: RunConfig, run_dir: Path) -> None:
        self.run = None
        if cfg.logging.wandb == "disabled":
            return
        try:
            import wandb

            self.run = wandb.init(project=cfg.logging.project, dir=str(run_dir), mode=cfg.logging.wandb,
                                  config=to_dict(cfg), name=run_dir.name, resume="allow", id=run_dir.name,
                                  settings=wandb.Settings(silent=True, console="off"))
        except Exception as err:  # noqa: BLE001 - logging must not kill training
            print(f"[league] wandb disabled: {type(err).__name__}: {err}", file=sys.stderr)

    def log(self, line: dict[str, Any]) -> None:
        if self.run is not None:
            self.run.log({k: v for k, v in line.items() if isinstance(v, (int, float))}, step=line["iteration"])

    def finish(self) -> None:
        if self.run is not None:
            self.run.finish()


def _matrix(m: np.ndarray) -> list[list[Any]]:
    return [[_num(v) for v in row] for row in m]


def time_split(metrics_path: Path, exploit_s: float) -> dict[str, float]:
    """Where the run's wall time went, summed over every iteration in ``metrics.jsonl`` (a resumed run's
    earlier iterations included) plus this process's exploitability measure."""
    from league.figures import load_metrics

    out = dict.fromkeys(("collect", "update", "trace", "payoff"), 0.0)
    for row in load_metrics(metrics_path) if metrics_path.exists() else []:
        for k in out:
            out[k] += float(row.get(f"{k}_s") or 0.0)
    out["exploit"] = exploit_s
    return {k: round(v, 1) for k, v in out.items()}


def summary(lg: League, wall: float, mode: str, exploit: dict[str, Any] | None, exploit_s: float = 0.0
            ) -> dict[str, Any]:
    table: PayoffTable = lg.pool.payoffs
    meta = lg.loop.meta_strategy
    last = lg.loop.history[-1] if lg.loop.history else None
    lo, hi = table.intervals()
    c = lg.counters
    return {
        "iterations": lg.loop.iteration, "env_steps": c.env_steps, "episodes": c.episodes,
        "eval_episodes": c.eval_episodes, "trace_episodes": c.trace_episodes, "exploit_episodes": c.exploit_episodes,
        "lost_episodes": c.lost_episodes,
        "pool_size": {role: lg.pool.size(role) for role in ROLES},
        "payoff": {"save_rate": _matrix(table.rates()), "lo": _matrix(lo), "hi": _matrix(hi),
                   "saves": table.saves().tolist(), "episodes": table.episodes().tolist(), "interval": "Jeffreys 95 %"},
        "outcomes": {"train": dict(c.outcomes_train), "eval": dict(c.outcomes_eval)},
        "meta_strategy": meta.to_dict(), "restricted_nashconv": _num(lg.loop.restricted_nashconv),
        "save_rate_vs_archive": _num(last.responder_vs_archive) if last else None,
        "trace": lg.trace,
        "exploitability": exploit,
        "learner_placement": "actor" if lg.remote_learners else "driver",
        "wall_s": round(wall, 2), "time_s": time_split(lg.run_dir / "metrics.jsonl", exploit_s), "mode": mode,
        "host": host(),
    }


def trace(lg: League, iteration: int) -> dict[str, Any] | None:
    """``league.trace_episodes`` episodes of the newest initiator against the newest responder: the
    physical-trace metrics of the iteration (:func:`league.metrics.episode_metrics`)."""
    n = lg.cfg.league.trace_episodes
    if n == 0:
        return None
    t = lg.trainer
    eps = lg.evaluator.play_split(Mixture.of(t.live_policy("initiator")), Mixture.of(t.live_policy("responder")),
                                  n, derive_seed(lg.cfg.seed, 6, iteration), "trace")
    return episode_metrics(eps, lg.cfg.env.pitch.num_regions)


def measure_exploitability(lg: League, log: Any) -> dict[str, Any] | None:
    """Exploitability of the first pool snapshot (the initial members) and of the final meta-strategy, with
    the same best-response budget (``league.exploit_iterations``, ``league.exploit_episodes``)."""
    cfg = lg.cfg
    if cfg.league.exploit_iterations == 0:
        return None
    metas = {"first": first_meta_strategy(lg.pool), "last": lg.loop.meta_strategy}
    return {"iterations": cfg.league.exploit_iterations, "episodes": cfg.league.exploit_episodes,
            "init": cfg.league.exploit_init,
            **measure_snapshots(cfg, policy_specs(cfg), lg.trainer.policies, metas, lg.group, lg.evaluator,
                                cfg.league.exploit_iterations, cfg.league.exploit_episodes, run_seed(cfg),
                                lg.remote_learners, log)}


# ----------------------------------------------------------------------------------------------- main
def build(cfg: RunConfig, run_dir: Path, local: bool) -> League:
    group = make_rollout_group(cfg, local=local, run_dir=run_dir)
    pool = LocalPolicyPool(run_dir / "pool")
    counters = Counters()
    specs = policy_specs(cfg)
    remote = cfg.learner.placement == "actor" and not local
    learners = {role: make_learner(specs[role], cfg.learner.for_role(role), cfg.league.iterations,
                                   derive_seed(cfg.seed, 1, i), remote)
                for i, role in enumerate(ROLES)}
    progress = Progress(cfg.logging.progress_every_s)
    trainer = LeagueTrainer(cfg, specs, pool, group, counters, learners, progress)
    evaluator = LeagueEvaluator(cfg, group, trainer.policies, counters, recordings=run_dir / "recordings",
                                progress=progress)
    loop = PSROLoop(cfg.league, pool, trainer, evaluator)
    return League(cfg, run_dir, pool, group, learners, trainer, evaluator, loop, counters, remote)


def parse(argv: list[str] | None) -> argparse.Namespace:
    ap = OneLineParser(prog="python -m league.run", description="Train a PSRO league of penalty policies.")
    ap.add_argument("--config", help="run config YAML (e.g. configs/default.yaml)")
    ap.add_argument("--local", action="store_true", help="run everything in this process (no Ray)")
    ap.add_argument("--run-dir", help="new run directory (default runs/league-<time>)")
    ap.add_argument("--resume", help="continue the run in this directory from its last complete checkpoint")
    ap.add_argument("--stop-after", type=int, default=None, help="stop after this iteration (split runs)")
    ap.add_argument("overrides", nargs="*", help="dotted.key=value config overrides")
    args = ap.parse_args(argv)
    if args.resume and (args.config or args.run_dir):
        ap.error("--resume takes the config and run directory of the run it continues")
    if not args.resume and not args.config:
        ap.error("--config is required (or --resume DIR)")
    return args


def run(args: argparse.Namespace) -> int:
    t_start = time.perf_counter()
    if args.resume:
        run_dir = Path(args.resume)
        ckpt, files, info = read_checkpoint(run_dir)
        cfg = load(RunConfig, run_dir / "config.yaml", args.overrides)
    else:
        cfg = load(RunConfig, args.config, args.overrides)
    check_estimator(cfg)
    check_device(cfg)
    mode = "local" if args.local else connect_ray(cfg)
    if not args.resume:
        run_dir = new_run_dir(args.run_dir)
        dump(cfg, run_dir / "config.yaml")
    print(f"[league] run dir {run_dir}  ({mode})", flush=True)
    lg = build(cfg, run_dir, args.local)
    wb = Wandb(cfg, run_dir)
    try:
        if args.resume:
            rewind_pool(lg.pool.root, files, info)
            lg.pool.refresh()
            restore(lg, files, info)
            print(f"[league] resumed from {ckpt.name} (iteration {lg.loop.iteration})", flush=True)
        else:
            lg.loop.initialize()
            write_checkpoint(lg)
        total = cfg.league.iterations
        stop = min(total, args.stop_after) if args.stop_after is not None else total
        while lg.loop.iteration < stop:
            t_it = time.perf_counter()
            stats = lg.loop.step()
            t_trace = time.perf_counter()
            lg.trace = trace(lg, stats.iteration)
            now = time.perf_counter()
            line = metrics_line(lg, stats, now - t_start, now - t_it, now - t_trace)
            with open(run_dir / "metrics.jsonl", "a") as fh:
                fh.write(json.dumps(line) + "\n")
            lg.metrics_lines += 1
            wb.log(line)
            print(progress(line, total), flush=True)
            if stats.iteration % cfg.league.checkpoint_every == 0 or stats.iteration == stop:
                write_checkpoint(lg)
        t_exploit = time.perf_counter()
        exploit = measure_exploitability(lg, lambda m: print(f"[league] {m}", flush=True)) if lg.loop.iteration >= total \
            else None
        exploit_s = time.perf_counter() - t_exploit
        out = summary(lg, time.perf_counter() - t_start, "local" if args.local else "ray", exploit, exploit_s)
        atomic_write_json(run_dir / "summary.json", out)
        figure(run_dir, out)
        if exploit:
            print(f"[league] exploitability first {exploit['first']['value']:.3f} "
                  f"[{exploit['first']['lo']:.3f}, {exploit['first']['hi']:.3f}], last {exploit['last']['value']:.3f} "
                  f"[{exploit['last']['lo']:.3f}, {exploit['last']['hi']:.3f}]", flush=True)
        print(f"[league] done: {out['iterations']} iterations, {out['episodes']} episodes, "
              f"pool {out['pool_size']['initiator']}/{out['pool_size']['responder']}, "
              f"lost {out['lost_episodes']}, {out['wall_s']:.0f} s", flush=True)
    except KeyboardInterrupt as err:        # Ctrl-C, or SIGTERM (common.cli.Terminated)
        # Checkpoints are written atomically, so the newest complete one is on disk (league.checkpoint).
        code, word = interrupted_exit(err)
        print(f"[league] {word} at iteration {lg.loop.iteration}; continue with "
              f"python -m league.run --resume {run_dir}", file=sys.stderr, flush=True)
        return code
    finally:
        wb.finish()
        for h in lg.learners.values():
            h.close()
        lg.group.close()
        if not args.local:
            import ray

            ray.shutdown()
    return 0


def figure(run_dir: Path, out: dict[str, Any]) -> None:
    from league.figures import load_metrics, payoff_figure, training_dynamics_figure

    training_dynamics_figure(load_metrics(run_dir / "metrics.jsonl"), run_dir / "figures" / "training_dynamics.png")
    payoff_figure(out["payoff"], run_dir / "figures" / "payoff_matrix.png", out["meta_strategy"])


def main(argv: list[str] | None = None) -> int:
    args = parse(argv)
    stop_on_sigterm()
    # Skipped (partial or corrupt) checkpoints are reported by read_checkpoint, not as log noise.
    logging.getLogger("league.checkpoint").setLevel(logging.ERROR)
    with exit_on_config_error():
        try:
            return run(args)
        except (RunError, CheckpointError, PoolError) as err:
            print(f"error: {err}", file=sys.stderr)
            return 2
        except WorkerFailure as err:
            print(f"error: {err}", file=sys.stderr)
            return 1


if __name__ == "__main__":
    raise SystemExit(main())
