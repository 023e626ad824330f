"""Physics throughput: raw mj_step on the compiled scene vs physics steps inside PenaltyEnv.

    python benchmarks/env_throughput.py [--episodes N] [--repeats R] [--skills reference|hold] [--parts]

Prints one JSON object. Both are measured in this process, interleaved, on the same model:
``raw_steps_per_s`` (a bare ``mujoco.mj_step`` loop replaying the same episode: its start state and the
controls the S-WBCs wrote at every tick, so both do the same physical work),
``env_steps_per_s`` (physics steps per wall second inside ``PenaltyEnv.step`` with both S-WBCs running),
and ``ratio`` = env / raw (goal ≥ 0.9, issue 13). ``--parts`` adds ``parts``: microseconds per control tick
and shares of the step's wall time for the shooter's and the keeper's skills (the shooter's QP solve on its own
too), the env's bookkeeping (motor metrics, contact and crossing checks, frames) and the rest, physics and the
tick loop, all from the same fresh episodes.
"""

from __future__ import annotations

import json
import time

import mujoco
import numpy as np

from actors.env import PenaltyEnv
from common.cli import OneLineParser
from configs.loader import load
from configs.schema import RunConfig


def record_controls(env: PenaltyEnv, seed: int) -> tuple[np.ndarray, list[np.ndarray], list[np.ndarray]]:
    """Run one env episode and record its start state and the ctrl / applied wrenches of every control tick."""
    env.reset(seed=seed)
    m = env.model
    spec = mujoco.mjtState.mjSTATE_INTEGRATION
    start = np.empty(mujoco.mj_stateSize(m, spec))
    mujoco.mj_getState(m, env.data, start, spec)
    ctrls, wrenches = [], []
    original = env._control_tick

    def tick() -> None:
        original()
        ctrls.append(env.data.ctrl.copy())
        wrenches.append(env.data.xfrc_applied.copy())

    env._control_tick = tick
    try:
        while env.agents:
            env.step({"initiator": seed % env.cfg.pitch.num_regions, "responder": 0})
    finally:
        env._control_tick = original
    return start, ctrls, wrenches


def raw_rate(env: PenaltyEnv, start: np.ndarray, ctrls: list[np.ndarray], wrenches: list[np.ndarray]) -> float:
    """Bare mj_step over the same trajectory: same start state, same ctrl per tick, no controllers."""
    m = env.model
    d = mujoco.MjData(m)
    mujoco.mj_setState(m, d, start, mujoco.mjtState.mjSTATE_INTEGRATION)
    sub = env.cfg.timing.substeps
    t0 = time.perf_counter()
    for c, w in zip(ctrls, wrenches, strict=True):
        d.ctrl[:] = c
        d.xfrc_applied[:] = w
        mujoco.mj_step(m, d, nstep=sub)
    return len(ctrls) * sub / (time.perf_counter() - t0)


def env_rate(env: PenaltyEnv, seed: int) -> tuple[float, int]:
    env.reset(seed=seed)
    t0 = time.perf_counter()
    while env.agents:
        env.step({"initiator": seed % env.cfg.pitch.num_regions, "responder": 0})
    wall = time.perf_counter() - t0
    return env.state.sim_steps / wall, env.state.sim_steps


#: What ``--parts`` times inside a step: the skills (the shooter's QP solve on its own too) and the env's own
#: bookkeeping; the rest of the step is physics (mj_step1/mj_step2/mj_step) and the tick loop.
BOOKKEEPING = ("_motor_metrics", "_fine_window", "_contact_events", "_check_crossing", "_check_falls",
               "_append_frames", "_observations", "_record")


def parts(env: PenaltyEnv, seeds: list[int]) -> dict[str, object]:
    """Microseconds per control tick of each part of ``PenaltyEnv.step`` over episodes with ``seeds``, and each
    part's share of the step's wall time (all from the same episodes: ratios side by side)."""
    spent: dict[str, float] = {}

    def timed(obj, name: str, label: str) -> None:
        inner = getattr(obj, name)

        def wrapper(*args, **kwargs):
            t = time.perf_counter()
            try:
                return inner(*args, **kwargs)
            finally:
                spent[label] = spent.get(label, 0.0) + time.perf_counter() - t
        setattr(obj, name, wrapper)                      # on the instance: the class stays as it is

    timed(env.shooter, "act", "shooter")
    timed(env.keeper, "act", "keeper")
    if hasattr(env.shooter, "qp"):
        timed(env.shooter.qp, "solve", "shooter_qp_solve")
    for name in BOOKKEEPING:
        timed(env, name, "env_bookkeeping")
    wall, ticks = 0.0, 0
    for seed in seeds:
        env.reset(seed=seed)
        t0 = time.perf_counter()
        while env.agents:
            env.step({"initiator": seed % env.cfg.pitch.num_regions, "responder": 0})
        wall += time.perf_counter() - t0
        ticks += env.state.ticks
    for label in ("shooter", "keeper", "shooter_qp_solve", "env_bookkeeping"):
        spent.setdefault(label, 0.0)
    spent["physics_and_loop"] = wall - spent["shooter"] - spent["keeper"] - spent["env_bookkeeping"]
    return {"us_per_tick": {k: round(v / ticks * 1e6, 1) for k, v in spent.items()},
            "share": {k: round(v / wall, 3) for k, v in spent.items()}, "ticks": ticks}


def skills_config(skills: str) -> RunConfig:
    """The default config with both robots on the ``skills`` controllers."""
    return load(RunConfig, overrides=[f"env.skills.shooter={skills}", f"env.skills.keeper={skills}"])


def measure(episodes: int = 3, repeats: int = 3, skills: str = "reference") -> dict[str, object]:
    """Everything this script reports, as a dict (``python -m benchmarks`` calls this)."""
    cfg = skills_config(skills)
    env = PenaltyEnv(cfg.env)
    raws, envs, total = [], [], 0
    for r in range(repeats):
        for e in range(episodes):
            seed = 100 * r + e
            start, ctrls, wrenches = record_controls(env, seed)
            raws.append(raw_rate(env, start, ctrls, wrenches))
            rate, n = env_rate(env, seed)
            envs.append(rate)
            total += n
    raw, inside = float(np.median(raws)), float(np.median(envs))
    sim_time = total * cfg.env.timing.physics_dt
    return {
        "benchmark": "env_throughput", "skills": skills, "nq": env.model.nq, "nv": env.model.nv,
        "raw_steps_per_s": round(raw, 1), "env_steps_per_s": round(inside, 1), "ratio": round(inside / raw, 3),
        "realtime_factor": round(inside * cfg.env.timing.physics_dt, 2), "sim_s": round(sim_time, 2),
        "goal_ratio": 0.9,
    }


def main() -> None:
    ap = OneLineParser(prog="python benchmarks/env_throughput.py")
    ap.add_argument("--episodes", type=int, default=3)
    ap.add_argument("--skills", default="reference", choices=["reference", "hold"])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--parts", action="store_true",
                    help="also time the parts of a step (skills, the shooter's QP, bookkeeping, physics) on fresh "
                         "episodes: microseconds per control tick and shares of the step")
    args = ap.parse_args()
    if args.episodes < 1 or args.repeats < 1:
        ap.error("--episodes and --repeats must be >= 1")
    out = measure(args.episodes, args.repeats, args.skills)
    if args.parts:
        env = PenaltyEnv(skills_config(args.skills).env)
        out["parts"] = parts(env, [1000 + e for e in range(args.episodes * args.repeats)])
    print(json.dumps(out))


if __name__ == "__main__":
    main()
