"""Supervised data for the base intent estimator f_ω, from nominal initiator rollouts in :class:`PenaltyEnv`.

A nominal episode: the shooter draws an aim region k uniformly at reset and keeps it for the episode, except
that before the first foot–ball contact it re-draws with probability ``learner.estimator_revision_prob`` at
each decision; the keeper defers throughout (the estimator must not learn from keeper reactions). The label
is the *realized* final side Y from the env's physics-based scoring (``EpisodeResult.side``), never the
command; episodes whose side is not an aim region (centre, outside the mouth, a fall, a timeout) are
dropped. The samples are the responder's observation histories at the episode's decisions, base columns only
(``RESP_FRAME_BASE_DIM``, never ŷ): with ``learner.estimator_samples: pre_contact`` those decided before the
first foot–ball contact, with ``all`` every decision until the episode ends. ``groups`` holds the episode
index, so the estimator's validation split holds out whole episodes.

This is the game layer's half of ``python -m learners.estimator --config FILE --out DIR`` (the learning
layer trains on what this returns and imports no simulator)::

    data = collect_estimator_data(run_cfg, seed=run_cfg.seed)           # progress lines on stderr
    model = train_estimator(data.histories, data.labels, run_cfg.learner,
                            num_sides=run_cfg.env.pitch.num_regions, seed=run_cfg.seed, groups=data.groups,
                            crossings=data.crossings)

Episode ``e`` is seeded from ``(seed, e)`` alone, so a collection is reproducible.
"""

from __future__ import annotations

import math
import sys
import time
from collections import Counter
from collections.abc import Callable

import numpy as np

from actors.env import RESP_FRAME_BASE_DIM, PenaltyEnv
from configs.schema import RunConfig
from learners.estimator import EstimatorData

Progress = Callable[[str], None]


def _stderr(line: str) -> None:
    print(line, file=sys.stderr, flush=True)


def _episode_seeds(seed: int, index: int) -> tuple[int, int]:
    """(env reset seed, aim-draw seed) of episode ``index``: a deterministic mix of the two."""
    a, b = np.random.SeedSequence([int(seed), int(index)]).generate_state(2)
    return int(a), int(b)


def collect_estimator_data(run_cfg: RunConfig, seed: int, episodes: int | None = None, *,
                           env: PenaltyEnv | None = None, progress: Progress | None = _stderr) -> EstimatorData:
    """Run nominal initiator episodes and return (history, realized side, episode id, the ball's lateral
    goal-plane crossing point) samples.

    Args:
        run_cfg: the run config (``env`` builds the game; ``learner.estimator_episodes``,
            ``estimator_revision_prob`` and ``estimator_samples`` shape the collection;
            ``logging.progress_every_s`` paces the progress lines).
        seed: master seed of the collection.
        episodes: number of episodes (default ``run_cfg.learner.estimator_episodes``).
        env: an env to use instead of a fresh ``PenaltyEnv(run_cfg.env)`` (tests, reuse); if it carries an
            estimator, its ŷ columns are cut off.
        progress: called with a progress line every ``progress_every_s`` and at the end; ``None`` is silent.

    Raises:
        ValueError: ``episodes < 1``, or no episode gave a usable sample (e.g. a shooter skill that never
            kicks the ball into an aim region).
    """
    lc = run_cfg.learner
    n = lc.estimator_episodes if episodes is None else int(episodes)
    if n < 1:
        raise ValueError(f"estimator data needs at least 1 episode, got {n}")
    env = env if env is not None else PenaltyEnv(run_cfg.env)
    k = run_cfg.env.pitch.num_regions
    histories: list[np.ndarray] = []
    labels: list[int] = []
    groups: list[int] = []
    crossings: list[float] = []
    dropped: Counter[str] = Counter()
    sides: Counter[int] = Counter()
    t0 = last = time.perf_counter()

    def report(done: int) -> None:
        rate = done / max(time.perf_counter() - t0, 1e-9)
        kept = ", ".join(f"side {s}: {sides[s]}" for s in range(k))
        lost = ", ".join(f"{why}: {c}" for why, c in sorted(dropped.items())) or "none"
        progress(f"estimator data: {done}/{n} episodes ({rate:.1f}/s), {len(labels)} histories "
                 f"[{kept}], dropped [{lost}]")

    for e in range(n):
        env_seed, aim_seed = _episode_seeds(seed, e)
        rng = np.random.default_rng(aim_seed)
        region = int(rng.integers(k))
        obs, _ = env.reset(seed=env_seed)
        ep_hist: list[np.ndarray] = []
        while env.agents:
            st = env.state
            if (st.decision > 0 and lc.estimator_revision_prob > 0 and math.isnan(st.t_contact)
                    and rng.random() < lc.estimator_revision_prob):
                region = int(rng.integers(k))
            ep_hist.append(np.array(obs["responder"][:, :RESP_FRAME_BASE_DIM], dtype=np.float32))
            obs, *_ = env.step({"initiator": region, "responder": 0})
        res = env.result()
        if not 0 <= res.side < k:
            dropped[f"{res.outcome}/{'centre' if res.side == -1 else 'outside'}"] += 1
        else:
            times = [rec.t for rec in env.state.log]
            keep = [i for i, t in enumerate(times)
                    if lc.estimator_samples == "all" or t < res.t_contact]
            if not keep:
                dropped["no pre-contact decision"] += 1
            else:
                histories.extend(ep_hist[i] for i in keep)
                labels.extend([res.side] * len(keep))
                groups.extend([e] * len(keep))
                crossings.extend([res.crossing_y] * len(keep))
                sides[res.side] += len(keep)
        now = time.perf_counter()
        if progress is not None and now - last >= run_cfg.logging.progress_every_s and e + 1 < n:
            report(e + 1)
            last = now
    if progress is not None:
        report(n)
    if not labels:
        outcomes = ", ".join(f"{why}: {c}" for why, c in sorted(dropped.items()))
        raise ValueError(f"no usable estimator samples from {n} episodes ({outcomes}); the shooter skill "
                         f"'{run_cfg.env.skills.shooter}' must kick the ball into an aim region")
    return EstimatorData(np.stack(histories), np.array(labels, dtype=np.int64), np.array(groups, dtype=np.int64),
                         np.array(crossings, dtype=np.float64))


__all__ = ["collect_estimator_data"]
