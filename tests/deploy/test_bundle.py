"""Bundles: export from pool members, sign/verify, tamper/key/tar checks, encrypted keys, the CLI's failure modes."""

from __future__ import annotations

import hashlib
import io
import json
import os
import re
import subprocess
import sys
import tarfile
from pathlib import Path

import numpy as np
import pytest
import safetensors.numpy

from common.files import read_member
from configs.schema import EnvConfig, SkillsConfig
from deploy import bundle as cli
from deploy import export as E
from deploy import keys as K
from deploy import verify as V
from deploy.manifest import NORM_MEAN, NORM_VAR, BundleError

REPO = Path(__file__).resolve().parents[2]
HISTORY, FRAME = 4, 5


def _verify(path, keys: K.KeyPair, **kw) -> V.Bundle:
    return V.load_bundle(path, K.load_public_key(keys.public), **kw)


def _files(path: Path) -> dict[str, bytes]:
    return V.read_bundle_files(path)[0]


def _tar(entries: list[tuple[str, bytes]]) -> bytes:
    buf = io.BytesIO()
    with tarfile.open(fileobj=buf, mode="w") as tar:
        for name, data in entries:
            info = tarfile.TarInfo(name)
            info.size = len(data)
            tar.addfile(info, io.BytesIO(data))
    return buf.getvalue()


# ------------------------------------------------------------------------------------------- round trip
@pytest.mark.parametrize("name", ["bundle", "bundle.tar"])
def test_round_trip_directory_and_tar(make_bundle, keys, name, tools):
    path = make_bundle("responder", name=name, version=3)
    assert path.is_dir() == (name == "bundle")
    bundle = _verify(path, keys, robot="go2")
    m = bundle.manifest
    assert (m.role, m.robot, m.version, m.num_joints) == ("responder", "go2", 3, 12)
    assert m.actions == ("defer", "cover_0", "cover_1") and m.safe_action == 0
    assert (m.obs.history_len, m.obs.frame_dim, len(m.obs.low), len(m.obs.high)) == (HISTORY, FRAME, FRAME, FRAME)
    assert m.network.hidden == (16, 12) and [lay.activation for lay in m.network.layers] == ["tanh", "tanh", "identity"]
    assert m.env == tools.env() and m.source.member == "responder-0000"
    assert sorted(bundle.tensors) == sorted([f"actor.{i}.{k}" for i in (0, 2, 4) for k in ("weight", "bias")]
                                            + [NORM_MEAN, NORM_VAR])
    assert all(t.dtype == np.float32 for t in bundle.tensors.values())
    np.testing.assert_array_equal(bundle.tensors["actor.2.weight"], tools.tensors(3)["model.actor.2.weight"])
    assert bundle.key_id == K.key_id(K.load_public_key(keys.public))


def test_env_layout_names_and_ranges(tmp_path, keys, tools):
    from actors.env import INIT_CAN_ACT, INIT_FRAME_DIM, RESP_CAN_ACT, RESP_FRAME_BASE_DIM

    frame = INIT_FRAME_DIM
    tensors = tools.tensors(2, norm=False, in_dim=HISTORY * frame, frame=frame)
    stem = tools.write(tmp_path / "pool", "initiator", tensors, obs_shape=(HISTORY, frame))
    m = E.export_bundle(E.read_pool_member(stem), K.load_private_key(keys.private), tmp_path / "b.tar",
                        env=tools.env(), version=1)
    assert m.robot == "g1" and m.num_joints == 29 and m.safe_action is None
    assert m.obs.fields[0] == "t_norm" and m.obs.fields[INIT_CAN_ACT] == "can_act"
    ranges = dict(zip(m.obs.fields, zip(m.obs.low, m.obs.high, strict=True), strict=True))
    assert ranges["yaw_cos"] == (-1.001, 1.001) and ranges["ball_vx"] == (-50.0, 50.0)
    assert ranges["t_norm"] == (-0.01, 2.0) and ranges["aim_target_y"] == (-10.0, 10.0)
    assert ranges["can_act"] == (0.0, 1.0)
    resp = E.default_fields("responder", RESP_FRAME_BASE_DIM, 2)
    assert len(resp) == RESP_FRAME_BASE_DIM and resp[RESP_CAN_ACT] == "can_act"


