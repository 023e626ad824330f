"""Running mean/variance observation normaliser.

Statistics are kept per feature over the trailing ``shape`` axes (for observation histories [.., H, D] the
learner uses ``shape = (D,)``, so every history slot shares the per-feature statistics). Updates merge batch
moments with Chan et al.'s parallel formula in float64, so the result does not depend on how data was
chunked (up to rounding). The state is three arrays, saved with the learner and shipped inside
:class:`learners.core.Weights` so inference normalises exactly as training did.
"""

from __future__ import annotations

import numpy as np


class RunningNormalizer:
    """``normalize(x) = clip((x − mean) / sqrt(var + eps), −clip, clip)``; identity until the first update."""

    def __init__(self, shape: tuple[int, ...], eps: float = 1e-8, clip: float = 10.0) -> None:
        self.shape = tuple(int(s) for s in shape)
        self.eps = float(eps)
        self.clip = float(clip)
        self.mean = np.zeros(self.shape, dtype=np.float64)
        self.var = np.ones(self.shape, dtype=np.float64)
        self.count = 0.0

    def _flatten(self, x: np.ndarray) -> np.ndarray:
        x = np.asarray(x, dtype=np.float64)
        k = len(self.shape)
        if x.ndim < k or x.shape[x.ndim - k:] != self.shape:
            raise ValueError(f"RunningNormalizer expects trailing shape {self.shape}, got {x.shape}")
        return x.reshape(-1, *self.shape)

    def update(self, x: np.ndarray) -> None:
        """Merge the moments of ``x`` (any leading axes, trailing axes == ``shape``) into the running ones."""
        flat = self._flatten(x)
        n = float(flat.shape[0])
        if n == 0:
            return
        b_mean = flat.mean(axis=0)
        b_var = flat.var(axis=0)
        total = self.count + n
        delta = b_mean - self.mean
        new_mean = self.mean + delta * (n / total)
        m2 = self.var * self.count + b_var * n + delta**2 * (self.count * n / total)
        self.mean, self.var, self.count = new_mean, m2 / total, total

    def normalize(self, x: np.ndarray) -> np.ndarray:
        """Normalised float32 copy of ``x`` (an unclipped copy while no data has been seen)."""
        x = np.asarray(x)
        self._flatten(x)
        if self.count == 0:
            return x.astype(np.float32, copy=True)
        out = (x - self.mean) / np.sqrt(self.var + self.eps)
        return np.clip(out, -self.clip, self.clip).astype(np.float32)

    def state_dict(self) -> dict[str, np.ndarray]:
        """Copies of ``mean`` [shape], ``var`` [shape] and ``count`` [1], all float64.

        ``count`` is a one-element array rather than a 0-d one, so that helpers which promote 0-d arrays (such as
        ``np.ascontiguousarray``) see the same shape everywhere a snapshot travels.
        """
        return {"mean": self.mean.copy(), "var": self.var.copy(), "count": np.array([self.count], dtype=np.float64)}

    def load_state_dict(self, state: dict[str, np.ndarray]) -> None:
        mean = np.asarray(state["mean"], dtype=np.float64)
        var = np.asarray(state["var"], dtype=np.float64)
        if mean.shape != self.shape or var.shape != self.shape:
            raise ValueError(f"RunningNormalizer state has shape {mean.shape}/{var.shape}, expected {self.shape}")
        self.mean, self.var = mean.copy(), var.copy()
        count = np.asarray(state["count"], dtype=np.float64)
        if count.size != 1:
            raise ValueError(f"RunningNormalizer count must hold one value, got shape {count.shape}")
        self.count = float(count.reshape(()))


__all__ = ["RunningNormalizer"]
