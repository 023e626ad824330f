"""The game-level actor–critic π_φ^game(c | h), V_φ(h) over a flattened observation history.

Input: a (normalised) observation history ``obs`` [B, H, D] (H = ``timing.history_len``), flattened to
[B, H·D]. Two separate MLPs (tanh hidden layers, orthogonal init, as in CleanRL/rsl_rl) read it:

- **Actor head**: logits [B, n_actions] of a Categorical over the role's discrete strategic actions.

  - initiator (G1 shooter): ``n_actions = K``; action k aims at terminal region k (``pitch.region_centers[k]``).
  - responder (Go2 keeper): ``n_actions = K + 1``; action 0 = defer (stay centred and ready), action 1 + k =
    cover region k. The responder's observation already carries ŷ_t = f_ω(h_t^G) (the env appends it).

- **Critic head**: a scalar state value [B]. With ``PolicySpec.critic_dim`` C > 0 (``learner.critic:
  privileged``) the critic reads, beside the flattened history, a C-vector of the simulator's current state
  (both roles' undelayed frames, :meth:`actors.env.PenaltyEnv.critic_state`): an asymmetric actor–critic. The
  baseline V(h, s) conditions on the history too, so it stays unbiased for a policy that sees only h; the
  actor and the exported bundles never see s. Without that input (matches, evaluation) the value is NaN.

Two action heads turn the actor MLP's outputs ``u`` into the Categorical's logits (``PolicySpec.head``):

- ``categorical``: the logits are ``u`` (every action equally likely at initialisation).
- ``hazard`` (responder only): action 0 is *wait* and actions ``1 + k`` commit to side ``k``. ``u[0]`` sets a
  commitment hazard rate ``λ = exp(u[0]) / T`` per second (``T`` the episode time limit), ``u[1:]`` the side
  logits: ``π(wait) = exp(-λ Δt)`` and ``π(1 + k) = (1 - exp(-λ Δt)) · softmax(u[1:])_k`` for a decision
  period ``Δt``. ``PolicySpec.hazard_step`` = ``Δt / T``. At initialisation (``u ≈ 0``) the time of the first
  commitment is exponential with mean ``T`` whatever the decision rate, instead of geometric with mean
  1.5 decisions as under ``categorical`` with K = 2: neutral in continuous time, not in decision count.
  The PPO entropy bonus is that of the whole per-decision distribution under either head (an entropy of the
  side choice alone was tried: ``docs/RESULTS.md``, league).

The paper's optional fine-offset Gaussian head (a continuous lateral offset inside the aimed region) is not
built: the strategic action is the region index, and the game layer maps it to the region centre.

The mapping from action indices to :mod:`swbc` commands lives in the game layer; :func:`num_actions` is the
one place the sizes are defined. Initialisation is a pure function of ``seed`` (its own torch.Generator;
the global torch RNG is never touched).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from typing import Literal

import torch
from torch import nn
from torch.distributions import Categorical

Role = Literal["initiator", "responder"]


def num_actions(role: Role, num_regions: int) -> int:
    """Size of the role's discrete action set: K for the initiator, K + 1 (defer + K covers) for the responder."""
    if num_regions < 2:
        raise ValueError(f"num_regions must be >= 2, got {num_regions}")
    if role == "initiator":
        return num_regions
    if role == "responder":
        return num_regions + 1
    raise ValueError(f"role must be 'initiator' or 'responder', got {role!r}")


