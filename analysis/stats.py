"""Small, exact statistics for binomial cells: counts, intervals and a 2×2 exact test.

Conventions used across :mod:`analysis` (paper, Sec. IV-A):

* a binomial cell is a :class:`Count` ``(k, n)``: ``k`` successes out of ``n > 0`` trials;
* rates reported in tables carry a Wald interval (Table I), sparse cells a Jeffreys interval
  (Figs. 2b, 7b) and Jeffreys posteriors ``Beta(k + 1/2, n - k + 1/2)`` (Table II, Fig. 5).

SciPy is imported inside the functions that need it, so that importing this module (and the CLIs built on
it) stays cheap.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from typing import Literal

__all__ = [
    "Count",
    "Interval",
    "TestResult",
    "fisher_exact_2x2",
    "jeffreys_interval",
    "wald_interval",
    "z_value",
]

_COUNT_RE = re.compile(r"^\s*([+-]?\d+)\s*/\s*([+-]?\d+)\s*$")


def _check_level(level: float) -> None:
    if not (isinstance(level, (int, float)) and 0.0 < level < 1.0):
        raise ValueError(f"confidence level must lie in (0, 1), got {level!r}")


@dataclass(frozen=True)
class Interval:
    """A closed interval ``[lo, hi]`` with its point estimate ``value`` (``lo <= value <= hi`` not enforced:
    a Jeffreys interval need not contain the raw rate ``k/n`` when ``k`` is 0 or ``n``)."""

    value: float
    lo: float
    hi: float

    @property
    def width(self) -> float:
        """``hi - lo``."""
        return self.hi - self.lo


@dataclass(frozen=True)
class Count:
    """A binomial cell: ``k`` successes out of ``n`` trials, ``0 <= k <= n`` and ``n >= 1``.

    ``Count.parse("43/58")`` reads the ``k/n`` notation used on command lines and in the paper.
    """

    k: int
    n: int

    def __post_init__(self) -> None:
        for name, v in (("k", self.k), ("n", self.n)):
            if isinstance(v, bool) or not isinstance(v, int):
                raise ValueError(f"{name} must be an integer, got {v!r}")
        if self.k < 0:
            raise ValueError(f"k={self.k} is negative")
        if self.n < 0:
            raise ValueError(f"n={self.n} is negative")
        if self.n == 0:
            raise ValueError("n=0: a rate needs at least one trial")
        if self.k > self.n:
            raise ValueError(f"k={self.k} > n={self.n}")

    @classmethod
    def parse(cls, text: str) -> Count:
        """Parse ``"k/n"`` (integers, surrounding blanks allowed); raise ValueError naming the problem."""
        if not isinstance(text, str):
            raise ValueError(f"expected a 'k/n' string, got {text!r}")
        match = _COUNT_RE.match(text)
        if match is None:
            raise ValueError(f"malformed count {text!r}: expected 'k/n' with integers k and n")
        return cls(int(match.group(1)), int(match.group(2)))

    @property
    def rate(self) -> float:
        """The maximum-likelihood rate ``k / n``."""
        return self.k / self.n

    @property
    def failures(self) -> int:
        """``n - k``."""
        return self.n - self.k

    def jeffreys(self, level: float = 0.95) -> Interval:
        """Central Jeffreys interval; see :func:`jeffreys_interval`."""
        return jeffreys_interval(self, level)

    def wald(self, level: float = 0.95) -> Interval:
        """Wald interval; see :func:`wald_interval`."""
        return wald_interval(self, level)

    def __str__(self) -> str:
        return f"{self.k}/{self.n}"


def z_value(level: float = 0.95) -> float:
    """Two-sided normal quantile ``z = Φ⁻¹((1 + level) / 2)`` (1.95996… for 95 %)."""
    from scipy.stats import norm

    _check_level(level)
    return float(norm.ppf(0.5 * (1.0 + level)))


def jeffreys_interval(count: Count, level: float = 0.95) -> Interval:
    """Central Jeffreys interval: the ``(1 ∓ level)/2`` quantiles of ``Beta(k + 1/2, n - k + 1/2)``.

    The plain central posterior interval (no endpoint adjustment at ``k = 0`` or ``k = n``); ``value`` is
    ``k / n``.
    """
    from scipy.stats import beta

    _check_level(level)
    a, b = count.k + 0.5, count.failures + 0.5
    tail = 0.5 * (1.0 - level)
    lo, hi = beta.ppf([tail, 1.0 - tail], a, b)
    return Interval(count.rate, float(lo), float(hi))


def wald_interval(count: Count, level: float = 0.95) -> Interval:
    """Wald interval ``p̂ ± z √(p̂(1 − p̂)/n)`` with ``p̂ = k/n``, clipped to ``[0, 1]`` (paper, Table I)."""
    p = count.rate
    half = z_value(level) * math.sqrt(p * (1.0 - p) / count.n)
    return Interval(p, max(0.0, p - half), min(1.0, p + half))


@dataclass(frozen=True)
class TestResult:
    """A hypothesis test: its ``statistic`` (odds ratio for Fisher, χ² for chi-square), ``p_value``, and
    ``method`` name."""

    __test__ = False  # not a pytest class

    statistic: float
    p_value: float
    method: str


def fisher_exact_2x2(
    a: Count, b: Count, alternative: Literal["two-sided", "less", "greater"] = "two-sided"
) -> TestResult:
    """Fisher's exact test of equal rates on the 2×2 table ``[[a.k, a.n − a.k], [b.k, b.n − b.k]]``.

    ``statistic`` is the sample odds ratio ``a.k (b.n − b.k) / ((a.n − a.k) b.k)`` (may be 0 or inf).
    """
    from scipy.stats import fisher_exact

    if alternative not in ("two-sided", "less", "greater"):
        raise ValueError(f"alternative must be 'two-sided', 'less' or 'greater', got {alternative!r}")
    table = [[a.k, a.failures], [b.k, b.failures]]
    res = fisher_exact(table, alternative=alternative)
    return TestResult(float(res.statistic), float(min(1.0, res.pvalue)), "fisher-exact")
