"""Verification: the robot side's only way from bundle bytes to a policy it may run.

:func:`load_bundle` checks, in order: the three files are there exactly once each and nothing else is (a
``.tar`` is read in memory, nothing is extracted; duplicate members, non-regular members and members over
:data:`MAX_FILE_BYTES` are refused), the manifest parses strictly, the signer is the given public key and not
revoked, the Ed25519 signature matches the manifest, the weights hash to the signed value, the tensors fit
the declared layers, and (when ``robot`` is given) the bundle is for this robot with this joint count. Any
failure is a :class:`~deploy.manifest.BundleError` with one line.

Calling loop (a robot, at every start and for every bundle offered)::

    bundle = load_bundle(path_or_tar_bytes, load_public_key(pub), revoked=load_revocations(rev), robot="go2")
    policy = MlpPolicy(bundle)                              # deploy.policy_runtime
"""

from __future__ import annotations

import base64
import hashlib
import io
import json
import tarfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from cryptography.exceptions import InvalidSignature
from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PublicKey

from common.files import MemberFileError, load_tensors, read_limited
from deploy.export import BUNDLE_FILES, MANIFEST_FILE, SIGNATURE_FILE, SIGNATURE_FORMAT, WEIGHTS_FILE
from deploy.keys import check_not_revoked, key_id
from deploy.manifest import BundleError, Manifest, json_object, parse_manifest, signed_message
from deploy.tensors import check_tensors

#: Largest file a bundle may hold (a game policy is a few hundred kB).
MAX_FILE_BYTES = 16 * 1024 * 1024
#: Largest bundle (tar) accepted as a whole, from disk or over the network.
MAX_BUNDLE_BYTES = 3 * MAX_FILE_BYTES + 64 * 1024


@dataclass(frozen=True)
class Bundle:
    """A verified bundle: manifest, float32 tensors, signer key id, where it came from, and its tar bytes."""

    manifest: Manifest
    tensors: dict[str, np.ndarray]
    key_id: str
    source: str
    files: dict[str, bytes]


def _read_tar(data: bytes, where: str) -> dict[str, bytes]:
    files: dict[str, bytes] = {}
    try:
        with tarfile.open(fileobj=io.BytesIO(data), mode="r:") as tar:
            for member in tar.getmembers():
                name = member.name[2:] if member.name.startswith("./") else member.name
                if name not in BUNDLE_FILES:
                    raise BundleError(f"{where}: unexpected member {member.name!r} (a bundle holds only "
                                      f"{', '.join(BUNDLE_FILES)})")
                if not member.isfile():
                    raise BundleError(f"{where}: {name} is not a regular file")
                if name in files:
                    raise BundleError(f"{where}: {name} appears twice")
                if member.size > MAX_FILE_BYTES:
                    raise BundleError(f"{where}: {name} is larger than {MAX_FILE_BYTES} bytes")
                fh = tar.extractfile(member)
                if fh is None:
                    raise BundleError(f"{where}: {name} cannot be read")
                files[name] = fh.read()
    except (tarfile.TarError, OSError, EOFError) as exc:
        raise BundleError(f"{where} is neither a directory nor a readable tar ({exc})") from None
    return files


def read_bundle_files(source: str | Path | bytes) -> tuple[dict[str, bytes], str]:
    """The three files of a bundle (folder, ``.tar`` path or tar bytes) and a name for messages."""
    if isinstance(source, (bytes, bytearray, memoryview)):
        data, where = bytes(source), "bundle (received)"
        if len(data) > MAX_BUNDLE_BYTES:
            raise BundleError(f"{where} is larger than {MAX_BUNDLE_BYTES} bytes")
        files = _read_tar(data, where)
    else:
        p = Path(source)
        where = f"bundle {p}"
        if not p.exists():
            raise BundleError(f"{where} does not exist")
        try:
            if p.is_dir():
                files = {n: read_limited(p / n, f"{where}: file", MAX_FILE_BYTES)
                         for n in BUNDLE_FILES if (p / n).is_file()}
            else:
                files = _read_tar(read_limited(p, "bundle", MAX_BUNDLE_BYTES), where)
        except MemberFileError as exc:
            raise BundleError(str(exc)) from None
    for name in BUNDLE_FILES:
        if name not in files:
            raise BundleError(f"{where} is missing {name}")
    return files, where


