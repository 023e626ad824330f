"""Theorem 2 against hand-worked confusion matrices, response values, tests and gradients."""

from __future__ import annotations

import math

import numpy as np
import pytest

from analysis.channel import (
    Episode,
    allocation_gradient,
    channel_analysis,
    channel_label,
    confusion_matrix,
    effective_threshold,
    equality_test,
    follow_preferable,
    response_values,
    response_values_from_episodes,
    symmetric_confusion,
    symmetric_gradients,
    symmetric_response_value,
)
from analysis.reduced_game import SymmetricCoverage, ceiling
from analysis.stats import Count


def test_confusion_matrix_columns_condition_on_outcome() -> None:
    conf = confusion_matrix([0, 0, 1, 1, 1, 0], [0, 0, 0, 1, 1, 1], k=2)
    np.testing.assert_allclose(conf.q, [[2 / 3, 1 / 3], [1 / 3, 2 / 3]])
    np.testing.assert_array_equal(conf.counts, [[2, 1], [1, 2]])
    assert conf.diagonal == (Count(2, 3), Count(2, 3))
    with pytest.raises(ValueError, match="never occur"):
        confusion_matrix([0, 1], [0, 0], k=2)
    with pytest.raises(ValueError, match="0..1"):
        confusion_matrix([0, 2], [0, 1], k=2)
    with pytest.raises(ValueError, match="predictions for"):
        confusion_matrix([0], [0, 1], k=2)


def test_response_values_hand_worked() -> None:
    q = np.array([[0.8, 0.3], [0.2, 0.7]])
    sigma = np.array([[0.9, 0.1], [0.2, 0.8]])
    # g_0 = 0.8·0.9 + 0.2·0.2, g_1 = 0.3·0.1 + 0.7·0.8
    np.testing.assert_allclose(response_values(q, sigma), [0.76, 0.59])
    with pytest.raises(ValueError, match="probability distribution"):
        response_values(np.array([[0.8, 0.3], [0.3, 0.7]]), sigma)
    with pytest.raises(ValueError, match="shape"):
        response_values(q, np.ones((3, 2)))


def test_response_values_from_episodes_equal_q_times_sigma() -> None:
    # outcome 0: (ŷ=0) 3 episodes, 2 saved; (ŷ=1) 1 episode, 0 saved → g_0 = 2/4
    # outcome 1: (ŷ=1) 4 episodes, 3 saved; (ŷ=0) 2 episodes, 1 saved → g_1 = 4/6
    eps = (
        [Episode(0, 0, True)] * 2 + [Episode(0, 0, False), Episode(1, 0, False)]
        + [Episode(1, 1, True)] * 3 + [Episode(1, 1, False), Episode(0, 1, True), Episode(0, 1, False)]
    )  # fmt: skip
    resp = response_values_from_episodes(eps, k=2)
    assert resp.counts == (Count(2, 4), Count(4, 6))
    np.testing.assert_allclose(resp.values, [0.5, 2 / 3])
    q = confusion_matrix([e.predicted for e in eps], [e.outcome for e in eps], 2).q
    sigma_hat = np.array([[2 / 3, 1 / 2], [0.0, 3 / 4]])  # σ̂(ŷ, y) = save rate in cell (ŷ, y)
    np.testing.assert_allclose(response_values(q, sigma_hat), resp.values)
    with pytest.raises(ValueError, match="never occur"):
        response_values_from_episodes([Episode(0, 0, True)], k=2)


def test_equality_test_fisher_for_two_classes() -> None:
    res = equality_test([Count(3, 3), Count(0, 3)])  # 2 / C(6, 3)
    assert res.method == "fisher-exact" and res.p_value == pytest.approx(0.1)
    assert channel_label(res) == "estimator-mediated"
    res = equality_test([Count(4, 4), Count(0, 4)])  # 2 / C(8, 4)
    assert res.p_value == pytest.approx(2 / 70)
    assert channel_label(res) == "allocation+estimator"


def test_counts_consistent_with_the_paper_flatness_result() -> None:
    # the paper reports g_L = 0.591, g_R = 0.455, Fisher p = 0.41 but not the counts; 13/22 and 15/33 fit all three
    left, right = Count(13, 22), Count(15, 33)
    assert (left.rate, right.rate) == pytest.approx((0.591, 0.455), abs=5e-4)
    res = equality_test([left, right])
    assert res.p_value == pytest.approx(0.41, abs=0.01)
    assert channel_label(res) == "estimator-mediated"


