"""Bundles: export from pool members, sign/verify round trip, tamper and key checks, the CLI's failure modes."""

from __future__ import annotations

import hashlib
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import safetensors.numpy

from deploy import bundle as B

REPO = Path(__file__).resolve().parents[2]
HISTORY, FRAME = 4, 5   # the layout of the conftest members (checked in test_round_trip…)


def _verify(path: Path, keys: B.KeyPair) -> B.Bundle:
    return B.load_bundle(path, B.load_public_key(keys.public))


# ------------------------------------------------------------------------------------------- round trip
@pytest.mark.parametrize("name", ["bundle", "bundle.tar"])
def test_round_trip_directory_and_tar(make_bundle, keys, name, tools):
    assert (tools.HISTORY, tools.FRAME) == (HISTORY, FRAME)
    path = make_bundle("responder", name=name)
    assert path.is_dir() == (name == "bundle")
    bundle = _verify(path, keys)
    m = bundle.manifest
    assert (m.role, m.robot, m.actions) == ("responder", "go2", ("defer", "cover_0", "cover_1"))
    assert (m.obs.history_len, m.obs.frame_dim, len(m.obs.fields)) == (HISTORY, FRAME, FRAME)
    assert m.network.hidden == (16, 12) and m.network.activation == "tanh"
    assert [lay.activation for lay in m.network.layers] == ["tanh", "tanh", "identity"]
    assert m.source.member == "responder-0000" and m.source.hash_scheme == "pool-tensors-v1"
    assert m.safe_action == 0
    # actor + normaliser only, all float32, critic and the normaliser's count dropped
    assert sorted(bundle.tensors) == sorted([f"actor.{i}.{k}" for i in (0, 2, 4) for k in ("weight", "bias")]
                                            + [B.NORM_MEAN, B.NORM_VAR])
    assert all(t.dtype == np.float32 for t in bundle.tensors.values())
    src = tools.tensors(3)
    np.testing.assert_array_equal(bundle.tensors["actor.2.weight"], src["model.actor.2.weight"])
    np.testing.assert_allclose(bundle.tensors[B.NORM_VAR], src["obs_norm.var"].astype(np.float32))
    assert bundle.key_id == B.key_id(B.load_public_key(keys.public))


def test_initiator_defaults_and_env_field_names(tmp_path, keys, tools):
    env = pytest.importorskip("actors.env")
    tensors = tools.tensors(2, norm=False)
    # a frame of the env's initiator size gets the env's column names
    rng = np.random.default_rng(1)
    dim = env.INIT_FRAME_DIM
    tensors["model.actor.0.weight"] = rng.normal(0, 0.3, (16, 2 * dim)).astype(np.float32)
    stem = tools.write(tmp_path / "pool", "initiator", 0, tensors, obs_shape=[2, dim])
    manifest = B.export_bundle(B.read_pool_member(stem), B.load_private_key(keys.private), tmp_path / "b")
    assert manifest.robot == "g1" and manifest.actions == ("region_0", "region_1")
    assert manifest.safe_action is None
    assert manifest.obs.fields[0] == "t_norm" and manifest.obs.fields[-1] == "can_act"
    assert len(B.default_fields("responder", env.RESP_FRAME_BASE_DIM, 2)) == env.RESP_FRAME_BASE_DIM
    assert B.default_fields("responder", env.RESP_FRAME_BASE_DIM, 2)[env.RESP_CAN_ACT] == "can_act"
    assert B.NORM_MEAN not in _verify(tmp_path / "b", keys).tensors


def test_exports_a_member_written_by_the_league_pool(tmp_path, keys, tools):
    pool_mod = pytest.importorskip("league.pool")
    pool = pool_mod.LocalPolicyPool(tmp_path / "pool")
    info = pool.add("responder", tools.tensors(3), parent_id=None, learner_iteration=1, weights_version=1,
                    obs_shape=(HISTORY, FRAME), action_shape=())
    member = B.read_pool_member(tmp_path / "pool" / info.key)
    assert (member.member_id, member.role, member.content_hash) == (0, "responder", info.content_hash)
    B.export_bundle(member, B.load_private_key(keys.private), tmp_path / "b")
    assert _verify(tmp_path / "b", keys).manifest.source.member == info.key


def test_obs_layout_from_normaliser_when_metadata_is_flat(tmp_path, keys, tools):
    stem = tools.write(tmp_path / "pool", "responder", 0, tools.tensors(3), obs_shape=[HISTORY * FRAME])
    manifest, _ = B.build_bundle_contents(B.read_pool_member(stem))
    assert (manifest.obs.history_len, manifest.obs.frame_dim) == (HISTORY, FRAME)


def test_infer_layers_head_naming_and_ambiguity():
    root, pairs = B.infer_layers(["pi.actor.0.weight", "pi.actor.0.bias", "pi.actor_head.weight"], "relu")
    assert root == "pi." and pairs == [("pi.actor.0.weight", "pi.actor.0.bias"), ("pi.actor_head.weight", None)]
    with pytest.raises(B.BundleError, match="several actors"):
        B.infer_layers(["a.actor.0.weight", "b.actor.0.weight"], "tanh")
    assert B.infer_layers(["a.actor.0.weight", "b.actor.0.weight"], "tanh", "b.actor")[0] == "b."
    with pytest.raises(B.BundleError, match="no actor layers"):
        B.infer_layers(["critic.0.weight"], "tanh")


