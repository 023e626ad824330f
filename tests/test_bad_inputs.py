"""The bad-input corpus (tests/data/bad/cases.yaml): every malformed config, CLI argument, checkpoint, pool
member, bundle and Zenoh message is refused cleanly, and nothing already written changes.

A CLI case runs ``python -m ...`` in a subprocess (with a timeout) against a finished tiny run, a signing key
pair, a signed bundle and a robot store, all made once here. It passes when the process exits non-zero
with exactly one non-empty stderr line that contains the case's ``expect`` text and no traceback, when the
hash of every pre-existing file (the run, keys, bundle, store) is what it was, and when the ``{out}`` path
the command was told to write still does not exist. A message case delivers the raw bytes on the go2
observation key of a bridge: the bridge counts one rejection with the expected reason and delivers
nothing.
"""

from __future__ import annotations

import hashlib
import io
import json
import os
import shutil
import subprocess
import sys
import tarfile
from pathlib import Path

import pytest
import yaml

REPO = Path(__file__).resolve().parents[1]
BAD = REPO / "tests" / "data" / "bad"
CASES = yaml.safe_load((BAD / "cases.yaml").read_text(encoding="utf-8"))
CLI_TIMEOUT_S = 120
FAST = ["env.skills.shooter=hold", "env.skills.keeper=hold", "env.timing.max_episode_s=1.0",
        "league.record_eval=0", "league.exploit_iterations=0"]
#: The store's install log is an audit trail: a refused install appends one "refused" line by design.
AUDIT_LOGS = {"install.log"}

pytestmark = pytest.mark.timeout(CLI_TIMEOUT_S + 240)


def tree_hash(root: Path) -> str:
    """sha256 over every path under ``root`` (names, file bytes), audit logs left out."""
    h = hashlib.sha256()
    for p in sorted(root.rglob("*")):
        if p.name in AUDIT_LOGS:
            continue
        h.update(str(p.relative_to(root)).encode() + b"\0")
        if p.is_file():
            h.update(p.read_bytes())
    return h.hexdigest()


