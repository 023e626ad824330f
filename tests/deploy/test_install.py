"""The robot's bundle store: monotonic versions (no rollback), atomic record, revocation, robot checks, CLI."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from deploy import bundle as cli
from deploy.install import LOG_FILE, RECORD_FILE, BundleStore, InstallRefused
from deploy.keys import key_id, load_public_key, revoke
from deploy.manifest import BundleError

REPO = Path(__file__).resolve().parents[2]


def _snapshot(store_dir) -> dict[str, bytes]:
    return {p.relative_to(store_dir).as_posix(): p.read_bytes() for p in store_dir.rglob("*")
            if p.is_file() and p.name != LOG_FILE}


def test_install_moves_only_forward(tmp_path, make_bundle, keys):
    pub = load_public_key(keys.public)
    v1, v2 = make_bundle(name="v1.tar", version=1), make_bundle(name="v2.tar", version=2, seed=1)
    store = BundleStore(tmp_path / "store", robot="go2")
    assert store.installed() is None
    assert store.install(v1, pub).version == 1
    assert store.install(v2, pub).version == 2
    before = _snapshot(tmp_path / "store")
    with pytest.raises(InstallRefused, match="version 1 is older than the installed version 2"):
        store.install(v1, pub)
    with pytest.raises(InstallRefused, match="version 2 is the same version as the installed version 2"):
        store.install(v2, pub)
    assert _snapshot(tmp_path / "store") == before           # nothing written by a refusal
    assert store.load_installed(pub).manifest.version == 2
    log = [json.loads(line) for line in (tmp_path / "store" / LOG_FILE).read_text().splitlines()]
    assert [e["event"] for e in log] == ["installed", "installed", "refused", "refused"]


def test_install_refuses_other_robot_revoked_key_and_tampered_store(tmp_path, make_bundle, keys, other_keys):
    pub = load_public_key(keys.public)
    with pytest.raises(BundleError, match="give --robot"):
        BundleStore(tmp_path / "new")
    g1_store = BundleStore(tmp_path / "g1", robot="g1")
    with pytest.raises(InstallRefused, match="for robot go2, not g1"):
        g1_store.install(make_bundle(name="a.tar"), pub)
    store = BundleStore(tmp_path / "store", robot="go2")
    revoke(store.revocations_path, key_id(pub), "test")
    with pytest.raises(InstallRefused, match="revoked key"):
        store.install(make_bundle(name="b.tar"), pub)
    assert store.installed() is None
    other = BundleStore(tmp_path / "other", robot="go2")
    record = other.install(make_bundle(name="c.tar", key=other_keys), load_public_key(other_keys.public))
    stored = tmp_path / "other" / record.bundle_file
    data = bytearray(stored.read_bytes())
    data[700] ^= 0xFF
    stored.write_bytes(bytes(data))
    with pytest.raises(BundleError):
        other.load_installed(load_public_key(other_keys.public))
    with pytest.raises(BundleError, match="belongs to robot go2"):
        BundleStore(tmp_path / "other", robot="g1")


def test_cli_install_rollback_is_exit_2_one_line(tmp_path, make_bundle, keys):
    v1, v2 = make_bundle(name="v1.tar", version=1), make_bundle(name="v2.tar", version=2, seed=1)
    store = tmp_path / "store"
    base = ["install", "--pubkey", str(keys.public), "--store", str(store)]
    assert cli.main([*base, "--bundle", str(v2), "--robot", "go2"]) == 0
    record = (store / RECORD_FILE).read_bytes()
    proc = subprocess.run([sys.executable, "-m", "deploy.bundle", *base, "--bundle", str(v1)],
                          cwd=REPO, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "older than the installed version 2" in lines[0]
    assert (store / RECORD_FILE).read_bytes() == record