@dataclass(frozen=True)
class PolicySpec:
    """Architecture of one actor–critic: enough to rebuild it from :class:`learners.core.Weights`."""

    obs_shape: tuple[int, int]
    n_actions: int
    hidden: tuple[int, ...] = (64, 64)
    head: Literal["categorical", "hazard"] = "categorical"
    hazard_step: float = 0.0       # Δt / T of the hazard head (0 under categorical)
    critic_dim: int = 0            # privileged state the critic reads beside the history (0: history only)

    def __post_init__(self) -> None:
        obs_shape = tuple(int(s) for s in self.obs_shape)
        hidden = tuple(int(h) for h in self.hidden)
        if len(obs_shape) != 2 or min(obs_shape) < 1:
            raise ValueError(f"PolicySpec.obs_shape must be (history_len, obs_dim) >= 1, got {self.obs_shape}")
        if int(self.n_actions) < 2:
            raise ValueError(f"PolicySpec.n_actions must be >= 2, got {self.n_actions}")
        if not hidden or min(hidden) < 1:
            raise ValueError(f"PolicySpec.hidden needs positive sizes, got {self.hidden}")
        if self.head not in ("categorical", "hazard"):
            raise ValueError(f"PolicySpec.head must be 'categorical' or 'hazard', got {self.head!r}")
        step = float(self.hazard_step)
        if self.head == "hazard" and not (0.0 < step <= 1.0 and int(self.n_actions) >= 3):
            raise ValueError(f"PolicySpec: a hazard head needs hazard_step in (0, 1] and >= 3 actions "
                             f"(wait + 2 sides), got {self.hazard_step} and {self.n_actions}")
        if self.head == "categorical" and step != 0.0:
            raise ValueError(f"PolicySpec.hazard_step is only for the hazard head, got {self.hazard_step}")
        object.__setattr__(self, "obs_shape", obs_shape)
        object.__setattr__(self, "n_actions", int(self.n_actions))
        object.__setattr__(self, "hidden", hidden)
        object.__setattr__(self, "hazard_step", step)
        if int(self.critic_dim) < 0:
            raise ValueError(f"PolicySpec.critic_dim must be >= 0, got {self.critic_dim}")
        object.__setattr__(self, "critic_dim", int(self.critic_dim))

    @classmethod
    def for_role(cls, role: Role, obs_shape: tuple[int, int], num_regions: int,
                 hidden: tuple[int, ...] = (64, 64), hazard_step: float = 0.0, critic_dim: int = 0) -> PolicySpec:
        """The spec of ``role``'s policy for K = ``num_regions`` (action count from :func:`num_actions`); a
        responder with ``hazard_step`` > 0 gets the hazard head."""
        if hazard_step and role != "responder":
            raise ValueError(f"only the responder has a hazard head, not the {role}")
        head = "hazard" if hazard_step else "categorical"
        return cls(obs_shape=obs_shape, n_actions=num_actions(role, num_regions), hidden=hidden, head=head,
                   hazard_step=hazard_step, critic_dim=critic_dim)

    @property
    def flat_obs_dim(self) -> int:
        return self.obs_shape[0] * self.obs_shape[1]

    def to_json(self) -> str:
        data = {"obs_shape": list(self.obs_shape), "n_actions": self.n_actions, "hidden": list(self.hidden)}
        if self.head != "categorical":
            data.update(head=self.head, hazard_step=self.hazard_step)
        if self.critic_dim:
            data.update(critic_dim=self.critic_dim)
        return json.dumps(data, sort_keys=True)

    @classmethod
    def from_json(cls, text: str) -> PolicySpec:
        data = json.loads(text)
        return cls(obs_shape=tuple(data["obs_shape"]), n_actions=data["n_actions"], hidden=tuple(data["hidden"]),
                   head=data.get("head", "categorical"), hazard_step=data.get("hazard_step", 0.0),
                   critic_dim=data.get("critic_dim", 0))


def policy_spec(role: Role, obs_shape: tuple[int, int], env_cfg, learner_cfg, critic_state_dim: int = 0
                ) -> PolicySpec:
    """``role``'s spec under an :class:`~configs.schema.EnvConfig` and a :class:`~configs.schema.LearnerConfig`
    (the hazard head's ``Δt / T`` from the env's decision rate and time limit; with ``learner.critic:
    privileged`` the critic reads the env's ``critic_state_dim``-vector, which must then be given)."""
    step = 0.0
    if role == "responder" and learner_cfg.responder_head == "hazard":
        step = min(1.0, 1.0 / (env_cfg.timing.decision_hz * env_cfg.timing.max_episode_s))
    critic_dim = 0
    if learner_cfg.critic == "privileged":
        if critic_state_dim < 1:
            raise ValueError("policy_spec: learner.critic privileged needs the env's critic state size")
        critic_dim = critic_state_dim
    return PolicySpec.for_role(role, obs_shape, env_cfg.pitch.num_regions, learner_cfg.hidden, step, critic_dim)


def head_logits(u: torch.Tensor, head: str, hazard_step: float) -> torch.Tensor:
    """The Categorical's logits from the actor's outputs ``u`` [B, A] (module docstring: the two heads)."""
    if head == "categorical":
        return u
    rate = torch.exp(u[:, :1].clamp(-30.0, 30.0)) * hazard_step          # λ Δt
    log_wait = -rate
    log_commit = torch.log(-torch.expm1(-rate.clamp_min(1e-12)))
    return torch.cat([log_wait, log_commit + torch.log_softmax(u[:, 1:], dim=-1)], dim=-1)


