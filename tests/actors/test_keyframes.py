"""Keyframe strips: which realized episodes qualify, which decisions are shown, and a strip rendered from
nothing but an MCAP recording (its /sim/qpos) puts each decision's world on screen."""

from types import SimpleNamespace

import numpy as np
import pytest

from actors.env import PenaltyEnv
from actors.keyframes import main, pick_decisions, qualifies, strip_from_mcap
from configs.loader import load
from configs.schema import RunConfig
from league.recording import RecordingError, write_episode_mcap


def _rec(**kw):
    base = dict(outcome="goal", revisions=1, read=0, region=0, side=1, committed_before_contact=True)
    return SimpleNamespace(**{**base, **kw})


def test_a_late_revision_is_a_goal_past_a_keeper_who_followed_the_first_aim():
    assert qualifies("late_revision", _rec())
    assert not qualifies("late_revision", _rec(revisions=0))                  # no revision: not this clip
    assert not qualifies("late_revision", _rec(read=1))                       # keeper read the final side
    assert not qualifies("late_revision", _rec(outcome="save"))
    assert not qualifies("late_revision", _rec(committed_before_contact=False))


def test_an_anticipatory_save_commits_before_contact_to_the_side_the_ball_takes():
    assert qualifies("anticipatory_save", _rec(outcome="save", read=1, side=1))
    assert not qualifies("anticipatory_save", _rec(outcome="save", read=1, side=1, committed_before_contact=False))
    assert not qualifies("anticipatory_save", _rec(outcome="goal", read=1, side=1))
    with pytest.raises(ValueError, match="unknown sequence"):
        qualifies("dance", _rec())


def test_decisions_run_from_before_contact_to_the_end():
    times = np.arange(0.0, 5.0, 0.1)
    idx = pick_decisions(times, t_contact=4.0, n=6)
    assert times[idx[0]] == pytest.approx(3.1) and idx[-1] == len(times) - 1
    assert idx == sorted(set(idx)) and len(idx) == 6
    assert pick_decisions(times, float("nan"), 3)[0] == 0                      # no contact: from the start


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    cfg = load(RunConfig, overrides=["env.skills.shooter=hold", "env.skills.keeper=hold"]).env
    env = PenaltyEnv(cfg)
    env.record_qpos = True
    env.reset(seed=1)
    for _ in range(6):
        env.step({"initiator": 0, "responder": 0})
    log = list(env.state.log)
    d = tmp_path_factory.mktemp("kf")
    return cfg, log, d


def test_a_strip_is_rendered_from_the_recording_alone(recorded):
    """Two recordings of one episode that differ only in the recorded ball position (qpos) give strips that
    differ in the picture (not only in the captions, which are the same)."""
    cfg, log, d = recorded
    ball_y = PenaltyEnv(cfg).scene.ball_qpos + 1
    moved = []
    for i, rec in enumerate(log):
        q = rec.qpos.copy()
        q[ball_y] = 0.3 * i
        moved.append(type(rec)(**{**rec.__dict__, "qpos": q}))
    summary = {"outcome": "timeout", "side": -1, "t_contact": 0.3}
    plain = strip_from_mcap(write_episode_mcap(d / "plain.mcap", log, summary), cfg, n=3, width=120, height=90)
    shifted = strip_from_mcap(write_episode_mcap(d / "moved.mcap", moved, summary), cfg, n=3, width=120, height=90)
    assert plain.shape == shifted.shape and plain.shape[1] == 3 * 120 and plain.shape[2] == 3
    top = slice(22 + 16, 22 + 90)                         # the kick row below its labels
    first = slice(0, 120)
    assert np.array_equal(plain[top, first], shifted[top, first])      # decision 0: the ball is where it was
    assert np.abs(plain[top].astype(int) - shifted[top].astype(int)).sum() > 0


def test_a_recording_without_qpos_or_for_another_world_is_refused(recorded, tmp_path):
    cfg, log, _ = recorded
    bare = [type(r)(**{**r.__dict__, "qpos": None}) for r in log]
    path = write_episode_mcap(tmp_path / "bare.mcap", bare, {"outcome": "timeout", "side": -1})
    with pytest.raises(RecordingError, match="no /sim/qpos"):
        strip_from_mcap(path, cfg)
    short = [type(r)(**{**r.__dict__, "qpos": r.qpos[:-1]}) for r in log]
    path = write_episode_mcap(tmp_path / "short.mcap", short, {"outcome": "timeout", "side": -1})
    with pytest.raises(RecordingError, match="this config's world"):
        strip_from_mcap(path, cfg)


def test_the_cli_refuses_to_overwrite_and_bad_counts(tmp_path, capsys):
    (tmp_path / "late_revision.png").write_bytes(b"keep me")
    assert main(["--out", str(tmp_path)]) == 2
    assert "exists" in capsys.readouterr().err and (tmp_path / "late_revision.png").read_bytes() == b"keep me"
    assert main(["--out", str(tmp_path / "new"), "--seeds", "0"]) == 2


def test_a_bad_argument_is_one_error_line_not_the_usage(tmp_path, usage_error):
    out = tmp_path / "strips"
    assert "--seeds" in usage_error(main, ["--out", str(out), "--seeds", "many"], "python -m actors.keyframes")
    assert "--out" in usage_error(main, [], "python -m actors.keyframes")
    assert not out.exists()