def test_deploy_reads_members_with_the_pools_own_reader(tmp_path, keys, tools):
    """No second hash formula: deploy reads members through common.files, which the pool also uses."""
    assert E.read_member is read_member
    stem = tools.write(tmp_path / "pool", "responder", tools.tensors(3))
    member = E.read_pool_member(stem)
    assert (member.member_id, member.role) == (0, "responder")
    tensors = dict(tools.tensors(3))
    tensors["model.actor.0.bias"] = tensors["model.actor.0.bias"] + 1.0
    stem.with_suffix(".safetensors").write_bytes(safetensors.numpy.save(tensors))
    with pytest.raises(BundleError, match="corrupt"):
        E.read_pool_member(stem)


def test_export_refuses_layout_that_does_not_fit_the_env(tmp_path, keys, tools):
    stem = tools.write(tmp_path / "pool", "responder", tools.tensors(3))
    with pytest.raises(BundleError, match="history_len 8"):
        E.build_bundle_contents(E.read_pool_member(stem), env=EnvConfig(), version=1)
    policy_env = EnvConfig(timing=tools.env().timing, skills=SkillsConfig(keeper="policy", keeper_policy="k.json"))
    with pytest.raises(BundleError, match="model-based skills"):
        E.build_bundle_contents(E.read_pool_member(stem), env=policy_env, version=1)


# ------------------------------------------------------------------------------------------- refusals
def test_tampered_weights_rejected(make_bundle, keys):
    path = make_bundle(name="b")
    blob = bytearray((path / E.WEIGHTS_FILE).read_bytes())
    blob[-3] ^= 0x01
    (path / E.WEIGHTS_FILE).write_bytes(bytes(blob))
    with pytest.raises(BundleError, match="does not match the signed hash"):
        _verify(path, keys)


def test_re_saved_weights_with_manifest_hash_updated_rejected(make_bundle, keys):
    path = make_bundle(name="b")
    tensors = {k: np.array(v) for k, v in safetensors.numpy.load((path / E.WEIGHTS_FILE).read_bytes()).items()}
    tensors["actor.4.bias"] += 1.0
    blob = safetensors.numpy.save(tensors)
    (path / E.WEIGHTS_FILE).write_bytes(blob)
    manifest = json.loads((path / E.MANIFEST_FILE).read_text())
    manifest["weights_sha256"] = hashlib.sha256(blob).hexdigest()
    (path / E.MANIFEST_FILE).write_text(json.dumps(manifest))
    with pytest.raises(BundleError, match="signature does not match"):
        _verify(path, keys)


@pytest.mark.parametrize("field, value", [("robot", "g1"), ("version", 99)])
def test_tampered_manifest_rejected(make_bundle, keys, field, value):
    path = make_bundle(name="b")
    manifest = json.loads((path / E.MANIFEST_FILE).read_text())
    manifest[field] = value
    (path / E.MANIFEST_FILE).write_text(json.dumps(manifest))
    with pytest.raises(BundleError, match="signature does not match"):
        _verify(path, keys)


def test_wrong_key_forged_key_id_and_revoked_key(make_bundle, keys, other_keys):
    path = make_bundle(name="b")
    with pytest.raises(BundleError, match="signed by key"):
        _verify(path, other_keys)
    sig = json.loads((path / E.SIGNATURE_FILE).read_text())
    sig["key_id"] = K.key_id(K.load_public_key(other_keys.public))
    (path / E.SIGNATURE_FILE).write_text(json.dumps(sig))
    with pytest.raises(BundleError, match="signature does not match"):
        _verify(path, other_keys)
    good = make_bundle(name="c.tar")
    kid = K.key_id(K.load_public_key(keys.public))
    with pytest.raises(BundleError, match=f"revoked key {kid}"):
        _verify(good, keys, revoked=frozenset({kid}))