def mlp(in_dim: int, hidden: tuple[int, ...], out_dim: int, out_gain: float, generator: torch.Generator) -> nn.Sequential:
    """tanh MLP with orthogonal weights (gain √2 hidden, ``out_gain`` last) and zero biases."""
    layers: list[nn.Module] = []
    dims = (in_dim, *hidden)
    for a, b in zip(dims[:-1], dims[1:], strict=True):
        layers += [_linear(a, b, math.sqrt(2.0), generator), nn.Tanh()]
    layers.append(_linear(dims[-1], out_dim, out_gain, generator))
    return nn.Sequential(*layers)


def _linear(a: int, b: int, gain: float, generator: torch.Generator) -> nn.Linear:
    layer = nn.Linear(a, b)
    with torch.no_grad():
        nn.init.orthogonal_(layer.weight, gain=gain, generator=generator)
        layer.bias.zero_()
    return layer


class ActorCritic(nn.Module):
    """Separate actor and critic MLPs over the flattened history. See the module docstring for the heads."""

    def __init__(self, obs_shape: tuple[int, int], n_actions: int, hidden: tuple[int, ...] = (64, 64),
                 seed: int = 0, head: str = "categorical", hazard_step: float = 0.0, critic_dim: int = 0) -> None:
        super().__init__()
        self.spec = PolicySpec(obs_shape=obs_shape, n_actions=n_actions, hidden=hidden, head=head,
                               hazard_step=hazard_step, critic_dim=critic_dim)
        gen = torch.Generator().manual_seed(int(seed))
        self.actor = mlp(self.spec.flat_obs_dim, self.spec.hidden, self.spec.n_actions, 0.01, gen)
        self.critic = mlp(self.spec.flat_obs_dim + self.spec.critic_dim, self.spec.hidden, 1, 1.0, gen)

    @classmethod
    def from_spec(cls, spec: PolicySpec, seed: int = 0) -> ActorCritic:
        return cls(spec.obs_shape, spec.n_actions, spec.hidden, seed=seed, head=spec.head,
                   hazard_step=spec.hazard_step, critic_dim=spec.critic_dim)

    def _flat(self, obs: torch.Tensor) -> torch.Tensor:
        if obs.dim() != 3 or tuple(obs.shape[1:]) != self.spec.obs_shape:
            raise ValueError(f"ActorCritic expects obs [B, {self.spec.obs_shape[0]}, {self.spec.obs_shape[1]}], "
                             f"got {tuple(obs.shape)}")
        return obs.reshape(obs.shape[0], -1)

    def logits(self, obs: torch.Tensor) -> torch.Tensor:
        """Logits [B, n_actions] of π(· | h) for normalised histories [B, H, D] (through the spec's head)."""
        return head_logits(self.actor(self._flat(obs)), self.spec.head, self.spec.hazard_step)

    def _value(self, flat: torch.Tensor, critic_obs: torch.Tensor | None) -> torch.Tensor:
        c = self.spec.critic_dim
        if not c:
            return self.critic(flat).squeeze(-1)
        if critic_obs is None:                       # acting without the simulator's state: no value
            return torch.full((flat.shape[0],), float("nan"), dtype=flat.dtype)
        if critic_obs.shape != (flat.shape[0], c):
            raise ValueError(f"ActorCritic expects critic_obs [{flat.shape[0]}, {c}], got {tuple(critic_obs.shape)}")
        return self.critic(torch.cat([flat, critic_obs], dim=-1)).squeeze(-1)

    def forward(self, obs: torch.Tensor, critic_obs: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        """(logits [B, n_actions], value [B]) for normalised histories [B, H, D] (and, with a privileged
        critic, normalised critic states [B, C])."""
        flat = self._flat(obs)
        logits = head_logits(self.actor(flat), self.spec.head, self.spec.hazard_step)
        return logits, self._value(flat, critic_obs)

    def distribution(self, obs: torch.Tensor) -> Categorical:
        return Categorical(logits=self.logits(obs))

    def value(self, obs: torch.Tensor, critic_obs: torch.Tensor | None = None) -> torch.Tensor:
        return self._value(self._flat(obs), critic_obs)

    def evaluate(self, obs: torch.Tensor, actions: torch.Tensor, logit_offsets: torch.Tensor | None = None,
                 critic_obs: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """(log π(actions | obs), entropy, value), each [B] — what the PPO loss needs. ``logit_offsets``
        [B, n_actions] are added to the logits first (the behaviour policy's exploration offsets)."""
        logits, value = self.forward(obs, critic_obs)
        if logit_offsets is not None and logit_offsets.shape[-1]:
            logits = logits + logit_offsets
        dist = Categorical(logits=logits)
        return dist.log_prob(actions), dist.entropy(), value


__all__ = ["ActorCritic", "PolicySpec", "Role", "head_logits", "mlp", "num_actions", "policy_spec"]
