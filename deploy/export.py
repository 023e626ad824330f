"""Export: a finished pool member becomes a signed bundle (training side; numpy, no torch).

A bundle is an uncompressed ``.tar`` (or a folder) of three files: ``policy.safetensors`` (the actor's
float32 tensors and the optional observation normaliser ``obs_mean`` / ``obs_var``; no critic),
``manifest.json`` (:class:`deploy.manifest.Manifest`) and ``signature`` (JSON ``{format, algorithm:
"ed25519", key_id, signature}`` over :func:`deploy.manifest.signed_message`).

Calling loop (the lead, once per release)::

    member = read_pool_member(run_dir / "pool" / "responder-0007")     # hash-checked (common.files)
    key = load_private_key(key_dir, passphrase=b"...")                  # deploy.keys
    manifest = export_bundle(member, key, "go2-v7.tar", env=cfg.env, version=7)
"""

from __future__ import annotations

import base64
import hashlib
import io
import json
import os
import re
import shutil
import tarfile
import tempfile
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import safetensors.numpy
from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PrivateKey

from common.files import MemberFileError, atomic_write, fsync_dir, read_member
from configs.schema import EnvConfig
from deploy.keys import key_id
from deploy.manifest import (
    ACTIVATIONS,
    BUNDLE_FORMAT,
    EST_NORM_MEAN,
    EST_NORM_VAR,
    NORM_MEAN,
    NORM_VAR,
    ROLE_ROBOT,
    ROLES,
    BundleError,
    Estimator,
    Layer,
    Manifest,
    Network,
    ObsLayout,
    Source,
    default_range,
    signed_message,
)
from deploy.tensors import check_tensors

WEIGHTS_FILE = "policy.safetensors"
MANIFEST_FILE = "manifest.json"
SIGNATURE_FILE = "signature"
BUNDLE_FILES = (WEIGHTS_FILE, MANIFEST_FILE, SIGNATURE_FILE)
SIGNATURE_FORMAT = "penalty-league/bundle-signature/2"

#: Observation column names in the order ``actors.env.PenaltyEnv`` builds its frames (used when the member's
#: metadata names none; any other frame size gets ``frame_<i>``).
_INITIATOR_FIELDS = (
    "t_norm", "ball_x", "ball_y", "ball_z", "ball_vx", "ball_vy", "ball_vz",
    "pelvis_rel_ball_x", "pelvis_rel_ball_y", "pelvis_rel_ball_z", "pelvis_vx", "pelvis_vy", "pelvis_vz",
    "yaw_cos", "yaw_sin", "keeper_rel_goal_x", "keeper_rel_goal_y", "keeper_vx", "keeper_vy", "aim_target_y",
    "can_act",
)
_RESPONDER_FIELDS = (
    "t_norm", "ball_x", "ball_y", "ball_z", "ball_vx", "ball_vy", "ball_vz",
    "pelvis_x", "pelvis_y", "pelvis_z", "pelvis_vx", "pelvis_vy", "pelvis_vz",
    "left_foot_rel_ball_x", "left_foot_rel_ball_y", "left_foot_rel_ball_z",
    "right_foot_rel_ball_x", "right_foot_rel_ball_y", "right_foot_rel_ball_z",
    "shooter_yaw_cos", "shooter_yaw_sin", "keeper_rel_goal_x", "keeper_rel_goal_y", "keeper_vx", "keeper_vy",
    "keeper_z", "keeper_up_z", "keeper_mode", "keeper_target_y", "can_act",
)


def default_fields(role: str, frame_dim: int, num_regions: int) -> tuple[str, ...]:
    """Column names for a ``role`` frame of ``frame_dim`` values (the env's layout where it matches)."""
    if role == "initiator" and frame_dim == len(_INITIATOR_FIELDS):
        return _INITIATOR_FIELDS
    if role == "responder" and frame_dim == len(_RESPONDER_FIELDS):
        return _RESPONDER_FIELDS
    if role == "responder" and frame_dim == len(_RESPONDER_FIELDS) + num_regions:
        return _RESPONDER_FIELDS + tuple(f"y_hat_{k}" for k in range(num_regions))
    return tuple(f"frame_{i}" for i in range(frame_dim))


def action_names(role: str, n_actions: int, wait_action: str = "defer") -> tuple[str, ...]:
    """``region_k`` for the initiator (K actions); ``defer`` (or ``wait`` under ``env.wait_action: keep``)
    then ``cover_k`` for the responder (K + 1)."""
    if role == "initiator":
        return tuple(f"region_{k}" for k in range(n_actions))
    return ("defer" if wait_action == "defer" else "wait", *(f"cover_{k}" for k in range(n_actions - 1)))


