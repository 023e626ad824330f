"""LocalPolicyPool: snapshots copy, loads verify, sampling is seeded, the archive and payoffs persist."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from league.pool import (
    LocalPolicyPool,
    MemberInfo,
    PolicyPool,
    PoolError,
    copy_weights,
    weights_hash,
)


def _weights(seed: int = 0) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(seed)
    return {"pi.w": rng.normal(size=(4, 3)).astype(np.float32), "pi.b": np.zeros(3, dtype=np.float32),
            "steps": np.array(7, dtype=np.int64)}


def _add(pool: PolicyPool, role: str, weights: dict[str, np.ndarray], parent: int | None = None) -> MemberInfo:
    return pool.add(role, weights, parent_id=parent, learner_iteration=3, weights_version=11,  # type: ignore[arg-type]
                    obs_shape=(8, 12), action_shape=(2,))


def test_add_writes_files_and_metadata(tmp_path: Path) -> None:
    pool = LocalPolicyPool(tmp_path / "pool")
    w = _weights()
    info = _add(pool, "initiator", w)
    assert (info.member_id, info.role, info.key) == (0, "initiator", "initiator-0000")
    assert (tmp_path / "pool" / "initiator-0000.safetensors").is_file()
    meta = json.loads((tmp_path / "pool" / "initiator-0000.json").read_text())
    assert meta["content_hash"] == weights_hash(w) == info.content_hash
    assert meta["obs_shape"] == [8, 12] and meta["action_shape"] == [2]
    assert meta["learner_iteration"] == 3 and meta["weights_version"] == 11 and meta["parent_id"] is None
    child = _add(pool, "initiator", _weights(1), parent=0)
    assert child.member_id == 1 and child.parent_id == 0
    assert pool.members("initiator") == (info, child)
    assert pool.members("responder") == ()


def test_snapshot_never_aliases_the_source(tmp_path: Path) -> None:
    pool = LocalPolicyPool(tmp_path)
    w = _weights()
    expected = {k: v.copy() for k, v in w.items()}
    _add(pool, "responder", w)
    w["pi.w"][:] = 123.0  # the learner keeps training in place
    w["pi.b"] += 1.0
    got = pool.get("responder", 0)
    for k, v in expected.items():
        np.testing.assert_array_equal(got.weights[k], v)
        assert got.weights[k].dtype == v.dtype and got.weights[k].shape == v.shape
    # nor does a loaded member alias anything the pool keeps
    got.weights["pi.w"][:] = -1.0
    np.testing.assert_array_equal(pool.get("responder", 0).weights["pi.w"], expected["pi.w"])


def test_copy_weights_is_deep_and_canonical() -> None:
    src = {"a": np.arange(6, dtype=">f8").reshape(2, 3).T}  # big-endian, non-contiguous view
    out = copy_weights(src)
    assert not np.shares_memory(out["a"], src["a"])
    assert out["a"].flags.c_contiguous and out["a"].dtype.isnative
    np.testing.assert_array_equal(out["a"], src["a"])
    assert weights_hash(out) == weights_hash(copy_weights(out))
    with pytest.raises(ValueError):
        copy_weights({})
    with pytest.raises(ValueError):
        copy_weights({"s": np.array(["x"])})


def test_hash_depends_on_names_shapes_and_bytes() -> None:
    w = {"a": np.arange(4, dtype=np.float32)}
    assert weights_hash(w) != weights_hash({"b": w["a"]})
    assert weights_hash(w) != weights_hash({"a": w["a"].reshape(2, 2)})
    assert weights_hash(w) != weights_hash({"a": w["a"] + 1})
    assert weights_hash({"a": w["a"], "b": w["a"]}) == weights_hash({"b": w["a"], "a": w["a"]})


def test_corrupt_or_missing_member_raises_clear_error(tmp_path: Path) -> None:
    pool = LocalPolicyPool(tmp_path)
    _add(pool, "initiator", _weights())
    _add(pool, "initiator", _weights(1))
    path = pool.weights_path("initiator", 0)
    # Same length, one tensor byte flipped near the end: the file still parses, the hash catches it.
    data = bytearray(path.read_bytes())
    data[-1] ^= 0xFF
    path.write_bytes(bytes(data))
    with pytest.raises(PoolError, match=r"initiator-0000.*content hash"):
        pool.get("initiator", 0)
    path.write_bytes(b"not a safetensors file")
    with pytest.raises(PoolError, match=r"initiator-0000.*corrupt"):
        pool.get("initiator", 0)
    pool.weights_path("initiator", 1).unlink()
    with pytest.raises(PoolError, match=r"initiator-0001.*missing"):
        pool.get("initiator", 1)
    with pytest.raises(PoolError, match="no initiator member 5"):
        pool.get("initiator", 5)


def test_corrupt_metadata_is_reported_on_open(tmp_path: Path) -> None:
    pool = LocalPolicyPool(tmp_path)
    _add(pool, "responder", _weights())
    pool.info_path("responder", 0).write_text("{ not json")
    with pytest.raises(PoolError, match="responder-0000.json"):
        LocalPolicyPool(tmp_path)


def test_sampling_follows_the_mixture_and_is_seeded(tmp_path: Path) -> None:
    pool = LocalPolicyPool(tmp_path)
    for k in range(3):
        _add(pool, "responder", _weights(k))
    mix = np.array([0.2, 0.0, 0.8])
    a = [pool.sample("responder", mix, np.random.default_rng(7)) for _ in range(5)]
    b = [pool.sample("responder", mix, np.random.default_rng(7)) for _ in range(5)]
    assert a == b
    rng = np.random.default_rng(0)
    draws = np.array([pool.sample("responder", mix, rng) for _ in range(2000)])
    assert not np.any(draws == 1)
    assert abs(np.mean(draws == 2) - 0.8) < 0.04
    with pytest.raises(ValueError, match="shape"):
        pool.sample("responder", np.array([0.5, 0.5]), rng)
    with pytest.raises(ValueError, match="sum to 1"):
        pool.sample("responder", np.array([0.5, 0.5, 0.5]), rng)


def test_payoffs_grow_with_members_and_persist(tmp_path: Path) -> None:
    pool = LocalPolicyPool(tmp_path)
    _add(pool, "initiator", _weights())
    _add(pool, "responder", _weights())
    _add(pool, "responder", _weights(1))
    assert pool.payoffs.missing_cells() == [(0, 0), (0, 1)]
    pool.record_match(0, 1, saved=6, n=8)
    pool.payoffs.record(0, 0, saved=1, n=1)  # a copy: does not touch the pool
    assert pool.payoffs.missing_cells() == [(0, 0)]
    reopened = LocalPolicyPool(tmp_path)
    assert reopened.payoffs == pool.payoffs
    assert reopened.members("responder") == pool.members("responder")


def test_reopen_grows_a_payoff_file_written_before_the_last_member(tmp_path: Path) -> None:
    pool = LocalPolicyPool(tmp_path)
    _add(pool, "initiator", _weights())
    _add(pool, "responder", _weights())
    pool.record_match(0, 0, saved=1, n=2)
    stale = (tmp_path / "payoffs.json").read_bytes()
    _add(pool, "initiator", _weights(1))
    (tmp_path / "payoffs.json").write_bytes(stale)  # as if the run died between the member and payoff writes
    reopened = LocalPolicyPool(tmp_path)
    assert reopened.payoffs.shape == (2, 1)
    assert reopened.payoffs.missing_cells() == [(1, 0)]


def test_archive_is_frozen_and_persisted(tmp_path: Path) -> None:
    pool = LocalPolicyPool(tmp_path)
    for k in range(2):
        _add(pool, "initiator", _weights(k))
        _add(pool, "responder", _weights(k))
    first = pool.archive_member("initiator", 0, iteration=0)
    pool.archive_member("responder", 0, iteration=0)
    pool.archive_member("initiator", 1, iteration=10)
    assert pool.archive_member("initiator", 0, iteration=20) == first  # already frozen: unchanged
    assert pool.archive("initiator") == (0, 1)
    assert pool.archive("responder") == (0,)
    blob = json.loads((tmp_path / "archive.json").read_text())
    assert [e["iteration"] for e in blob["entries"]] == [0, 0, 10]
    assert LocalPolicyPool(tmp_path).archive_entries() == pool.archive_entries()
    with pytest.raises(KeyError):
        pool.archive_member("responder", 9, iteration=1)


def test_member_info_round_trip_and_validation() -> None:
    info = MemberInfo(member_id=2, role="responder", parent_id=1, learner_iteration=5, weights_version=9,
                      content_hash="a" * 64, created_time=1.5, obs_shape=(3,), action_shape=(1, 2))
    assert MemberInfo.from_dict(json.loads(json.dumps(info.to_dict()))) == info
    with pytest.raises(ValueError):
        MemberInfo(member_id=0, role="responder", parent_id=0, learner_iteration=0, weights_version=0,
                   content_hash="a" * 64, created_time=0.0, obs_shape=(), action_shape=())


def test_members_record_their_action_head_and_old_pools_still_load(tmp_path: Path) -> None:
    pool = LocalPolicyPool(tmp_path / "pool")
    info = pool.add("responder", _weights(), parent_id=None, learner_iteration=1, weights_version=1,
                    obs_shape=(8, 12), action_shape=(3,), head="hazard", hazard_step=0.02)
    meta = json.loads((tmp_path / "pool" / "responder-0000.json").read_text())
    assert (meta["head"], meta["hazard_step"]) == ("hazard", 0.02)
    assert LocalPolicyPool(tmp_path / "pool").members("responder") == (info,)
    old = {k: v for k, v in meta.items() if k not in ("head", "hazard_step")}     # written before heads
    assert MemberInfo.from_dict(old).head == "categorical"
    with pytest.raises(ValueError, match="head"):
        MemberInfo.from_dict({**meta, "head": "gaussian"})
