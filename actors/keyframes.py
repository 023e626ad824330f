"""Keyframe strips cut from recorded MCAP episodes (issue 11 item 6, the paper's qualitative sequences).

    python -m actors.keyframes --out DIR [--config FILE] [--estimator DIR] [--seeds N] [--first-seed S] [--force]

Plays scripted matches on the real physics (:class:`actors.matches.MatchWorker`, the reproduction's workers)
with ``env.record_qpos`` on, until it finds

- **late revision**: the scripted feint (one switch to the other region 0.45 s before its nominal contact)
  against the responder that follows the early read (``early``: commits about 0.5 s before contact): the
  keeper dives to the first aim, the ball goes to the other side — a goal;
- **anticipatory save**: the nominal initiator against the deferring responder D, which commits before the
  foot meets the ball and saves;

writes each as ``DIR/<name>.mcap`` (:func:`league.recording.write_episode_mcap`, with ``/sim/qpos``), then
reads the file back and renders the strip from it alone (``DIR/<name>.png``: a kick camera over a keeper
camera at the same decisions, each frame captioned with its time to contact and the two commands). Any
recording with ``/sim/qpos`` can be cut the same way: :func:`strip_from_mcap`.
"""

from __future__ import annotations

import math
import os
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from common.cli import OneLineParser
from configs.loader import exit_on_config_error, load
from configs.schema import EnvConfig, RunConfig


@dataclass(frozen=True)
class Clip:
    """What one strip shows: which match to play and which realized episode qualifies."""

    name: str
    initiator: str
    responder: str
    caption: str


CLIPS = (
    Clip("late_revision", "feint", "early", "late revision misdirects the keeper"),
    Clip("anticipatory_save", "nominal", "D", "anticipatory save"),
)


def qualifies(name: str, rec: Any) -> bool:
    """Does match record ``rec`` (:class:`actors.matches.MatchRecord`) show what strip ``name`` is about?"""
    if name == "late_revision":      # the keeper followed the first aim, the shooter revised, the ball went in
        return (rec.outcome == "goal" and rec.revisions >= 1 and rec.read == rec.region and rec.side != rec.read
                and rec.committed_before_contact)
    if name == "anticipatory_save":  # committed before the foot met the ball, to the side the ball took
        return rec.outcome == "save" and rec.committed_before_contact and rec.read == rec.side
    raise ValueError(f"unknown sequence {name!r}; choose one of {[s.name for s in CLIPS]}")


def find_and_record(env_cfg: EnvConfig, estimator: str, out: Path, seeds: Sequence[int]) -> dict[str, Path]:
    """Play each sequence's match over ``seeds`` until one qualifies; write its MCAP; return the paths."""
    from actors.matches import MatchJob, MatchWorker
    from league.recording import write_episode_mcap

    worker = MatchWorker(env_cfg, estimator)
    beta = float(env_cfg.launch.beta)
    env = worker.env(beta)
    env.record_qpos = True
    paths: dict[str, Path] = {}
    for seq in CLIPS:
        for i, seed in enumerate(seeds):
            rec = worker.run(MatchJob(seq.name, i, int(seed), seq.initiator, seq.responder, beta))
            if not qualifies(seq.name, rec):
                continue
            res = env.result()
            summary = {"outcome": rec.outcome, "side": rec.side, "seed": int(seed), "initiator": seq.initiator,
                       "responder": seq.responder, "t_contact": rec.t_contact, "t_commit": rec.t_commit,
                       "aim_first": rec.region, "read": rec.read, "revisions": rec.revisions,
                       "crossing_y": float(res.crossing_y), "caption": seq.caption}
            paths[seq.name] = write_episode_mcap(out / f"{seq.name}.mcap", env.state.log, summary,
                                                 pitch=env_cfg.pitch)
            print(f"[keyframes] {seq.name}: seed {seed} ({i + 1} tried) outcome {rec.outcome}, keeper read "
                  f"{rec.read} at {rec.t_contact - rec.t_commit:.2f} s before contact", flush=True)
            break
        else:
            print(f"[keyframes] {seq.name}: none of {len(seeds)} seeds qualifies", file=sys.stderr)
    return paths


def pick_decisions(times: np.ndarray, t_contact: float, n: int, before_s: float = 0.9) -> list[int]:
    """``n`` decision indices spread from ``before_s`` before contact to the last decision."""
    if times.size == 0:
        raise ValueError("a recording with no decisions")
    start = t_contact - before_s if math.isfinite(t_contact) else times[0]
    wanted = np.linspace(max(start, times[0]), times[-1], n)
    idx = sorted({int(np.argmin(np.abs(times - t))) for t in wanted})
    return idx


