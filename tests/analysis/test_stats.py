"""Counts, intervals and Fisher's exact test against hand-worked values and the paper's Table I."""

from __future__ import annotations

import math

import pytest

from analysis.stats import Count, fisher_exact_2x2, jeffreys_interval, wald_interval, z_value


def test_parse_counts() -> None:
    assert Count.parse("43/58") == Count(43, 58)
    assert Count.parse(" 2 / 3 ") == Count(2, 3)
    assert Count.parse("0/1").rate == 0.0
    assert str(Count(16, 21)) == "16/21"
    assert Count(3, 4).failures == 1


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("5/3", "k=5 > n=3"),
        ("0/0", "n=0"),
        ("3/0", "n=0"),
        ("-1/3", "negative"),
        ("1/-3", "negative"),
        ("a/3", "malformed"),
        ("3", "malformed"),
        ("1/2/3", "malformed"),
        ("1.5/3", "malformed"),
        ("", "malformed"),
    ],
)
def test_parse_errors(text: str, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        Count.parse(text)


def test_count_type_checks() -> None:
    with pytest.raises(ValueError, match="integer"):
        Count(1, 2.0)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="integer"):
        Count(True, 2)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="'k/n' string"):
        Count.parse(3)  # type: ignore[arg-type]


def test_z_value() -> None:
    assert z_value(0.95) == pytest.approx(1.959964, abs=1e-6)
    with pytest.raises(ValueError):
        z_value(1.0)


def test_wald_hand_worked() -> None:
    ci = wald_interval(Count(50, 100))  # 0.5 ± 1.96 · 0.05
    assert (ci.value, ci.lo, ci.hi) == pytest.approx((0.5, 0.5 - 0.0979982, 0.5 + 0.0979982), abs=1e-6)
    zero = wald_interval(Count(0, 10))
    assert (zero.lo, zero.hi) == (0.0, 0.0)
    clipped = wald_interval(Count(1, 2))  # 0.5 ± 0.693 → clipped to [0, 1]
    assert (clipped.lo, clipped.hi) == (0.0, 1.0)


@pytest.mark.parametrize(
    ("count", "lo", "hi"),
    [  # paper Table I, policies D, E, F (k recovered from rate × episodes)
        (Count(266, 1081), 0.220, 0.272),
        (Count(443, 1050), 0.392, 0.452),
        (Count(491, 1041), 0.442, 0.502),
        (Count(222, 924), 0.212, 0.268),
    ],
)
def test_wald_matches_table_one(count: Count, lo: float, hi: float) -> None:
    ci = count.wald()
    assert ci.lo == pytest.approx(lo, abs=1.5e-3)
    assert ci.hi == pytest.approx(hi, abs=1.5e-3)


def _beta_half_three_halves_cdf(x: float) -> float:
    """CDF of Beta(1/2, 3/2): with x = sin²θ, F = (2/π)(θ + sinθ cosθ)."""
    th = math.asin(math.sqrt(x))
    return 2.0 / math.pi * (th + math.sin(th) * math.cos(th))


def test_jeffreys_closed_form_zero_of_one() -> None:
    ci = jeffreys_interval(Count(0, 1))  # posterior Beta(1/2, 3/2)
    assert _beta_half_three_halves_cdf(ci.lo) == pytest.approx(0.025, abs=1e-9)
    assert _beta_half_three_halves_cdf(ci.hi) == pytest.approx(0.975, abs=1e-9)
    assert ci.value == 0.0
    # mirror image: 1/1 is Beta(3/2, 1/2)
    one = Count(1, 1).jeffreys()
    assert (one.lo, one.hi) == pytest.approx((1.0 - ci.hi, 1.0 - ci.lo), abs=1e-12)


def test_jeffreys_symmetric_and_narrowing() -> None:
    ci = Count(5, 10).jeffreys()
    assert ci.lo + ci.hi == pytest.approx(1.0, abs=1e-12)
    assert 0.0 < ci.lo < 0.5 < ci.hi < 1.0
    assert Count(500, 1000).jeffreys().width < ci.width
    assert Count(5, 10).jeffreys(0.5).width < ci.width


def test_fisher_exact_hand_worked() -> None:
    # [[3, 0], [0, 3]]: only the two extreme tables are as unlikely: 2 / C(6, 3) = 0.1
    res = fisher_exact_2x2(Count(3, 3), Count(0, 3))
    assert res.p_value == pytest.approx(0.1, abs=1e-12)
    assert math.isinf(res.statistic)
    # lady tasting tea [[4, 0], [0, 4]]: one-sided 1/70, two-sided 2/70
    assert fisher_exact_2x2(Count(4, 4), Count(0, 4), "greater").p_value == pytest.approx(1 / 70)
    assert fisher_exact_2x2(Count(4, 4), Count(0, 4)).p_value == pytest.approx(2 / 70)
    assert fisher_exact_2x2(Count(2, 4), Count(2, 4)).p_value == pytest.approx(1.0)
    with pytest.raises(ValueError, match="alternative"):
        fisher_exact_2x2(Count(1, 2), Count(1, 2), "both")  # type: ignore[arg-type]
