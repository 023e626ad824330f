"""Trajectory storage: the :class:`TrajectoryBatch` that workers send and learners consume, a per-worker
:class:`RolloutBuffer` that fills one, and generalised advantage estimation (:func:`compute_gae`).

A batch is flat: N decision steps of one role, laid out as contiguous *segments*. A segment is a run of
consecutive steps of one environment stream (one env of one worker); ``segment_ends[t]`` marks its last
step. Episodes may end anywhere inside a segment (``dones``) and a segment may stop mid-episode (the chunk
was full); GAE never links step ``t`` to step ``t + 1`` across either boundary. Because every segment carries
its own end marker, concatenating chunks is plain array concatenation.

Masks. ``mask[t]`` is False where the decision could not act on the body (the shooter after ball contact,
a keeper in a committed dive; see :meth:`actors.env.PenaltyEnv.can_act`). Such steps still carry rewards
and values through GAE, but the learner leaves them out of the policy loss and the entropy bonus.

Exploration offsets. ``logit_offsets[t]`` (float32 [N, A], default 0) is what the behaviour policy added to
its logits at step t (a per-episode exploration draw, see :class:`configs.schema.LearnerConfig`); the learner
adds the same offsets when it recomputes log-probabilities, so the importance ratio compares like with like.

Bootstrapping. Where the return must continue past the data (a segment that stops mid-episode, or an
episode cut by a time limit, ``truncated``), the value of the following observation is read from
``bootstrap_values[t]``. A true terminal (``dones & ~truncated``) bootstraps with 0. Elsewhere
``bootstrap_values`` is ignored (keep it 0).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, fields

import numpy as np

_FLOAT_FIELDS = ("logp", "values", "rewards", "bootstrap_values")
_BOOL_FIELDS = ("dones", "truncated", "segment_ends", "mask")


@dataclass(frozen=True)
class TrajectoryBatch:
    """N decision steps of one role. Shapes and dtypes (checked and coerced on construction):

    - ``obs`` float32 [N, H, D]: the observation history the policy acted on (H = history_len).
    - ``actions`` int64 [N]: the discrete action taken.
    - ``logp`` float32 [N]: log π_old(action | obs) under the policy that acted.
    - ``values`` float32 [N]: V_old(obs) under the policy that acted.
    - ``rewards`` float32 [N]: reward received after the action.
    - ``dones`` bool [N]: the episode ended after this step (terminal or truncated).
    - ``truncated`` bool [N]: the episode was cut by a time limit after this step (implies ``dones``);
      the return bootstraps from ``bootstrap_values``.
    - ``segment_ends`` bool [N]: last step of a contiguous segment of one env stream; the final step of a
      batch must be one.
    - ``bootstrap_values`` float32 [N]: V(next obs), used where ``truncated`` or where a segment ends
      without ``dones``; ignored elsewhere.
    - ``mask`` bool [N]: the action could act on the body (default: all True); False steps are left out of
      the policy loss.
    - ``logit_offsets`` float32 [N, A]: exploration offsets the behaviour policy added to its logits
      (default: none, a [N, 0] array).
    - ``critic_obs`` float32 [N, C]: the privileged state the critic reads beside the history
      (``learner.critic: privileged``; default: none, a [N, 0] array). The actor never sees it.
    """

    obs: np.ndarray
    actions: np.ndarray
    logp: np.ndarray
    values: np.ndarray
    rewards: np.ndarray
    dones: np.ndarray
    truncated: np.ndarray
    segment_ends: np.ndarray
    bootstrap_values: np.ndarray
    mask: np.ndarray | None = None
    logit_offsets: np.ndarray | None = None
    critic_obs: np.ndarray | None = None

    def __post_init__(self) -> None:
        obs = np.ascontiguousarray(self.obs, dtype=np.float32)
        if obs.ndim != 3:
            raise ValueError(f"TrajectoryBatch.obs must be [N, history_len, obs_dim], got shape {obs.shape}")
        n = obs.shape[0]
        object.__setattr__(self, "obs", obs)
        actions = np.ascontiguousarray(self.actions)
        if actions.shape != (n,) or not np.issubdtype(actions.dtype, np.integer):
            raise ValueError(f"TrajectoryBatch.actions must be integers of shape ({n},), got "
                             f"{actions.dtype} {actions.shape}")
        object.__setattr__(self, "actions", actions.astype(np.int64, copy=False))
        for name in _FLOAT_FIELDS:
            arr = np.ascontiguousarray(getattr(self, name), dtype=np.float32)
            if arr.shape != (n,):
                raise ValueError(f"TrajectoryBatch.{name} must have shape ({n},), got {arr.shape}")
            object.__setattr__(self, name, arr)
        if self.mask is None:
            object.__setattr__(self, "mask", np.ones(n, dtype=bool))
        off = np.zeros((n, 0), np.float32) if self.logit_offsets is None else self.logit_offsets
        off = np.ascontiguousarray(off, dtype=np.float32)
        if off.ndim != 2 or off.shape[0] != n:
            raise ValueError(f"TrajectoryBatch.logit_offsets must be [{n}, n_actions], got {off.shape}")
        object.__setattr__(self, "logit_offsets", off)
        crit = np.zeros((n, 0), np.float32) if self.critic_obs is None else self.critic_obs
        crit = np.ascontiguousarray(crit, dtype=np.float32)
        if crit.ndim != 2 or crit.shape[0] != n:
            raise ValueError(f"TrajectoryBatch.critic_obs must be [{n}, critic_dim], got {crit.shape}")
        object.__setattr__(self, "critic_obs", crit)
        for name in _BOOL_FIELDS:
            arr = np.ascontiguousarray(getattr(self, name))
            if arr.shape != (n,):
                raise ValueError(f"TrajectoryBatch.{name} must have shape ({n},), got {arr.shape}")
            object.__setattr__(self, name, arr.astype(bool, copy=False))
        if np.any(self.truncated & ~self.dones):
            raise ValueError("TrajectoryBatch.truncated steps must also be dones")
        if n and not self.segment_ends[-1]:
            raise ValueError("TrajectoryBatch: the last step must end a segment (segment_ends[-1] is False)")

    def __len__(self) -> int:
        return int(self.obs.shape[0])

    @property
    def obs_shape(self) -> tuple[int, int]:
        """(history_len, obs_dim)."""
        return int(self.obs.shape[1]), int(self.obs.shape[2])

    @property
    def num_episodes_ended(self) -> int:
        return int(self.dones.sum())

    @classmethod
    def concatenate(cls, chunks: Sequence[TrajectoryBatch]) -> TrajectoryBatch:
        """Join chunks (from any workers, in any order) into one batch; obs shapes must agree."""
        if not chunks:
            raise ValueError("TrajectoryBatch.concatenate needs at least one chunk")
        shapes = {c.obs_shape for c in chunks}
        if len(shapes) != 1:
            raise ValueError(f"TrajectoryBatch.concatenate: chunks disagree on obs shape: {sorted(shapes)}")
        width = max(c.logit_offsets.shape[1] for c in chunks)
        offsets = [c.logit_offsets if c.logit_offsets.shape[1] == width else np.zeros((len(c), width), np.float32)
                   for c in chunks]
        if any(c.logit_offsets.shape[1] not in (0, width) for c in chunks):
            raise ValueError("TrajectoryBatch.concatenate: chunks disagree on the logit-offset width")
        if len({c.critic_obs.shape[1] for c in chunks}) != 1:
            raise ValueError("TrajectoryBatch.concatenate: chunks disagree on the critic-state width")
        data = {f.name: np.concatenate([getattr(c, f.name) for c in chunks]) for f in fields(cls)
                if f.name != "logit_offsets"}
        return cls(**data, logit_offsets=np.concatenate(offsets))


def compute_gae(batch: TrajectoryBatch, gamma: float, lam: float) -> tuple[np.ndarray, np.ndarray]:
    """Generalised advantage estimation over a flat batch (see the module docstring for boundaries).

    δ_t = r_t + γ V_next(t) − V(s_t),  A_t = δ_t + γλ A_{t+1} (the A_{t+1} term dropped at a boundary), where
    V_next(t) is V(s_{t+1}) inside a segment, ``bootstrap_values[t]`` after a truncation or a segment end
    without a done, and 0 after a true terminal. Returns (advantages, returns = advantages + values), both
    float32 [N]; the recursion runs in float64.
    """
    n = len(batch)
    values = batch.values.astype(np.float64)
    rewards = batch.rewards.astype(np.float64)
    boundary = batch.dones | batch.segment_ends
    bootstrap = batch.truncated | (batch.segment_ends & ~batch.dones)
    next_values = np.zeros(n, dtype=np.float64)
    if n > 1:
        next_values[:-1] = values[1:]
    next_values = np.where(boundary, 0.0, next_values)
    next_values = np.where(bootstrap, batch.bootstrap_values.astype(np.float64), next_values)
    deltas = rewards + gamma * next_values - values
    advantages = np.zeros(n, dtype=np.float64)
    running = 0.0
    for t in range(n - 1, -1, -1):
        if boundary[t]:
            running = 0.0
        running = deltas[t] + gamma * lam * running
        advantages[t] = running
    returns = advantages + values
    return advantages.astype(np.float32), returns.astype(np.float32)


class RolloutBuffer:
    """Fixed-capacity, time-major buffer for ``num_envs`` parallel env streams of one role.

    Calling loop inside a rollout worker::

        buf = RolloutBuffer(num_envs, capacity, obs_shape)
        while not buf.full:
            a, logp, v = policy.act(hist, rng)                         # hist: [num_envs, H, D]
            ... step the envs ...                                      # rewards, dones, truncated: [num_envs]
            boot = policy.value(final_hist) where truncated else 0     # V of the cut episode's last obs
            buf.add(hist, a, logp, v, rewards, dones, truncated, boot)
        batch = buf.to_batch(last_values=policy.value(next_hist))   # V of each stream's next obs

    :meth:`to_batch` lays the streams out one after another (env-major), each stream one segment.
    """

    def __init__(self, num_envs: int, capacity: int, obs_shape: tuple[int, int]) -> None:
        if num_envs < 1 or capacity < 1:
            raise ValueError(f"RolloutBuffer needs num_envs >= 1 and capacity >= 1, got {num_envs}, {capacity}")
        self.num_envs, self.capacity = int(num_envs), int(capacity)
        self.obs_shape = (int(obs_shape[0]), int(obs_shape[1]))
        t, e = self.capacity, self.num_envs
        self._obs = np.zeros((t, e, *self.obs_shape), dtype=np.float32)
        self._actions = np.zeros((t, e), dtype=np.int64)
        self._floats = {name: np.zeros((t, e), dtype=np.float32) for name in _FLOAT_FIELDS}
        self._dones = np.zeros((t, e), dtype=bool)
        self._truncated = np.zeros((t, e), dtype=bool)
        self._mask = np.ones((t, e), dtype=bool)
        self.step = 0

    @property
    def full(self) -> bool:
        return self.step >= self.capacity

    def add(self, obs: np.ndarray, actions: np.ndarray, logp: np.ndarray, values: np.ndarray,
            rewards: np.ndarray, dones: np.ndarray, truncated: np.ndarray | None = None,
            bootstrap_values: np.ndarray | None = None, mask: np.ndarray | None = None) -> None:
        """Store one decision step of every env. ``truncated``/``bootstrap_values``/``mask`` default to
        none/0/all."""
        if self.full:
            raise RuntimeError(f"RolloutBuffer is full ({self.capacity} steps); call to_batch() and clear()")
        e = self.num_envs
        obs = np.asarray(obs, dtype=np.float32)
        if obs.shape != (e, *self.obs_shape):
            raise ValueError(f"RolloutBuffer.add: obs must be {(e, *self.obs_shape)}, got {obs.shape}")
        t = self.step
        self._obs[t] = obs
        self._actions[t] = np.asarray(actions).reshape(e)
        self._floats["logp"][t] = np.asarray(logp).reshape(e)
        self._floats["values"][t] = np.asarray(values).reshape(e)
        self._floats["rewards"][t] = np.asarray(rewards).reshape(e)
        self._dones[t] = np.asarray(dones).reshape(e)
        self._truncated[t] = False if truncated is None else np.asarray(truncated).reshape(e)
        self._floats["bootstrap_values"][t] = 0.0 if bootstrap_values is None else np.asarray(
            bootstrap_values).reshape(e)
        self._mask[t] = True if mask is None else np.asarray(mask).reshape(e)
        self.step += 1

    def to_batch(self, last_values: np.ndarray) -> TrajectoryBatch:
        """Flatten the filled steps into a batch; ``last_values`` [num_envs] = V(next obs) of each stream."""
        t, e = self.step, self.num_envs
        if t == 0:
            raise ValueError("RolloutBuffer.to_batch: the buffer is empty")
        last = np.asarray(last_values, dtype=np.float32).reshape(e)
        boot = self._floats["bootstrap_values"][:t].copy()
        # A stream that did not end its episode on the final step continues past the data: bootstrap there.
        boot[t - 1] = np.where(self._dones[t - 1], boot[t - 1], last)
        seg = np.zeros((t, e), dtype=bool)
        seg[t - 1] = True

        def env_major(a: np.ndarray) -> np.ndarray:
            return np.swapaxes(a[:t], 0, 1).reshape(t * e, *a.shape[2:])

        return TrajectoryBatch(
            obs=env_major(self._obs), actions=env_major(self._actions),
            logp=env_major(self._floats["logp"]), values=env_major(self._floats["values"]),
            rewards=env_major(self._floats["rewards"]), dones=env_major(self._dones),
            truncated=env_major(self._truncated), segment_ends=env_major(seg),
            bootstrap_values=env_major(boot), mask=env_major(self._mask),
        )

    def clear(self) -> None:
        """Start filling from step 0 again (arrays are reused)."""
        self.step = 0


__all__ = ["RolloutBuffer", "TrajectoryBatch", "compute_gae"]