# ------------------------------------------------------------------------------------------- rejection
def test_tampered_weights_rejected(make_bundle, keys):
    path = make_bundle()
    blob = bytearray((path / B.WEIGHTS_FILE).read_bytes())
    blob[-3] ^= 0x01                      # one bit inside the last tensor's data
    (path / B.WEIGHTS_FILE).write_bytes(bytes(blob))
    with pytest.raises(B.BundleError, match="does not match the signed hash"):
        _verify(path, keys)


def test_re_saved_weights_with_manifest_hash_updated_rejected(make_bundle, keys):
    path = make_bundle()
    tensors = safetensors.numpy.load((path / B.WEIGHTS_FILE).read_bytes())
    tensors = {k: np.array(v) for k, v in tensors.items()}
    tensors["actor.4.bias"] += 1.0
    blob = safetensors.numpy.save(tensors)
    (path / B.WEIGHTS_FILE).write_bytes(blob)
    manifest = json.loads((path / B.MANIFEST_FILE).read_text())
    manifest["weights_sha256"] = hashlib.sha256(blob).hexdigest()
    (path / B.MANIFEST_FILE).write_text(json.dumps(manifest))
    with pytest.raises(B.BundleError, match="signature does not match"):
        _verify(path, keys)


def test_tampered_manifest_rejected(make_bundle, keys):
    path = make_bundle()
    manifest = json.loads((path / B.MANIFEST_FILE).read_text())
    manifest["robot"] = "g1"
    (path / B.MANIFEST_FILE).write_text(json.dumps(manifest))
    with pytest.raises(B.BundleError, match="signature does not match"):
        _verify(path, keys)


def test_wrong_key_rejected(make_bundle, other_keys):
    with pytest.raises(B.BundleError, match="signed by key .* not by the given public key"):
        _verify(make_bundle(), other_keys)


def test_forged_key_id_rejected(make_bundle, keys, other_keys):
    path = make_bundle()
    sig = json.loads((path / B.SIGNATURE_FILE).read_text())
    sig["key_id"] = B.key_id(B.load_public_key(other_keys.public))
    (path / B.SIGNATURE_FILE).write_text(json.dumps(sig))
    with pytest.raises(B.BundleError, match="signature does not match"):
        _verify(path, other_keys)


@pytest.mark.parametrize("missing", B.BUNDLE_FILES)
def test_missing_file_rejected(make_bundle, keys, missing):
    path = make_bundle()
    (path / missing).unlink()
    with pytest.raises(B.BundleError, match=f"missing {missing}"):
        _verify(path, keys)


@pytest.mark.parametrize("edit, message", [
    (lambda m: "{not json", "not valid JSON"),
    (lambda m: json.dumps({**m, "surprise": 1}), "unknown keys surprise"),
    (lambda m: json.dumps({k: v for k, v in m.items() if k != "obs"}), "missing obs"),
    (lambda m: json.dumps({**m, "obs": {**m["obs"], "history_len": "4"}}), "history_len must be an int"),
    (lambda m: json.dumps({**m, "network": {**m["network"], "layers": [["w", None]]}}), r"layers\[0\]"),
    (lambda m: json.dumps({**m, "format": "other/9"}), "format must be"),
    (lambda m: json.dumps([1, 2]), "must be a JSON object"),
])
def test_malformed_manifest_rejected(make_bundle, keys, edit, message):
    path = make_bundle()
    manifest = json.loads((path / B.MANIFEST_FILE).read_text())
    (path / B.MANIFEST_FILE).write_text(edit(manifest))
    with pytest.raises(B.BundleError, match=message):
        _verify(path, keys)


def test_malformed_signature_and_not_a_bundle(make_bundle, keys, tmp_path):
    path = make_bundle()
    (path / B.SIGNATURE_FILE).write_text('{"format": 1}')
    with pytest.raises(B.BundleError, match="signature is missing"):
        _verify(path, keys)
    junk = tmp_path / "junk.tar"
    junk.write_bytes(b"definitely not a tar")
    with pytest.raises(B.BundleError, match="neither a directory nor a readable tar"):
        _verify(junk, keys)
    with pytest.raises(B.BundleError, match="does not exist"):
        _verify(tmp_path / "nowhere", keys)


