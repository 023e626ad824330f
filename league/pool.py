"""The shared policy pool: frozen snapshots of both roles' game policies, their payoff table and an archive.

A member is a snapshot of one role's weights (``dict[str, np.ndarray]``, copied on the way in, verified by
content hash on the way out) plus its :class:`MemberInfo`. Member ids are per role and sequential from 0, so
initiator member ``i`` is row ``i`` and responder member ``j`` column ``j`` of the pool's :class:`PayoffTable`
(see :mod:`league.meta` for the convention). The archive is an append-only list of members frozen at given
iterations; the league measures progress as the save rate against it.

Calling loop (the league driver, :class:`league.psro.PSROLoop`, and the rollout workers)::

    pool = LocalPolicyPool(run_dir / "pool")                  # reopens what an earlier run left there
    info = pool.add("responder", learner.weights(), parent_id=prev_id, learner_iteration=it,
                    weights_version=learner.version, obs_shape=(obs_dim,), action_shape=(act_dim,))
    for i, j in pool.payoffs.missing_cells():                 # the new column is unplayed
        saved, n = evaluator.evaluate(i, j, episodes)
        pool.record_match(i, j, saved, n)
    strategy = solve(pool.payoffs.rates())                    # league.meta
    if it % archive_every == 0:
        pool.archive_member("initiator", pool.latest("initiator").member_id, it)

    # in a rollout worker, once per episode
    opponent_id = pool.sample("responder", strategy.responder, rng)
    weights = pool.get("responder", opponent_id).weights      # hash-verified copy, safe to mutate
"""

from __future__ import annotations

import json
import re
import time
from abc import ABC, abstractmethod
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
import safetensors.numpy

from common.files import MemberFileError, read_member_weights, tensor_hash
from league.checkpoint import atomic_write_bytes, atomic_write_json
from league.payoff import ROLES, PayoffTable, Role, check_role

Weights = dict[str, np.ndarray]
"""A policy's parameters by tensor name."""

ARCHIVE_FILE = "archive.json"
PAYOFFS_FILE = "payoffs.json"
_FORMAT = 1
_MEMBER_FILE = re.compile(r"^(initiator|responder)-(\d{4,})\.json$")


class PoolError(RuntimeError):
    """A pool member or pool file is missing, corrupt or inconsistent; the message names which and why."""


def _shape(value: Any, name: str) -> tuple[int, ...]:
    items = tuple(value)
    if not all(isinstance(v, (int, np.integer)) and not isinstance(v, bool) and v >= 0 for v in items):
        raise ValueError(f"{name} must be a tuple of non-negative ints, got {value!r}")
    return tuple(int(v) for v in items)


