"""The robot's bundle store: verified, monotonic, atomic installs and a record of what is installed.

Layout of a store folder (one per robot)::

    STORE/installed.json        what is installed now (format STORE_FORMAT): robot, version, key id,
                                weights sha256, bundle file, time; written last, atomically (the switch)
    STORE/bundles/v000007.tar   every bundle ever installed, as verified tar bytes
    STORE/revoked.json          revocation list (deploy.keys); bundles by these keys are refused
    STORE/install.log           one JSON line per install or refusal (append-only)

:meth:`BundleStore.install` verifies the bundle fully (:func:`deploy.verify.load_bundle` with this store's
revocation list and robot), then refuses any version not newer than the installed one (no rollback, no
re-install of the same version), writes the tar and only then the record. A crash at any point leaves the
previous record in force. Refusals raise :class:`InstallRefused` (a ``BundleError``; one line) and are logged.

Calling loop (the CLI ``install``, and the runner for bundles pushed over Zenoh)::

    store = BundleStore(store_dir, robot="go2")
    result = store.install(tar_bytes_or_path, public_key)     # InstallRefused if not newer, bad, revoked
    bundle = store.load_installed(public_key)                 # re-verified at every start
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PublicKey

from common.files import atomic_write, atomic_write_json
from deploy.export import tar_bytes
from deploy.keys import REVOCATIONS_FILE, load_revocations
from deploy.manifest import ROBOTS, BundleError, json_object
from deploy.verify import Bundle, load_bundle

STORE_FORMAT = "penalty-league/installed/1"
RECORD_FILE = "installed.json"
LOG_FILE = "install.log"
BUNDLES_DIR = "bundles"


class InstallRefused(BundleError):
    """A bundle was not installed (bad, revoked, for another robot, or not newer than the installed one)."""


@dataclass(frozen=True)
class InstalledRecord:
    """What a store has installed."""

    robot: str
    version: int
    key_id: str
    weights_sha256: str
    role: str
    source_member: str
    bundle_file: str
    installed_time: float

    def to_dict(self) -> dict[str, Any]:
        return {"format": STORE_FORMAT, "robot": self.robot, "version": self.version, "key_id": self.key_id,
                "weights_sha256": self.weights_sha256, "role": self.role, "source_member": self.source_member,
                "bundle_file": self.bundle_file, "installed_time": self.installed_time}

    @classmethod
    def from_dict(cls, data: Any, where: str) -> InstalledRecord:
        d = json_object(data, where, required=("format", "robot", "version", "key_id", "weights_sha256", "role",
                                               "source_member", "bundle_file", "installed_time"))
        if d["format"] != STORE_FORMAT or d["robot"] not in ROBOTS or isinstance(d["version"], bool) \
                or not isinstance(d["version"], int) or d["version"] < 1:
            raise BundleError(f"{where} is malformed")
        return cls(**{k: d[k] for k in cls.__dataclass_fields__})


class BundleStore:
    """One robot's store folder (see the module docstring)."""

    def __init__(self, root: str | Path, robot: str | None = None) -> None:
        self.root = Path(root)
        if self.root.exists() and not self.root.is_dir():
            raise BundleError(f"store {self.root} exists and is not a directory")
        record = self.installed()
        if robot is None and record is None:
            raise BundleError(f"store {self.root} has nothing installed yet: give --robot")
        if robot is not None and robot not in ROBOTS:
            raise BundleError(f"robot must be one of {ROBOTS}, got {robot!r}")
        if robot is not None and record is not None and record.robot != robot:
            raise BundleError(f"store {self.root} belongs to robot {record.robot}, not {robot}")
        self.robot: str = robot if robot is not None else record.robot  # type: ignore[union-attr]

    @property
    def revocations_path(self) -> Path:
        return self.root / REVOCATIONS_FILE

    def installed(self) -> InstalledRecord | None:
        """The current record, or None when nothing is installed."""
        path = self.root / RECORD_FILE
        if not path.exists():
            return None
        try:
            data = json.loads(path.read_text(encoding="utf-8"))
        except (OSError, ValueError) as exc:
            raise BundleError(f"store record {path} is unreadable ({exc})") from None
        return InstalledRecord.from_dict(data, f"store record {path}")

    def _log(self, event: dict[str, Any]) -> None:
        self.root.mkdir(parents=True, exist_ok=True)
        with open(self.root / LOG_FILE, "a", encoding="utf-8") as fh:
            fh.write(json.dumps({"time": time.time(), **event}, sort_keys=True) + "\n")

    def verify(self, source: str | Path | bytes, public_key: Ed25519PublicKey) -> Bundle:
        """Fully verify ``source`` for this store's robot and revocation list, and check it is newer."""
        bundle = load_bundle(source, public_key, revoked=load_revocations(self.revocations_path), robot=self.robot)
        record = self.installed()
        v = bundle.manifest.version
        if record is not None and v <= record.version:
            what = "the same version as" if v == record.version else "older than"
            raise InstallRefused(f"{bundle.source}: version {v} is {what} the installed version {record.version} "
                                 f"(a robot only moves forward)")
        return bundle

    def install(self, source: str | Path | bytes, public_key: Ed25519PublicKey) -> InstalledRecord:
        """Verify, version-check and atomically install ``source``; return the new record."""
        try:
            bundle = self.verify(source, public_key)
        except BundleError as exc:
            self._log({"event": "refused", "reason": str(exc)})
            raise InstallRefused(str(exc)) from None
        m = bundle.manifest
        name = f"{BUNDLES_DIR}/v{m.version:06d}.tar"
        atomic_write(self.root / name, tar_bytes(bundle.files, m.created_time))
        record = InstalledRecord(robot=m.robot, version=m.version, key_id=bundle.key_id,
                                 weights_sha256=m.weights_sha256, role=m.role, source_member=m.source.member,
                                 bundle_file=name, installed_time=time.time())
        atomic_write_json(self.root / RECORD_FILE, record.to_dict())
        self._log({"event": "installed", "version": m.version, "key_id": bundle.key_id,
                   "weights_sha256": m.weights_sha256})
        return record

    def load_installed(self, public_key: Ed25519PublicKey) -> Bundle:
        """The installed bundle, verified again (and still matching the record and not revoked)."""
        record = self.installed()
        if record is None:
            raise BundleError(f"store {self.root} has no bundle installed")
        bundle = load_bundle(self.root / record.bundle_file, public_key,
                             revoked=load_revocations(self.revocations_path), robot=self.robot)
        m = bundle.manifest
        if (m.version, m.weights_sha256) != (record.version, record.weights_sha256):
            raise BundleError(f"store {self.root}: {record.bundle_file} does not match the record "
                              f"(version {m.version} vs {record.version})")
        return bundle


__all__ = ["BundleStore", "InstallRefused", "InstalledRecord", "LOG_FILE", "RECORD_FILE", "STORE_FORMAT"]
