"""Every benchmark in one run, one table, one JSON object.

    python -m benchmarks [--quick] [--json] [--only env,league,learner,probe,zenoh,deploy]

Runs the scripts' own measurement functions (``env_throughput.measure``, ``league_throughput.measure``,
``probe_throughput.measure``, ``deploy_latency.rtt`` / ``one_runner``) one after the other in this process,
so every figure comes from the same run on the same machine, and prints a table to stderr and, with
``--json``, one JSON object as the last line of stdout. Keys (each a ratio or figure of this run):

* ``env.ratio``: physics steps/s inside ``PenaltyEnv`` with the reference skills ÷ a bare ``mj_step`` loop
  replaying the same episode on the same model (goal ≥ 0.9);
* ``league.ratio_ray1_local`` (goal ≥ 0.95), ``league.ratio_ray2_ray1`` (goal ≥ 1.8 on 2 cores): rollout
  env steps/s, Ray with one worker ÷ in-process, two Ray workers ÷ one, on the same requests;
* ``league.learner_samples_per_s``: samples × epochs per second of ``PPOLearner.update`` on the batch the
  local rollout collected; ``league.learner_vs_reference``: that rate ÷ the rate of :func:`reference_update`,
  a minimal textbook PPO update of the same network (same spec, epochs, minibatches) on the same batch,
  measured interleaved with it;
* ``probe.two_vs_one``: DIC-Map branch rollouts/s, two probe worker processes ÷ one;
  ``probe.snapshot_vs_naive``: one in-process probe worker restoring snapshots ÷ a naive replay loop;
* ``zenoh.rtt_p50_ms``, ``zenoh.rtt_p99_ms``: round trip of a go2-state-sized message between two
  processes over TCP on loopback (goal p99 < 1 ms);
* ``deploy.obs_to_cmd_p99_ms``: observation frame put → the go2 runner's command for it (two transport
  legs, the runner's checks, inference and gate);
* ``worker.peak_rss_mb``: the largest peak resident memory (VmHWM) of the two Ray rollout workers after
  their timed collection.

A section that fails leaves its keys ``null``, names the error under ``errors`` and makes the exit code 1.
``--quick`` (smaller sizes, no train_iteration placements) fits in 5 minutes on 2 cores.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from common.cli import OneLineParser

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

KEYS = ("env.ratio", "league.ratio_ray1_local", "league.ratio_ray2_ray1", "league.learner_samples_per_s",
        "league.learner_vs_reference", "probe.two_vs_one", "probe.snapshot_vs_naive", "zenoh.rtt_p50_ms",
        "zenoh.rtt_p99_ms", "deploy.obs_to_cmd_p99_ms", "worker.peak_rss_mb")

#: (key, comparison, threshold) of the issue's goals.
GOALS = (("env.ratio", ">=", 0.9), ("league.ratio_ray1_local", ">=", 0.95), ("league.ratio_ray2_ray1", ">=", 1.8),
         ("zenoh.rtt_p99_ms", "<", 1.0))


@dataclass(frozen=True)
class Sizes:
    """How much each section measures."""

    env_episodes: int = 3
    env_repeats: int = 3
    league_episodes: int = 6
    league_placements: bool = True
    learner_repeats: int = 7
    probe_episodes: int = 4
    probe_repeats: int = 3
    pings: int = 2000
    frames: int = 1000
    states: int = 200


FULL = Sizes()
QUICK = Sizes(env_episodes=2, env_repeats=3, league_episodes=4, league_placements=False, learner_repeats=5,
              probe_episodes=2, probe_repeats=2, pings=1000, frames=500, states=50)


# ----------------------------------------------------------------------------------------- reference PPO
def reference_gae(batch, gamma: float, lam: float) -> np.ndarray:
    """Advantages by the textbook backward recursion, one step at a time (float64)."""
    n = len(batch)
    adv = np.zeros(n, dtype=np.float64)
    running, nxt = 0.0, 0.0
    for t in range(n - 1, -1, -1):
        end = bool(batch.dones[t] or batch.segment_ends[t])
        if batch.dones[t] and not batch.truncated[t]:
            nxt = 0.0
        elif end:
            nxt = float(batch.bootstrap_values[t])
        running = 0.0 if end else running
        running = float(batch.rewards[t]) + gamma * nxt - float(batch.values[t]) + gamma * lam * running
        adv[t] = running
        nxt = float(batch.values[t])
    return adv


def reference_update(model, batch, epochs: int, minibatches: int, clip: float, gamma: float, lam: float,
                     lr: float, value_coef: float, ent_coef: float, max_grad_norm: float,
                     optimizer=None, generator=None) -> None:
    """A minimal PPO update: GAE in a plain loop, normalised advantages, clipped surrogate + value MSE −
    entropy, Adam, gradient clipping. No masks, offsets, value normalisation or statistics: the floor that
    ``PPOLearner.update`` is compared with."""
    import torch
    from torch.distributions import Categorical

    n = len(batch)
    adv = reference_gae(batch, gamma, lam)
    ret = torch.as_tensor(adv + batch.values, dtype=torch.float32)
    a = torch.as_tensor(adv, dtype=torch.float32)
    a = (a - a.mean()) / (a.std() + 1e-8)
    obs = torch.as_tensor(batch.obs).reshape(n, -1)
    actions = torch.as_tensor(batch.actions)
    old = torch.as_tensor(batch.logp)
    opt = optimizer or torch.optim.Adam(model.parameters(), lr=lr, eps=1e-5)
    for _ in range(epochs):
        for idx in torch.tensor_split(torch.randperm(n, generator=generator), min(minibatches, n)):
            dist = Categorical(logits=model.actor(obs[idx]))
            ratio = (dist.log_prob(actions[idx]) - old[idx]).exp()
            surrogate = -torch.min(ratio * a[idx], ratio.clamp(1 - clip, 1 + clip) * a[idx]).mean()
            value = model.critic(obs[idx]).squeeze(-1)
            loss = surrogate + value_coef * 0.5 * (value - ret[idx]).pow(2).mean() - ent_coef * dist.entropy().mean()
            opt.zero_grad(set_to_none=True)
            loss.backward()
            torch.nn.utils.clip_grad_norm_(model.parameters(), max_grad_norm)
            opt.step()


def learner_vs_reference(spec, cfg, batch, repeats: int) -> dict[str, float]:
    """``PPOLearner.update`` and :func:`reference_update` on the same network spec and batch, interleaved
    ``repeats`` times; medians of samples × epochs per second."""
    import torch

    from learners.model import ActorCritic
    from learners.ppo import PPOLearner, scheduled_entropy, scheduled_lr

    torch.set_num_threads(1)
    learner = PPOLearner(spec, cfg, total_updates=1000, seed=0)
    ref = ActorCritic.from_spec(spec, seed=0)
    opt = torch.optim.Adam(ref.parameters(), lr=scheduled_lr(cfg, 0, 1000), eps=1e-5)
    gen = torch.Generator().manual_seed(1)
    work = len(batch) * cfg.epochs
    ours, theirs = [], []
    for _ in range(repeats):
        t0 = time.perf_counter()
        learner.update(batch)
        ours.append(work / (time.perf_counter() - t0))
        t0 = time.perf_counter()
        reference_update(ref, batch, cfg.epochs, cfg.minibatches, cfg.clip, cfg.gamma, cfg.gae_lambda,
                         scheduled_lr(cfg, 0, 1000), cfg.value_coef, scheduled_entropy(cfg, 0, 1000),
                         cfg.max_grad_norm if cfg.max_grad_norm > 0 else float("inf"), opt, gen)
        theirs.append(work / (time.perf_counter() - t0))
    a, b = float(np.median(ours)), float(np.median(theirs))
    return {"league.learner_samples_per_s": round(a, 1), "league.learner_vs_reference": round(a / b, 3),
            "learner.reference_samples_per_s": round(b, 1), "learner.batch": len(batch)}


# ----------------------------------------------------------------------------------------- sections
def peak_rss_mb(pids: list[int]) -> float | None:
    """The largest VmHWM (peak resident set) of these processes, in MiB; None where /proc cannot tell."""
    peaks = []
    for pid in pids:
        try:
            for line in Path(f"/proc/{pid}/status").read_text().splitlines():
                if line.startswith("VmHWM:"):
                    peaks.append(int(line.split()[1]) / 1024.0)
        except OSError:
            continue
    return round(max(peaks), 1) if peaks else None


def section_env(s: Sizes) -> dict[str, object]:
    from benchmarks.env_throughput import measure

    r = measure(s.env_episodes, s.env_repeats, "reference")
    return {"env.ratio": r["ratio"], "env.steps_per_s": r["env_steps_per_s"], "env.raw_steps_per_s": r["raw_steps_per_s"]}


def section_league(s: Sizes) -> dict[str, object]:
    from benchmarks.league_throughput import measure

    def rss(group) -> dict[str, object]:
        return {"worker.peak_rss_mb": peak_rss_mb([int(p) for p in group.call_all("pid")])}

    r = measure(s.league_episodes, "reference", s.league_placements, on_group=rss)
    out: dict[str, object] = {"league.ratio_ray1_local": r["ratio_ray1_local"],
                              "league.ratio_ray2_ray1": r["ratio_ray2_ray1"],
                              "league.local_steps_per_s": r["local_steps_per_s"],
                              "worker.peak_rss_mb": r.get("worker.peak_rss_mb")}
    if "ratio_update_driver_actor" in r:
        out["league.ratio_update_driver_actor"] = r["ratio_update_driver_actor"]
    from league.run import policy_specs

    cfg = r["_cfg"]
    out.update(learner_vs_reference(policy_specs(cfg)["initiator"], cfg.learner, r["_batch"], s.learner_repeats))
    return out


def section_probe(s: Sizes) -> dict[str, object]:
    from benchmarks.probe_throughput import measure

    r = measure(s.probe_episodes, "hold", "process", s.probe_repeats)
    return {"probe.two_vs_one": r["two_vs_one"], "probe.snapshot_vs_naive": r["serial_vs_naive"],
            "probe.branches": r["branches"], "probe.outcomes_match": bool(r["naive_matches"] and r["pools_match"])}


def section_zenoh(s: Sizes) -> dict[str, object]:
    from benchmarks.deploy_latency import rtt

    r = rtt(s.pings, None)
    return {"zenoh.rtt_p50_ms": round(r["p50"] / 1e3, 4), "zenoh.rtt_p99_ms": round(r["p99"] / 1e3, 4)}


def section_deploy(s: Sizes) -> dict[str, object]:
    from benchmarks.deploy_latency import one_runner
    from deploy.match import demo_bundles

    with tempfile.TemporaryDirectory(prefix="bench-deploy-") as tmp:
        work = Path(tmp)
        bundles, pub = demo_bundles(work / "demo", seed=0)
        r = one_runner(work, "go2", bundles["go2"], pub, s.frames, s.states)
    return {"deploy.obs_to_cmd_p50_ms": round(r["obs_to_cmd_us"]["p50"] / 1e3, 3),
            "deploy.obs_to_cmd_p99_ms": round(r["obs_to_cmd_us"]["p99"] / 1e3, 3),
            "deploy.state_to_joint_cmd_p99_ms": round(r["state_to_joint_cmd_us"]["p99"] / 1e3, 3)}


SECTIONS: dict[str, tuple[Callable[[Sizes], dict[str, object]], tuple[str, ...]]] = {
    "env": (section_env, ("env.ratio",)),
    "league": (section_league, ("league.ratio_ray1_local", "league.ratio_ray2_ray1", "league.learner_samples_per_s",
                                "league.learner_vs_reference", "worker.peak_rss_mb")),
    "probe": (section_probe, ("probe.two_vs_one", "probe.snapshot_vs_naive")),
    "zenoh": (section_zenoh, ("zenoh.rtt_p50_ms", "zenoh.rtt_p99_ms")),
    "deploy": (section_deploy, ("deploy.obs_to_cmd_p99_ms",)),
}


def _commit() -> str:
    try:
        return subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=REPO, capture_output=True, text=True,
                              timeout=10).stdout.strip() or "unknown"
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def goals(result: dict[str, object]) -> dict[str, bool | None]:
    met: dict[str, bool | None] = {}
    for key, op, bound in GOALS:
        v = result.get(key)
        met[f"{key} {op} {bound}"] = None if v is None else bool(v >= bound if op == ">=" else v < bound)
    return met


def run(sizes: Sizes, only: tuple[str, ...], log=print) -> tuple[dict[str, object], list[str]]:
    result: dict[str, object] = dict.fromkeys(KEYS)
    errors: list[str] = []
    for name in only:
        fn, keys = SECTIONS[name]
        t0 = time.perf_counter()
        log(f"benchmarks: {name} ...")
        try:
            result.update(fn(sizes))
        except Exception as err:                           # one failed section must not hide the others
            errors.append(f"{name}: {type(err).__name__}: {err}")
            log(f"benchmarks: {name} failed: {type(err).__name__}: {err}")
        log(f"benchmarks: {name} took {time.perf_counter() - t0:.1f} s")
    return result, errors


def main(argv: list[str] | None = None) -> int:
    ap = OneLineParser(prog="python -m benchmarks", description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="smaller sizes: fits in 5 minutes on 2 cores")
    ap.add_argument("--json", action="store_true", help="print one JSON object as the last line of stdout")
    ap.add_argument("--only", default=",".join(SECTIONS), help=f"comma-separated sections of {','.join(SECTIONS)}")
    args = ap.parse_args(argv)
    only = tuple(x for x in args.only.split(",") if x)
    unknown = [x for x in only if x not in SECTIONS]
    if unknown or not only:
        ap.error(f"--only: unknown section(s) {','.join(unknown) or '(none given)'}; choose from {','.join(SECTIONS)}")

    def log(msg: str) -> None:
        print(msg, file=sys.stderr, flush=True)

    from common.host import host

    t0 = time.perf_counter()
    result, errors = run(QUICK if args.quick else FULL, only, log)
    result["goals_met"] = goals(result)
    result["meta"] = {"quick": args.quick, "commit": _commit(), **host(), "wall_s": round(time.perf_counter() - t0, 1),
                      "load_avg_1m": round(os.getloadavg()[0], 2)}
    result["errors"] = errors
    width = max(len(k) for k in KEYS)
    for k in KEYS:
        log(f"{k:<{width}}  {result[k]}")
    for g, ok in result["goals_met"].items():
        log(f"goal {g}: {'met' if ok else 'NOT met' if ok is False else 'not measured'}")
    if args.json:
        print(json.dumps(result), flush=True)
    return 1 if errors else 0


if __name__ == "__main__":
    sys.exit(main())
