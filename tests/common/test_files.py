"""The shared torch-free file module: one tensor hash (pinned), atomic writes, pool-member reading."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import safetensors.numpy

from common.files import MemberFileError, atomic_write, read_member, tensor_hash

REPO = Path(__file__).resolve().parents[2]


def test_tensor_hash_is_pinned_and_sensitive():
    t = {"b": np.arange(4, dtype=np.float32).reshape(2, 2), "a": np.array([1, 2, 3], dtype=np.int64)}
    digest = tensor_hash(t)
    assert digest == "87004cdca84f4ce3e417f415e19473e5beb5863f4f29fca78f3c7b0580a181b6"
    assert tensor_hash(dict(reversed(list(t.items())))) == digest
    assert tensor_hash(dict(t, b=t["b"].reshape(4))) != digest
    assert tensor_hash(dict(t, b=t["b"].astype(np.float64))) != digest


def test_pool_learners_and_deploy_share_the_one_hash():
    import common.files
    from deploy import export
    from league import pool
    from learners import io

    assert pool.weights_hash is tensor_hash
    assert io.content_hash is tensor_hash
    assert export.read_member is common.files.read_member          # deploy reads members the pool's way


def test_atomic_write_replaces_whole_file_and_keeps_mode(tmp_path: Path):
    p = tmp_path / "sub" / "f.bin"
    atomic_write(p, b"one", mode=0o600)
    atomic_write(p, b"two", mode=0o600)
    assert p.read_bytes() == b"two"
    assert (p.stat().st_mode & 0o777) == 0o600
    assert [x.name for x in p.parent.iterdir()] == ["f.bin"]   # no temp files left


def test_read_member_checks_hash(tmp_path: Path):
    tensors = {"w": np.ones((2, 2), np.float32)}
    stem = tmp_path / "responder-0000"
    stem.with_suffix(".safetensors").write_bytes(safetensors.numpy.save(tensors))
    stem.with_suffix(".json").write_text(json.dumps({"content_hash": tensor_hash(tensors)}))
    assert np.array_equal(read_member(stem).tensors["w"], tensors["w"])
    stem.with_suffix(".safetensors").write_bytes(safetensors.numpy.save({"w": np.zeros((2, 2), np.float32)}))
    with pytest.raises(MemberFileError, match="corrupt"):
        read_member(stem)


def test_pool_and_checkpoints_import_without_torch():
    """The pool must not load torch (DESIGN: the pool does not load torch)."""
    code = ("import sys; import league.pool, league.checkpoint, common.files; "
            "bad = [m for m in ('torch', 'ray', 'wandb') if m in sys.modules]; print(bad); sys.exit(1 if bad else 0)")
    r = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True, timeout=120,
                       env={**os.environ, "PYTHONPATH": str(REPO)})
    assert r.returncode == 0, r.stdout + r.stderr
