"""Crash-safe files: atomic single-file writes and atomic checkpoint directories.

A checkpoint is a directory ``<run_dir>/checkpoints/ckpt-<iteration:06d>/`` holding the caller's files and a
``MANIFEST.json`` (size and sha256 of every file). It is written as ``ckpt-<iteration>.tmp/``: every file is
written and fsynced, the manifest is written last, the directory is fsynced and only then renamed to its final
name. A directory without the ``.tmp`` suffix therefore had all of its bytes on disk before it got its name,
and :func:`latest_checkpoint` still re-hashes every file before it trusts one.

Calling loop (the league's driver)::

    for iteration in range(start, config.league.iterations + 1):
        ...                                                     # one PSRO step
        if iteration % config.league.checkpoint_every == 0:
            save_checkpoint(run_dir, iteration, {"state.json": blob}, keep_last=3)
        atomic_write_json(run_dir / "summary.json", summary)

    # on restart
    path = latest_checkpoint(run_dir)                           # None when there is no complete one
    if path is not None:
        files = load_checkpoint(path)                           # verified bytes per file name
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
import re
import shutil
import time
import uuid
from collections.abc import Mapping
from pathlib import Path, PurePosixPath
from typing import Any

from common.files import atomic_write, atomic_write_json, fsync_dir

log = logging.getLogger(__name__)

CHECKPOINTS_DIR = "checkpoints"
MANIFEST = "MANIFEST.json"
_FORMAT = 1
_NAME = re.compile(r"^ckpt-(\d{6,})$")


class CheckpointError(RuntimeError):
    """A checkpoint is missing, partial or corrupt; the message names the directory and what is wrong."""


# --------------------------------------------------------------------------------------------- atomic files
def _write_synced(path: Path, data: bytes) -> None:
    with open(path, "wb") as fh:
        fh.write(data)
        fh.flush()
        os.fsync(fh.fileno())


def atomic_write_bytes(path: str | os.PathLike[str], data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically: temp file in the same directory, fsync, rename, fsync the dir.

    Readers see either the old file or the new one, never a torn write. Parent directories are created.
    """
    return atomic_write(path, data)


def sha256_bytes(data: bytes) -> str:
    """Hex sha256 of ``data``."""
    return hashlib.sha256(data).hexdigest()


# --------------------------------------------------------------------------------------------- checkpoints
def checkpoint_name(iteration: int) -> str:
    """Directory name of the checkpoint of ``iteration``: ``ckpt-000123``."""
    return f"ckpt-{iteration:06d}"


def _check_file_name(name: str) -> PurePosixPath:
    rel = PurePosixPath(name)
    if (not name or rel.is_absolute() or "\\" in name or any(part in ("", ".", "..") for part in name.split("/"))
            or name == MANIFEST):
        raise ValueError(f"checkpoint file name {name!r} must be a relative POSIX path without '.', '..' "
                         f"or empty parts, and not {MANIFEST}")
    return rel


def _listed(run_dir: Path) -> list[tuple[int, Path]]:
    """Final (non-temporary) checkpoint directories, newest first."""
    root = run_dir / CHECKPOINTS_DIR
    if not root.is_dir():
        return []
    found = []
    for entry in root.iterdir():
        m = _NAME.match(entry.name)
        if m and entry.is_dir():
            found.append((int(m.group(1)), entry))
    return sorted(found, reverse=True)


def save_checkpoint(run_dir: str | os.PathLike[str], iteration: int, files: Mapping[str, bytes],
                    *, keep_last: int | None = None) -> Path:
    """Write ``files`` (name -> bytes) as the checkpoint of ``iteration``; return its final directory.

    Names may contain ``/`` for sub-directories. A checkpoint of the same iteration is replaced. Stale
    ``.tmp`` directories from interrupted saves are removed. With ``keep_last = N`` only the newest ``N``
    complete checkpoints (this one included) are kept, together with anything newer than the oldest of them;
    older checkpoint directories are deleted.
    """
    if isinstance(iteration, bool) or not isinstance(iteration, int) or iteration < 0:
        raise ValueError(f"checkpoint iteration must be an int >= 0, got {iteration!r}")
    if keep_last is not None and keep_last < 1:
        raise ValueError(f"keep_last must be >= 1, got {keep_last}")
    checked = {}
    for name, data in files.items():
        if not isinstance(data, (bytes, bytearray, memoryview)):
            raise TypeError(f"checkpoint file {name!r} must be bytes, got {type(data).__name__}")
        checked[name] = (_check_file_name(name), bytes(data))

    run_dir = Path(run_dir)
    root = run_dir / CHECKPOINTS_DIR
    root.mkdir(parents=True, exist_ok=True)
    for stale in root.glob("ckpt-*.tmp"):
        shutil.rmtree(stale, ignore_errors=True)

    final = root / checkpoint_name(iteration)
    tmp = root / (final.name + ".tmp")
    tmp.mkdir()
    try:
        entries = {}
        dirs = {tmp}
        for name, (rel, data) in sorted(checked.items()):
            target = tmp.joinpath(*rel.parts)
            if target.parent != tmp:
                target.parent.mkdir(parents=True, exist_ok=True)
                dirs.update(p for p in target.parents if p.is_relative_to(tmp))
            _write_synced(target, data)
            entries[name] = {"sha256": sha256_bytes(data), "size": len(data)}
        manifest = {"format": _FORMAT, "iteration": iteration, "created": time.time(), "files": entries}
        _write_synced(tmp / MANIFEST, (json.dumps(manifest, indent=2, sort_keys=True) + "\n").encode("utf-8"))
        for d in sorted(dirs, key=lambda p: len(p.parts), reverse=True):
            fsync_dir(d)
        if final.exists():
            old = root / f"{final.name}.old-{uuid.uuid4().hex[:8]}.tmp"
            os.rename(final, old)
            os.rename(tmp, final)
            shutil.rmtree(old, ignore_errors=True)
        else:
            os.rename(tmp, final)
        fsync_dir(root)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    if keep_last is not None:
        _prune(run_dir, keep_last)
    return final