def test_unsigned_and_missing_files_rejected(make_bundle, keys, tmp_path):
    files = _files(make_bundle())
    unsigned = tmp_path / "unsigned.tar"
    unsigned.write_bytes(_tar([(n, files[n]) for n in (E.WEIGHTS_FILE, E.MANIFEST_FILE)]))
    with pytest.raises(BundleError, match="missing signature"):
        _verify(unsigned, keys)
    with pytest.raises(BundleError, match="does not exist"):
        _verify(tmp_path / "nowhere", keys)
    junk = tmp_path / "junk.tar"
    junk.write_bytes(b"definitely not a tar")
    with pytest.raises(BundleError, match="neither a directory nor a readable tar"):
        _verify(junk, keys)


def test_tar_with_a_duplicate_member_is_refused(make_bundle, keys, tmp_path):
    """A second manifest after the signed one would otherwise win silently (breakage: duplicate check off)."""
    files = _files(make_bundle())
    forged = json.loads(files[E.MANIFEST_FILE])
    forged["actions"] = ["defer", "cover_1", "cover_0"]
    entries = [(n, files[n]) for n in E.BUNDLE_FILES] + [(E.MANIFEST_FILE, json.dumps(forged).encode())]
    for data in (_tar(entries), _tar([entries[0], entries[0], *entries[1:]])):
        with pytest.raises(BundleError, match="appears twice"):
            _verify(data, keys)


def test_tar_member_over_the_size_limit_is_refused(make_bundle, keys):
    """Refused by its header, before it is read (breakage: size limit off)."""
    assert V.MAX_FILE_BYTES <= 64 * 1024 * 1024
    files = _files(make_bundle())
    big = b"\0" * (V.MAX_FILE_BYTES + 1)
    data = _tar([(E.WEIGHTS_FILE, big), (E.MANIFEST_FILE, files[E.MANIFEST_FILE]),
                 (E.SIGNATURE_FILE, files[E.SIGNATURE_FILE])])
    with pytest.raises(BundleError, match="larger than"):
        V.read_bundle_files(data[: V.MAX_BUNDLE_BYTES])
    with pytest.raises(BundleError, match="larger than"):
        V.read_bundle_files(data + b"\0" * V.MAX_BUNDLE_BYTES)


def test_tar_with_other_members_is_refused(make_bundle, keys):
    files = _files(make_bundle())
    with pytest.raises(BundleError, match="unexpected member"):
        _verify(_tar([*files.items(), ("../evil.sh", b"rm -rf /")]), keys)


@pytest.mark.parametrize("edit, message", [
    (lambda m: {**m, "role": "striker"}, "role must be one of"),
    (lambda m: {**m, "version": 0}, "version must be an int >= 1"),
    (lambda m: {**m, "surprise": 1}, "unknown keys surprise"),
    (lambda m: {**m, "env": {**m["env"], "timing": {"bogus": 1}}}, "env.timing.bogus"),
    (lambda m: {**m, "obs": {**m["obs"], "low": m["obs"]["high"]}}, "below obs.high"),
    (lambda m: [1, 2], "must be a JSON object"),
])
def test_malformed_manifest_rejected(make_bundle, keys, edit, message):
    path = make_bundle(name="b")
    manifest = json.loads((path / E.MANIFEST_FILE).read_text())
    (path / E.MANIFEST_FILE).write_text(json.dumps(edit(manifest)))
    with pytest.raises(BundleError, match=message):
        _verify(path, keys)


def test_robot_compatibility(make_bundle, keys):
    path = make_bundle()
    _verify(path, keys, robot="go2")
    with pytest.raises(BundleError, match="for robot go2, not g1"):
        _verify(path, keys, robot="g1")


# ------------------------------------------------------------------------------------------- keys
def test_passphrase_encrypted_private_key(tmp_path):
    pair = K.generate_keypair(tmp_path / "k", passphrase=b"correct horse")
    text = pair.private.read_text()
    assert "ENCRYPTED PRIVATE KEY" in text and (pair.private.stat().st_mode & 0o777) == 0o600
    with pytest.raises(BundleError, match="is encrypted"):
        K.load_private_key(pair.private)
    with pytest.raises(BundleError, match="wrong passphrase"):
        K.load_private_key(pair.private, b"battery staple")
    key = K.load_private_key(pair.private, b"correct horse")
    assert K.key_id(key.public_key()) == K.key_id(K.load_public_key(pair.public))
    with pytest.raises(BundleError, match="at least 8"):
        K.generate_keypair(tmp_path / "k2", passphrase=b"short")


