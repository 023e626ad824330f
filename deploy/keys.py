"""Signing keys: Ed25519 key pairs (the private key passphrase-encrypted), key ids, and the revocation list.

A key pair is two PEM files in a folder: ``signing_key.pem`` (PKCS#8, encrypted with the passphrase when
one is given; mode 0600) and ``signing_key.pub.pem``. A key id is the first 16 hex digits of sha256 over
the raw 32-byte public key. The revocation list (``revoked.json``, format :data:`REVOCATION_FORMAT`) names
key ids whose bundles a robot refuses, whatever they are signed with.

Calling loop (the lead makes a key once; a robot loads only the public half)::

    pair = generate_keypair(key_dir, passphrase=b"...")         # or: python -m deploy.bundle keygen
    key = load_private_key(pair.private, passphrase=b"...")     # export signs with it
    pub = load_public_key(pair.public)                          # on the robot
    revoked = load_revocations(store / REVOCATIONS_FILE)        # set of key ids
    check_not_revoked(key_id(pub), revoked, where="bundle b.tar")
"""

from __future__ import annotations

import hashlib
import json
import os
import time
from dataclasses import dataclass
from pathlib import Path

from cryptography.hazmat.primitives import serialization
from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PrivateKey, Ed25519PublicKey

from common.files import MemberFileError, atomic_write, atomic_write_json, read_limited
from deploy.manifest import BundleError, json_object

PRIVATE_KEY_FILE = "signing_key.pem"
PUBLIC_KEY_FILE = "signing_key.pub.pem"
REVOCATIONS_FILE = "revoked.json"
REVOCATION_FORMAT = "penalty-league/revocations/1"
#: Shortest passphrase keygen accepts.
MIN_PASSPHRASE = 8


@dataclass(frozen=True)
class KeyPair:
    """Paths of a saved signing key pair."""

    private: Path
    public: Path


def key_id(public_key: Ed25519PublicKey) -> str:
    """Short fingerprint of a public key: the first 16 hex digits of sha256 over its raw 32 bytes."""
    raw = public_key.public_bytes(serialization.Encoding.Raw, serialization.PublicFormat.Raw)
    return hashlib.sha256(raw).hexdigest()[:16]


def generate_keypair(out_dir: str | Path, *, passphrase: bytes | None, force: bool = False) -> KeyPair:
    """Create an Ed25519 key pair in ``out_dir``; the private key is encrypted with ``passphrase`` (None:
    unencrypted, which the CLI allows only with ``--no-passphrase``). Existing files are kept unless ``force``."""
    out = Path(out_dir)
    pair = KeyPair(private=out / PRIVATE_KEY_FILE, public=out / PUBLIC_KEY_FILE)
    if passphrase is not None and len(passphrase) < MIN_PASSPHRASE:
        raise BundleError(f"passphrase must have at least {MIN_PASSPHRASE} characters")
    for path in (pair.private, pair.public):
        if path.exists() and not force:
            raise BundleError(f"refusing to overwrite existing {path} (use --force)")
    if out.exists() and not out.is_dir():
        raise BundleError(f"key directory {out} exists and is not a directory")
    key = Ed25519PrivateKey.generate()
    encryption: serialization.KeySerializationEncryption = (
        serialization.BestAvailableEncryption(passphrase) if passphrase is not None
        else serialization.NoEncryption())
    private_pem = key.private_bytes(serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8, encryption)
    public_pem = key.public_key().public_bytes(serialization.Encoding.PEM,
                                               serialization.PublicFormat.SubjectPublicKeyInfo)
    atomic_write(pair.private, private_pem, mode=0o600)
    atomic_write(pair.public, public_pem, mode=0o644)
    return pair


def _key_path(path: str | Path, default_name: str) -> Path:
    p = Path(path)
    return p / default_name if p.is_dir() else p


def _read(path: Path, what: str) -> bytes:
    try:
        return read_limited(path, what, max_bytes=1 << 20)
    except MemberFileError as exc:
        raise BundleError(str(exc).replace(" is missing", " does not exist")) from None


