"""Theorem 2: which first-order channel moves the initiator's payoff on the estimator-following branch.

Paper, Sec. III-D and Algorithm 1, lines 8–12. The responder predicts ``Ŷ ∈ A`` with confusion matrix
``Q[ŷ, y] = P(Ŷ = ŷ | Y = y)`` and, on the estimator-following branch, commits to ``Ŷ``. The response value of
outcome ``y`` is ``g_y(Q) = Σ_ŷ Q[ŷ, y] σ(ŷ, y)`` (Eq. responsevalue), and the initiator's payoff there is
``J(μ, Q) = −Σ_y μ(y) g_y(Q)``.

* The direct allocation gradient ``∂J/∂μ = −g`` vanishes on the tangent space of ``Δ(A)`` iff ``g_y`` is
  the same for every ``y``; Algorithm 1 then labels the channel "estimator-mediated", otherwise
  "allocation+estimator". Equality is tested on the per-class save counts (Fisher's exact test for ``K = 2``,
  Pearson's chi-square for ``K > 2``) and accepted at resolution ``p ≥ 0.05``.
* With symmetric coverage and a symmetric estimator (``Q_yy = α``, off-diagonal ``(1 − α)/(K − 1)``):
  ``g_y ≡ α p1 + (1 − α) p2``; following beats deferral iff ``α > r``; for ``α ≥ 1/K`` the effective threshold
  is ``α*_eff = clip(r, 1/K, 1) = μ̄`` (Theorem 1's ceiling), ``∂J/∂μ = 0`` and ``∂J/∂α = −(p1 − p2) < 0``.

Outcome labels are integer indices ``0..K−1`` into ``A``.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np

from analysis.reduced_game import SymmetricCoverage
from analysis.stats import Count, Interval, TestResult, fisher_exact_2x2

__all__ = [
    "ChannelLabel",
    "ChannelResult",
    "Confusion",
    "Episode",
    "Gradients",
    "ResponseValues",
    "allocation_gradient",
    "channel_analysis",
    "channel_label",
    "confusion_matrix",
    "effective_threshold",
    "equality_test",
    "follow_preferable",
    "response_values",
    "response_values_from_episodes",
    "symmetric_confusion",
    "symmetric_gradients",
    "symmetric_response_value",
]

ChannelLabel = Literal["estimator-mediated", "allocation+estimator"]


def _check_k(k: int) -> int:
    if isinstance(k, bool) or not isinstance(k, (int, np.integer)) or k < 2:
        raise ValueError(f"K must be an integer >= 2, got {k!r}")
    return int(k)


def _check_label(v: object, k: int, what: str) -> int:
    if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or not 0 <= v < k:
        raise ValueError(f"{what} must be an integer label in 0..{k - 1}, got {v!r}")
    return int(v)


def _readonly(a: np.ndarray) -> np.ndarray:
    a = np.array(a)
    a.setflags(write=False)
    return a


# ------------------------------------------------------------------------------------- confusion, g_y
@dataclass(frozen=True, eq=False)
class Confusion:
    """``q[ŷ, y] = counts[ŷ, y] / Σ_ŷ' counts[ŷ', y]``: column ``y`` is the prediction distribution given the
    realised outcome ``y``; ``counts`` are the raw ``(Ŷ, Y)`` tallies. Arrays are read-only."""

    q: np.ndarray
    counts: np.ndarray

    @property
    def k(self) -> int:
        """Number of alternatives ``K``."""
        return int(self.q.shape[0])

    @property
    def diagonal(self) -> tuple[Count, ...]:
        """Class-conditional accuracies ``Q_yy`` as counts (correct of episodes with outcome ``y``)."""
        return tuple(Count(int(self.counts[y, y]), int(self.counts[:, y].sum())) for y in range(self.k))


def confusion_matrix(predicted: Sequence[int], actual: Sequence[int], k: int) -> Confusion:
    """Estimate ``Q[ŷ, y] = P(Ŷ = ŷ | Y = y)`` from paired predictions ``Ŷ`` and realised outcomes ``Y``.

    ValueError if the sequences differ in length, a label is outside ``0..K−1``, or some outcome never
    occurs (its column would be undefined)."""
    k = _check_k(k)
    if len(predicted) != len(actual):
        raise ValueError(f"{len(predicted)} predictions for {len(actual)} outcomes")
    counts = np.zeros((k, k), dtype=np.int64)
    for yh, y in zip(predicted, actual, strict=True):
        counts[_check_label(yh, k, "prediction"), _check_label(y, k, "outcome")] += 1
    totals = counts.sum(axis=0)
    missing = [y for y in range(k) if totals[y] == 0]
    if missing:
        raise ValueError(f"outcome(s) {missing} never occur: their columns of Q are undefined")
    return Confusion(_readonly(counts / totals), _readonly(counts))


def response_values(q: np.ndarray, sigma: np.ndarray) -> np.ndarray:
    """``g_y = Σ_ŷ Q[ŷ, y] σ(ŷ, y)`` for a ``K×K`` confusion matrix and the ``K×K`` committed-coverage block
    ``σ(b, y)``, ``b, y ∈ A`` (for :func:`analysis.reduced_game.coverage_matrix` pass its first ``K`` rows)."""
    q = np.asarray(q, dtype=float)
    s = np.asarray(sigma, dtype=float)
    if q.ndim != 2 or q.shape[0] != q.shape[1] or q.shape[0] < 2:
        raise ValueError(f"Q must be a square K×K matrix with K >= 2, got shape {q.shape}")
    if s.shape != q.shape:
        raise ValueError(f"sigma must have Q's shape {q.shape}, got {s.shape}")
    if not (np.all(np.isfinite(q)) and np.all(np.isfinite(s))):
        raise ValueError("Q and sigma must be finite")
    if np.any(q < 0) or not np.allclose(q.sum(axis=0), 1.0, atol=1e-9):
        raise ValueError("every column of Q must be a probability distribution over predictions")
    if np.any(s < 0) or np.any(s > 1):
        raise ValueError("sigma entries must be probabilities in [0, 1]")
    return (q * s).sum(axis=0)


@dataclass(frozen=True)
class Episode:
    """One estimator-following episode: the prediction ``Ŷ`` the responder committed to, the realised outcome
    ``Y`` and whether it saved."""

    predicted: int
    outcome: int
    saved: bool


@dataclass(frozen=True)
class ResponseValues:
    """Per-outcome save counts on the estimator-following branch, ``g_y = saves_y / n_y``, with Jeffreys
    intervals."""

    counts: tuple[Count, ...]
    intervals: tuple[Interval, ...]

    @property
    def values(self) -> np.ndarray:
        """``(g_0, …, g_{K−1})``."""
        return np.array([c.rate for c in self.counts])


def response_values_from_episodes(episodes: Iterable[Episode], k: int, level: float = 0.95) -> ResponseValues:
    """``g_y`` = save rate among estimator-following episodes with outcome ``y`` (by the law of total
    probability this is ``Σ_ŷ Q̂[ŷ, y] σ̂(ŷ, y)`` with the empirical ``Q̂`` and ``σ̂``)."""
    k = _check_k(k)
    saves = [0] * k
    n = [0] * k
    for ep in episodes:
        _check_label(ep.predicted, k, "prediction")
        y = _check_label(ep.outcome, k, "outcome")
        n[y] += 1
        saves[y] += int(bool(ep.saved))
    missing = [y for y in range(k) if n[y] == 0]
    if missing:
        raise ValueError(f"outcome(s) {missing} never occur: their response values are undefined")
    counts = tuple(Count(s, m) for s, m in zip(saves, n, strict=True))
    return ResponseValues(counts, tuple(c.jeffreys(level) for c in counts))


def equality_test(saves: Sequence[Count]) -> TestResult:
    """Test ``H0: g_0 = … = g_{K−1}`` on per-class save counts: Fisher's exact test (two-sided) for ``K = 2``,
    Pearson's chi-square on the ``K×2`` table (saved, not saved) for ``K > 2``. If nobody or everybody saved,
    the rates are equal and ``p = 1``."""
    cells = tuple(saves)
    if len(cells) < 2:
        raise ValueError(f"need at least 2 classes, got {len(cells)}")
    if len(cells) == 2:
        return fisher_exact_2x2(cells[0], cells[1])
    from scipy.stats import chi2_contingency

    table = np.array([[c.k, c.failures] for c in cells], dtype=float)
    if np.any(table.sum(axis=0) == 0):
        return TestResult(0.0, 1.0, "chi-square")
    res = chi2_contingency(table, correction=False)
    return TestResult(float(res.statistic), float(res.pvalue), "chi-square")


def channel_label(test: TestResult, resolution: float = 0.05) -> ChannelLabel:
    """Algorithm 1, lines 9–12: ``"estimator-mediated"`` when ``g_y`` is equal within resolution
    (``p ≥ resolution``), else ``"allocation+estimator"``."""
    if not 0.0 < resolution < 1.0:
        raise ValueError(f"resolution must lie in (0, 1), got {resolution!r}")
    return "estimator-mediated" if test.p_value >= resolution else "allocation+estimator"


@dataclass(frozen=True)
class ChannelResult:
    """Algorithm 1's channel step: the confusion matrix, response values, their equality test and label."""

    confusion: Confusion
    response: ResponseValues
    test: TestResult
    label: ChannelLabel


