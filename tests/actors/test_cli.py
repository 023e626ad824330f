"""The foundation CLIs as a user runs them."""

import json
import subprocess
import sys

HOLD = ["env.skills.shooter=hold", "env.skills.keeper=hold", "env.timing.max_episode_s=0.5"]


def _run(*args, timeout=120):
    return subprocess.run([sys.executable, "-m", *args], capture_output=True, text=True, timeout=timeout)


def test_episode_json_is_deterministic_apart_from_wall_time():
    a = _run("actors.episode", "--seed", "4", "--beta", "0.9", "--json", *HOLD)
    b = _run("actors.episode", "--seed", "4", "--beta", "0.9", "--json", *HOLD)
    assert a.returncode == 0 and b.returncode == 0, a.stderr
    ja, jb = json.loads(a.stdout), json.loads(b.stdout)
    for key in ("seed", "beta", "outcome", "side", "ball_speed", "t_contact", "t_cross", "sim_steps", "wall_s"):
        assert key in ja
    assert ja["beta"] == 0.9 and ja["seed"] == 4
    ja.pop("wall_s"), jb.pop("wall_s")
    assert ja == jb


def test_episode_rejects_bad_region():
    p = _run("actors.episode", "--region", "7", "--json", *HOLD)
    assert p.returncode == 2 and "--region" in p.stderr


def test_episode_and_view_bad_arguments_are_one_error_line_not_the_usage(usage_error):
    from actors import episode, view

    assert "--seed" in usage_error(episode.main, ["--seed", "four"], "python -m actors.episode")
    assert "--keeper" in usage_error(episode.main, ["--keeper"], "python -m actors.episode")
    assert "--seed" in usage_error(view.main, ["--seed", "four"], "python -m actors.view")


def test_models_json():
    p = _run("swbc.models", "--json")
    assert p.returncode == 0, p.stderr
    data = json.loads(p.stdout)
    assert data["g1"]["nq"] == 36 and data["g1"]["nv"] == 35 and data["g1"]["nu"] == 29
    assert data["go2"]["nq"] == 19 and data["go2"]["nu"] == 12
    assert abs(data["g1"]["mass"] - 33.341) < 0.02 * 33.341
    acts = {a["name"]: a["torque_limit"] for a in data["g1"]["actuators"]}
    assert acts["left_knee_joint"] == 139.0 and len(data["g1"]["joints"]) == 29


def test_view_without_display_says_so(monkeypatch):
    env = {k: v for k, v in __import__("os").environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    p = subprocess.run([sys.executable, "-m", "actors.view", *HOLD], capture_output=True, text=True,
                       timeout=60, env=env)
    assert p.returncode != 0 and "no display" in p.stderr and "--record" in p.stderr


def test_view_records_a_png_strip(tmp_path):
    out = tmp_path / "strip.png"
    p = _run("actors.view", "--record", str(out), *HOLD)
    assert p.returncode == 0, p.stderr
    data = out.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 10_000
