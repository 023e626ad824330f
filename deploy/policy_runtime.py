"""Numpy-only inference of a bundle's game policy (no torch on the robot).

The network is read from the manifest's explicit layer list ``[[weight, bias, activation], ...]``, so the
runtime does not depend on how the learner names its tensors: ``x ← act(x @ W.T + b)`` for each layer in
order, the last layer's output going through the manifest's head (``categorical``: the logits; ``hazard``: a
commitment rate and side logits, as in :func:`learners.model.head_logits`) to the logits of a Categorical over
``manifest.actions``. When the bundle
carries ``obs_mean`` / ``obs_var`` the history is first normalised as in training:
``clip((h − mean) / sqrt(var + eps), −clip, clip)``, with per-frame statistics broadcast over the history.

Calling loop (the robot runner, 10 Hz)::

    policy = MlpPolicy(load_bundle(path, pubkey))        # deploy.verify; shapes checked once here
    rng = np.random.default_rng(seed)
    while running:
        history = window.array()                         # [history_len, frame_dim], oldest first
        decision = policy.act(history, greedy=True)      # or greedy=False, rng=rng to sample
        send(decision.action)                            # decision.probs: π(· | h) as float64
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from deploy.manifest import EST_NORM_MEAN, EST_NORM_VAR, NORM_MEAN, NORM_VAR, BundleError, Manifest
from deploy.tensors import check_tensors
from deploy.verify import Bundle

Activation = Callable[[np.ndarray], np.ndarray]


def _elu(x: np.ndarray) -> np.ndarray:
    return np.where(x > 0, x, np.expm1(np.minimum(x, 0)))


def _sigmoid(x: np.ndarray) -> np.ndarray:
    return 0.5 * (1.0 + np.tanh(0.5 * x))


ACTIVATION_FNS: dict[str, Activation] = {
    "identity": lambda x: x,
    "tanh": np.tanh,
    "relu": lambda x: np.maximum(x, 0),
    "elu": _elu,
    "sigmoid": _sigmoid,
}


Layers = list[tuple[np.ndarray, np.ndarray | None, Activation]]


def _load_layers(layers, tensors) -> Layers:
    """(Wᵀ, b, activation) per manifest layer, float32 and contiguous."""
    out: Layers = []
    for lay in layers:
        w = np.ascontiguousarray(tensors[lay.weight], dtype=np.float32)
        b = None if lay.bias is None else np.ascontiguousarray(tensors[lay.bias], dtype=np.float32)
        out.append((w.T.copy(), b, ACTIVATION_FNS[lay.activation]))
    return out


def _forward(layers: Layers, x: np.ndarray) -> np.ndarray:
    """``x ← act(x @ Wᵀ + b)`` through ``layers``."""
    for w_t, b, act in layers:
        x = x @ w_t
        if b is not None:
            x = x + b
        x = act(x)
    return x


def hazard_logits(u: np.ndarray, hazard_step: float) -> np.ndarray:
    """Logits of a hazard head from its inputs ``u`` [B, A]: ``log π(wait) = -λΔt`` with ``λΔt = exp(u_0) ·
    hazard_step``, ``log π(1 + k) = log(1 - exp(-λΔt)) + log softmax(u_1:)_k``."""
    u = u.astype(np.float64)
    rate = np.exp(np.clip(u[:, :1], -30.0, 30.0)) * hazard_step
    side = u[:, 1:] - u[:, 1:].max(axis=1, keepdims=True)
    side = side - np.log(np.exp(side).sum(axis=1, keepdims=True))
    return np.concatenate([-rate, np.log(-np.expm1(-np.maximum(rate, 1e-12))) + side], axis=1).astype(np.float32)


@dataclass(frozen=True)
class Decision:
    """One policy decision: the chosen action index and name, and π(· | h)."""

    action: int
    name: str
    probs: np.ndarray


class MlpPolicy:
    """The actor MLP of a verified :class:`~deploy.bundle.Bundle`, evaluated in float32 with numpy."""

    def __init__(self, bundle: Bundle) -> None:
        self.manifest: Manifest = bundle.manifest
        check_tensors(self.manifest, bundle.tensors)
        self._layers = _load_layers(self.manifest.network.layers, bundle.tensors)
        obs = self.manifest.obs
        self.history_len = obs.history_len
        self.frame_dim = obs.frame_dim
        self.actions = self.manifest.actions
        self._mean: np.ndarray | None = None
        self._scale: np.ndarray | None = None
        if NORM_MEAN in bundle.tensors:
            mean = np.asarray(bundle.tensors[NORM_MEAN], dtype=np.float64)
            var = np.asarray(bundle.tensors[NORM_VAR], dtype=np.float64)
            shape = (self.history_len, self.frame_dim)
            self._mean = np.broadcast_to(mean.reshape(-1, self.frame_dim), shape).copy()
            self._scale = np.broadcast_to(np.sqrt(var.reshape(-1, self.frame_dim) + obs.norm_eps), shape).copy()
        self._clip = obs.norm_clip
        self._head, self._hazard_step = self.manifest.network.head, self.manifest.network.hazard_step
        est = self.manifest.estimator
        self._est_layers = _load_layers(est.layers, bundle.tensors) if est is not None else []
        self._est_mean: np.ndarray | None = None
        self._est_scale: np.ndarray | None = None
        if est is not None:
            if EST_NORM_MEAN in bundle.tensors:
                self._est_mean = np.asarray(bundle.tensors[EST_NORM_MEAN], dtype=np.float64)
                self._est_scale = np.sqrt(np.asarray(bundle.tensors[EST_NORM_VAR], dtype=np.float64) + est.norm_eps)
        #: Width of the frames the robot side sends: the policy's frames less the ŷ columns it computes itself.
        self.wire_dim = self.frame_dim - (est.num_sides if est is not None else 0)

    @property
    def n_actions(self) -> int:
        """Size of the discrete action set."""
        return len(self.actions)

    def _batch(self, history: np.ndarray) -> tuple[np.ndarray, bool]:
        h = np.asarray(history)
        single = h.ndim == 2
        if single:
            h = h[None]
        if h.ndim != 3 or h.shape[1:] != (self.history_len, self.frame_dim):
            raise ValueError(f"policy expects history [{self.history_len}, {self.frame_dim}] "
                             f"(or a batch of them), got {np.shape(history)}")
        if not np.all(np.isfinite(h)):
            raise ValueError("policy history has non-finite values")
        return h, single

    def normalize(self, history: np.ndarray) -> np.ndarray:
        """The network input for ``history`` [H, D] or [B, H, D]: normalised (if the bundle says so), float32."""
        h, single = self._batch(history)
        if self._mean is not None and self._scale is not None:
            h = np.clip((h.astype(np.float64) - self._mean) / self._scale, -self._clip, self._clip)
        out = h.astype(np.float32)
        return out[0] if single else out

    def logits(self, history: np.ndarray) -> np.ndarray:
        """Logits ``[n_actions]`` for one history ``[H, D]``, or ``[B, n_actions]`` for a batch ``[B, H, D]``."""
        h, single = self._batch(history)
        x = _forward(self._layers, self.normalize(h).reshape(h.shape[0], -1))
        if self._head == "hazard":
            x = hazard_logits(x, self._hazard_step)
        return x[0] if single else x

    def y_hat(self, wire_history: np.ndarray) -> np.ndarray:
        """ŷ ``[K]`` (float64, sums to 1) of the bundle's intent estimator for one history of sent frames
        ``[history_len, wire_dim]``, as :class:`actors.env.PenaltyEnv` appends it in training."""
        est = self.manifest.estimator
        if est is None:
            raise ValueError("this bundle carries no intent estimator")
        h = np.asarray(wire_history, dtype=np.float64)
        if h.shape != (est.history_len, est.frame_dim):
            raise ValueError(f"estimator expects history [{est.history_len}, {est.frame_dim}], got {h.shape}")
        if self._est_mean is not None and self._est_scale is not None:
            h = np.clip((h - self._est_mean) / self._est_scale, -est.norm_clip, est.norm_clip)
        z = _forward(self._est_layers, h.astype(np.float32).reshape(1, -1))[0].astype(np.float64)
        e = np.exp(z - z.max())
        return e / e.sum()

    def probs(self, history: np.ndarray) -> np.ndarray:
        """π(· | h) in float64 (softmax of the logits), same leading shape as :meth:`logits`."""
        z = self.logits(history).astype(np.float64)
        z = z - z.max(axis=-1, keepdims=True)
        e = np.exp(z)
        return e / e.sum(axis=-1, keepdims=True)

    def act(self, history: np.ndarray, *, greedy: bool = True, rng: np.random.Generator | None = None) -> Decision:
        """Choose an action for one history: the most probable one, or a sample drawn with ``rng``."""
        p = self.probs(history)
        if p.ndim != 1:
            raise ValueError("act takes one history [H, D]; use probs() for batches")
        if greedy:
            a = int(np.argmax(p))
        else:
            if rng is None:
                raise ValueError("sampling (greedy=False) needs an rng")
            a = int(rng.choice(p.shape[0], p=p))
        return Decision(action=a, name=self.actions[a], probs=p)


def policy_from_bundle(bundle: Bundle) -> MlpPolicy:
    """Build the runtime for ``bundle`` (a :class:`BundleError` names what does not fit)."""
    try:
        return MlpPolicy(bundle)
    except (KeyError, ValueError) as exc:
        if isinstance(exc, BundleError):
            raise
        raise BundleError(f"{bundle.source}: policy cannot be built ({exc})") from None


__all__ = ["ACTIVATION_FNS", "Decision", "MlpPolicy", "hazard_logits", "policy_from_bundle"]