def test_pool_member_errors(tmp_path, tools):
    pool = tmp_path / "pool"
    stem = tools.write(pool, "responder", 0, tools.tensors(3))
    with pytest.raises(B.BundleError, match="responder-0001.json does not exist"):
        B.read_pool_member(pool / "responder-0001")
    meta = json.loads(stem.with_suffix(".json").read_text())
    stem.with_suffix(".json").write_text(json.dumps({k: v for k, v in meta.items() if k != "content_hash"}))
    # the safetensors metadata still carries the hash: tolerated
    assert B.read_pool_member(stem).content_hash == meta["content_hash"]
    stem.with_suffix(".safetensors").write_bytes(safetensors.numpy.save(tools.tensors(3)))
    with pytest.raises(B.BundleError, match="records no content hash"):
        B.read_pool_member(stem)
    stem.with_suffix(".json").write_text(json.dumps({**meta, "content_hash": "0" * 64}))
    with pytest.raises(B.BundleError, match="does not match its recorded content hash"):
        B.read_pool_member(stem)
    stem.with_suffix(".json").write_text(json.dumps({**meta, "role": "striker"}))
    with pytest.raises(B.BundleError, match="no valid role"):
        B.read_pool_member(stem)
    stem.with_suffix(".json").write_text("[")
    with pytest.raises(B.BundleError, match="not valid JSON"):
        B.read_pool_member(stem)


def test_tolerant_metadata_names(tmp_path, tools):
    tensors = tools.tensors(3)
    stem = tools.write(tmp_path / "pool", "responder", 2, tensors)
    meta = json.loads(stem.with_suffix(".json").read_text())
    alt = {"id": 2, "sha256": meta["content_hash"], "obs_shape": meta["obs_shape"]}
    stem.with_suffix(".json").write_text(json.dumps(alt))
    member = B.read_pool_member(stem)
    assert (member.member_id, member.role) == (2, "responder")


# ------------------------------------------------------------------------------------------- CLI
def _one_error_line(capsys) -> str:
    captured = capsys.readouterr()
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1, captured.err
    assert lines[0].startswith("error: ")
    return lines[0]


def test_cli_keygen_export_verify_info(tmp_path, capsys, tools):
    keydir = tmp_path / "keys"
    assert B.main(["keygen", "--out", str(keydir)]) == 0
    assert (keydir / B.PRIVATE_KEY_FILE).stat().st_mode & 0o777 == 0o600
    stem = tools.write(tmp_path / "pool", "initiator", 0, tools.tensors(2))
    out = tmp_path / "b.tar"
    assert B.main(["export", "--member", str(stem), "--key", str(keydir), "--out", str(out)]) == 0
    assert B.main(["verify", "--bundle", str(out), "--pubkey", str(keydir / B.PUBLIC_KEY_FILE)]) == 0
    assert "OK" in capsys.readouterr().out
    assert B.main(["info", "--bundle", str(out)]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["manifest"]["robot"] == "g1" and info["weights_intact"] and not info["signature_checked"]


def test_cli_bad_input_is_one_line_exit_2(tmp_path, make_bundle, keys, other_keys, capsys):
    path = make_bundle()
    assert B.main(["verify", "--bundle", str(path), "--pubkey", str(other_keys.public)]) == 2
    assert "signed by key" in _one_error_line(capsys)
    assert B.main(["verify", "--bundle", str(tmp_path / "none"), "--pubkey", str(keys.public)]) == 2
    assert "does not exist" in _one_error_line(capsys)
    assert B.main(["verify", "--bundle", str(path)]) == 2                      # argparse usage error
    assert "--pubkey" in _one_error_line(capsys)
    assert B.main(["export", "--member", str(tmp_path / "pool" / "initiator-0009"), "--key", str(keys.private),
                   "--out", str(tmp_path / "x")]) == 2
    assert "initiator-0009.json does not exist" in _one_error_line(capsys)
    assert not (tmp_path / "x").exists()
    assert B.main(["verify", "--bundle", str(path), "--pubkey", str(keys.private)]) == 2
    assert "public key" in _one_error_line(capsys)
    assert B.main(["keygen", "--out", str(keys.private.parent)]) == 2
    assert "refusing to overwrite" in _one_error_line(capsys)


def test_cli_refuses_to_overwrite_unless_forced(tmp_path, make_bundle, keys, capsys, tools):
    path = make_bundle(seed=0)
    before = {name: (path / name).read_bytes() for name in B.BUNDLE_FILES}
    stem = tools.write(tmp_path / "pool", "responder", 1, tools.tensors(3, seed=1))
    args = ["export", "--member", str(stem), "--key", str(keys.private), "--out", str(path)]
    assert B.main(args) == 2
    assert "refusing to overwrite" in _one_error_line(capsys)
    assert {name: (path / name).read_bytes() for name in B.BUNDLE_FILES} == before
    assert B.main([*args, "--force"]) == 0
    assert _verify(path, keys).manifest.source.member == "responder-0001"
    assert sorted(p.name for p in path.parent.iterdir() if p.name.startswith(".")) == []


def test_cli_subprocess_exit_code_on_tampered_bundle(make_bundle, keys):
    path = make_bundle()
    blob = bytearray((path / B.WEIGHTS_FILE).read_bytes())
    blob[-1] ^= 0x10
    (path / B.WEIGHTS_FILE).write_bytes(bytes(blob))
    proc = subprocess.run([sys.executable, "-m", "deploy.bundle", "verify", "--bundle", str(path),
                           "--pubkey", str(keys.public)], cwd=REPO, capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2
    assert len(proc.stderr.strip().splitlines()) == 1 and "tampered" in proc.stderr