def strip_from_mcap(path: Path, env_cfg: EnvConfig, n: int = 7, width: int = 300, height: int = 240) -> np.ndarray:
    """Render the decisions of an MCAP recording (it must carry ``/sim/qpos``) as a captioned two-row strip."""
    import mujoco

    from actors.view import captioned
    from league.recording import RecordingError, read_episode_mcap
    from swbc.scene import build_scene

    records, summary = read_episode_mcap(path)
    if any(r.get("qpos") is None for r in records):
        raise RecordingError(f"{path}: no /sim/qpos (record with env.record_qpos = True to re-render)")
    model, _ = build_scene(env_cfg)
    if model.nq != len(records[0]["qpos"]):
        raise RecordingError(f"{path}: qpos has {len(records[0]['qpos'])} values, this config's world {model.nq}")
    data = mujoco.MjData(model)
    times = np.array([r["t"] for r in records])
    t_c = float(summary.get("t_contact") or math.nan)
    idx = pick_decisions(times, t_c, n)
    kick_cam, keep_cam = mujoco.MjvCamera(), mujoco.MjvCamera()
    kick_cam.lookat[:] = [0.6, 0.0, 0.4]
    kick_cam.distance, kick_cam.azimuth, kick_cam.elevation = 3.4, 150.0, -14.0
    gx = env_cfg.pitch.goal_distance
    keep_cam.lookat[:] = [gx - 0.3, 0.0, 0.3]
    keep_cam.distance, keep_cam.azimuth, keep_cam.elevation = 3.6, 180.0, -16.0
    renderer = mujoco.Renderer(model, height, width)
    rows: list[list[np.ndarray]] = [[], []]
    labels = []
    centers = list(env_cfg.pitch.region_centers)
    try:
        for i in idx:
            data.qpos[:] = np.nan_to_num(np.array(records[i]["qpos"], float))
            mujoco.mj_forward(model, data)
            for row, cam in zip(rows, (kick_cam, keep_cam), strict=True):
                renderer.update_scene(data, camera=cam)
                row.append(renderer.render().copy())
            r = records[i]
            aim = int(np.argmin([abs(c - r["shooter_target"]) for c in centers]))
            keeper = "wait" if r["keeper_mode"] == "defer" else \
                f"cover {int(np.argmin([abs(c - r['keeper_target']) for c in centers]))}"
            labels.append(f"t {r['t'] - t_c:+.1f} s   aim {aim}   keeper {keeper}")
    finally:
        renderer.close()
    top = np.concatenate([_label(tile, text) for tile, text in zip(rows[0], labels, strict=True)], axis=1)
    head = (f"{summary.get('caption', path.stem)}: {summary.get('initiator')} vs {summary.get('responder')}, "
            f"seed {summary.get('seed')}, outcome {summary['outcome']} (side {summary['side']}); "
            "top: kick camera, bottom: keeper camera (behind the goal); t = time to first contact")
    return captioned([top, np.concatenate(rows[1], axis=1)], [head, ""])


def _label(tile: np.ndarray, text: str) -> np.ndarray:
    """``tile`` with ``text`` on a dark band at its top."""
    from PIL import Image, ImageDraw

    img = Image.fromarray(tile)
    draw = ImageDraw.Draw(img)
    draw.rectangle((0, 0, tile.shape[1], 16), fill=(20, 20, 24))
    draw.text((4, 2), text, fill=(240, 240, 240))
    return np.asarray(img)


def main(argv: list[str] | None = None) -> int:
    ap = OneLineParser(prog="python -m actors.keyframes", description=__doc__.splitlines()[0])
    ap.add_argument("--out", required=True, help="folder for the .mcap recordings and .png strips")
    ap.add_argument("--config", default="configs/default.yaml")
    ap.add_argument("--estimator", default=None, help="frozen estimator folder (default: the config's)")
    ap.add_argument("--seeds", type=int, default=40, help="seeds to try per sequence (default 40)")
    ap.add_argument("--first-seed", type=int, default=9000)
    ap.add_argument("--force", action="store_true", help="replace strips and recordings already in --out")
    ap.add_argument("overrides", nargs="*")
    args = ap.parse_args(argv)
    out = Path(args.out)
    there = [out / f"{c.name}{ext}" for c in CLIPS for ext in (".mcap", ".png") if (out / f"{c.name}{ext}").exists()]
    if there and not args.force:
        print(f"error: {there[0]} exists (use --force to replace the strips in {out})", file=sys.stderr)
        return 2
    if args.seeds < 1:
        print(f"error: --seeds must be >= 1, got {args.seeds}", file=sys.stderr)
        return 2
    with exit_on_config_error():
        cfg = load(RunConfig, args.config, args.overrides)
    estimator = args.estimator or cfg.env.estimator
    if not estimator or not (Path(estimator) / "estimator.json").is_file():
        print(f"error: no frozen estimator at {estimator!r} (train one: python -m learners.estimator "
              f"--config {args.config} --out {estimator or 'DIR'})", file=sys.stderr)
        return 2
    os.environ.setdefault("MUJOCO_GL", "egl")
    from PIL import Image

    out.mkdir(parents=True, exist_ok=True)
    paths = find_and_record(cfg.env, estimator, out, range(args.first_seed, args.first_seed + args.seeds))
    for name, path in paths.items():
        png = out / f"{name}.png"
        Image.fromarray(strip_from_mcap(path, cfg.env)).save(png)
        print(f"wrote {png} (from {path})")
    return 0 if len(paths) == len(CLIPS) else 1


if __name__ == "__main__":
    sys.exit(main())