def test_equality_test_chi_square_for_more_classes() -> None:
    flat = equality_test([Count(10, 20)] * 3)
    assert (
        flat.method == "chi-square"
        and flat.statistic == pytest.approx(0.0)
        and flat.p_value == pytest.approx(1.0)
    )
    # expected 10 in every cell: χ² = 4 · 10²/10 = 40 on 2 dof, p = exp(−40/2)
    res = equality_test([Count(20, 20), Count(0, 20), Count(10, 20)])
    assert res.statistic == pytest.approx(40.0)
    assert res.p_value == pytest.approx(math.exp(-20.0), rel=1e-9)
    everyone = equality_test([Count(5, 5), Count(3, 3), Count(4, 4)])
    assert everyone.p_value == 1.0
    with pytest.raises(ValueError):
        equality_test([Count(1, 2)])


def test_channel_label_validation() -> None:
    with pytest.raises(ValueError, match="resolution"):
        channel_label(equality_test([Count(1, 2), Count(1, 2)]), resolution=0.0)


def test_channel_analysis_end_to_end() -> None:
    eps = [Episode(y, y, s) for y in (0, 1) for s in (True, False) for _ in range(5)]
    res = channel_analysis(eps, k=2)
    np.testing.assert_allclose(res.confusion.q, np.eye(2))
    np.testing.assert_allclose(res.response.values, [0.5, 0.5])
    assert res.test.p_value == pytest.approx(1.0)
    assert res.label == "estimator-mediated"


def test_symmetric_estimator() -> None:
    q = symmetric_confusion(0.7, 3)
    np.testing.assert_allclose(q, [[0.7, 0.15, 0.15], [0.15, 0.7, 0.15], [0.15, 0.15, 0.7]])
    cov = SymmetricCoverage(0.8, 0.2, 0.65, 2)  # r = 0.75
    assert symmetric_response_value(0.7, cov) == pytest.approx(0.62)  # 0.7·0.8 + 0.3·0.2
    sigma = np.array([[0.8, 0.2], [0.2, 0.8]])
    np.testing.assert_allclose(response_values(symmetric_confusion(0.7, 2), sigma), [0.62, 0.62])
    assert follow_preferable(0.8, cov)  # g = 0.68 > pC = 0.65
    assert not follow_preferable(0.7, cov)  # g = 0.62 < 0.65
    assert not follow_preferable(0.75, cov)  # g = pC: not strictly preferable
    with pytest.raises(ValueError, match="alpha"):
        symmetric_confusion(1.5, 2)


@pytest.mark.parametrize(
    ("params", "alpha_eff"),
    [
        ((0.8, 0.2, 0.4, 2), 0.5),  # uniform: r = 1/3 clipped up to 1/K
        ((0.8, 0.2, 0.65, 2), 0.75),  # partial: r
        ((0.8, 0.2, 0.8, 2), 1.0),  # pure
        ((0.9, 0.3, 0.4, 3), 1 / 3),  # uniform, K = 3
        ((0.9, 0.3, 0.6, 3), 0.5),  # partial, K = 3
    ],
)
def test_effective_threshold_equals_ceiling(
    params: tuple[float, float, float, int], alpha_eff: float
) -> None:
    cov = SymmetricCoverage(*params)
    assert effective_threshold(cov) == pytest.approx(alpha_eff)
    assert effective_threshold(cov) == ceiling(cov).mu_bar


def test_effective_threshold_identity_random_sweep() -> None:
    rng = np.random.default_rng(11)
    for _ in range(200):
        k = int(rng.integers(2, 6))
        p2, p1 = np.sort(rng.uniform(0.0, 1.0, 2))
        cov = SymmetricCoverage(float(p1), float(p2), float(rng.uniform(p2, p1)), k)
        assert effective_threshold(cov) == ceiling(cov).mu_bar


def test_gradients() -> None:
    cov = SymmetricCoverage(0.8, 0.2, 0.65, 3)
    grads = symmetric_gradients(0.6, cov)
    np.testing.assert_array_equal(grads.d_mu, np.zeros(3))
    assert grads.d_alpha == pytest.approx(-0.6)
    # finite difference of J(α) = −(α p1 + (1 − α) p2)
    h = 1e-6
    fd = -(symmetric_response_value(0.6 + h, cov) - symmetric_response_value(0.6 - h, cov)) / (2 * h)
    assert fd == pytest.approx(grads.d_alpha, rel=1e-6)
    # unequal response values leave a direct allocation gradient: −(g − mean g)
    np.testing.assert_allclose(allocation_gradient([0.76, 0.59]), [-0.085, 0.085])
    np.testing.assert_allclose(allocation_gradient([0.5, 0.5, 0.5]), [0.0, 0.0, 0.0])