# ------------------------------------------------------------------------------------------- pool members
@dataclass(frozen=True)
class PoolMember:
    """A hash-checked pool member as ``deploy/`` sees it."""

    key: str
    member_id: int
    role: str
    content_hash: str
    tensors: dict[str, np.ndarray]
    metadata: dict[str, Any]


def read_pool_member(stem: str | Path) -> PoolMember:
    """Read ``<stem>.safetensors`` + ``<stem>.json`` (``stem`` = ``POOL_DIR/<role>-<id>``) with the pool's
    own reader (:func:`common.files.read_member`: the content hash is checked); role and id must agree with
    the file name."""
    try:
        files = read_member(stem)
    except MemberFileError as exc:
        raise BundleError(str(exc).replace(" is missing", " does not exist")) from None
    m = re.fullmatch(r"(initiator|responder)-(\d+)", files.key)
    role, member_id = files.info.get("role"), files.info.get("member_id")
    if role not in ROLES:
        raise BundleError(f"pool member {files.key} has no valid role (got {role!r}; expected one of {ROLES})")
    if isinstance(member_id, bool) or not isinstance(member_id, int) or member_id < 0:
        raise BundleError(f"pool member {files.key} has no valid member_id (got {member_id!r})")
    if m is None or (m.group(1), int(m.group(2))) != (role, member_id):
        raise BundleError(f"pool member {files.key} describes {role}-{member_id}, not its own file name")
    return PoolMember(key=files.key, member_id=member_id, role=role, content_hash=files.info["content_hash"],
                      tensors=files.tensors, metadata=files.info)


def infer_layers(tensor_names: Sequence[str], activation: str,
                 actor_prefix: str | None = None) -> tuple[str, list[tuple[str, str | None]]]:
    """Find the actor MLP among ``tensor_names``: ``<p>actor.<i>.weight`` by index, then ``<p>actor_head.weight``.

    Returns the name root ``<p>`` (stripped in the bundle) and (weight, bias-or-None) pairs in order. With
    several candidate actors ``actor_prefix`` must name one.
    """
    if activation not in ACTIVATIONS:
        raise BundleError(f"activation must be one of {ACTIVATIONS}, got {activation!r}")
    names = set(tensor_names)
    pattern = re.compile(r"^(?P<root>(?:.*\.)?)actor\.(?P<idx>\d+)\.weight$")
    found: dict[str, list[tuple[int, str]]] = {}
    for name in names:
        mm = pattern.match(name)
        if mm:
            found.setdefault(mm.group("root") + "actor", []).append((int(mm.group("idx")), name))
    for name in names:
        if name.endswith("actor_head.weight"):
            found.setdefault(name[: -len("_head.weight")], [])
    if actor_prefix is not None:
        if actor_prefix not in found:
            raise BundleError(f"no actor tensors under prefix {actor_prefix!r} (found {sorted(found) or 'none'})")
        prefix = actor_prefix
    elif len(found) == 1:
        prefix = next(iter(found))
    elif not found:
        raise BundleError("no actor layers found (expected tensors named like actor.0.weight or actor_head.weight)")
    else:
        raise BundleError(f"several actors found ({', '.join(sorted(found))}); choose one with --actor-prefix")
    weights = [w for _, w in sorted(found[prefix])]
    if prefix + "_head.weight" in names:
        weights.append(prefix + "_head.weight")
    pairs: list[tuple[str, str | None]] = []
    for w in weights:
        b = w[: -len("weight")] + "bias"
        pairs.append((w, b if b in names else None))
    return prefix[: -len("actor")], pairs


def _float32(arr: np.ndarray, name: str) -> np.ndarray:
    a = np.asarray(arr)
    if a.dtype.kind not in "biuf":
        raise BundleError(f"tensor {name} has non-numeric dtype {a.dtype}")
    out = np.ascontiguousarray(a, dtype=np.float32)
    if not np.all(np.isfinite(out)):
        raise BundleError(f"tensor {name} has non-finite values (after conversion to float32)")
    return out


def _norm_tensor(tensors: Mapping[str, np.ndarray], root: str, kind: str) -> np.ndarray | None:
    for name in (f"{root}obs_norm.{kind}", f"obs_norm.{kind}", f"{root}obs_{kind}", f"obs_{kind}"):
        if name in tensors:
            return np.asarray(tensors[name])
    return None


