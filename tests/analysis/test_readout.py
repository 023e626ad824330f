"""The readability classifier: held-out predictions of a separable and of an uninformative signal."""

import numpy as np
import pytest

from analysis.readout import cross_validated_predictions, fit_logistic, stratified_folds


def test_separable_signal_is_read_and_noise_is_not():
    rng = np.random.default_rng(0)
    y = np.arange(60) % 2
    x = np.c_[y * 2.0 - 1.0 + 0.3 * rng.normal(size=60), rng.normal(size=(60, 5)), np.ones(60)]
    assert np.mean(cross_validated_predictions(x, y, 2, folds=5) == y) >= 0.9
    noise = rng.normal(size=(60, 6))
    assert np.mean(cross_validated_predictions(noise, y, 2, folds=5) == y) < 0.75


def test_single_class_and_bad_input():
    model = fit_logistic(np.zeros((4, 3)), np.array([1, 1, 1, 1]), 2)
    assert model.predict(np.ones((2, 3))).tolist() == [1, 1]
    with pytest.raises(ValueError):
        fit_logistic(np.zeros((3, 2)), np.array([0, 2, 1]), 2)
    with pytest.raises(ValueError):
        cross_validated_predictions(np.zeros((1, 2)), np.array([0]), 2)


def test_stratified_folds_partition_and_balance():
    y = np.array([0] * 12 + [1] * 8)
    parts = stratified_folds(y, 4, seed=3)
    assert sorted(np.concatenate(parts).tolist()) == list(range(20))
    assert all(abs(int((y[p] == 0).sum()) - 3) <= 1 for p in parts)