def load_private_key(path: str | Path, passphrase: bytes | None = None) -> Ed25519PrivateKey:
    """An Ed25519 private key from a PEM file (or a key folder), decrypted with ``passphrase`` if encrypted."""
    p = _key_path(path, PRIVATE_KEY_FILE)
    data = _read(p, "private key")
    try:
        key = serialization.load_pem_private_key(data, password=passphrase)
    except TypeError as exc:
        if "encrypted" in str(exc) and passphrase is None:
            raise BundleError(f"{p} is encrypted: give its passphrase (--passphrase-file)") from None
        raise BundleError(f"{p} is not encrypted, but a passphrase was given") from None
    except ValueError as exc:
        if b"ENCRYPTED" in data:
            raise BundleError(f"{p}: wrong passphrase") from None
        raise BundleError(f"{p} is not a PEM private key ({exc})") from None
    if not isinstance(key, Ed25519PrivateKey):
        raise BundleError(f"{p} holds a {type(key).__name__}, not an Ed25519 private key")
    return key


def load_public_key(path: str | Path) -> Ed25519PublicKey:
    """An Ed25519 public key from a PEM file (or a key folder made by :func:`generate_keypair`)."""
    p = _key_path(path, PUBLIC_KEY_FILE)
    data = _read(p, "public key")
    try:
        key = serialization.load_pem_public_key(data)
    except (ValueError, TypeError) as exc:
        raise BundleError(f"{p} is not a PEM public key ({exc})") from None
    if not isinstance(key, Ed25519PublicKey):
        raise BundleError(f"{p} holds a {type(key).__name__}, not an Ed25519 public key")
    return key


def read_passphrase(path: str | Path) -> bytes:
    """A passphrase from the first line of a file (which must not be readable by others)."""
    p = Path(path)
    data = _read(p, "passphrase file")
    if os.name == "posix" and p.stat().st_mode & 0o077:
        raise BundleError(f"passphrase file {p} is readable by group or others (chmod 600 it)")
    lines = data.decode("utf-8", errors="strict").splitlines()
    if not lines or not lines[0]:
        raise BundleError(f"passphrase file {p} is empty")
    return lines[0].encode("utf-8")


# ------------------------------------------------------------------------------------------- revocation
def load_revocations(path: str | Path) -> frozenset[str]:
    """Key ids in the revocation list at ``path`` (an absent file is an empty list)."""
    p = Path(path)
    if not p.exists():
        return frozenset()
    try:
        obj = json.loads(_read(p, "revocation list").decode("utf-8"))
        top = json_object(obj, f"revocation list {p}", required=("format", "revoked"))
        if top["format"] != REVOCATION_FORMAT or not isinstance(top["revoked"], list):
            raise BundleError(f"revocation list {p} must be {REVOCATION_FORMAT!r} with a list 'revoked'")
        ids = []
        for entry in top["revoked"]:
            e = json_object(entry, f"revocation list {p} entry", required=("key_id",), optional=("reason", "time"))
            if not isinstance(e["key_id"], str) or len(e["key_id"]) != 16:
                raise BundleError(f"revocation list {p}: key_id must be 16 hex digits, got {e['key_id']!r}")
            ids.append(e["key_id"])
    except (UnicodeDecodeError, ValueError) as exc:
        if isinstance(exc, BundleError):
            raise
        raise BundleError(f"revocation list {p} is not valid JSON ({exc})") from None
    return frozenset(ids)


def revoke(path: str | Path, revoked_key_id: str, reason: str = "") -> bool:
    """Add ``revoked_key_id`` to the list at ``path`` (atomic); False if it was already there."""
    if len(revoked_key_id) != 16 or any(c not in "0123456789abcdef" for c in revoked_key_id):
        raise BundleError(f"key id must be 16 hex digits, got {revoked_key_id!r}")
    p = Path(path)
    if revoked_key_id in load_revocations(p):
        return False
    entries = json.loads(p.read_text(encoding="utf-8"))["revoked"] if p.exists() else []
    entries.append({"key_id": revoked_key_id, "reason": reason, "time": time.time()})
    atomic_write_json(p, {"format": REVOCATION_FORMAT, "revoked": entries})
    return True


def check_not_revoked(signer: str, revoked: frozenset[str], where: str) -> None:
    """``BundleError`` if ``signer`` is on the revocation list."""
    if signer in revoked:
        raise BundleError(f"{where} is signed by revoked key {signer}")


__all__ = [
    "KeyPair", "PRIVATE_KEY_FILE", "PUBLIC_KEY_FILE", "REVOCATIONS_FILE", "check_not_revoked",
    "generate_keypair", "key_id", "load_private_key", "load_public_key", "load_revocations", "read_passphrase",
    "revoke",
]
