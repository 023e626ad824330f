"""Meta-solvers: pure functions from an empirical payoff matrix to a meta-strategy.

Convention (used everywhere in :mod:`league`): ``P[i, j]`` is the responder's save rate when initiator member
``i`` meets responder member ``j``. Rows are initiators, columns responders. The responder maximises ``P``, the
initiator minimises it; the game is zero-sum (the initiator's payoff is ``-P`` up to a constant).

Calling loop (what :class:`league.psro.PSROLoop` does after every empirical-game update)::

    solve = make_meta_solver(config.league)       # by name: uniform | nash | replicator
    strategy = solve(pool.payoffs.rates())        # MetaStrategy: initiator mix over rows, responder over columns
    gap = nashconv(pool.payoffs.rates(), strategy)  # exploitability on the empirical game, >= 0

Unplayed cells (``NaN`` in ``rates()``) are read as :data:`UNPLAYED_VALUE` = 0.5 by every function here: a coin
flip between save and goal, the value that claims nothing about who is better. The PSRO loop fills every
missing cell before it solves, so in practice this only matters for callers that solve a partial table.
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from types import MappingProxyType
from typing import Any

import numpy as np
from scipy.optimize import linprog

from configs.schema import LeagueConfig

UNPLAYED_VALUE: float = 0.5
"""The value an unplayed (``NaN``) payoff cell is read as: an even save rate."""

_SUM_TOL = 1e-6


def _as_mixture(values: Any, name: str) -> np.ndarray:
    arr = np.array(values, dtype=np.float64, copy=True)
    if arr.ndim != 1 or arr.size == 0:
        raise ValueError(f"{name} mixture must be a non-empty 1-D array, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)) or np.any(arr < -1e-12):
        raise ValueError(f"{name} mixture must be finite and non-negative, got {arr}")
    total = float(arr.sum())
    if abs(total - 1.0) > _SUM_TOL:
        raise ValueError(f"{name} mixture must sum to 1, got {total}")
    arr = np.clip(arr, 0.0, None)
    arr /= arr.sum()
    arr.setflags(write=False)
    return arr


@dataclass(frozen=True, eq=False)
class MetaStrategy:
    """A mixed strategy for each role over its pool members (read-only arrays that each sum to 1).

    ``initiator[i]`` is the probability of initiator member ``i`` (row ``i``); ``responder[j]`` that of
    responder member ``j`` (column ``j``).
    """

    initiator: np.ndarray
    responder: np.ndarray

    def __post_init__(self) -> None:
        object.__setattr__(self, "initiator", _as_mixture(self.initiator, "initiator"))
        object.__setattr__(self, "responder", _as_mixture(self.responder, "responder"))

    @property
    def shape(self) -> tuple[int, int]:
        """(number of initiator members, number of responder members)."""
        return (self.initiator.size, self.responder.size)

    def to_dict(self) -> dict[str, list[float]]:
        """Plain JSON-able form."""
        return {"initiator": self.initiator.tolist(), "responder": self.responder.tolist()}

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> MetaStrategy:
        """Inverse of :meth:`to_dict`."""
        return cls(initiator=np.asarray(data["initiator"]), responder=np.asarray(data["responder"]))


MetaSolver = Callable[[np.ndarray], MetaStrategy]
"""A meta-solver: payoff matrix ``P`` (rows initiators, columns responders) -> :class:`MetaStrategy`."""


def prepare_payoffs(payoffs: np.ndarray) -> np.ndarray:
    """Validate ``payoffs`` and return a float64 copy with unplayed (``NaN``) cells set to :data:`UNPLAYED_VALUE`.

    Raises ``ValueError`` for a matrix that is not 2-D, has an empty dimension, or holds an infinite value.
    """
    arr = np.array(payoffs, dtype=np.float64, copy=True)
    if arr.ndim != 2 or arr.shape[0] == 0 or arr.shape[1] == 0:
        raise ValueError(f"payoff matrix must be 2-D with at least one row and column, got shape {arr.shape}")
    if np.any(np.isinf(arr)):
        raise ValueError("payoff matrix holds an infinite value")
    arr[np.isnan(arr)] = UNPLAYED_VALUE
    return arr


# --------------------------------------------------------------------------------------------- solvers
def uniform(payoffs: np.ndarray) -> MetaStrategy:
    """Fictitious self-play: every member of each role equally likely (ignores the payoff values)."""
    rows, cols = prepare_payoffs(payoffs).shape
    return MetaStrategy(initiator=np.full(rows, 1.0 / rows), responder=np.full(cols, 1.0 / cols))


def _clean(x: np.ndarray) -> np.ndarray:
    x = np.clip(np.asarray(x, dtype=np.float64), 0.0, None)
    x[x < 1e-12] = 0.0
    return x / x.sum()


def nash(payoffs: np.ndarray) -> MetaStrategy:
    """A Nash equilibrium of the zero-sum matrix game by linear programming (HiGHS), one LP per role.

    Responder (maximiser): ``max v`` s.t. ``(P y)_i >= v`` for every row ``i``, ``y`` in the simplex.
    Initiator (minimiser): ``min w`` s.t. ``(P^T x)_j <= w`` for every column ``j``, ``x`` in the simplex.
    Where the equilibrium is not unique the LP returns one of them (deterministically for a given matrix).
    """
    p = prepare_payoffs(payoffs)
    rows, cols = p.shape
    # Responder: variables (y_1..y_cols, v); minimise -v; -P y + v <= 0.
    resp = linprog(
        c=np.r_[np.zeros(cols), -1.0],
        A_ub=np.c_[-p, np.ones(rows)],
        b_ub=np.zeros(rows),
        A_eq=np.r_[np.ones(cols), 0.0][None, :],
        b_eq=[1.0],
        bounds=[(0.0, None)] * cols + [(None, None)],
        method="highs",
    )
    # Initiator: variables (x_1..x_rows, w); minimise w; P^T x - w <= 0.
    init = linprog(
        c=np.r_[np.zeros(rows), 1.0],
        A_ub=np.c_[p.T, -np.ones(cols)],
        b_ub=np.zeros(cols),
        A_eq=np.r_[np.ones(rows), 0.0][None, :],
        b_eq=[1.0],
        bounds=[(0.0, None)] * rows + [(None, None)],
        method="highs",
    )
    for role, res in (("responder", resp), ("initiator", init)):
        if res.status != 0:
            raise RuntimeError(f"nash meta-solver: the {role} LP failed on a {rows}x{cols} matrix: {res.message}")
    return MetaStrategy(initiator=_clean(init.x[:rows]), responder=_clean(resp.x[:cols]))


def project_to_simplex(v: np.ndarray, floor: float = 0.0) -> np.ndarray:
    """Euclidean projection of ``v`` onto ``{x : sum(x) = 1, x_i >= floor}`` (needs ``floor * len(v) < 1``)."""
    v = np.asarray(v, dtype=np.float64)
    n = v.size
    total = 1.0 - n * floor
    if total <= 0.0:
        raise ValueError(f"floor {floor} is too large for {n} entries")
    u = v - floor
    s = np.sort(u)[::-1]
    excess = np.cumsum(s) - total
    k = np.arange(1, n + 1)
    r = int(k[s - excess / k > 0][-1])
    tau = excess[r - 1] / r
    return np.maximum(u - tau, 0.0) + floor


def replicator(payoffs: np.ndarray, steps: int = 2000, lr: float = 0.1, floor: float = 1e-10) -> MetaStrategy:
    """Projected replicator dynamics (Lanctot et al. 2017), deterministic; returns the time-averaged strategies.

    Both roles start uniform and update simultaneously for ``steps`` Euler steps of size ``lr``:
    ``x <- proj(x + lr * x * (f - x.f))`` with fitness ``f = -P y`` for the initiator and ``f = P^T x`` for
    the responder, ``proj`` the Euclidean projection onto the simplex with every entry ``>= floor`` (which keeps
    each member alive, as PRD's exploration floor). In a zero-sum game the iterates cycle around an interior
    equilibrium rather than settle on it; their running average is what approaches Nash, so that is returned.
    """
    if steps < 1:
        raise ValueError(f"replicator steps must be >= 1, got {steps}")
    if not lr > 0:
        raise ValueError(f"replicator lr must be > 0, got {lr}")
    p = prepare_payoffs(payoffs)
    rows, cols = p.shape
    x = np.full(rows, 1.0 / rows)
    y = np.full(cols, 1.0 / cols)
    sum_x = np.zeros(rows)
    sum_y = np.zeros(cols)
    for _ in range(steps):
        fx = -(p @ y)
        fy = p.T @ x
        x, y = (
            project_to_simplex(x + lr * x * (fx - x @ fx), floor),
            project_to_simplex(y + lr * y * (fy - y @ fy), floor),
        )
        sum_x += x
        sum_y += y
    return MetaStrategy(initiator=sum_x / sum_x.sum(), responder=sum_y / sum_y.sum())


# --------------------------------------------------------------------------------------------- registry
META_SOLVERS: Mapping[str, MetaSolver] = MappingProxyType({
    "uniform": uniform,
    "nash": nash,
    "replicator": replicator,
})
"""Every meta-solver by its config name (``LeagueConfig.meta_solver``), with default parameters."""


def make_meta_solver(config: LeagueConfig) -> MetaSolver:
    """The meta-solver ``config.meta_solver`` names, with its parameters bound from ``config``."""
    name = config.meta_solver
    if name not in META_SOLVERS:
        raise ValueError(f"unknown meta_solver {name!r}; choose one of {sorted(META_SOLVERS)}")
    if name == "replicator":
        return functools.partial(replicator, steps=config.replicator_steps, lr=config.replicator_lr)
    return META_SOLVERS[name]


# --------------------------------------------------------------------------------------------- evaluation
def _check_shapes(p: np.ndarray, strategy: MetaStrategy) -> None:
    if strategy.shape != p.shape:
        raise ValueError(f"meta-strategy shape {strategy.shape} does not match payoff matrix shape {p.shape}")


def game_value(payoffs: np.ndarray, strategy: MetaStrategy) -> float:
    """Expected save rate ``x^T P y`` when both roles play ``strategy`` (unplayed cells read as 0.5)."""
    p = prepare_payoffs(payoffs)
    _check_shapes(p, strategy)
    return float(strategy.initiator @ p @ strategy.responder)


def nashconv(payoffs: np.ndarray, strategy: MetaStrategy) -> float:
    """Exploitability of ``strategy`` on the empirical game (unplayed cells read as 0.5); >= 0, 0 at Nash.

    ``(max_j (x^T P)_j - x^T P y) + (x^T P y - min_i (P y)_i)``: what a best-responding responder gains
    against the initiator mix plus what a best-responding initiator gains against the responder mix.
    """
    p = prepare_payoffs(payoffs)
    _check_shapes(p, strategy)
    x, y = strategy.initiator, strategy.responder
    value = float(x @ p @ y)
    responder_gain = float(np.max(x @ p)) - value
    initiator_gain = value - float(np.min(p @ y))
    return max(0.0, responder_gain + initiator_gain)


__all__ = [
    "META_SOLVERS", "UNPLAYED_VALUE", "MetaSolver", "MetaStrategy", "game_value", "make_meta_solver", "nash",
    "nashconv", "prepare_payoffs", "project_to_simplex", "replicator", "uniform",
]
