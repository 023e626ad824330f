"""Shared fixtures for the deploy tests: signing keys, pool members written in the pool's file format, bundles."""

from __future__ import annotations

import json
import socket
from collections.abc import Callable
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
import safetensors.numpy

from deploy import bundle as B

HISTORY, FRAME = 4, 5


def pool_hash(tensors: dict[str, np.ndarray]) -> str:
    """The league pool's own content hash: deploy/ re-implements it (the robot side must not import the
    training stack), so the fixtures use the real one and the tests catch any drift between the two."""
    from league.pool import weights_hash

    return weights_hash(tensors)


def actor_critic_tensors(n_actions: int, hidden: tuple[int, ...] = (16, 12), seed: int = 0,
                         norm: bool = True) -> dict[str, np.ndarray]:
    """Tensors named as the PPO learner ships them: ``model.actor.{0,2,4}``, ``model.critic.*``, ``obs_norm.*``."""
    rng = np.random.default_rng(seed)
    dims = (HISTORY * FRAME, *hidden)
    out: dict[str, np.ndarray] = {}
    for head, n_out in (("actor", n_actions), ("critic", 1)):
        for i, (a, b) in enumerate(zip(dims, (*hidden, n_out), strict=True)):
            out[f"model.{head}.{2 * i}.weight"] = rng.normal(0, 0.5, (b, a)).astype(np.float32)
            out[f"model.{head}.{2 * i}.bias"] = rng.normal(0, 0.1, b).astype(np.float32)
    if norm:
        out["obs_norm.mean"] = rng.normal(0, 1, FRAME)
        out["obs_norm.var"] = rng.uniform(0.5, 2.0, FRAME)
        out["obs_norm.count"] = np.array(100.0)
    return out


def write_member(pool: Path, role: str, member_id: int, tensors: dict[str, np.ndarray],
                 **meta: object) -> Path:
    """Write ``<role>-<id>.safetensors`` + ``.json`` as the pool does; returns the stem path."""
    pool.mkdir(parents=True, exist_ok=True)
    stem = pool / f"{role}-{member_id:04d}"
    digest = pool_hash(tensors)
    stem.with_suffix(".safetensors").write_bytes(safetensors.numpy.save(tensors, metadata={"content_hash": digest}))
    info = {"member_id": member_id, "role": role, "parent_id": None, "learner_iteration": 3, "weights_version": 3,
            "content_hash": digest, "created_time": 1.0, "obs_shape": [HISTORY, FRAME], "action_shape": []}
    info.update(meta)
    stem.with_suffix(".json").write_text(json.dumps(info))
    return stem


@pytest.fixture(scope="session")
def tools() -> SimpleNamespace:
    """Helpers for test modules (conftest is not importable under ``--import-mode=importlib``)."""
    return SimpleNamespace(HISTORY=HISTORY, FRAME=FRAME, tensors=actor_critic_tensors, write=write_member,
                           pool_hash=pool_hash)


@pytest.fixture(scope="session")
def keys(tmp_path_factory: pytest.TempPathFactory) -> B.KeyPair:
    """One signing key pair for the whole session."""
    return B.generate_keypair(tmp_path_factory.mktemp("keys"))


@pytest.fixture(scope="session")
def other_keys(tmp_path_factory: pytest.TempPathFactory) -> B.KeyPair:
    """A second, unrelated key pair."""
    return B.generate_keypair(tmp_path_factory.mktemp("other-keys"))


@pytest.fixture
def make_bundle(tmp_path: Path, keys: B.KeyPair) -> Callable[..., Path]:
    """``make_bundle(role="responder", name="b", **member_meta) -> bundle path`` (a fresh signed bundle)."""
    def make(role: str = "responder", name: str = "bundle", seed: int = 0, norm: bool = True,
             **meta: object) -> Path:
        n_actions = 3 if role == "responder" else 2
        stem = write_member(tmp_path / "pool", role, seed, actor_critic_tensors(n_actions, seed=seed, norm=norm),
                            **meta)
        out = tmp_path / name
        B.export_bundle(B.read_pool_member(stem), B.load_private_key(keys.private), out)
        return out
    return make


@pytest.fixture
def free_port() -> Callable[[], int]:
    """A function returning a currently free TCP port on 127.0.0.1."""
    def get() -> int:
        with socket.socket() as s:
            s.bind(("127.0.0.1", 0))
            return int(s.getsockname()[1])
    return get
