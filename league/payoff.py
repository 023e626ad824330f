"""The empirical payoff table: save counts per (initiator member, responder member) cell.

Row ``i`` is initiator member ``i``, column ``j`` responder member ``j`` (member ids are their indices; see
:mod:`league.pool`). Each cell holds ``saves`` (k, episodes the responder saved) and ``episodes`` (n); its rate
k / n is the responder's save rate, the entry ``P[i, j]`` the meta-solvers in :mod:`league.meta` read.

Typical use (inside a :class:`league.pool.PolicyPool`)::

    table = PayoffTable()
    i = table.add("initiator")                   # a new row, all of its cells unplayed
    j = table.add("responder")                   # a new column
    for i, j in table.missing_cells():
        table.record(i, j, saved=5, n=8)         # counts accumulate over repeated records
    rates = table.rates()                        # float matrix, NaN where n == 0
    lo, hi = table.intervals()                   # Jeffreys 95 % intervals per cell (NaN where unplayed)
    table.wide_cells(0.15)                       # cells whose interval half-width exceeds 0.15
    blob = table.to_dict(); table = PayoffTable.from_dict(blob)   # checkpoint round trip
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, Literal

import numpy as np

Role = Literal["initiator", "responder"]
"""The two sides of the penalty game: the G1 shooter initiates, the Go2 keeper responds."""

ROLES: tuple[Role, Role] = ("initiator", "responder")

_FORMAT = 1


def check_role(role: str) -> Role:
    """Return ``role`` if it names a role, else raise ``ValueError``."""
    if role not in ROLES:
        raise ValueError(f"role must be one of {ROLES}, got {role!r}")
    return role  # type: ignore[return-value]


def _int_matrix(values: Any, rows: int, cols: int) -> np.ndarray:
    arr = np.array(values)
    if arr.size and arr.dtype.kind not in "iu":
        raise ValueError(f"counts must be integers, got dtype {arr.dtype}")
    return arr.astype(np.int64).reshape(rows, cols)


class PayoffTable:
    """Save counts ``k`` and episode counts ``n`` per cell; grows by one row or column per added member."""

    def __init__(self, num_initiators: int = 0, num_responders: int = 0) -> None:
        if num_initiators < 0 or num_responders < 0:
            raise ValueError(f"member counts must be >= 0, got ({num_initiators}, {num_responders})")
        self._saves = np.zeros((num_initiators, num_responders), dtype=np.int64)
        self._episodes = np.zeros((num_initiators, num_responders), dtype=np.int64)

    # ------------------------------------------------------------------ shape
    @property
    def shape(self) -> tuple[int, int]:
        """(number of initiator members, number of responder members)."""
        return (int(self._saves.shape[0]), int(self._saves.shape[1]))

    def size(self, role: Role) -> int:
        """Number of members of ``role`` in the table."""
        return self.shape[ROLES.index(check_role(role))]

    def add(self, role: Role) -> int:
        """Append a member of ``role`` (a row for an initiator, a column for a responder); return its index."""
        axis = ROLES.index(check_role(role))
        index = self.shape[axis]
        pad = [(0, 0), (0, 0)]
        pad[axis] = (0, 1)
        self._saves = np.pad(self._saves, pad)
        self._episodes = np.pad(self._episodes, pad)
        return index

    # ------------------------------------------------------------------ data
    def record(self, i: int, j: int, saved: int, n: int) -> None:
        """Add ``n`` episodes of initiator ``i`` against responder ``j``, ``saved`` of them saved."""
        rows, cols = self.shape
        for name, v in (("i", i), ("j", j), ("saved", saved), ("n", n)):
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)):
                raise TypeError(f"PayoffTable.record: {name} must be an int, got {type(v).__name__}")
        if not (0 <= i < rows and 0 <= j < cols):
            raise IndexError(f"PayoffTable.record: cell ({i}, {j}) is outside the {rows}x{cols} table")
        if n < 1 or not 0 <= saved <= n:
            raise ValueError(f"PayoffTable.record: need n >= 1 and 0 <= saved <= n, got saved={saved}, n={n}")
        self._saves[i, j] += saved
        self._episodes[i, j] += n

    def saves(self) -> np.ndarray:
        """Copy of the save counts k (int64, rows initiators, columns responders)."""
        return self._saves.copy()

    def episodes(self) -> np.ndarray:
        """Copy of the episode counts n (int64)."""
        return self._episodes.copy()

    def rates(self) -> np.ndarray:
        """Save rates k / n (float64), ``NaN`` where a cell is unplayed (n = 0)."""
        out = np.full(self.shape, np.nan)
        played = self._episodes > 0
        out[played] = self._saves[played] / self._episodes[played]
        return out

    def intervals(self, level: float = 0.95) -> tuple[np.ndarray, np.ndarray]:
        """Jeffreys intervals of every cell's save rate: ``(lo, hi)`` matrices, ``NaN`` where unplayed."""
        from analysis.stats import Count, jeffreys_interval

        lo, hi = np.full(self.shape, np.nan), np.full(self.shape, np.nan)
        for i, j in np.argwhere(self._episodes > 0):
            ci = jeffreys_interval(Count(int(self._saves[i, j]), int(self._episodes[i, j])), level)
            lo[i, j], hi[i, j] = ci.lo, ci.hi
        return lo, hi

    def halfwidths(self, level: float = 0.95) -> np.ndarray:
        """Half the width of each cell's Jeffreys interval (``inf`` where unplayed)."""
        lo, hi = self.intervals(level)
        return np.where(self._episodes > 0, 0.5 * (hi - lo), np.inf)

    def wide_cells(self, max_halfwidth: float, level: float = 0.95) -> list[tuple[int, int]]:
        """Played cells whose interval half-width exceeds ``max_halfwidth``, row-major."""
        hw = self.halfwidths(level)
        return [(int(i), int(j)) for i, j in np.argwhere((self._episodes > 0) & (hw > max_halfwidth))]

    def missing_cells(self) -> list[tuple[int, int]]:
        """Unplayed cells (n = 0) in row-major order."""
        return [(int(i), int(j)) for i, j in np.argwhere(self._episodes == 0)]

    def copy(self) -> PayoffTable:
        """An independent copy."""
        out = PayoffTable()
        out._saves = self._saves.copy()
        out._episodes = self._episodes.copy()
        return out

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, PayoffTable):
            return NotImplemented
        return bool(np.array_equal(self._saves, other._saves) and np.array_equal(self._episodes, other._episodes))

    def __repr__(self) -> str:
        rows, cols = self.shape
        return f"PayoffTable({rows}x{cols}, {len(self.missing_cells())} unplayed)"

    # ------------------------------------------------------------------ serialisation
    def to_dict(self) -> dict[str, Any]:
        """Plain JSON-able form (nested lists of ints) for checkpoints."""
        return {
            "format": _FORMAT,
            "shape": list(self.shape),
            "saves": self._saves.tolist(),
            "episodes": self._episodes.tolist(),
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> PayoffTable:
        """Inverse of :meth:`to_dict`; raises ``ValueError`` on a malformed or inconsistent blob."""
        try:
            fmt = data["format"]
            rows, cols = (int(v) for v in data["shape"])
            saves = _int_matrix(data["saves"], rows, cols)
            episodes = _int_matrix(data["episodes"], rows, cols)
        except (KeyError, TypeError, ValueError) as exc:
            raise ValueError(f"malformed payoff table blob: {exc}") from exc
        if fmt != _FORMAT:
            raise ValueError(f"payoff table format {fmt!r} is not supported (expected {_FORMAT})")
        if np.any(episodes < 0) or np.any(saves < 0) or np.any(saves > episodes):
            raise ValueError("payoff table blob has counts outside 0 <= saves <= episodes")
        out = cls()
        out._saves = saves
        out._episodes = episodes
        return out


__all__ = ["ROLES", "PayoffTable", "Role", "check_role"]
