"""Pickle-free persistence: bitwise resume, content hashes, corrupt files."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from configs.schema import LearnerConfig
from learners.core import Weights
from learners.io import (
    WeightsFileError,
    content_hash,
    load_learner_state,
    load_policy_spec,
    load_weights,
    read_weights_metadata,
    save_learner_state,
    save_weights,
)
from learners.model import PolicySpec
from learners.ppo import PPOLearner, TorchPolicy
from learners.storage import TrajectoryBatch

SPEC = PolicySpec(obs_shape=(3, 2), n_actions=3, hidden=(8, 8))
CFG = LearnerConfig(lr=1e-2, hidden=(8, 8), epochs=2, minibatches=3)


def episode_batch(policy: TorchPolicy, rng: np.random.Generator, n: int = 30) -> TrajectoryBatch:
    obs = rng.normal(size=(n, *SPEC.obs_shape)).astype(np.float32) * 2 + 1
    actions, logp, values = policy.act(obs, rng)
    dones = rng.random(n) < 0.2
    dones[-1] = False
    return TrajectoryBatch(obs=obs, actions=actions, logp=logp, values=values,
                           rewards=(actions == 1).astype(np.float32), dones=dones, truncated=np.zeros(n, bool),
                           segment_ends=np.eye(1, n, n - 1, dtype=bool)[0], bootstrap_values=np.full(n, 0.3))


def assert_states_equal(a, b, path="state"):
    assert type(a) is type(b), path
    if isinstance(a, torch.Tensor):
        assert a.dtype == b.dtype and a.shape == b.shape and torch.equal(a, b), path
    elif isinstance(a, np.ndarray):
        assert a.dtype == b.dtype and a.shape == b.shape and np.array_equal(a, b), path
    elif isinstance(a, dict):
        assert list(a) == list(b), path
        for k in a:
            assert_states_equal(a[k], b[k], f"{path}.{k}")
    elif isinstance(a, (list, tuple)):
        assert len(a) == len(b), path
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            assert_states_equal(x, y, f"{path}[{i}]")
    else:
        assert a == b, path


def test_bitwise_resume(tmp_path):
    rng = np.random.default_rng(0)
    learner = PPOLearner(SPEC, CFG, total_updates=5, seed=3)
    policy = TorchPolicy(SPEC, learner.weights())
    for _ in range(2):
        policy.load(learner.weights())
        learner.update(episode_batch(policy, rng))
    path = tmp_path / "ckpt" / "learner.safetensors"
    save_learner_state(path, learner.state_dict())
    assert [p.name for p in path.parent.iterdir()] == ["learner.safetensors"]   # no temp files left behind

    resumed = PPOLearner(SPEC, CFG, total_updates=5, seed=99)   # different seed: everything must come from the file
    resumed.load_state_dict(load_learner_state(path))
    assert_states_equal(resumed.state_dict(), learner.state_dict())

    policy.load(learner.weights())
    batch = episode_batch(policy, rng)
    m1, m2 = learner.update(batch), resumed.update(batch)
    assert m1 == m2
    assert_states_equal(resumed.state_dict(), learner.state_dict())
    assert content_hash(resumed.weights().tensors) == content_hash(learner.weights().tensors)
    assert resumed.version == learner.version == 3


def test_state_codec_preserves_structure(tmp_path):
    state = {
        "ints": {0: torch.arange(3), 1: (np.float64(1.5), None, True)},
        "list": [1, 2.5, "x", float("inf")],
        "empty": torch.zeros(0, 2),
        "scalar": torch.tensor(7.0),
        "bools": np.array([True, False]),
        "gen": torch.Generator().manual_seed(1).get_state(),
    }
    path = tmp_path / "s.safetensors"
    save_learner_state(path, state)
    assert_states_equal(load_learner_state(path), state)
    with pytest.raises(TypeError):
        save_learner_state(tmp_path / "bad.safetensors", {"x": object()})


def test_weights_round_trip_and_metadata(tmp_path):
    learner = PPOLearner(SPEC, CFG, total_updates=1, seed=0)
    w = learner.weights()
    path = tmp_path / "w.safetensors"
    digest = save_weights(path, w, spec=SPEC, metadata={"role": "initiator"})
    loaded = load_weights(path)
    assert loaded.version == w.version
    assert sorted(loaded.tensors) == sorted(w.tensors)
    for k in w.tensors:
        assert loaded.tensors[k].dtype == w.tensors[k].dtype
        np.testing.assert_array_equal(loaded.tensors[k], w.tensors[k])
    assert content_hash(loaded.tensors) == digest == content_hash(w.tensors)
    meta = read_weights_metadata(path)
    assert meta["role"] == "initiator" and meta["sha256"] == digest
    assert load_policy_spec(path) == SPEC
    with pytest.raises(ValueError, match="reserved"):
        save_weights(path, w, metadata={"sha256": "x"})


def test_content_hash_stability():
    tensors = {"b": np.arange(4, dtype=np.float32).reshape(2, 2), "a": np.array([1, 2, 3], dtype=np.int64)}
    digest = content_hash(tensors)
    # Pinned: a change here silently invalidates every stored weights file's and pool member's hash
    # (the one tensor hash of common.files, shared with the pool and deploy).
    assert digest == "87004cdca84f4ce3e417f415e19473e5beb5863f4f29fca78f3c7b0580a181b6"
    assert content_hash(dict(reversed(list(tensors.items())))) == digest           # order-independent
    assert content_hash(Weights(version=5, tensors=tensors).tensors) == digest       # version-independent
    changed = dict(tensors, b=tensors["b"].copy())
    changed["b"][0, 0] = np.nextafter(np.float32(0), np.float32(1))
    assert content_hash(changed) != digest
    assert content_hash(dict(tensors, b=tensors["b"].astype(np.float64))) != digest  # dtype counts
    assert content_hash(dict(tensors, b=tensors["b"].reshape(4))) != digest          # shape counts
    assert content_hash({"c": tensors["b"], "a": tensors["a"]}) != digest            # names count


def test_corrupt_and_missing_files(tmp_path):
    learner = PPOLearner(SPEC, CFG, total_updates=1, seed=0)
    good = tmp_path / "w.safetensors"
    save_weights(good, learner.weights())
    data = good.read_bytes()

    with pytest.raises(WeightsFileError, match="not found"):
        load_weights(tmp_path / "missing.safetensors")
    truncated = tmp_path / "truncated.safetensors"
    truncated.write_bytes(data[: len(data) // 2])
    with pytest.raises(WeightsFileError):
        load_weights(truncated)
    flipped = tmp_path / "flipped.safetensors"
    raw = bytearray(data)
    raw[-3] ^= 0xFF                    # a byte inside the tensor data: the header still parses
    flipped.write_bytes(bytes(raw))
    with pytest.raises(WeightsFileError, match="hash"):
        load_weights(flipped)
    garbage = tmp_path / "garbage.safetensors"
    garbage.write_bytes(b"\x00\x01not a file")
    with pytest.raises(WeightsFileError):
        load_weights(garbage)
    with pytest.raises(WeightsFileError, match="format"):   # a weights file is not a learner state
        load_learner_state(good)
    assert issubclass(WeightsFileError, ValueError)


def test_load_state_rejects_other_spec(tmp_path):
    path = tmp_path / "s.safetensors"
    save_learner_state(path, PPOLearner(SPEC, CFG, total_updates=1, seed=0).state_dict())
    other = PPOLearner(dataclasses.replace(SPEC, n_actions=4), CFG, total_updates=1, seed=0)
    with pytest.raises(ValueError, match="learner state is for"):
        other.load_state_dict(load_learner_state(path))
