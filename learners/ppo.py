"""Game-level PPO: :class:`PPOLearner` (the :class:`~learners.core.Learner`) and :class:`TorchPolicy`
(the :class:`~learners.core.GamePolicy` that workers and pool members run from :class:`~learners.core.Weights`).

One update on a batch (``cfg`` is a :class:`configs.schema.LearnerConfig`):

1. GAE(γ, λ) advantages and returns from the behaviour policy's ``values`` (:func:`learners.storage.compute_gae`);
   advantages normalised over the batch's *acting* steps (``batch.mask``) when ``normalize_adv``.
2. Value targets on the scale of the returns (``value_norm``, PopArt): the running mean μ and std σ of the
   returns absorb the batch first, the critic's last layer is rescaled so that its outputs in return units
   are unchanged, and the value loss and its clip are then computed on ``(R − μ)/σ``: ``value_clip`` is a
   fraction of the return std, whatever the reward scale (±5 here).
3. Observations normalised with the *current* running statistics — the ones shipped in the weights the
   workers acted with — so the importance ratio starts at 1 for on-policy data. A privileged critic's state
   (``batch.critic_obs``, ``PolicySpec.critic_dim`` > 0) has running statistics of its own, kept the same way.
4. ``epochs`` passes over ``minibatches`` random minibatches (permutations drawn from the learner's own
   ``torch.Generator``), each one Adam step on
   ``L = L_clip + value_coef · L_V − c_H · H`` with
   ``L_clip = E_m[max(−A·ρ, −A·clip(ρ, 1 ± ε))]`` and ``H`` averaged over acting steps only (``E_m``: mean
   over steps whose ``mask`` is True — a decision that could not act on the body has no gradient), and
   ``L_V = ½ E[max((V − R)², (V_old + clip(V − V_old, ±value_clip) − R)²)]`` over every step (plain
   ½(V − R)² when ``value_clip`` is 0), after clipping the global gradient norm to ``max_grad_norm``. The
   entropy coefficient ``c_H`` goes linearly from ``entropy_coef`` to ``entropy_coef_end`` over the run.
   Log-probabilities include the batch's ``logit_offsets``: with ``explore_logit_std`` > 0 the workers add a
   random offset per episode and action to the logits (temporally consistent exploration, decaying to 0 over
   the run, :func:`scheduled_exploration`), and the ratio is taken under that same distribution.
5. The observation (and critic-state) statistics absorb the batch, the learning rate follows the schedule
   (``adaptive``: from the update's mean approx KL, :func:`adapted_lr`), version += 1.

Determinism: the model init and the minibatch permutations come from generators seeded by ``seed``, and
nothing else in an update draws random numbers, so two learners with the same seed fed the same batches
have identical parameters. The caller fixes ``torch.set_num_threads``; the global torch RNG is not used.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np
import torch
from torch import nn

from configs.schema import LearnerConfig
from learners.core import GamePolicy, Learner, Weights
from learners.model import ActorCritic, PolicySpec
from learners.normalizer import RunningNormalizer
from learners.storage import TrajectoryBatch, compute_gae

_MODEL_PREFIX = "model."
_NORM_PREFIX = "obs_norm."
_VALUE_PREFIX = "value_norm."
_CRITIC_PREFIX = "critic_norm."


def scheduled_lr(cfg: LearnerConfig, update_index: int, total_updates: int) -> float:
    """Learning rate for the ``update_index``-th update (0-based).

    ``constant``: ``cfg.lr``. ``linear``: ``cfg.lr · (1 − update_index / total_updates)``, i.e. from ``cfg.lr``
    at the first update down to ``cfg.lr / total_updates`` at the last; 0 for updates past the total.
    ``adaptive``: ``cfg.lr``, its first update's rate; the learner then follows :func:`adapted_lr`.
    """
    if cfg.lr_schedule == "linear":
        return cfg.lr * max(0.0, 1.0 - update_index / total_updates)
    return cfg.lr


def adapted_lr(cfg: LearnerConfig, lr: float, kl: float) -> float:
    """The ``adaptive`` schedule's learning rate for the next update, after one at ``lr`` whose mean approx KL
    was ``kl``: ×1.5 when ``kl`` < ``desired_kl``/2, ÷1.5 when ``kl`` > 2·``desired_kl``, else unchanged, and
    kept within ``lr_range`` (the rule of rsl_rl's adaptive schedule, applied once per update instead of once
    per minibatch). A non-finite KL (a diverged update) lowers the rate."""
    lo, hi = cfg.lr_range
    if not math.isfinite(kl) or kl > 2.0 * cfg.desired_kl:
        lr = lr / 1.5
    elif kl < 0.5 * cfg.desired_kl:
        lr = lr * 1.5
    return min(hi, max(lo, lr))


def scheduled_entropy(cfg: LearnerConfig, update_index: int, total_updates: int) -> float:
    """Entropy coefficient of the ``update_index``-th update: ``entropy_coef`` at the first, linearly to
    ``entropy_coef_end`` at the last (constant when ``entropy_coef_end`` is None)."""
    if cfg.entropy_coef_end is None or total_updates <= 1:
        return cfg.entropy_coef
    frac = min(1.0, update_index / (total_updates - 1))
    return cfg.entropy_coef + frac * (cfg.entropy_coef_end - cfg.entropy_coef)


def scheduled_exploration(cfg: LearnerConfig, update_index: int, total_updates: int) -> float:
    """Std of the per-episode logit offsets for rollouts before update ``update_index``: ``explore_logit_std``
    at the first, linearly to 0 at the last."""
    if cfg.explore_logit_std == 0 or total_updates <= 1:
        return cfg.explore_logit_std if total_updates <= 1 else 0.0
    return cfg.explore_logit_std * max(0.0, 1.0 - update_index / (total_updates - 1))


def _normalizer(weights: Weights, prefix: str) -> RunningNormalizer | None:
    if prefix + "mean" not in weights.tensors:
        return None
    mean = weights.tensors[prefix + "mean"]
    norm = RunningNormalizer(mean.shape)
    norm.load_state_dict({k: weights.tensors[prefix + k] for k in ("mean", "var", "count")})
    return norm


def value_scale(norm: RunningNormalizer | None) -> tuple[float, float]:
    """(μ, σ) that map the critic's output to return units (identity without statistics)."""
    if norm is None or norm.count == 0:
        return 0.0, 1.0
    return float(norm.mean[0]), float(math.sqrt(norm.var[0] + norm.eps))