def parse_signature(data: bytes, where: str) -> tuple[str, bytes]:
    """(signer key id, 64 raw signature bytes) of a ``signature`` file."""
    try:
        obj = json.loads(data.decode("utf-8"))
        sig = json_object(obj, "signature", required=("format", "algorithm", "key_id", "signature"))
        if sig["format"] != SIGNATURE_FORMAT or sig["algorithm"] != "ed25519":
            raise BundleError(f"signature must be {SIGNATURE_FORMAT!r} ed25519, got {sig['format']!r} "
                              f"{sig['algorithm']!r}")
        if not isinstance(sig["key_id"], str) or not isinstance(sig["signature"], str):
            raise BundleError("signature key_id and signature must be strings")
        raw = base64.b64decode(sig["signature"], validate=True)
    except BundleError as exc:
        raise BundleError(f"{where}: {exc}") from None
    except (UnicodeDecodeError, ValueError) as exc:
        raise BundleError(f"{where}: signature file is malformed ({exc})") from None
    if len(raw) != 64:
        raise BundleError(f"{where}: signature must be 64 bytes, got {len(raw)}")
    return sig["key_id"], raw


def load_bundle(source: str | Path | bytes, public_key: Ed25519PublicKey, *, revoked: frozenset[str] = frozenset(),
                robot: str | None = None) -> Bundle:
    """Verify and load a bundle (see the module docstring); :class:`BundleError` if any check fails."""
    files, where = read_bundle_files(source)
    manifest = parse_manifest(files[MANIFEST_FILE], where)
    signer, raw = parse_signature(files[SIGNATURE_FILE], where)
    expected = key_id(public_key)
    check_not_revoked(expected, revoked, where)
    if signer != expected:
        raise BundleError(f"{where} was signed by key {signer}, not by the given public key {expected}")
    try:
        public_key.verify(raw, signed_message(manifest))
    except InvalidSignature:
        raise BundleError(f"{where}: signature does not match the manifest (tampered manifest or wrong key)") from None
    actual = hashlib.sha256(files[WEIGHTS_FILE]).hexdigest()
    if actual != manifest.weights_sha256:
        raise BundleError(f"{where}: {WEIGHTS_FILE} does not match the signed hash "
                          f"(sha256 {actual[:12]}… vs {manifest.weights_sha256[:12]}…): tampered or corrupt")
    try:
        tensors = load_tensors(files[WEIGHTS_FILE], f"{where}: {WEIGHTS_FILE}")
        check_tensors(manifest, tensors)
    except (BundleError, MemberFileError) as exc:
        raise BundleError(f"{where}: {exc}") from None
    if robot is not None:
        check_robot(manifest, robot, where)
    return Bundle(manifest=manifest, tensors=tensors, key_id=signer, source=where, files=files)


def check_robot(manifest: Manifest, robot: str, where: str) -> None:
    """``BundleError`` unless the bundle is for ``robot`` and its joint count is that robot's."""
    if manifest.robot != robot:
        raise BundleError(f"{where} is for robot {manifest.robot}, not {robot}")
    from swbc.robots import g1, go2

    joints = (g1 if robot == "g1" else go2).NUM_JOINTS
    if manifest.num_joints != joints:
        raise BundleError(f"{where} was made for {manifest.num_joints} joints; this {robot} has {joints}")


def inspect_bundle(source: str | Path | bytes) -> tuple[Manifest, str, bool]:
    """(manifest, signer key id, weights match the manifest hash) without checking the signature."""
    files, where = read_bundle_files(source)
    manifest = parse_manifest(files[MANIFEST_FILE], where)
    signer, _ = parse_signature(files[SIGNATURE_FILE], where)
    return manifest, signer, hashlib.sha256(files[WEIGHTS_FILE]).hexdigest() == manifest.weights_sha256


__all__ = ["Bundle", "MAX_BUNDLE_BYTES", "MAX_FILE_BYTES", "check_robot", "inspect_bundle", "load_bundle",
           "parse_signature", "read_bundle_files"]