def channel_analysis(episodes: Iterable[Episode], k: int = 2, resolution: float = 0.05) -> ChannelResult:
    """``Q̂`` from ``(Ŷ, Y)``, ``g_y`` from the saves, the equality test and the channel label."""
    eps = tuple(episodes)
    conf = confusion_matrix([e.predicted for e in eps], [e.outcome for e in eps], k)
    resp = response_values_from_episodes(eps, k)
    test = equality_test(resp.counts)
    return ChannelResult(conf, resp, test, channel_label(test, resolution))


# ----------------------------------------------------------------------------------- gradient channel
def allocation_gradient(g: Sequence[float]) -> np.ndarray:
    """``∂J/∂μ`` projected on the tangent space ``{v : Σ v = 0}`` of ``Δ(A)``: with ``∂J/∂μ(y) = −g_y``,
    the projection is ``−(g − mean(g))``; it is zero iff all ``g_y`` are equal."""
    v = np.asarray(g, dtype=float)
    if v.ndim != 1 or v.size < 2 or not np.all(np.isfinite(v)):
        raise ValueError("g must be a finite 1-D sequence with at least 2 entries")
    return -(v - v.mean())


def _check_alpha(alpha: float) -> float:
    if isinstance(alpha, bool) or not isinstance(alpha, (int, float)) or not 0.0 <= alpha <= 1.0:
        raise ValueError(f"alpha must be a probability in [0, 1], got {alpha!r}")
    return float(alpha)


