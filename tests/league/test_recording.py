"""Episode recordings: a real (PD-hold, scripted-launch) PenaltyEnv episode round-trips through MCAP."""

import dataclasses
import json
import math

import jsonschema
import numpy as np
import pytest
from mcap.reader import make_reader

from actors import scoring
from actors.env import PenaltyEnv
from configs.loader import load
from configs.schema import RunConfig
from league.recording import (
    RECORD_FIELDS,
    TOPICS,
    RecordingError,
    read_episode_mcap,
    write_episode_mcap,
)


@pytest.fixture(scope="module")
def episode():
    """Three decisions, then a scripted launch into region 1; returns (env config, log, result)."""
    cfg = load(RunConfig, overrides=["env.skills.shooter=hold", "env.skills.keeper=hold"]).env
    env = PenaltyEnv(cfg)
    env.reset(seed=4)
    for a in (0, 1, 1):
        env.step({"initiator": a, "responder": 1 if a == 0 else 0})
    gx, r, speed, y, z = cfg.pitch.goal_distance, cfg.pitch.ball_radius, 8.0, 0.85, 0.3
    dt = gx / speed
    env.launch_ball(np.array([speed, y / dt, (z - r + 0.5 * scoring.GRAVITY * dt * dt) / dt]))
    while env.agents:
        env.step({"initiator": 1, "responder": 0})
    return cfg, tuple(env.state.log), env.result()


def _summary(res):
    return {"outcome": res.outcome, "side": res.side, "seed": res.seed, "initiator_member": 3, "responder_member": 7,
            "t_block": res.t_block}


def test_round_trip_of_a_real_episode(tmp_path, episode):
    cfg, log, res = episode
    assert res.outcome == "goal" and res.side == 1 and len(log) > 5
    path = write_episode_mcap(tmp_path / "recordings" / "ep.mcap", log, _summary(res), pitch=cfg.pitch)
    assert path.is_file() and [p.name for p in path.parent.iterdir()] == ["ep.mcap"]   # no temp file left
    records, summary = read_episode_mcap(path)
    assert len(records) == len(log)
    for got, want in zip(records, log, strict=True):
        assert set(got) == {*RECORD_FIELDS, "qpos"} and got["qpos"] is None      # not kept in training
        for name in RECORD_FIELDS:
            value = getattr(want, name)
            if isinstance(value, np.ndarray):
                assert np.array_equal(np.array(got[name]), value), name     # JSON floats round-trip exactly
            else:
                assert got[name] == value, name
    assert summary["outcome"] == "goal" and summary["side"] == 1 and summary["seed"] == 4
    assert (summary["initiator_member"], summary["responder_member"], summary["decisions"]) == (3, 7, len(log))
    assert summary["t_block"] is None and math.isnan(res.t_block)          # NaN is stored as null
    assert [r["keeper_mode"] for r in records[:3]] == ["cover", "defer", "defer"]


def test_file_is_plain_mcap_with_json_schemas(tmp_path, episode):
    cfg, log, res = episode
    path = write_episode_mcap(tmp_path / "ep.mcap", log, _summary(res), pitch=cfg.pitch)
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        topics = {c.topic: c for c in summary.channels.values()}
        assert set(topics) == set(TOPICS)
        counts = summary.statistics.channel_message_counts
        for topic, ch in topics.items():
            assert ch.message_encoding == "json"
            schema = summary.schemas[ch.schema_id]
            assert schema.encoding == "jsonschema"
            assert counts[ch.id] == (1 if topic == "/episode" else len(log))
        assert summary.statistics.message_start_time == 0
        assert summary.statistics.message_end_time == round(log[-1].t * 1e9)
        assert topics["/scene"] and summary.schemas[topics["/scene"].schema_id].name == "foxglove.SceneUpdate"
        for schema, channel, message in reader.iter_messages():
            jsonschema.validate(json.loads(message.data), json.loads(schema.data))
            if channel.topic == "/decision":
                assert message.log_time == round(json.loads(message.data)["t"] * 1e9)


def test_y_hat_and_dict_records(tmp_path, episode):
    _, log, res = episode
    with_y = [dataclasses.replace(r, y_hat=np.array([0.25, 0.75])) for r in log[:4]]
    path = write_episode_mcap(tmp_path / "a.mcap", with_y, _summary(res))
    records, _ = read_episode_mcap(path)
    assert all(r["y_hat"] == [0.25, 0.75] for r in records)
    again, _ = read_episode_mcap(write_episode_mcap(tmp_path / "b.mcap", records, _summary(res)))
    assert again == records
    write_episode_mcap(tmp_path / "a.mcap", log[:2], _summary(res))           # overwrite in place
    assert len(read_episode_mcap(tmp_path / "a.mcap")[0]) == 2


def test_bad_input_and_bad_files(tmp_path, episode):
    _, log, res = episode
    with pytest.raises(RecordingError, match="side"):
        write_episode_mcap(tmp_path / "x.mcap", log, {"outcome": "goal"})
    with pytest.raises(RecordingError, match="at least one"):
        write_episode_mcap(tmp_path / "x.mcap", [], _summary(res))
    with pytest.raises(RecordingError, match="must not decrease"):
        write_episode_mcap(tmp_path / "x.mcap", list(reversed(log)), _summary(res))
    assert not (tmp_path / "x.mcap").exists()
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(b"not an mcap file at all")
    with pytest.raises(RecordingError, match="not a readable"):
        read_episode_mcap(bad)
    with pytest.raises(RecordingError, match="not found"):
        read_episode_mcap(tmp_path / "missing.mcap")


def test_qpos_recordings_restore_the_world_they_were_taken_from(tmp_path):
    """With ``env.record_qpos`` the file carries ``/sim/qpos``; setting it back into a fresh model and running
    forward kinematics puts the ball and both robots where the decision records say they were."""
    import mujoco

    cfg = load(RunConfig, overrides=["env.skills.shooter=hold", "env.skills.keeper=hold"]).env
    env = PenaltyEnv(cfg)
    env.record_qpos = True
    env.reset(seed=2)
    for a in (0, 1, 1, 0, 1):
        env.step({"initiator": a, "responder": 1 + a})
    log = env.state.log
    path = write_episode_mcap(tmp_path / "q.mcap", log, {"outcome": "timeout", "side": -1})
    with open(path, "rb") as f:
        assert "/sim/qpos" in {c.topic for c in make_reader(f).get_summary().channels.values()}
    records, _ = read_episode_mcap(path)
    fresh = PenaltyEnv(cfg)
    sc = fresh.scene
    moved = 0.0
    for rec, want in zip(records, log, strict=True):
        fresh.data.qpos[:] = rec["qpos"]
        mujoco.mj_kinematics(fresh.model, fresh.data)
        assert np.allclose(fresh.data.qpos[sc.go2.qpos_adr[:3]], want.go2_base)
        assert np.allclose(fresh.data.geom_xpos[fresh._kick_foot], want.kick_foot, atol=1e-9)
        moved = max(moved, float(np.abs(np.array(rec["qpos"]) - np.array(records[0]["qpos"])).max()))
    assert moved > 1e-3                                           # the decisions are different states
    partial = [dataclasses.replace(r, qpos=None) if i == 2 else r for i, r in enumerate(log)]
    path2 = write_episode_mcap(tmp_path / "p.mcap", partial, {"outcome": "timeout", "side": -1})
    assert all(r["qpos"] is None for r in read_episode_mcap(path2)[0])   # all or nothing