@dataclass(frozen=True)
class MemberInfo:
    """Metadata of one pool member (stored next to its weights as ``<role>-<id>.json``)."""

    member_id: int
    """Index of the member within its role (its payoff-table row or column)."""
    role: Role
    parent_id: int | None
    """The member of the same role this one was trained on from (its learner's previous snapshot), if any."""
    learner_iteration: int
    """Learner iteration at which the snapshot was taken."""
    weights_version: int
    """The learner's weights version at the snapshot."""
    content_hash: str
    """sha256 over the sorted tensor names with each tensor's dtype, shape and bytes (:func:`weights_hash`)."""
    created_time: float
    """Unix time the member was added."""
    obs_shape: tuple[int, ...]
    action_shape: tuple[int, ...]
    head: str = "categorical"
    """The policy's action head (:class:`learners.model.PolicySpec`: categorical or hazard)."""
    hazard_step: float = 0.0
    """Δt / T of a hazard head (0 under categorical)."""

    def __post_init__(self) -> None:
        check_role(self.role)
        if self.head not in ("categorical", "hazard"):
            raise ValueError(f"MemberInfo.head must be 'categorical' or 'hazard', got {self.head!r}")
        for name in ("member_id", "learner_iteration", "weights_version"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 0:
                raise ValueError(f"MemberInfo.{name} must be an int >= 0, got {v!r}")
        if self.parent_id is not None and (isinstance(self.parent_id, bool) or not isinstance(self.parent_id, int)
                                           or not 0 <= self.parent_id < self.member_id):
            raise ValueError(f"MemberInfo.parent_id must be None or an earlier member id, got {self.parent_id!r}")
        if not re.fullmatch(r"[0-9a-f]{64}", self.content_hash):
            raise ValueError(f"MemberInfo.content_hash must be a hex sha256, got {self.content_hash!r}")
        object.__setattr__(self, "obs_shape", _shape(self.obs_shape, "obs_shape"))
        object.__setattr__(self, "action_shape", _shape(self.action_shape, "action_shape"))

    @property
    def key(self) -> str:
        """File stem of the member: ``<role>-<id:04d>``."""
        return member_key(self.role, self.member_id)

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON-able form."""
        out = asdict(self)
        out["obs_shape"] = list(self.obs_shape)
        out["action_shape"] = list(self.action_shape)
        return out

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> MemberInfo:
        """Inverse of :meth:`to_dict`."""
        optional = {"head", "hazard_step"}         # pools written before action heads were recorded
        return cls(**{k: data[k] for k in cls.__dataclass_fields__ if k in data or k not in optional})


@dataclass(frozen=True, eq=False)
class Member:
    """A pool member: its metadata and its own copy of the weights."""

    info: MemberInfo
    weights: Weights


@dataclass(frozen=True)
class ArchiveEntry:
    """A member frozen into the archive at ``iteration``."""

    role: Role
    member_id: int
    iteration: int


def member_key(role: Role, member_id: int) -> str:
    """File stem of a member: ``initiator-0003``."""
    return f"{check_role(role)}-{member_id:04d}"


def copy_weights(weights: Mapping[str, Any]) -> Weights:
    """Validated deep copy of ``weights``: C-contiguous, native byte order, numeric or bool dtypes only.

    The copy never shares memory with the input, so mutating the source later cannot change a snapshot.
    """
    if not weights:
        raise ValueError("a policy snapshot needs at least one tensor")
    out: Weights = {}
    for name in sorted(weights):
        if not isinstance(name, str) or not name:
            raise ValueError(f"tensor names must be non-empty strings, got {name!r}")
        arr = np.asarray(weights[name])
        if arr.dtype.kind not in "biuf":
            raise ValueError(f"tensor {name!r} has unsupported dtype {arr.dtype}")
        out[name] = np.array(arr, dtype=arr.dtype.newbyteorder("="), order="C", copy=True)
    return out


#: The pool's content hash of a snapshot: the project's one tensor hash (:func:`common.files.tensor_hash`).
weights_hash = tensor_hash


class PolicyPool(ABC):
    """The league's shared pool; see the module docstring for the calling loop.

    Implementations persist members, the payoff table and the archive; :meth:`get` always returns weights
    that match the member's content hash (or raises :class:`PoolError`), never an alias of stored arrays.
    """

    @abstractmethod
    def add(self, role: Role, weights: Mapping[str, Any], *, parent_id: int | None, learner_iteration: int,
            weights_version: int, obs_shape: Sequence[int], action_shape: Sequence[int],
            head: str = "categorical", hazard_step: float = 0.0) -> MemberInfo:
        """Snapshot (copy) ``weights`` as the next member of ``role``; grow the payoff table; return its info."""

    @abstractmethod
    def get(self, role: Role, member_id: int) -> Member:
        """The member's info and a verified copy of its weights (:class:`PoolError` if missing or corrupt)."""

    @abstractmethod
    def members(self, role: Role) -> tuple[MemberInfo, ...]:
        """Every member of ``role``, by id."""

    @property
    @abstractmethod
    def payoffs(self) -> PayoffTable:
        """A copy of the payoff table (rows initiator members, columns responder members)."""

    @abstractmethod
    def record_match(self, initiator_id: int, responder_id: int, saved: int, n: int) -> None:
        """Add ``n`` evaluation episodes of the pair, ``saved`` of them saved, to the payoff table."""

    @abstractmethod
    def archive_member(self, role: Role, member_id: int, iteration: int) -> ArchiveEntry:
        """Freeze a member into the archive (a member already archived keeps its first entry, returned)."""

    @abstractmethod
    def archive_entries(self) -> tuple[ArchiveEntry, ...]:
        """The archive in the order members were frozen."""

    # ------------------------------------------------------------------ derived
    def size(self, role: Role) -> int:
        """Number of members of ``role``."""
        return len(self.members(role))

    def info(self, role: Role, member_id: int) -> MemberInfo:
        """Metadata of one member (``KeyError`` if there is none with that id)."""
        members = self.members(role)
        if isinstance(member_id, bool) or not isinstance(member_id, (int, np.integer)) \
                or not 0 <= member_id < len(members):
            raise KeyError(f"no {role} member {member_id!r} (the pool has {len(members)})")
        return members[int(member_id)]

    def latest(self, role: Role) -> MemberInfo:
        """The newest member of ``role`` (``KeyError`` if the role has none)."""
        members = self.members(role)
        if not members:
            raise KeyError(f"the pool has no {role} members")
        return members[-1]

    def archive(self, role: Role) -> tuple[int, ...]:
        """Ids of the archived members of ``role``, in archive order."""
        check_role(role)
        return tuple(e.member_id for e in self.archive_entries() if e.role == role)

    def sample(self, role: Role, mixture: np.ndarray, rng: np.random.Generator) -> int:
        """Draw a member id of ``role`` from ``mixture`` (one probability per member) with ``rng``."""
        n = self.size(role)
        p = np.asarray(mixture, dtype=np.float64)
        if p.shape != (n,):
            raise ValueError(f"mixture over {role} members must have shape ({n},), got {p.shape}")
        if not np.all(np.isfinite(p)) or np.any(p < 0) or abs(float(p.sum()) - 1.0) > 1e-6:
            raise ValueError(f"mixture over {role} members must be non-negative and sum to 1, got {p}")
        return int(rng.choice(n, p=p / p.sum()))


class LocalPolicyPool(PolicyPool):
    """A pool in one directory: ``<role>-<id>.safetensors`` + ``<role>-<id>.json`` per member,
    ``payoffs.json`` and ``archive.json``. Every file is written atomically; a member exists once its JSON does.

    Opening a directory that already holds members reloads them (their ids must run 0..n-1 per role), the
    payoff table (grown with unplayed cells for members added after it was last written) and the archive.
    One process writes a pool directory; others read it and call :meth:`refresh` to see new members.
    """

    def __init__(self, root: str | Path) -> None:
        self.root = Path(root)
        self.root.mkdir(parents=True, exist_ok=True)
        self._members: dict[Role, list[MemberInfo]] = {role: [] for role in ROLES}
        self._archive: list[ArchiveEntry] = []
        self._payoffs = PayoffTable()
        self._reload()

    # ------------------------------------------------------------------ files
    def weights_path(self, role: Role, member_id: int) -> Path:
        """Where a member's safetensors file lives."""
        return self.root / f"{member_key(role, member_id)}.safetensors"

    def info_path(self, role: Role, member_id: int) -> Path:
        """Where a member's JSON metadata lives."""
        return self.root / f"{member_key(role, member_id)}.json"

    def refresh(self) -> None:
        """Re-read the directory: picks up members another process (the single writer) added since."""
        self._reload()

    def _read_json(self, path: Path) -> Any:
        try:
            return json.loads(path.read_text(encoding="utf-8"))
        except (OSError, ValueError) as exc:
            raise PoolError(f"pool file {path} is unreadable: {exc}") from None

    def _reload(self) -> None:
        found: dict[Role, dict[int, MemberInfo]] = {role: {} for role in ROLES}
        for path in sorted(self.root.iterdir()):
            m = _MEMBER_FILE.match(path.name)
            if not m:
                continue
            try:
                info = MemberInfo.from_dict(self._read_json(path))
            except (KeyError, TypeError, ValueError) as exc:
                raise PoolError(f"pool member file {path} is corrupt: {exc}") from None
            if (info.role, info.member_id) != (m.group(1), int(m.group(2))):
                raise PoolError(f"pool member file {path} describes {info.key}, not its own name")
            found[info.role][info.member_id] = info
        for role in ROLES:
            ids = sorted(found[role])
            if ids != list(range(len(ids))):
                raise PoolError(f"pool {self.root}: {role} member ids must run 0..{len(ids) - 1}, found {ids}")
            self._members[role] = [found[role][i] for i in ids]

        shape = (len(self._members["initiator"]), len(self._members["responder"]))
        ppath = self.root / PAYOFFS_FILE
        table = PayoffTable()
        if ppath.exists():
            try:
                table = PayoffTable.from_dict(self._read_json(ppath))
            except ValueError as exc:
                raise PoolError(f"pool file {ppath} is corrupt: {exc}") from None
        if table.shape[0] > shape[0] or table.shape[1] > shape[1]:
            raise PoolError(f"pool file {ppath} is {table.shape[0]}x{table.shape[1]} but the pool has only "
                            f"{shape[0]} initiator and {shape[1]} responder members")
        for axis, role in enumerate(ROLES):
            while table.shape[axis] < shape[axis]:
                table.add(role)
        self._payoffs = table

        apath = self.root / ARCHIVE_FILE
        self._archive = []
        if apath.exists():
            blob = self._read_json(apath)
            try:
                entries = [ArchiveEntry(role=check_role(e["role"]), member_id=int(e["member_id"]),
                                        iteration=int(e["iteration"])) for e in blob["entries"]]
            except (KeyError, TypeError, ValueError) as exc:
                raise PoolError(f"pool file {apath} is corrupt: {exc}") from None
            for e in entries:
                if not 0 <= e.member_id < len(self._members[e.role]):
                    raise PoolError(f"pool file {apath} archives {member_key(e.role, e.member_id)}, "
                                    f"which is not in the pool")
            self._archive = entries

    def _write_payoffs(self) -> None:
        atomic_write_json(self.root / PAYOFFS_FILE, self._payoffs.to_dict(), indent=None)

    # ------------------------------------------------------------------ PolicyPool
    def add(self, role: Role, weights: Mapping[str, Any], *, parent_id: int | None, learner_iteration: int,
            weights_version: int, obs_shape: Sequence[int], action_shape: Sequence[int],
            head: str = "categorical", hazard_step: float = 0.0) -> MemberInfo:
        role = check_role(role)
        snapshot = copy_weights(weights)
        info = MemberInfo(
            member_id=len(self._members[role]), role=role, parent_id=parent_id,
            learner_iteration=learner_iteration, weights_version=weights_version,
            content_hash=weights_hash(snapshot), created_time=time.time(),
            obs_shape=tuple(obs_shape), action_shape=tuple(action_shape), head=head, hazard_step=float(hazard_step),
        )
        data = safetensors.numpy.save(snapshot, metadata={"content_hash": info.content_hash})
        atomic_write_bytes(self.weights_path(role, info.member_id), data)
        atomic_write_json(self.info_path(role, info.member_id), info.to_dict())
        self._members[role].append(info)
        self._payoffs.add(role)
        self._write_payoffs()
        return info

    def get(self, role: Role, member_id: int) -> Member:
        try:
            info = self.info(role, member_id)
        except KeyError as exc:
            raise PoolError(f"pool {self.root}: {exc.args[0]}") from None
        path = self.weights_path(role, info.member_id)
        try:
            weights = read_member_weights(path, info.content_hash, info.key)
        except MemberFileError as exc:
            raise PoolError(str(exc)) from None
        return Member(info=info, weights=weights)

    def members(self, role: Role) -> tuple[MemberInfo, ...]:
        return tuple(self._members[check_role(role)])

    @property
    def payoffs(self) -> PayoffTable:
        return self._payoffs.copy()

    def record_match(self, initiator_id: int, responder_id: int, saved: int, n: int) -> None:
        self._payoffs.record(initiator_id, responder_id, saved, n)
        self._write_payoffs()

    def archive_member(self, role: Role, member_id: int, iteration: int) -> ArchiveEntry:
        info = self.info(role, member_id)
        for e in self._archive:
            if (e.role, e.member_id) == (info.role, info.member_id):
                return e
        if isinstance(iteration, bool) or not isinstance(iteration, int) or iteration < 0:
            raise ValueError(f"archive iteration must be an int >= 0, got {iteration!r}")
        entry = ArchiveEntry(role=info.role, member_id=info.member_id, iteration=iteration)
        entries = [*self._archive, entry]
        atomic_write_json(self.root / ARCHIVE_FILE,
                          {"format": _FORMAT, "entries": [asdict(e) for e in entries]})
        self._archive = entries
        return entry

    def archive_entries(self) -> tuple[ArchiveEntry, ...]:
        return tuple(self._archive)


__all__ = [
    "ARCHIVE_FILE", "PAYOFFS_FILE", "ArchiveEntry", "LocalPolicyPool", "Member", "MemberInfo", "PolicyPool",
    "PoolError", "Weights", "copy_weights", "member_key", "weights_hash",
]