def estimator_contents(directory: str | Path) -> tuple[Estimator, dict[str, np.ndarray]]:
    """The bundle's view of a frozen intent estimator directory (``learners.estimator``; hash-checked on load)."""
    from learners.estimator import EstimatorModel

    try:
        model = EstimatorModel.load(directory)
    except (OSError, ValueError, KeyError) as exc:
        raise BundleError(f"intent estimator {directory}: {exc}") from None
    tensors = model.tensors()
    out = {f"estimator.{k}": _float32(v, k) for k, v in tensors.items() if k.startswith("net.")}
    names = sorted((k for k in out if k.endswith(".weight")), key=lambda k: int(k.split(".")[2]))
    layers = tuple(Layer(weight=w, bias=w[:-len("weight")] + "bias" if w[:-len("weight")] + "bias" in out else None,
                         activation="identity" if i == len(names) - 1 else "tanh") for i, w in enumerate(names))
    if float(np.asarray(tensors["obs_norm.count"]).reshape(-1)[0]) > 0:
        out[EST_NORM_MEAN] = _float32(tensors["obs_norm.mean"], "estimator normaliser mean")
        out[EST_NORM_VAR] = _float32(tensors["obs_norm.var"], "estimator normaliser var")
    est = Estimator(history_len=model.obs_shape[0], frame_dim=model.obs_shape[1], num_sides=model.num_sides,
                    layers=layers, norm_eps=model.normalizer.eps, norm_clip=model.normalizer.clip)
    return est, out


def build_bundle_contents(member: PoolMember, *, env: EnvConfig, version: int, activation: str | None = None,
                          actor_prefix: str | None = None, fields: Sequence[str] | None = None,
                          norm_eps: float = 1e-8, norm_clip: float = 10.0, estimator: str | Path | None = None,
                          created_time: float | None = None) -> tuple[Manifest, dict[str, np.ndarray]]:
    """The manifest (``weights_sha256`` not yet filled) and float32 tensors of ``member``'s bundle.

    The observation layout is the member's ``obs_shape`` ``[history_len, frame_dim]``, which must match the
    env's ``timing.history_len``; the action count comes from the last layer, the robot from the role. A
    responder trained on frames with ŷ takes its frozen intent estimator from the directory ``estimator``
    (the run's ``env.estimator``) into the bundle: the robot sends frames without ŷ and the runner appends it.
    """
    meta = member.metadata
    act = activation or meta.get("activation") or "tanh"
    root, pairs = infer_layers(list(member.tensors), act, actor_prefix)
    out: dict[str, np.ndarray] = {}
    layers: list[Layer] = []
    for i, (w, b) in enumerate(pairs):
        wn, bn = w[len(root):], (b[len(root):] if b is not None else None)
        out[wn] = _float32(member.tensors[w], w)
        if b is not None and bn is not None:
            out[bn] = _float32(member.tensors[b], b)
        layers.append(Layer(weight=wn, bias=bn, activation="identity" if i == len(pairs) - 1 else act))
    in_dim = int(out[layers[0].weight].shape[-1])
    obs_shape = meta.get("obs_shape")
    if not (isinstance(obs_shape, list) and len(obs_shape) == 2 and all(isinstance(v, int) for v in obs_shape)):
        raise BundleError(f"pool member {member.key} records no 2-D obs_shape [history_len, frame_dim]")
    history_len, frame_dim = obs_shape
    if history_len * frame_dim != in_dim:
        raise BundleError(f"obs layout {history_len}x{frame_dim} does not match the network input {in_dim}")
    if history_len != env.timing.history_len:
        raise BundleError(f"pool member {member.key} was trained on histories of {history_len} frames but the "
                          f"env config says timing.history_len {env.timing.history_len}")
    mean, var = _norm_tensor(member.tensors, root, "mean"), _norm_tensor(member.tensors, root, "var")
    if (mean is None) != (var is None):
        raise BundleError(f"pool member {member.key} carries only one of the normaliser's mean and var")
    if mean is not None and var is not None:
        out[NORM_MEAN], out[NORM_VAR] = _float32(mean, "normaliser mean"), _float32(var, "normaliser var")
    role = member.role
    robot = ROLE_ROBOT[role]
    n_actions = int(out[layers[-1].weight].shape[0])
    names = tuple(fields) if fields else tuple(
        meta.get("obs_fields") or default_fields(role, frame_dim, n_actions if role == "initiator" else n_actions - 1))
    ranges = [default_range(f) for f in names]
    est = None
    if estimator and role == "responder" and frame_dim != len(_RESPONDER_FIELDS):
        est, est_tensors = estimator_contents(estimator)
        out.update(est_tensors)
    elif role == "responder" and frame_dim == len(_RESPONDER_FIELDS) + n_actions - 1:
        raise BundleError(f"pool member {member.key} reads the intent estimator's ŷ; export it with the run's "
                          f"env.estimator (its config names none)")
    from swbc.robots import g1, go2

    manifest = Manifest(
        role=role, robot=robot, version=version, num_joints=(g1 if robot == "g1" else go2).NUM_JOINTS,
        obs=ObsLayout(history_len=history_len, frame_dim=frame_dim, fields=names,
                      low=tuple(r[0] for r in ranges), high=tuple(r[1] for r in ranges),
                      norm_eps=norm_eps, norm_clip=norm_clip),
        actions=tuple(meta.get("action_names") or action_names(role, n_actions, env.wait_action)),
        network=Network(hidden=tuple(int(out[lay.weight].shape[0]) for lay in layers[:-1]), activation=act,
                        layers=tuple(layers), head=str(meta.get("head", "categorical")),
                        hazard_step=float(meta.get("hazard_step", 0.0))),
        source=Source(member=member.key, member_id=member.member_id, content_hash=member.content_hash),
        weights_sha256="0" * 64, created_time=time.time() if created_time is None else created_time, env=env,
        estimator=est,
    )
    check_tensors(manifest, out)
    return manifest, out


