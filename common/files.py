"""The project's file formats that both sides of the deploy boundary share, torch-free.

One copy each of: the atomic write (temp file in the same folder, fsync, rename, fsync the folder), the
tensor content hash, and the reading of a pool member (``<role>-<id>.safetensors`` + ``<role>-<id>.json``,
hash-checked). The league's pool and checkpoints, the learners' weights files and ``deploy/`` all import
them from here, so the robot side (which has no torch) and the training side cannot drift apart.

Calling loop (the pool writes, deploy reads)::

    digest = tensor_hash(weights)                                 # pool: content_hash of a new member
    atomic_write(pool / "responder-0004.safetensors", blob)
    atomic_write_json(pool / "responder-0004.json", info)
    ...
    member = read_member(pool / "responder-0004")                 # deploy: MemberFileError if corrupt
    member.tensors, member.info["content_hash"]
"""

from __future__ import annotations

import hashlib
import json
import os
import tempfile
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import safetensors.numpy

#: Largest single file the readers here accept (a game policy is a few hundred kB).
MAX_FILE_BYTES = 256 * 1024 * 1024


class MemberFileError(ValueError):
    """A pool member's files are missing, unreadable or do not match their recorded hash (one line)."""


# ------------------------------------------------------------------------------------------- atomic writes
def fsync_dir(path: str | os.PathLike[str]) -> None:
    """fsync a directory so that entries created, renamed or removed in it are durable."""
    fd = os.open(os.fspath(path), os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def atomic_write(path: str | os.PathLike[str], data: bytes, *, mode: int = 0o644) -> Path:
    """Write ``data`` to ``path`` so that readers see the old file or the new one, never a torn write.

    Temp file in the same folder (created with ``mode``), write, fsync, rename over ``path``, fsync the
    folder. Parent folders are created. On any failure the temp file is removed and ``path`` is untouched.
    """
    target = Path(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".tmp", dir=target.parent)
    try:
        os.fchmod(fd, mode)
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, target)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    fsync_dir(target.parent)
    return target


def atomic_write_json(path: str | os.PathLike[str], obj: Any, *, indent: int | None = 2,
                      mode: int = 0o644) -> Path:
    """:func:`atomic_write` of ``obj`` as strict JSON (sorted keys; NaN/inf raise ``ValueError``)."""
    text = json.dumps(obj, indent=indent, sort_keys=True, allow_nan=False) + "\n"
    return atomic_write(path, text.encode("utf-8"), mode=mode)


def read_limited(path: str | os.PathLike[str], what: str, max_bytes: int = MAX_FILE_BYTES) -> bytes:
    """The bytes of ``path``; ``MemberFileError`` (one line naming ``what``) if missing, a folder or too big."""
    p = Path(path)
    try:
        if p.stat().st_size > max_bytes:
            raise MemberFileError(f"{what} {p} is larger than {max_bytes} bytes")
        return p.read_bytes()
    except FileNotFoundError:
        raise MemberFileError(f"{what} {p} is missing") from None
    except IsADirectoryError:
        raise MemberFileError(f"{what} {p} is a directory, not a file") from None
    except OSError as exc:
        raise MemberFileError(f"{what} {p} cannot be read ({exc.strerror})") from None


# ------------------------------------------------------------------------------------------- tensor hash
def tensor_hash(tensors: Mapping[str, np.ndarray]) -> str:
    """sha256 over the tensors in sorted name order: per tensor a length-prefixed JSON header
    ``[name, dtype, shape]`` (8-byte little-endian length), then the 8-byte byte count and the C-order bytes.

    Independent of dict order; any change of a name, dtype, shape or value changes it.
    """
    h = hashlib.sha256()
    for name in sorted(tensors):
        arr = np.ascontiguousarray(tensors[name])
        header = json.dumps([name, arr.dtype.str, list(arr.shape)]).encode("utf-8")
        h.update(len(header).to_bytes(8, "little"))
        h.update(header)
        h.update(arr.nbytes.to_bytes(8, "little"))
        h.update(arr.tobytes())
    return h.hexdigest()


# ------------------------------------------------------------------------------------------- pool members
@dataclass(frozen=True)
class MemberFiles:
    """A pool member as read from disk: its JSON metadata and its hash-checked tensors."""

    key: str
    info: dict[str, Any]
    tensors: dict[str, np.ndarray]


def member_paths(stem: str | os.PathLike[str]) -> tuple[Path, Path]:
    """(``<stem>.json``, ``<stem>.safetensors``); a stem given with either suffix is accepted."""
    p = Path(stem)
    if p.suffix in (".json", ".safetensors"):
        p = p.with_suffix("")
    return p.with_name(p.name + ".json"), p.with_name(p.name + ".safetensors")


def load_tensors(blob: bytes, where: str) -> dict[str, np.ndarray]:
    """Tensors of a safetensors blob as writable copies; ``MemberFileError`` if it is not one."""
    try:
        return {k: np.array(v, copy=True) for k, v in safetensors.numpy.load(blob).items()}
    except Exception as exc:  # safetensors raises its own error types for malformed input
        raise MemberFileError(f"{where} is not a readable safetensors file ({' '.join(str(exc).split())})") from None


def read_member_weights(weights_path: Path, content_hash: str, key: str) -> dict[str, np.ndarray]:
    """The tensors of ``weights_path``, checked against ``content_hash`` (:func:`tensor_hash`)."""
    where = f"pool member {key}: weights file {weights_path}"
    blob = read_limited(weights_path, f"pool member {key}: weights file")
    tensors = load_tensors(blob, where)        # its error already names the member and the file
    actual = tensor_hash(tensors)
    if actual != content_hash:
        raise MemberFileError(f"pool member {key}: weights file {weights_path} is corrupt (content hash "
                              f"{actual[:12]}… does not match the recorded {content_hash[:12]}…)")
    return tensors


def read_member(stem: str | os.PathLike[str]) -> MemberFiles:
    """Read a pool member's metadata and weights and check the weights against its ``content_hash``."""
    meta_path, weights_path = member_paths(stem)
    key = meta_path.with_suffix("").name
    raw = read_limited(meta_path, "pool member metadata")
    try:
        info = json.loads(raw.decode("utf-8"))
    except (UnicodeDecodeError, ValueError) as exc:
        raise MemberFileError(f"pool member metadata {meta_path} is not valid JSON ({exc})") from None
    if not isinstance(info, dict):
        raise MemberFileError(f"pool member metadata {meta_path} must be a JSON object")
    digest = info.get("content_hash")
    if not isinstance(digest, str) or len(digest) != 64 or any(c not in "0123456789abcdef" for c in digest):
        raise MemberFileError(f"pool member metadata {meta_path} has no hex sha256 content_hash (got {digest!r})")
    return MemberFiles(key=key, info=info, tensors=read_member_weights(weights_path, digest, key))


__all__ = [
    "MAX_FILE_BYTES", "MemberFileError", "MemberFiles", "atomic_write", "atomic_write_json", "fsync_dir",
    "load_tensors", "member_paths", "read_limited", "read_member", "read_member_weights", "tensor_hash",
]