def symmetric_confusion(alpha: float, k: int) -> np.ndarray:
    """``Q`` with ``Q_yy = α`` and off-diagonal entries ``(1 − α)/(K − 1)``."""
    alpha, k = _check_alpha(alpha), _check_k(k)
    q = np.full((k, k), (1.0 - alpha) / (k - 1))
    np.fill_diagonal(q, alpha)
    return q


def symmetric_response_value(alpha: float, cov: SymmetricCoverage) -> float:
    """``g_y ≡ α p1 + (1 − α) p2`` under symmetric coverage and a symmetric estimator."""
    alpha = _check_alpha(alpha)
    return alpha * cov.p1 + (1.0 - alpha) * cov.p2


def follow_preferable(alpha: float, cov: SymmetricCoverage) -> bool:
    """Following the estimator beats deferral, ``α p1 + (1 − α) p2 > pC``, exactly when ``α > r`` (a tie within
    1e-12, rounding noise of ``r``, is not preferable)."""
    return _check_alpha(alpha) > cov.r + 1e-12


def effective_threshold(cov: SymmetricCoverage) -> float:
    """``α*_eff = clip(r, 1/K, 1)``: the accuracy a symmetric estimator (``α ≥ 1/K``) must exceed for following
    to beat deferral; equals Theorem 1's ceiling ``μ̄``."""
    return float(min(1.0, max(1.0 / cov.k, cov.r)))


@dataclass(frozen=True, eq=False)
class Gradients:
    """Eq. gradients: ``d_mu`` is ``∂J/∂μ`` on the tangent space of ``Δ(A)`` (zero for a symmetric estimator),
    ``d_alpha = ∂J/∂α = −(p1 − p2)``."""

    d_mu: np.ndarray
    d_alpha: float


def symmetric_gradients(alpha: float, cov: SymmetricCoverage) -> Gradients:
    """With ``J = −Σ_y μ(y) g_y`` and ``g_y ≡ α p1 + (1 − α) p2``: ``∂J/∂μ = 0`` on the tangent space and
    ``∂J/∂α = −(p1 − p2)``."""
    q = symmetric_confusion(alpha, cov.k)
    sigma = np.full((cov.k, cov.k), cov.p2)
    np.fill_diagonal(sigma, cov.p1)
    g = response_values(q, sigma)
    d_mu = allocation_gradient(g)
    # the g_y are equal in exact arithmetic; columns sum in different orders, so clear the 1e-17 residue
    d_mu[np.abs(d_mu) < 1e-15] = 0.0
    return Gradients(_readonly(d_mu), -(cov.p1 - cov.p2))
