"""Shared fixtures for the deploy tests: signing keys, pool members written by the league's own pool, bundles."""

from __future__ import annotations

import socket
from collections.abc import Callable
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from configs.schema import EnvConfig, TimingConfig
from deploy.export import export_bundle, read_pool_member
from deploy.keys import KeyPair, generate_keypair, load_private_key

HISTORY, FRAME = 4, 5
REPO = Path(__file__).resolve().parents[2]


def small_env(history_len: int = HISTORY) -> EnvConfig:
    """The default env with a short history (the synthetic members' layout)."""
    return EnvConfig(timing=TimingConfig(history_len=history_len), estimator="")


def actor_critic_tensors(n_actions: int, hidden: tuple[int, ...] = (16, 12), seed: int = 0, norm: bool = True,
                         in_dim: int = HISTORY * FRAME, frame: int = FRAME) -> dict[str, np.ndarray]:
    """Tensors named as the PPO learner ships them: ``model.actor.{0,2,4}``, ``model.critic.*``, ``obs_norm.*``."""
    rng = np.random.default_rng(seed)
    dims = (in_dim, *hidden)
    out: dict[str, np.ndarray] = {}
    for head, n_out in (("actor", n_actions), ("critic", 1)):
        for i, (a, b) in enumerate(zip(dims, (*hidden, n_out), strict=True)):
            out[f"model.{head}.{2 * i}.weight"] = rng.normal(0, 0.5, (b, a)).astype(np.float32)
            out[f"model.{head}.{2 * i}.bias"] = rng.normal(0, 0.1, b).astype(np.float32)
    if norm:
        out["obs_norm.mean"] = rng.normal(0, 1, frame)
        out["obs_norm.var"] = rng.uniform(0.5, 2.0, frame)
        out["obs_norm.count"] = np.array(100.0)
    return out


def write_member(pool: Path, role: str, tensors: dict[str, np.ndarray], obs_shape: tuple[int, int] = (HISTORY, FRAME),
                 head: str = "categorical", hazard_step: float = 0.0) -> Path:
    """Add a member through :class:`league.pool.LocalPolicyPool` itself (the real file format and hash)."""
    from league.pool import LocalPolicyPool

    info = LocalPolicyPool(pool).add(role, tensors, parent_id=None, learner_iteration=1, weights_version=1,
                                     obs_shape=obs_shape, action_shape=(), head=head, hazard_step=hazard_step)
    return pool / info.key


@pytest.fixture(scope="session")
def tools() -> SimpleNamespace:
    """Helpers for test modules (conftest is not importable under ``--import-mode=importlib``)."""
    return SimpleNamespace(HISTORY=HISTORY, FRAME=FRAME, tensors=actor_critic_tensors, write=write_member,
                           env=small_env, REPO=REPO)


@pytest.fixture(scope="session")
def keys(tmp_path_factory: pytest.TempPathFactory) -> KeyPair:
    """One (unencrypted) signing key pair for the whole session."""
    return generate_keypair(tmp_path_factory.mktemp("keys"), passphrase=None)


@pytest.fixture(scope="session")
def other_keys(tmp_path_factory: pytest.TempPathFactory) -> KeyPair:
    """A second, unrelated key pair."""
    return generate_keypair(tmp_path_factory.mktemp("other-keys"), passphrase=None)


@pytest.fixture
def make_bundle(tmp_path: Path, keys: KeyPair) -> Callable[..., Path]:
    """``make_bundle(role="responder", name="b.tar", version=1, seed=0) -> bundle path`` (fresh, signed)."""
    def make(role: str = "responder", name: str = "bundle.tar", seed: int = 0, norm: bool = True, version: int = 1,
             key: KeyPair | None = None) -> Path:
        n_actions = 3 if role == "responder" else 2
        stem = write_member(tmp_path / f"pool-{name}", role, actor_critic_tensors(n_actions, seed=seed, norm=norm))
        out = tmp_path / name
        export_bundle(read_pool_member(stem), load_private_key((key or keys).private), out, env=small_env(),
                      version=version)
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