@pytest.fixture(scope="module")
def world(tmp_path_factory):
    """A finished tiny run, two key pairs, a signed go2 bundle of one of its members and a store holding it."""
    from configs.loader import load
    from configs.schema import RunConfig
    from deploy.export import export_bundle, read_pool_member
    from deploy.install import BundleStore
    from deploy.keys import generate_keypair, load_private_key, load_public_key

    w = tmp_path_factory.mktemp("bad-inputs")
    proc = subprocess.run([sys.executable, "-m", "league.run", "--config", "configs/smoke.yaml", "--local",
                           "--run-dir", str(w / "run"), *FAST], cwd=REPO, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    keys, other = generate_keypair(w / "keys", passphrase=None), generate_keypair(w / "other-keys", passphrase=None)
    member = read_pool_member(w / "run" / "pool" / "responder-0003")
    export_bundle(member, load_private_key(keys.private), w / "bundle.tar",
                  env=load(RunConfig, w / "run" / "config.yaml").env, version=1)
    BundleStore(w / "store", robot="go2").install(w / "bundle.tar", load_public_key(keys.public))
    return {"root": w, "run": w / "run", "pub": keys.public, "priv": keys.private, "other_pub": other.public,
            "bundle": w / "bundle.tar", "store": w / "store", "hash": tree_hash(w)}


def _damage(root: Path, edits: list) -> None:
    for op, pattern, arg in edits:
        targets = sorted(root.glob(pattern))
        assert targets, f"damage {op}: nothing matches {pattern}"
        for t in targets:
            if op == "truncate":
                t.write_bytes(t.read_bytes()[:arg])
            elif op == "write":
                t.write_text(arg)
            elif op == "delete":
                shutil.rmtree(t) if t.is_dir() else t.unlink()
            elif op == "flip":
                b = bytearray(t.read_bytes())
                b[arg] ^= 0xFF
                t.write_bytes(bytes(b))
            elif op == "json":
                data = json.loads(t.read_text())
                data[arg[0]] = arg[1]
                t.write_text(json.dumps(data))
            elif op == "rename_tmp":
                t.rename(t.with_name(t.name + ".tmp"))
            else:
                raise AssertionError(f"unknown damage op {op}")


def _damaged_bundle(src: Path, dst: Path, edits: list) -> None:
    tmp = dst.with_suffix(".d")
    tmp.mkdir()
    with tarfile.open(src) as t:
        names = t.getnames()
        for n in names:
            (tmp / n).write_bytes(t.extractfile(n).read())
    _damage(tmp, edits)
    with tarfile.open(dst, "w") as t:
        for n in names:
            data = (tmp / n).read_bytes()
            info = tarfile.TarInfo(n)
            info.size = len(data)
            t.addfile(info, io.BytesIO(data))


def _ids(kind: str) -> list:
    return [pytest.param(c, id=c["id"]) for c in CASES if ("message" in c) == (kind == "message")]


def test_corpus_is_big_enough_and_every_file_is_used():
    assert len(CASES) >= 30 and len({c["id"] for c in CASES}) == len(CASES)
    text = (BAD / "cases.yaml").read_text(encoding="utf-8")
    unused = [p.name for p in BAD.iterdir() if p.name != "cases.yaml" and p.name not in text]
    assert unused == []


@pytest.mark.parametrize("case", _ids("cli"))
def test_cli_refuses_cleanly(world, case, tmp_path):
    run = world["run"]
    if "damage" in case:
        run = tmp_path / "run"
        shutil.copytree(world["run"], run)
        _damage(run, case["damage"])
    bundle = world["bundle"]
    if "bundle_damage" in case:
        bundle = tmp_path / "bundle.tar"
        _damaged_bundle(world["bundle"], bundle, case["bundle_damage"])
    scratch = tmp_path / "case"
    scratch.mkdir()
    subs = {"bad": BAD, "run": run, "out": tmp_path / "out", "pub": world["pub"], "priv": world["priv"],
            "other_pub": world["other_pub"], "bundle": bundle, "store": world["store"], "case": scratch}
    argv = [str(a).format(**{k: str(v) for k, v in subs.items()}) for a in case["argv"]]
    before = tree_hash(run)
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    proc = subprocess.run([sys.executable, "-m", *argv], cwd=REPO, capture_output=True, text=True,
                          timeout=CLI_TIMEOUT_S, env=env)
    lines = [x for x in proc.stderr.splitlines() if x.strip()]
    assert proc.returncode != 0, f"exit 0 for {argv}\nstdout: {proc.stdout[-2000:]}"
    assert "Traceback" not in proc.stderr, proc.stderr[-3000:]
    assert len(lines) == 1, f"{len(lines)} stderr lines:\n" + "\n".join(lines[-20:])
    expect = str(case["expect"]).format(**{k: str(v) for k, v in subs.items()})
    assert expect.lower() in lines[0].lower(), lines[0]
    assert not (tmp_path / "out").exists(), "the refused command wrote its output"
    assert tree_hash(run) == before, "the refused command changed the run directory"
    assert tree_hash(world["root"]) == world["hash"], "the refused command changed a pre-existing file"
    assert list(scratch.iterdir()) == [], "the refused command wrote into the directory it was given"


@pytest.mark.parametrize("case", _ids("message"))
def test_message_is_counted_logged_once_and_dropped(case, caplog):
    from deploy.bridge import LocalBridge, LocalBus, key
    from deploy.messages import Channel

    bus = LocalBus()
    rx = LocalBridge(bus)
    got = []
    rx.subscribe("go2", Channel.OBS, got.append)
    data = (BAD / case["message"]).read_bytes()
    with caplog.at_level("WARNING", logger="deploy.bridge"):
        for _ in range(3):
            rx.deliver(key("go2", Channel.OBS), Channel.OBS, data)
    assert got == [] and dict(rx.rejected) == {case["reason"]: 3}
    lines = [r.getMessage() for r in caplog.records if r.name == "deploy.bridge"]
    assert len(lines) == 1 and "penalty/go2/obs" in lines[0] and case["reason"] in lines[0], lines
    rx.close()
