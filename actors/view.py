"""Watch an episode: MuJoCo's interactive viewer where a display exists, offscreen recording otherwise.

    python -m actors.view [--seed S] [--config FILE] [--record FILE.mp4|FILE.png] [key=value ...]

``--record x.mp4`` writes a video at 50 fps; ``--record x.png`` writes a keyframe strip (8 frames).
"""

from __future__ import annotations

import os
import sys
import time
from pathlib import Path

import numpy as np

from common.cli import OneLineParser
from configs.loader import exit_on_config_error, load
from configs.schema import RunConfig


def render_episode(env, seed: int, width: int = 480, height: int = 320, every: int = 1,
                   camera: str | None = None) -> list[np.ndarray]:
    """Run one episode (shooter aims at the last region, keeper defers) and return RGB frames per control tick."""
    import mujoco

    renderer = mujoco.Renderer(env.model, height, width)
    cam = mujoco.MjvCamera()
    cam.lookat[:] = [env.cfg.pitch.goal_distance * 0.5, 0.0, 0.3]
    cam.distance, cam.azimuth, cam.elevation = 9.0, 118.0, -20.0
    frames: list[np.ndarray] = []
    env.reset(seed=seed)
    tick = [0]
    original = env._control_tick

    def tick_and_render() -> None:
        original()
        if tick[0] % every == 0:
            renderer.update_scene(env.data, camera=cam if camera is None else camera)
            frames.append(renderer.render().copy())
        tick[0] += 1

    env._control_tick = tick_and_render
    try:
        while env.agents:
            env.step({"initiator": env.cfg.pitch.num_regions - 1, "responder": 0})
    finally:
        env._control_tick = original
        renderer.close()
    return frames


