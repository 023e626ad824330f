"""A small readability classifier: multinomial logistic regression on responder observation frames.

Used by DIC-Map for "readability vs lead" (paper, Fig. 3c): how accurately the final side ``Y`` can be
read from what the responder observes ``τ`` seconds before contact. Features are standardised on the
training split (constant columns are dropped), the model minimises the mean softmax cross-entropy plus
``l2/2 · ‖W‖²`` (bias unpenalised) with BFGS, and :func:`cross_validated_predictions` returns held-out
predictions for every sample from ``folds`` class-stratified folds, so each episode is read by a model that
never saw it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["LogisticModel", "cross_validated_predictions", "fit_logistic", "stratified_folds"]


@dataclass(frozen=True, eq=False)
class LogisticModel:
    """A fitted classifier: ``predict_proba(x) = softmax(((x − mean)/scale)[:, keep] @ w + b)``; a model
    trained on a single class (``constant`` set) predicts that class."""

    mean: np.ndarray
    scale: np.ndarray
    keep: np.ndarray
    w: np.ndarray
    b: np.ndarray
    k: int
    constant: int | None = None

    def predict_proba(self, x: np.ndarray) -> np.ndarray:
        """Class probabilities, shape ``(N, K)``."""
        x = np.atleast_2d(np.asarray(x, dtype=float))
        if self.constant is not None:
            p = np.zeros((len(x), self.k))
            p[:, self.constant] = 1.0
            return p
        z = ((x - self.mean) / self.scale)[:, self.keep] @ self.w + self.b
        z -= z.max(axis=1, keepdims=True)
        e = np.exp(z)
        return e / e.sum(axis=1, keepdims=True)

    def predict(self, x: np.ndarray) -> np.ndarray:
        """Most probable class per row."""
        return np.argmax(self.predict_proba(x), axis=1)


def _loss_grad(theta: np.ndarray, x: np.ndarray, onehot: np.ndarray, l2: float) -> tuple[float, np.ndarray]:
    n, d = x.shape
    k = onehot.shape[1]
    w = theta[: d * k].reshape(d, k)
    b = theta[d * k:]
    z = x @ w + b
    z -= z.max(axis=1, keepdims=True)
    logp = z - np.log(np.exp(z).sum(axis=1, keepdims=True))
    p = np.exp(logp)
    loss = -float((onehot * logp).sum()) / n + 0.5 * l2 * float((w * w).sum())
    diff = (p - onehot) / n
    gw = x.T @ diff + l2 * w
    gb = diff.sum(axis=0)
    return loss, np.concatenate([gw.ravel(), gb])


def fit_logistic(x: np.ndarray, y: np.ndarray, k: int, l2: float = 1.0) -> LogisticModel:
    """Fit the L2-regularised multinomial logistic regression on features ``x`` (N×D) and labels ``y`` in
    ``0..K−1``."""
    from scipy.optimize import minimize

    x = np.asarray(x, dtype=float)
    y = np.asarray(y, dtype=int)
    if x.ndim != 2 or len(x) != len(y) or len(x) == 0:
        raise ValueError(f"need N×D features and N labels, got {x.shape} and {y.shape}")
    if np.any((y < 0) | (y >= k)):
        raise ValueError(f"labels must lie in 0..{k - 1}")
    mean = x.mean(axis=0)
    std = x.std(axis=0)
    keep = np.flatnonzero(std > 1e-9)
    scale = np.where(std > 1e-9, std, 1.0)
    classes = np.unique(y)
    if classes.size == 1 or keep.size == 0:
        major = int(np.bincount(y, minlength=k).argmax())
        return LogisticModel(mean, scale, keep, np.zeros((keep.size, k)), np.zeros(k), k, major)
    xs = ((x - mean) / scale)[:, keep]
    onehot = np.eye(k)[y]
    theta0 = np.zeros(keep.size * k + k)
    res = minimize(_loss_grad, theta0, args=(xs, onehot, l2), jac=True, method="BFGS",
                   options={"maxiter": 500})
    d = keep.size
    return LogisticModel(mean, scale, keep, res.x[: d * k].reshape(d, k), res.x[d * k:], k)


def stratified_folds(y: np.ndarray, folds: int, seed: int = 0) -> list[np.ndarray]:
    """Split sample indices into ``min(folds, N)`` folds with each class dealt round-robin after a shuffle, so
    every training split keeps the class balance (an unbalanced split makes held-out reads of an
    uninformative signal fall below chance)."""
    rng = np.random.default_rng(seed)
    n = len(y)
    f = min(folds, n)
    parts: list[list[int]] = [[] for _ in range(f)]
    start = 0
    for c in np.unique(y):
        idx = rng.permutation(np.flatnonzero(y == c))
        for j, i in enumerate(idx):
            parts[(start + j) % f].append(int(i))
        start += len(idx)
    return [np.array(sorted(p), dtype=int) for p in parts if p]


def cross_validated_predictions(x: np.ndarray, y: np.ndarray, k: int, folds: int = 5, l2: float = 1.0,
                                seed: int = 0) -> np.ndarray:
    """Held-out predictions: each of the :func:`stratified_folds` is predicted by a model fit on the others.
    Needs ``N >= 2``."""
    x = np.asarray(x, dtype=float)
    y = np.asarray(y, dtype=int)
    n = len(y)
    if n < 2:
        raise ValueError(f"cross-validation needs at least 2 samples, got {n}")
    pred = np.empty(n, dtype=int)
    everything = np.arange(n)
    for part in stratified_folds(y, folds, seed):
        train = np.setdiff1d(everything, part)
        model = fit_logistic(x[train], y[train], k, l2)
        pred[part] = model.predict(x[part])
    return pred