def _prune(run_dir: Path, keep_last: int) -> None:
    complete = 0
    for _, path in _listed(run_dir):
        if complete >= keep_last:
            shutil.rmtree(path, ignore_errors=True)
            continue
        try:
            _read_manifest(path, deep=False)
        except CheckpointError:
            continue
        complete += 1
    fsync_dir(run_dir / CHECKPOINTS_DIR)


def _read_manifest(path: Path, *, deep: bool) -> tuple[dict[str, Any], dict[str, bytes]]:
    """Parse and check ``path``'s manifest; with ``deep`` also read and hash every file (returned)."""
    if not path.is_dir():
        raise CheckpointError(f"checkpoint {path} is missing")
    mpath = path / MANIFEST
    try:
        manifest = json.loads(mpath.read_bytes())
        entries = manifest["files"]
        iteration = manifest["iteration"]
        if manifest["format"] != _FORMAT or not isinstance(entries, dict) or not isinstance(iteration, int):
            raise ValueError("unexpected manifest layout")
        for name, entry in entries.items():
            _check_file_name(name)
            if not (isinstance(entry, dict) and isinstance(entry.get("size"), int)
                    and isinstance(entry.get("sha256"), str)):
                raise ValueError(f"bad entry for {name!r}")
    except FileNotFoundError:
        raise CheckpointError(f"checkpoint {path} is partial: it has no {MANIFEST}") from None
    except (ValueError, KeyError, TypeError) as exc:
        raise CheckpointError(f"checkpoint {path} is corrupt: unreadable {MANIFEST} ({exc})") from None
    on_disk = {p.relative_to(path).as_posix() for p in path.rglob("*") if p.is_file()} - {MANIFEST}
    extra = sorted(on_disk - set(entries))
    if extra:
        raise CheckpointError(f"checkpoint {path} is corrupt: files not in its manifest: {extra}")
    files: dict[str, bytes] = {}
    for name, entry in sorted(entries.items()):
        fpath = path.joinpath(*PurePosixPath(name).parts)
        if not fpath.is_file():
            raise CheckpointError(f"checkpoint {path} is partial: file {name!r} is missing")
        if fpath.stat().st_size != entry["size"]:
            raise CheckpointError(f"checkpoint {path} is corrupt: file {name!r} has {fpath.stat().st_size} "
                                  f"bytes, its manifest says {entry['size']}")
        if deep:
            data = fpath.read_bytes()
            if sha256_bytes(data) != entry["sha256"]:
                raise CheckpointError(f"checkpoint {path} is corrupt: file {name!r} does not match its sha256")
            files[name] = data
    return manifest, files


def latest_checkpoint(run_dir: str | os.PathLike[str]) -> Path | None:
    """The newest complete checkpoint of ``run_dir`` (manifest present, every hash matches), or ``None``.

    Temporary (``.tmp``) directories are never considered; partial or corrupt ones are skipped with a warning.
    """
    for _, path in _listed(Path(run_dir)):
        try:
            _read_manifest(path, deep=True)
        except CheckpointError as exc:
            log.warning("skipping checkpoint: %s", exc)
            continue
        return path
    return None


def load_checkpoint(path: str | os.PathLike[str]) -> dict[str, bytes]:
    """Verify the checkpoint directory ``path`` and return its files (name -> bytes), manifest excluded.

    Raises :class:`CheckpointError` if it is missing, partial or corrupt.
    """
    return _read_manifest(Path(path), deep=True)[1]


def checkpoint_iteration(path: str | os.PathLike[str]) -> int:
    """The iteration recorded in a checkpoint's manifest (raises :class:`CheckpointError` if unreadable)."""
    return int(_read_manifest(Path(path), deep=False)[0]["iteration"])


def run_arrays(run_dir: str | os.PathLike[str]) -> dict[str, Any]:
    """Every array a run ends with: both learners' tensors from its newest checkpoint (``role/name``) and
    every pool member's (``pool/member/name``), as numpy arrays — what "two runs ended in the same place"
    compares. ValueError if the run has no checkpoint."""
    import safetensors.numpy

    run_dir = Path(run_dir)
    latest = latest_checkpoint(run_dir)
    if latest is None:
        raise ValueError(f"{run_dir}: no checkpoint")
    files = load_checkpoint(latest)
    out: dict[str, Any] = {}
    for role in ("initiator", "responder"):
        for k, v in safetensors.numpy.load(files[f"learner-{role}.safetensors"]).items():
            out[f"{role}/{k}"] = v
    for p in sorted((run_dir / "pool").glob("*.safetensors")):
        for k, v in safetensors.numpy.load(p.read_bytes()).items():
            out[f"pool/{p.stem}/{k}"] = v
    return out


__all__ = [
    "run_arrays",
    "CHECKPOINTS_DIR", "MANIFEST", "CheckpointError", "atomic_write_bytes", "atomic_write_json",
    "checkpoint_iteration", "checkpoint_name", "fsync_dir", "latest_checkpoint", "load_checkpoint",
    "save_checkpoint", "sha256_bytes",
]