def kick_and_save(env, seed: int, width: int = 360, height: int = 300, n: int = 6) -> np.ndarray:
    """Two rows of keyframes: the G1's kick (camera at the ball) and the Go2's save (camera at the keeper).

    The shooter aims at the last region; the keeper defers until the ball is launched, then covers that
    region, so the save row shows a dive committed at kick time.
    """
    import mujoco

    renderer = mujoco.Renderer(env.model, height, width)
    kick_cam, save_cam = mujoco.MjvCamera(), mujoco.MjvCamera()
    kick_cam.lookat[:] = [-0.25, 0.15, 0.45]
    kick_cam.distance, kick_cam.azimuth, kick_cam.elevation = 2.6, 60.0, -12.0
    gx = env.cfg.pitch.goal_distance
    save_cam.lookat[:] = [gx - 0.3, 0.4, 0.25]
    save_cam.distance, save_cam.azimuth, save_cam.elevation = 3.4, 20.0, -18.0
    k = env.cfg.pitch.num_regions
    env.reset(seed=seed)
    frames: list[tuple[float, np.ndarray, np.ndarray]] = []
    original = env._control_tick

    def tick() -> None:
        original()
        renderer.update_scene(env.data, camera=kick_cam)
        a = renderer.render().copy()
        renderer.update_scene(env.data, camera=save_cam)
        frames.append((float(env.data.time), a, renderer.render().copy()))

    env._control_tick = tick
    try:
        while env.agents:
            keeper = k if env.state.launched else 0
            env.step({"initiator": k - 1, "responder": keeper})
    finally:
        env._control_tick = original
        renderer.close()
    res = env.result()
    times = np.array([f[0] for f in frames])
    t_c = res.t_contact if np.isfinite(res.t_contact) else times[len(times) // 2]
    t_end = times[-1]
    kick_t = np.linspace(t_c - 0.6, t_c + 0.15, n)
    save_t = np.linspace(t_c + 0.1, t_end, n)
    row1 = [frames[int(np.argmin(abs(times - t)))][1] for t in kick_t]
    row2 = [frames[int(np.argmin(abs(times - t)))][2] for t in save_t]
    return np.concatenate([np.concatenate(row1, axis=1), np.concatenate(row2, axis=1)], axis=0)


def revision_rows(env, seed: int, leads: tuple[float, ...] = (0.4, 0.08), width: int = 300, height: int = 250,
                  n: int = 6) -> tuple[np.ndarray, list[str]]:
    """One row of keyframes per lead: the shooter aims at the first region, then switches to the last one
    ``lead`` s before its contact (branching from the nominal run's snapshot, as ``actors.check`` does).
    The camera looks over the shooter's shoulder at the goal, so the ball's path shows where the revision
    got it. Returns the stacked rows and a caption per row (lead and where the ball crossed)."""
    import mujoco

    from actors.check_shooter import _run
    from swbc.core import ShooterCommand

    centers = env.cfg.pitch.region_centers
    cam = mujoco.MjvCamera()
    cam.lookat[:] = [3.0, 0.0, 0.2]
    cam.distance, cam.azimuth, cam.elevation = 6.5, 0.0, -24.0
    renderer = mujoco.Renderer(env.model, height, width)
    rows, captions = [], []
    try:
        for lead in leads:
            res, snaps, _ = _run(env, seed, centers[0], snapshot_after=0.0)
            tick = int(round((res.t_contact - lead) * env.cfg.timing.control_hz))
            env.restore(snaps[tick])
            frames: list[tuple[float, np.ndarray]] = []
            original = env._control_tick

            def record(original=original, frames=frames) -> None:
                original()
                renderer.update_scene(env.data, camera=cam)
                frames.append((float(env.data.time), renderer.render().copy()))

            env._control_tick = record
            try:
                while env.agents:
                    env.step_commands(ShooterCommand(centers[-1]))
            finally:
                env._control_tick = original
            out = env.result()
            times = np.array([f[0] for f in frames])
            ts = np.linspace(res.t_contact - lead, min(times[-1], res.t_contact + 0.8), n)
            rows.append(np.concatenate([frames[int(np.argmin(abs(times - t)))][1] for t in ts], axis=1))
            captions.append(f"switch {lead:.2f} s before contact: crossed at y = {out.crossing_y:+.2f} m "
                            f"({'new' if out.side == len(centers) - 1 else 'old' if out.side == 0 else 'neither'} region)")
    finally:
        renderer.close()
    return np.concatenate(rows, axis=0), captions


def captioned(blocks: list[np.ndarray], captions: list[str], rows_per_block: list[int] | None = None,
              bar: int = 22) -> np.ndarray:
    """Stack image blocks (each split into ``rows_per_block`` equal rows) with a caption bar above the first
    row of each caption: captions run over the rows of all blocks in order."""
    from PIL import Image, ImageDraw

    rows = []
    for block, k in zip(blocks, rows_per_block or [1] * len(blocks), strict=False):
        h = block.shape[0] // max(k, 1)
        rows += [block[i * h:(i + 1) * h] for i in range(max(k, 1))]
    width = max(r.shape[1] for r in rows)
    out = []
    for i, row in enumerate(rows):
        if i < len(captions) and captions[i]:
            img = Image.new("RGB", (width, bar), (20, 20, 24))
            ImageDraw.Draw(img).text((6, 5), captions[i], fill=(235, 235, 235))
            out.append(np.asarray(img))
        out.append(np.pad(row, ((0, 0), (0, width - row.shape[1]), (0, 0))))
    return np.concatenate(out, axis=0)


def keyframe_strip(frames: list[np.ndarray], n: int = 8, rows: int = 2) -> np.ndarray:
    """``n`` evenly spaced frames tiled in ``rows`` rows (left to right, top to bottom)."""
    idx = np.linspace(0, len(frames) - 1, n).round().astype(int)
    per_row = -(-n // rows)
    tiles = [frames[i] for i in idx] + [np.zeros_like(frames[0])] * (rows * per_row - n)
    return np.concatenate([np.concatenate(tiles[r * per_row:(r + 1) * per_row], axis=1) for r in range(rows)],
                          axis=0)


def main(argv: list[str] | None = None) -> int:
    ap = OneLineParser(prog="python -m actors.view", description=__doc__.splitlines()[0])
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--config", default=None)
    ap.add_argument("--record", default=None, help="FILE.mp4 or FILE.png: render offscreen instead")
    ap.add_argument("--keyframes", default=None, help="FILE.png: kick and save keyframes (offscreen)")
    ap.add_argument("overrides", nargs="*")
    args = ap.parse_args(argv)
    with exit_on_config_error():
        cfg = load(RunConfig, args.config, args.overrides)
    if args.keyframes is not None:
        os.environ.setdefault("MUJOCO_GL", "egl")
        from PIL import Image

        from actors.check_shooter import _cfg as check_cfg
        from actors.env import PenaltyEnv

        env = PenaltyEnv(cfg.env)
        out = Path(args.keyframes)
        out.parent.mkdir(parents=True, exist_ok=True)
        top = kick_and_save(env, args.seed)
        outcome = env.result().outcome
        revisions, captions = revision_rows(PenaltyEnv(check_cfg(cfg.env)), args.seed, width=top.shape[1] // 6,
                                            height=top.shape[0] // 2)
        Image.fromarray(captioned([top, revisions], [f"kick (top) and save (outcome: {outcome})", "", *captions],
                                  [2, len(captions)])).save(out)
        print(f"wrote {out} (outcome {outcome}; {'; '.join(captions)})")
        return 0
    if args.record is not None:
        out = Path(args.record)
        if out.suffix not in (".mp4", ".png"):
            print(f"error: --record must end in .mp4 or .png, got {out.name}", file=sys.stderr)
            return 2
        os.environ.setdefault("MUJOCO_GL", "egl")
        from actors.env import PenaltyEnv

        env = PenaltyEnv(cfg.env)
        frames = render_episode(env, args.seed)
        out.parent.mkdir(parents=True, exist_ok=True)
        if out.suffix == ".png":
            from PIL import Image

            Image.fromarray(keyframe_strip(frames)).save(out)
        else:
            import imageio.v2 as imageio

            imageio.mimwrite(out, frames, fps=int(cfg.env.timing.control_hz))
        print(f"wrote {out} ({len(frames)} frames, outcome {env.result().outcome})")
        return 0
    if not os.environ.get("DISPLAY") and not os.environ.get("WAYLAND_DISPLAY"):
        print("error: no display found (DISPLAY is unset); use --record FILE.mp4 or --record FILE.png "
              "to render offscreen", file=sys.stderr)
        return 1
    import mujoco.viewer

    from actors.env import PenaltyEnv

    env = PenaltyEnv(cfg.env)
    env.reset(seed=args.seed)
    with mujoco.viewer.launch_passive(env.model, env.data) as viewer:
        while viewer.is_running() and env.agents:
            t0 = time.perf_counter()
            env.step({"initiator": cfg.env.pitch.num_regions - 1, "responder": 0})
            viewer.sync()
            time.sleep(max(0.0, 1.0 / cfg.env.timing.decision_hz - (time.perf_counter() - t0)))
        while viewer.is_running():
            time.sleep(0.05)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