def sign_bundle(manifest: Manifest, tensors: Mapping[str, np.ndarray],
                key: Ed25519PrivateKey) -> tuple[Manifest, dict[str, bytes]]:
    """Serialise ``tensors``, fill ``manifest.weights_sha256`` and sign; return the manifest and file bytes."""
    check_tensors(manifest, tensors)
    blob = safetensors.numpy.save({k: np.ascontiguousarray(v) for k, v in sorted(tensors.items())},
                                  metadata={"format": BUNDLE_FORMAT})
    data = manifest.to_dict()
    data["weights_sha256"] = hashlib.sha256(blob).hexdigest()
    final = Manifest.from_dict(data)
    signature = {"format": SIGNATURE_FORMAT, "algorithm": "ed25519", "key_id": key_id(key.public_key()),
                 "signature": base64.b64encode(key.sign(signed_message(final))).decode("ascii")}
    files = {WEIGHTS_FILE: blob,
             MANIFEST_FILE: (json.dumps(final.to_dict(), indent=2, sort_keys=True) + "\n").encode("utf-8"),
             SIGNATURE_FILE: (json.dumps(signature, indent=2, sort_keys=True) + "\n").encode("utf-8")}
    return final, files


def tar_bytes(files: Mapping[str, bytes], mtime: float) -> bytes:
    """The three bundle files as an uncompressed POSIX tar, in :data:`BUNDLE_FILES` order."""
    buf = io.BytesIO()
    with tarfile.open(fileobj=buf, mode="w", format=tarfile.PAX_FORMAT) as tar:
        for name in BUNDLE_FILES:
            info = tarfile.TarInfo(name)
            info.size, info.mode, info.mtime = len(files[name]), 0o644, int(mtime)
            tar.addfile(info, io.BytesIO(files[name]))
    return buf.getvalue()


def write_bundle(files: Mapping[str, bytes], out: str | Path, *, force: bool = False) -> Path:
    """Write bundle files to ``out`` (a ``.tar`` file, or a folder) atomically; refuse to overwrite unless ``force``."""
    out_path = Path(out)
    if (out_path.exists() or out_path.is_symlink()) and not force:
        raise BundleError(f"refusing to overwrite existing {out_path} (use --force)")
    if out_path.suffix == ".tar":
        if out_path.is_dir():
            raise BundleError(f"{out_path} is a directory; cannot replace it with a .tar bundle")
        return atomic_write(out_path, tar_bytes(files, time.time()))
    if out_path.exists() and not out_path.is_dir():
        raise BundleError(f"{out_path} exists and is not a directory; cannot replace it with a bundle directory")
    out_path.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out_path.name}.", suffix=".tmp", dir=out_path.parent))
    try:
        for name in BUNDLE_FILES:
            atomic_write(tmp / name, files[name])
        if out_path.exists():
            old = out_path.with_name(f".{out_path.name}.old-{os.getpid()}-{time.monotonic_ns()}")
            os.replace(out_path, old)
            os.replace(tmp, out_path)
            shutil.rmtree(old, ignore_errors=True)
        else:
            os.replace(tmp, out_path)
        fsync_dir(out_path.parent)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return out_path


def export_bundle(member: PoolMember, key: Ed25519PrivateKey, out: str | Path, *, env: EnvConfig, version: int,
                  force: bool = False, **options: Any) -> Manifest:
    """Build, sign and write the bundle of ``member`` (``options``: see :func:`build_bundle_contents`)."""
    out_path = Path(out)
    if (out_path.exists() or out_path.is_symlink()) and not force:
        raise BundleError(f"refusing to overwrite existing {out_path} (use --force)")
    manifest, tensors = build_bundle_contents(member, env=env, version=version, **options)
    final, files = sign_bundle(manifest, tensors, key)
    write_bundle(files, out_path, force=force)
    return final


__all__ = [
    "BUNDLE_FILES", "MANIFEST_FILE", "PoolMember", "SIGNATURE_FILE", "SIGNATURE_FORMAT", "WEIGHTS_FILE",
    "action_names", "build_bundle_contents", "default_fields", "export_bundle", "infer_layers",
    "read_pool_member", "sign_bundle", "tar_bytes", "write_bundle",
]
