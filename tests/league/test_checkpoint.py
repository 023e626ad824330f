"""Atomic checkpoints: partial and corrupt ones are never picked, pruning keeps the newest complete ones."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from league.checkpoint import (
    MANIFEST,
    CheckpointError,
    atomic_write_bytes,
    atomic_write_json,
    checkpoint_iteration,
    latest_checkpoint,
    load_checkpoint,
    save_checkpoint,
)


def _files(k: int) -> dict[str, bytes]:
    return {"state.json": json.dumps({"k": k}).encode(), "pool/payoffs.json": b"[]", "weights.bin": bytes([k]) * 64}


def test_save_and_load_round_trip(tmp_path: Path) -> None:
    path = save_checkpoint(tmp_path, 123, _files(1))
    assert path == tmp_path / "checkpoints" / "ckpt-000123"
    assert (path / MANIFEST).is_file()
    assert not list((tmp_path / "checkpoints").glob("*.tmp"))
    assert load_checkpoint(path) == _files(1)
    assert checkpoint_iteration(path) == 123
    assert latest_checkpoint(tmp_path) == path


def test_no_checkpoint_gives_none(tmp_path: Path) -> None:
    assert latest_checkpoint(tmp_path) is None
    with pytest.raises(CheckpointError, match="missing"):
        load_checkpoint(tmp_path / "checkpoints" / "ckpt-000001")


def test_partial_tmp_dir_is_ignored_and_cleaned(tmp_path: Path) -> None:
    good = save_checkpoint(tmp_path, 1, _files(1))
    partial = tmp_path / "checkpoints" / "ckpt-000002.tmp"
    partial.mkdir()
    (partial / "state.json").write_bytes(b"{")  # died mid-write, before the manifest
    assert latest_checkpoint(tmp_path) == good
    save_checkpoint(tmp_path, 3, _files(3))
    assert not partial.exists()


def test_final_dir_without_manifest_is_partial(tmp_path: Path) -> None:
    good = save_checkpoint(tmp_path, 1, _files(1))
    bad = save_checkpoint(tmp_path, 2, _files(2))
    (bad / MANIFEST).unlink()
    assert latest_checkpoint(tmp_path) == good
    with pytest.raises(CheckpointError, match=r"ckpt-000002 is partial"):
        load_checkpoint(bad)


def test_corrupt_file_falls_back_to_previous_complete(tmp_path: Path) -> None:
    good = save_checkpoint(tmp_path, 4, _files(4))
    bad = save_checkpoint(tmp_path, 5, _files(5))
    blob = bytearray((bad / "weights.bin").read_bytes())
    blob[10] ^= 0x01  # same size, different bytes: only the hash sees it
    (bad / "weights.bin").write_bytes(bytes(blob))
    assert latest_checkpoint(tmp_path) == good
    with pytest.raises(CheckpointError, match=r"ckpt-000005 is corrupt: file 'weights.bin' does not match"):
        load_checkpoint(bad)


def test_missing_extra_or_resized_files_are_errors(tmp_path: Path) -> None:
    p = save_checkpoint(tmp_path, 1, _files(1))
    (p / "extra.txt").write_text("x")
    with pytest.raises(CheckpointError, match="not in its manifest"):
        load_checkpoint(p)
    (p / "extra.txt").unlink()
    (p / "weights.bin").write_bytes(b"short")
    with pytest.raises(CheckpointError, match="bytes"):
        load_checkpoint(p)
    (p / "pool" / "payoffs.json").unlink()
    (p / "weights.bin").unlink()
    with pytest.raises(CheckpointError, match="is missing"):
        load_checkpoint(p)
    (p / MANIFEST).write_text("{ garbage")
    with pytest.raises(CheckpointError, match="unreadable"):
        load_checkpoint(p)
    assert latest_checkpoint(tmp_path) is None


def test_keep_last_prunes_older_but_keeps_n_complete(tmp_path: Path) -> None:
    for k in range(1, 5):
        save_checkpoint(tmp_path, k, _files(k), keep_last=2)
    names = sorted(p.name for p in (tmp_path / "checkpoints").iterdir())
    assert names == ["ckpt-000003", "ckpt-000004"]
    # A corrupt (here: manifest-less) checkpoint does not count toward the N kept.
    (tmp_path / "checkpoints" / "ckpt-000004" / MANIFEST).unlink()
    save_checkpoint(tmp_path, 5, _files(5), keep_last=2)
    names = sorted(p.name for p in (tmp_path / "checkpoints").iterdir())
    assert names == ["ckpt-000003", "ckpt-000004", "ckpt-000005"]
    assert latest_checkpoint(tmp_path) == tmp_path / "checkpoints" / "ckpt-000005"


def test_resaving_an_iteration_replaces_it(tmp_path: Path) -> None:
    save_checkpoint(tmp_path, 7, _files(1))
    p = save_checkpoint(tmp_path, 7, {"only.txt": b"new"})
    assert load_checkpoint(p) == {"only.txt": b"new"}
    assert sorted(x.name for x in (tmp_path / "checkpoints").iterdir()) == ["ckpt-000007"]


def test_bad_names_and_arguments(tmp_path: Path) -> None:
    for name in ("../escape", "/abs", "a//b", MANIFEST, ""):
        with pytest.raises(ValueError):
            save_checkpoint(tmp_path, 1, {name: b"x"})
    with pytest.raises(TypeError):
        save_checkpoint(tmp_path, 1, {"a": "text"})  # type: ignore[dict-item]
    with pytest.raises(ValueError):
        save_checkpoint(tmp_path, -1, {})
    assert latest_checkpoint(tmp_path) is None


def test_atomic_write_helpers(tmp_path: Path) -> None:
    target = tmp_path / "sub" / "summary.json"
    atomic_write_json(target, {"b": 1, "a": [1.5]})
    assert json.loads(target.read_text()) == {"a": [1.5], "b": 1}
    atomic_write_bytes(target, b"replaced")
    assert target.read_bytes() == b"replaced"
    with pytest.raises(ValueError):
        atomic_write_json(target, {"x": float("nan")})
    assert target.read_bytes() == b"replaced"  # a failed write leaves the old file
    assert sorted(p.name for p in target.parent.iterdir()) == ["summary.json"]


# ---- what mutation testing left unchecked (docs/MUTATION.md)
def _hand_made(run_dir: Path, name: str, files: dict[str, bytes], iteration: int | None = None) -> Path:
    """A checkpoint laid out by hand as the on-disk format says (what an earlier version wrote)."""
    import hashlib

    d = run_dir / "checkpoints" / name
    d.mkdir(parents=True)
    for n, data in files.items():
        (d / n).write_bytes(data)
    entries = {n: {"sha256": hashlib.sha256(b).hexdigest(), "size": len(b)} for n, b in files.items()}
    it = int(name[5:]) if iteration is None else iteration
    (d / "MANIFEST.json").write_text(json.dumps({"format": 1, "iteration": it, "created": 0.0, "files": entries}))
    return d


def test_a_checkpoint_in_the_documented_on_disk_format_loads(tmp_path):
    d = _hand_made(tmp_path, "ckpt-000007", {"a.bin": b"\x01\x02"})
    assert latest_checkpoint(tmp_path) == d and load_checkpoint(d) == {"a.bin": b"\x01\x02"}
    assert checkpoint_iteration(d) == 7
    saved = save_checkpoint(tmp_path, 8, {"a.bin": b"x"})
    assert saved.name == "ckpt-000008" and (saved / "MANIFEST.json").is_file() and MANIFEST == "MANIFEST.json"
    assert json.loads((saved / "MANIFEST.json").read_text())["format"] == 1


def test_directories_that_are_not_named_like_checkpoints_are_ignored(tmp_path):
    _hand_made(tmp_path, "ckpt-000003", {"a.bin": b"3"})
    for odd in ("ckpt-9", "ckpt-000009x", "xckpt-000009", "ckpt-000009.tmp"):     # complete, but misnamed
        _hand_made(tmp_path, odd, {"a.bin": b"9"}, iteration=9)
    assert latest_checkpoint(tmp_path).name == "ckpt-000003"


@pytest.mark.parametrize("name", ["a\\b", "a//b", "a/./b", "./a", "a/../b", "", "/abs", "MANIFEST.json"])
def test_unsafe_file_names_are_refused_with_the_rule(tmp_path, name):
    with pytest.raises(ValueError, match=r"must be a relative POSIX path without '\.', '\.\.' or empty parts, "
                                         r"and not MANIFEST\.json"):
        save_checkpoint(tmp_path, 1, {name: b"x"})
    assert not (tmp_path / "checkpoints").exists() or not any((tmp_path / "checkpoints").iterdir())


def test_iteration_zero_and_keep_last_one_are_allowed_and_bad_values_are_named(tmp_path):
    run = tmp_path / "deep" / "run"                               # parents do not exist yet
    assert save_checkpoint(run, 0, {"a.bin": b"0"}).name == "ckpt-000000"
    save_checkpoint(run, 1, {"a.bin": b"1"}, keep_last=1)
    assert [p.name for p in (run / "checkpoints").iterdir()] == ["ckpt-000001"]
    for bad in (-1, 1.5, True, "3"):
        with pytest.raises(ValueError, match=rf"^checkpoint iteration must be an int >= 0, got {bad!r}$"):
            save_checkpoint(run, bad, {"a.bin": b"x"})  # type: ignore[arg-type]
    with pytest.raises(ValueError, match=r"^keep_last must be >= 1, got 0$"):
        save_checkpoint(run, 2, {"a.bin": b"x"}, keep_last=0)
    with pytest.raises(TypeError, match=r"^checkpoint file 'a.bin' must be bytes, got str$"):
        save_checkpoint(run, 2, {"a.bin": "x"})  # type: ignore[dict-item]


def test_run_arrays_refuses_a_run_without_checkpoint(tmp_path):
    from league.checkpoint import run_arrays

    with pytest.raises(ValueError, match="no checkpoint"):
        run_arrays(tmp_path)