def test_revocation_list_round_trip(tmp_path):
    path = tmp_path / "revoked.json"
    assert K.load_revocations(path) == frozenset()
    assert K.revoke(path, "0123456789abcdef", "leaked")
    assert not K.revoke(path, "0123456789abcdef")
    assert K.load_revocations(path) == {"0123456789abcdef"}
    path.write_text("{")
    with pytest.raises(BundleError, match="not valid JSON"):
        K.load_revocations(path)


# ------------------------------------------------------------------------------------------- CLI
def _one_error_line(capsys) -> str:
    captured = capsys.readouterr()
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1, captured.err
    assert lines[0].startswith("error: ")
    return lines[0]


def test_cli_keygen_export_verify_info(tmp_path, capsys, tools):
    keydir = tmp_path / "keys"
    pw = tmp_path / "pw"
    pw.write_text("a long passphrase\n")
    os.chmod(pw, 0o600)
    assert cli.main(["keygen", "--out", str(keydir), "--passphrase-file", str(pw)]) == 0
    stem = tools.write(tmp_path / "run" / "pool", "initiator", tools.tensors(2))
    from configs.loader import dump
    from configs.schema import RunConfig

    dump(RunConfig(env=tools.env()), tmp_path / "run" / "config.yaml")
    out = tmp_path / "b.tar"
    args = ["export", "--member", str(stem), "--key", str(keydir), "--out", str(out), "--version", "2"]
    assert cli.main(args) == 2
    assert "is encrypted" in _one_error_line(capsys)
    assert cli.main([*args, "--passphrase-file", str(pw)]) == 0
    capsys.readouterr()
    assert cli.main(["verify", "--bundle", str(out), "--pubkey", str(keydir / K.PUBLIC_KEY_FILE)]) == 0
    out_text = capsys.readouterr().out
    assert "OK" in out_text and "v2" in out_text
    assert cli.main(["info", "--bundle", str(out)]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["manifest"]["robot"] == "g1" and info["weights_intact"] and not info["signature_checked"]


def test_cli_bad_input_is_one_line_exit_2(tmp_path, make_bundle, keys, other_keys, capsys):
    path = make_bundle()
    assert cli.main(["verify", "--bundle", str(path), "--pubkey", str(other_keys.public)]) == 2
    assert "signed by key" in _one_error_line(capsys)
    assert cli.main(["verify", "--bundle", str(tmp_path / "none"), "--pubkey", str(keys.public)]) == 2
    assert "does not exist" in _one_error_line(capsys)
    assert cli.main(["verify", "--bundle", str(path)]) == 2
    assert "--pubkey" in _one_error_line(capsys)
    assert cli.main(["export", "--member", str(tmp_path / "pool" / "initiator-0009"), "--key", str(keys.private),
                     "--out", str(tmp_path / "x.tar"), "--version", "1"]) == 2
    assert "initiator-0009.json does not exist" in _one_error_line(capsys)
    assert not (tmp_path / "x.tar").exists()
    assert cli.main(["verify", "--bundle", str(path), "--pubkey", str(keys.private)]) == 2
    assert "public key" in _one_error_line(capsys)
    assert cli.main(["keygen", "--out", str(keys.private.parent), "--no-passphrase"]) == 2
    assert "refusing to overwrite" in _one_error_line(capsys)
    assert cli.main(["keygen", "--out", str(tmp_path / "k")]) == 2
    assert "passphrase" in _one_error_line(capsys)


def test_cli_export_refuses_to_overwrite_unless_forced(tmp_path, make_bundle, keys, capsys, tools):
    path = make_bundle(seed=0)
    before = path.read_bytes()
    stem = tools.write(tmp_path / "pool2", "responder", tools.tensors(3, seed=1))
    cfg = tmp_path / "cfg.yaml"
    from configs.loader import dump
    from configs.schema import RunConfig

    dump(RunConfig(env=tools.env()), cfg)
    args = ["export", "--member", str(stem), "--key", str(keys.private), "--out", str(path), "--version", "2",
            "--config", str(cfg)]
    assert cli.main(args) == 2
    assert "refusing to overwrite" in _one_error_line(capsys)
    assert path.read_bytes() == before
    assert cli.main([*args, "--force"]) == 0
    assert _verify(path, keys).manifest.version == 2
    assert sorted(p.name for p in path.parent.iterdir() if p.name.startswith(".")) == []


def test_cli_subprocess_exit_code_on_tampered_bundle(make_bundle, keys):
    path = make_bundle(name="b")
    blob = bytearray((path / E.WEIGHTS_FILE).read_bytes())
    blob[-1] ^= 0x10
    (path / E.WEIGHTS_FILE).write_bytes(bytes(blob))
    proc = subprocess.run([sys.executable, "-m", "deploy.bundle", "verify", "--bundle", str(path),
                           "--pubkey", str(keys.public)], cwd=REPO, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2
    assert len(proc.stderr.strip().splitlines()) == 1 and "tampered" in proc.stderr


# ---- what mutation testing left unchecked (docs/MUTATION.md)
def test_members_written_with_a_dot_slash_prefix_are_the_same_files(make_bundle, keys):
    files = _files(make_bundle())
    b = _verify(_tar([(f"./{n}", data) for n, data in files.items()]), keys)
    assert b.files == files


def test_tar_refusals_name_the_member_and_what_is_wrong(make_bundle, keys):
    files = _files(make_bundle())
    where = "bundle (received)"
    with pytest.raises(BundleError, match=rf"^{re.escape(where)}: unexpected member '\.\./evil\.sh' \(a bundle "
                                          rf"holds only {re.escape(', '.join(E.BUNDLE_FILES))}\)$"):
        _verify(_tar([*files.items(), ("../evil.sh", b"x")]), keys)
    entries = list(files.items())
    with pytest.raises(BundleError, match=rf"^{re.escape(where)}: {re.escape(entries[0][0])} appears twice$"):
        _verify(_tar([entries[0], *entries]), keys)
    buf = io.BytesIO()
    with tarfile.open(fileobj=buf, mode="w") as tar:
        link = tarfile.TarInfo(E.WEIGHTS_FILE)
        link.type, link.linkname = tarfile.SYMTYPE, "/etc/passwd"
        tar.addfile(link)
    with pytest.raises(BundleError, match=rf"^{re.escape(where)}: {re.escape(E.WEIGHTS_FILE)} is not a regular file$"):
        V.read_bundle_files(buf.getvalue())


def test_a_member_of_exactly_the_size_limit_is_not_refused_for_its_size(make_bundle):
    files = _files(make_bundle())
    data = _tar([(E.WEIGHTS_FILE, b"\0" * V.MAX_FILE_BYTES), (E.MANIFEST_FILE, files[E.MANIFEST_FILE]),
                 (E.SIGNATURE_FILE, files[E.SIGNATURE_FILE])])
    got, _ = V.read_bundle_files(data)
    assert len(got[E.WEIGHTS_FILE]) == V.MAX_FILE_BYTES


def test_cli_export_refuses_a_member_whose_head_is_not_its_runs(tmp_path, keys, capsys, tools):
    """A responder of a run with the hazard head whose pool JSON records no head (written before heads were
    recorded) would be exported as a categorical policy: refused in one line, nothing written. With the head
    recorded it exports, and the bundle carries it."""
    import dataclasses

    from configs.loader import dump
    from configs.schema import RunConfig

    cfg = RunConfig(env=dataclasses.replace(tools.env(), wait_action="keep"))
    cfg = dataclasses.replace(cfg, learner=dataclasses.replace(cfg.learner, responder_head="hazard"))
    dump(cfg, tmp_path / "cfg.yaml")
    out = tmp_path / "go2.tar"
    old = tools.write(tmp_path / "old", "responder", tools.tensors(3))
    args = ["export", "--key", str(keys.private), "--out", str(out), "--version", "1", "--config", str(tmp_path / "cfg.yaml")]
    assert cli.main([*args, "--member", str(old)]) == 2
    assert "records a categorical action head but its run config trains a hazard head" in _one_error_line(capsys)
    assert not out.exists()
    new = tools.write(tmp_path / "new", "responder", tools.tensors(3), head="hazard", hazard_step=1 / 60)
    assert cli.main([*args, "--member", str(new)]) == 0
    manifest = _verify(out, keys).manifest
    assert manifest.network.head == "hazard" and manifest.actions[0] == "wait"