def weights_to_model(model: nn.Module, weights: Weights) -> RunningNormalizer | None:
    """Load ``weights`` into ``model`` in place; return the observation normaliser it carries (or None)."""
    params = {k[len(_MODEL_PREFIX):]: torch.from_numpy(np.array(v)) for k, v in weights.tensors.items()
              if k.startswith(_MODEL_PREFIX)}
    try:
        model.load_state_dict(params, strict=True)
    except RuntimeError as err:
        raise ValueError(f"weights (version {weights.version}) do not fit this model: {err}") from None
    return _normalizer(weights, _NORM_PREFIX)


class PPOLearner(Learner):
    """Clipped-surrogate PPO on one role's :class:`ActorCritic`. See the module docstring for one update.

    Args:
        spec: the actor–critic architecture (obs shape, action count, hidden sizes).
        cfg: hyper-parameters (:class:`LearnerConfig`; ``cfg.hidden`` is not read — ``spec.hidden`` rules).
        total_updates: updates the linear lr and entropy schedules span (normally ``league.iterations``).
        seed: seeds the parameter init and the minibatch generator.
        device: torch device of the update (``cpu``, ``cuda``, ``cuda:1``); weights leave as numpy.
    """

    def __init__(self, spec: PolicySpec, cfg: LearnerConfig, total_updates: int, seed: int = 0,
                 device: str = "cpu") -> None:
        if total_updates < 1:
            raise ValueError(f"total_updates must be >= 1, got {total_updates}")
        self.spec = spec
        self.cfg = cfg
        self.total_updates = int(total_updates)
        self.seed = int(seed)
        self.device = torch.device(device)
        self.model = ActorCritic.from_spec(spec, seed=self.seed).to(self.device)
        self.optimizer = torch.optim.Adam(self.model.parameters(), lr=scheduled_lr(cfg, 0, self.total_updates),
                                          eps=1e-5)
        self.normalizer = RunningNormalizer((spec.obs_shape[1],))
        self.returns = RunningNormalizer((1,))
        self.critic_norm = RunningNormalizer((spec.critic_dim,)) if spec.critic_dim else None
        self.generator = torch.Generator().manual_seed(self.seed + 1)
        self.version = 0
        self.num_updates = 0
        self.lr = cfg.lr            # the adaptive schedule's rate for the next update

    # ------------------------------------------------------------------------------------------- value scale
    def _rescale_returns(self, returns: np.ndarray) -> tuple[float, float]:
        """Absorb ``returns`` into the return statistics and rescale the critic's last layer so that its
        outputs in return units stay what they were (PopArt's output preservation). Returns the new (μ, σ)."""
        mu0, sd0 = value_scale(self.returns)
        self.returns.update(returns.reshape(-1, 1))
        mu1, sd1 = value_scale(self.returns)
        last = self.model.critic[-1]
        with torch.no_grad():
            last.weight.mul_(sd0 / sd1)
            last.bias.mul_(sd0).add_(mu0 - mu1).div_(sd1)
        return mu1, sd1

    # ------------------------------------------------------------------------------------------- Learner
    def update(self, batch: TrajectoryBatch) -> dict[str, float]:
        cfg = self.cfg
        n = len(batch)
        if n == 0:
            raise ValueError("PPOLearner.update: empty batch")
        if batch.obs_shape != self.spec.obs_shape:
            raise ValueError(f"PPOLearner.update: batch obs shape {batch.obs_shape} != spec {self.spec.obs_shape}")
        if batch.actions.min() < 0 or batch.actions.max() >= self.spec.n_actions:
            raise ValueError(f"PPOLearner.update: actions outside [0, {self.spec.n_actions})")
        if batch.critic_obs.shape[1] != self.spec.critic_dim:
            raise ValueError(f"PPOLearner.update: batch critic state width {batch.critic_obs.shape[1]} != spec "
                             f"critic_dim {self.spec.critic_dim}")

        advantages, returns = compute_gae(batch, cfg.gamma, cfg.gae_lambda)
        lr = self.lr if cfg.lr_schedule == "adaptive" else scheduled_lr(cfg, self.num_updates, self.total_updates)
        ent_coef = scheduled_entropy(cfg, self.num_updates, self.total_updates)
        for group in self.optimizer.param_groups:
            group["lr"] = lr
        mu, sd = self._rescale_returns(returns) if cfg.value_norm else (0.0, 1.0)

        dev = self.device
        obs_np = self.normalizer.normalize(batch.obs) if cfg.normalize_obs else batch.obs
        obs = torch.from_numpy(obs_np).to(dev)
        actions = torch.from_numpy(batch.actions).to(dev)
        old_logp = torch.from_numpy(batch.logp).to(dev)
        old_values = torch.from_numpy((batch.values - mu) / sd).to(dev)      # critic units
        ret = torch.from_numpy((returns - mu) / sd).to(dev)
        mask = torch.from_numpy(batch.mask).to(dev)
        offsets = torch.from_numpy(batch.logit_offsets).to(dev) if batch.logit_offsets.shape[1] else None
        crit = None
        if self.critic_norm is not None:
            crit_np = self.critic_norm.normalize(batch.critic_obs) if cfg.normalize_obs else batch.critic_obs
            crit = torch.from_numpy(crit_np).to(dev)
        acting = int(batch.mask.sum())
        adv = torch.from_numpy(advantages).to(dev)
        if cfg.normalize_adv and acting > 1:
            a_m = adv[mask]
            adv = (adv - a_m.mean()) / (a_m.std() + 1e-8)
        weight = mask.float()

        def masked_mean(x: torch.Tensor, w: torch.Tensor) -> torch.Tensor:
            return (x * w).sum() / w.sum().clamp(min=1.0)

        max_norm = cfg.max_grad_norm if cfg.max_grad_norm > 0 else math.inf
        sums = dict.fromkeys(("policy_loss", "value_loss", "entropy", "approx_kl", "clip_frac", "grad_norm"), 0.0)
        steps = 0
        self.model.train()
        for _ in range(cfg.epochs):
            perm = torch.randperm(n, generator=self.generator).to(dev)
            for idx in torch.tensor_split(perm, min(cfg.minibatches, n)):
                logp, entropy, value = self.model.evaluate(obs[idx], actions[idx],
                                                           None if offsets is None else offsets[idx],
                                                           None if crit is None else crit[idx])
                w = weight[idx]
                log_ratio = logp - old_logp[idx]
                ratio = log_ratio.exp()
                a = adv[idx]
                policy_loss = masked_mean(torch.max(-a * ratio, -a * ratio.clamp(1 - cfg.clip, 1 + cfg.clip)), w)
                v_err = (value - ret[idx]).pow(2)
                if cfg.value_clip > 0:
                    v_clipped = old_values[idx] + (value - old_values[idx]).clamp(-cfg.value_clip, cfg.value_clip)
                    v_err = torch.max(v_err, (v_clipped - ret[idx]).pow(2))
                value_loss = 0.5 * v_err.mean()
                entropy_mean = masked_mean(entropy, w)
                loss = policy_loss + cfg.value_coef * value_loss - ent_coef * entropy_mean

                self.optimizer.zero_grad(set_to_none=True)
                loss.backward()
                grad_norm = nn.utils.clip_grad_norm_(self.model.parameters(), max_norm)
                self.optimizer.step()

                with torch.no_grad():
                    sums["policy_loss"] += policy_loss.item()
                    sums["value_loss"] += value_loss.item()
                    sums["entropy"] += entropy_mean.item()
                    sums["approx_kl"] += masked_mean((ratio - 1) - log_ratio, w).item()
                    sums["clip_frac"] += masked_mean(((ratio - 1).abs() > cfg.clip).float(), w).item()
                    sums["grad_norm"] += float(grad_norm)
                steps += 1

        if cfg.normalize_obs:
            self.normalizer.update(batch.obs)
            if self.critic_norm is not None:
                self.critic_norm.update(batch.critic_obs)
        self.num_updates += 1
        self.version += 1

        metrics = {k: v / steps for k, v in sums.items()}
        if cfg.lr_schedule == "adaptive":
            self.lr = adapted_lr(cfg, lr, metrics["approx_kl"])
        var_ret = float(np.var(returns))
        metrics["explained_variance"] = (float(1.0 - np.var(returns - batch.values) / var_ret)
                                         if var_ret > 0 else float("nan"))
        metrics["lr"] = lr
        metrics["entropy_coef"] = ent_coef
        metrics["num_steps"] = float(n)
        metrics["acting_share"] = acting / n
        metrics["mean_reward"] = float(batch.rewards.mean())
        metrics["return_std"] = sd
        metrics["version"] = float(self.version)
        return metrics

    def weights(self) -> Weights:
        tensors = {_MODEL_PREFIX + k: v.detach().cpu().numpy() for k, v in self.model.state_dict().items()}
        if self.cfg.normalize_obs:
            tensors.update({_NORM_PREFIX + k: v for k, v in self.normalizer.state_dict().items()})
            if self.critic_norm is not None:
                tensors.update({_CRITIC_PREFIX + k: v for k, v in self.critic_norm.state_dict().items()})
        if self.cfg.value_norm:
            tensors.update({_VALUE_PREFIX + k: v for k, v in self.returns.state_dict().items()})
        return Weights(version=self.version, tensors=tensors)

    def start_from(self, weights: Weights) -> None:
        """Start from a trained policy's weights (network and the statistics it carries); the optimizer,
        the schedules and the version counter stay those of this fresh learner (a warm-started best response)."""
        norm = weights_to_model(self.model, weights)
        if self.cfg.normalize_obs and norm is not None:
            self.normalizer.load_state_dict(norm.state_dict())
        crit = _normalizer(weights, _CRITIC_PREFIX)
        if self.critic_norm is not None and self.cfg.normalize_obs and crit is not None:
            self.critic_norm.load_state_dict(crit.state_dict())
        returns = _normalizer(weights, _VALUE_PREFIX)
        if self.cfg.value_norm and returns is not None:
            self.returns.load_state_dict(returns.state_dict())
        self.version += 1

    def state_dict(self) -> dict[str, Any]:
        return {
            "spec": self.spec.to_json(),
            "version": self.version,
            "num_updates": self.num_updates,
            "lr": self.lr,
            "model": {k: v.detach().cpu() for k, v in self.model.state_dict().items()},
            "optimizer": _to_cpu(self.optimizer.state_dict()),
            "normalizer": self.normalizer.state_dict(),
            "returns": self.returns.state_dict(),
            **({"critic_norm": self.critic_norm.state_dict()} if self.critic_norm is not None else {}),
            "generator": self.generator.get_state(),
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        if PolicySpec.from_json(state["spec"]) != self.spec:
            raise ValueError(f"learner state is for {state['spec']}, this learner is {self.spec.to_json()}")
        self.model.load_state_dict(state["model"], strict=True)
        self.optimizer.load_state_dict(state["optimizer"])
        self.normalizer.load_state_dict(state["normalizer"])
        self.returns.load_state_dict(state["returns"])
        if self.critic_norm is not None:
            self.critic_norm.load_state_dict(state["critic_norm"])
        self.generator.set_state(state["generator"])
        self.lr = float(state.get("lr", self.cfg.lr))   # checkpoints from before the adaptive schedule lack it
        self.version = int(state["version"])
        self.num_updates = int(state["num_updates"])


def _to_cpu(obj: Any) -> Any:
    if isinstance(obj, torch.Tensor):
        return obj.detach().cpu()
    if isinstance(obj, dict):
        return {k: _to_cpu(v) for k, v in obj.items()}
    if isinstance(obj, list):
        return [_to_cpu(v) for v in obj]
    return obj


class TorchPolicy(GamePolicy):
    """Inference-only actor–critic built from :class:`Weights`; numpy in, numpy out, no autograd.

    ``deterministic=True`` takes the most probable action (evaluation); otherwise actions are sampled from the
    Categorical with the caller's numpy generator(s): one generator for the whole batch, or one per row (one
    random stream per env slot, so a row's actions do not depend on which rows share its batch).
    ``value`` is in return units (the critic's output through the value statistics the weights carry). A
    privileged critic (``spec.critic_dim`` > 0) needs ``critic_obs`` [B, C]; without it ``act`` returns NaN
    values (matches and evaluation never read them) and ``value`` refuses.
    """

    def __init__(self, spec: PolicySpec, weights: Weights, deterministic: bool = False) -> None:
        self.spec = spec
        self.deterministic = deterministic
        self.model = ActorCritic.from_spec(spec)
        self.model.eval()
        self.normalizer: RunningNormalizer | None = None
        self.value_mu, self.value_sd = 0.0, 1.0
        self.critic_norm: RunningNormalizer | None = None
        self.version = -1
        self.load(weights)

    def load(self, weights: Weights) -> None:
        """Swap in a new snapshot (any version)."""
        self.normalizer = weights_to_model(self.model, weights)
        self.value_mu, self.value_sd = value_scale(_normalizer(weights, _VALUE_PREFIX))
        self.critic_norm = _normalizer(weights, _CRITIC_PREFIX)
        self.version = weights.version

    def _prepare(self, obs_history: np.ndarray) -> torch.Tensor:
        obs = np.asarray(obs_history, dtype=np.float32)
        if obs.ndim != 3 or obs.shape[1:] != self.spec.obs_shape:
            raise ValueError(f"TorchPolicy expects obs_history [B, {self.spec.obs_shape[0]}, "
                             f"{self.spec.obs_shape[1]}], got {obs.shape}")
        if self.normalizer is not None:
            obs = self.normalizer.normalize(obs)
        return torch.from_numpy(np.ascontiguousarray(obs))

    def log_probs(self, obs_history: np.ndarray) -> np.ndarray:
        """log π(· | h) as float32 [B, n_actions]."""
        with torch.inference_mode():
            logits = self.model.logits(self._prepare(obs_history))
            return torch.log_softmax(logits, dim=-1).numpy()

    def probs(self, obs_history: np.ndarray) -> np.ndarray:
        """π(· | h) as float32 [B, n_actions]."""
        return np.exp(self.log_probs(obs_history))

    def _critic(self, critic_obs: np.ndarray | None) -> torch.Tensor | None:
        if critic_obs is None or not self.spec.critic_dim:
            return None
        c = np.asarray(critic_obs, dtype=np.float32)
        if c.ndim != 2 or c.shape[1] != self.spec.critic_dim:
            raise ValueError(f"TorchPolicy expects critic_obs [B, {self.spec.critic_dim}], got {c.shape}")
        if self.critic_norm is not None:
            c = self.critic_norm.normalize(c)
        return torch.from_numpy(np.ascontiguousarray(c))

    def value(self, obs_history: np.ndarray, critic_obs: np.ndarray | None = None) -> np.ndarray:
        """V(h) (V(h, s) with a privileged critic) in return units as float32 [B] (for bootstrapping)."""
        if self.spec.critic_dim and critic_obs is None:
            raise ValueError("TorchPolicy.value: this policy's critic reads the simulator state (critic_obs)")
        with torch.inference_mode():
            v = self.model.value(self._prepare(obs_history), self._critic(critic_obs)).numpy()
        return (v * self.value_sd + self.value_mu).astype(np.float32)

    def act(self, obs_history: np.ndarray, rng: np.random.Generator | Sequence[np.random.Generator],
            logit_offsets: np.ndarray | None = None, critic_obs: np.ndarray | None = None
            ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Sample actions; ``logit_offsets`` [B, n_actions] are added to the logits first (exploration);
        ``critic_obs`` [B, C] is what a privileged critic reads for the values."""
        with torch.inference_mode():
            logits, value = self.model(self._prepare(obs_history), self._critic(critic_obs))
            if logit_offsets is not None:
                logits = logits + torch.from_numpy(np.asarray(logit_offsets, dtype=np.float32))
            logp_all = torch.log_softmax(logits, dim=-1).numpy()
        if self.deterministic:
            actions = logp_all.argmax(axis=1)
        else:
            cdf = np.cumsum(np.exp(logp_all.astype(np.float64)), axis=1)
            if isinstance(rng, np.random.Generator):
                draws = rng.random(len(cdf))
            else:
                if len(rng) != len(cdf):
                    raise ValueError(f"TorchPolicy.act: {len(rng)} generators for a batch of {len(cdf)}")
                draws = np.array([g.random() for g in rng])
            u = draws[:, None] * cdf[:, -1:]
            actions = np.minimum((u >= cdf).sum(axis=1), self.spec.n_actions - 1)
        actions = actions.astype(np.int64)
        logp = logp_all[np.arange(len(actions)), actions].astype(np.float32)
        v = value.numpy() * self.value_sd + self.value_mu
        return actions, logp, v.astype(np.float32)


__all__ = ["PPOLearner", "TorchPolicy", "scheduled_entropy", "scheduled_exploration", "scheduled_lr", "adapted_lr", "value_scale", "weights_to_model"]
