"""PPOLearner and TorchPolicy on tiny synthetic problems."""

from __future__ import annotations

import dataclasses
import io
import itertools

import numpy as np
import pytest
import torch

from configs.schema import LearnerConfig
from learners.model import ActorCritic, PolicySpec, num_actions
from learners.ppo import PPOLearner, TorchPolicy, adapted_lr, scheduled_lr
from learners.storage import TrajectoryBatch, compute_gae

SPEC = PolicySpec(obs_shape=(2, 3), n_actions=3, hidden=(16, 16))
CFG = LearnerConfig(lr=3e-3, lr_schedule="constant", hidden=(16, 16), epochs=4, minibatches=2, entropy_coef=0.0)


def bandit_batch(policy: TorchPolicy, rng: np.random.Generator, n: int = 64) -> TrajectoryBatch:
    """Contextual bandit: the best of 3 actions is 0 or 1 depending on the sign of the newest obs' feature 0;
    reward 1 for the best action, else 0. One-step episodes. Features are offset and scaled so that the
    observation normaliser matters."""
    obs = (rng.normal(size=(n, *SPEC.obs_shape)) * 3.0 + 5.0).astype(np.float32)
    best = (obs[:, -1, 0] > 5.0).astype(np.int64)
    actions, logp, values = policy.act(obs, rng)
    return TrajectoryBatch(obs=obs, actions=actions, logp=logp, values=values,
                           rewards=(actions == best).astype(np.float32), dones=np.ones(n, bool),
                           truncated=np.zeros(n, bool), segment_ends=np.ones(n, bool),
                           bootstrap_values=np.zeros(n, np.float32))


def greedy_reward(policy: TorchPolicy, rng: np.random.Generator, n: int = 512) -> float:
    obs = (rng.normal(size=(n, *SPEC.obs_shape)) * 3.0 + 5.0).astype(np.float32)
    best = (obs[:, -1, 0] > 5.0).astype(np.int64)
    return float((policy.probs(obs).argmax(axis=1) == best).mean())


def train(learner: PPOLearner, updates: int, seed: int) -> list[dict[str, float]]:
    rng = np.random.default_rng(seed)
    policy = TorchPolicy(SPEC, learner.weights())
    history = []
    for _ in range(updates):
        policy.load(learner.weights())
        history.append(learner.update(bandit_batch(policy, rng)))
    return history


def test_ppo_learns_contextual_bandit():
    torch.set_num_threads(1)
    learner = PPOLearner(SPEC, CFG, total_updates=30, seed=0)
    before = greedy_reward(TorchPolicy(SPEC, learner.weights()), np.random.default_rng(1))
    history = train(learner, 30, seed=0)
    policy = TorchPolicy(SPEC, learner.weights())
    after = greedy_reward(policy, np.random.default_rng(1))
    assert before < 0.7
    assert after > 0.9
    assert np.mean([m["mean_reward"] for m in history[-5:]]) > 0.8     # the sampling policy improved too
    assert history[-1]["entropy"] < 0.5 * history[0]["entropy"]
    assert learner.version == 30 and policy.version == 30


def test_same_seed_identical_params_different_seed_not():
    a, b, c = (PPOLearner(SPEC, CFG, total_updates=4, seed=s) for s in (7, 7, 8))
    rng_batches = np.random.default_rng(3)
    behaviour = TorchPolicy(SPEC, a.weights())
    batches = [bandit_batch(behaviour, rng_batches) for _ in range(3)]
    for batch in batches:
        ma, mb = a.update(batch), b.update(batch)
        c.update(batch)
        assert ma == mb
    for (name, pa), pb in zip(a.model.state_dict().items(), b.model.state_dict().values(), strict=True):
        assert torch.equal(pa, pb), name
    assert not all(torch.equal(pa, pc) for pa, pc in zip(a.model.parameters(), c.model.parameters(), strict=True))


def test_metrics_sane_and_on_policy_ratio_is_one():
    cfg = dataclasses.replace(CFG, epochs=1, minibatches=1)
    learner = PPOLearner(SPEC, cfg, total_updates=10, seed=0)
    batch = bandit_batch(TorchPolicy(SPEC, learner.weights()), np.random.default_rng(0))
    m = learner.update(batch)
    for key in ("policy_loss", "value_loss", "entropy", "approx_kl", "clip_frac", "lr", "grad_norm"):
        assert key in m and np.isfinite(m[key]), key
    # One epoch, one minibatch, on-policy data: the importance ratio is exactly 1 before the only step.
    assert m["clip_frac"] == 0.0
    assert abs(m["approx_kl"]) < 1e-6
    assert m["entropy"] == pytest.approx(np.log(3), abs=1e-3)   # near-uniform initial policy
    assert m["grad_norm"] > 0


def test_clip_fraction_rises_with_aggressive_updates():
    cfg = dataclasses.replace(CFG, lr=0.05, epochs=8, minibatches=1, clip=0.1)
    learner = PPOLearner(SPEC, cfg, total_updates=10, seed=0)
    m = learner.update(bandit_batch(TorchPolicy(SPEC, learner.weights()), np.random.default_rng(0)))
    assert 0.0 < m["clip_frac"] <= 1.0
    assert m["approx_kl"] > 0.0


def test_grad_norm_metric_is_the_pre_clip_norm():
    cfg = dataclasses.replace(CFG, epochs=1, minibatches=1, max_grad_norm=1e-3, value_clip=0.0, value_norm=False)
    learner = PPOLearner(SPEC, cfg, total_updates=10, seed=0)
    batch = bandit_batch(TorchPolicy(SPEC, learner.weights()), np.random.default_rng(0))
    reference = PPOLearner(SPEC, cfg, total_updates=10, seed=0)
    m = learner.update(batch)
    # Recompute the same loss on the untouched twin and take its gradient norm by hand.
    adv, ret = compute_gae(batch, cfg.gamma, cfg.gae_lambda)
    adv_t = torch.from_numpy(adv)
    adv_t = (adv_t - adv_t.mean()) / (adv_t.std() + 1e-8)
    obs = torch.from_numpy(batch.obs)   # the normaliser is still the identity before the first update
    logp, entropy, value = reference.model.evaluate(obs, torch.from_numpy(batch.actions))
    ratio = (logp - torch.from_numpy(batch.logp)).exp()
    pg = torch.max(-adv_t * ratio, -adv_t * ratio.clamp(1 - cfg.clip, 1 + cfg.clip)).mean()
    vl = 0.5 * (value - torch.from_numpy(ret)).pow(2).mean()
    (pg + cfg.value_coef * vl - cfg.entropy_coef * entropy.mean()).backward()
    norm = torch.sqrt(sum(p.grad.pow(2).sum() for p in reference.model.parameters()))
    assert m["grad_norm"] == pytest.approx(float(norm), rel=1e-4)
    assert m["grad_norm"] > cfg.max_grad_norm   # so clipping was active


def test_linear_lr_schedule():
    cfg = dataclasses.replace(CFG, lr=1e-3, lr_schedule="linear", epochs=1, minibatches=1)
    learner = PPOLearner(SPEC, cfg, total_updates=4, seed=0)
    lrs = [m["lr"] for m in train(learner, 4, seed=0)]
    np.testing.assert_allclose(lrs, [1e-3, 7.5e-4, 5e-4, 2.5e-4])
    assert learner.optimizer.param_groups[0]["lr"] == pytest.approx(2.5e-4)
    assert scheduled_lr(cfg, 10, 4) == 0.0
    assert scheduled_lr(CFG, 10, 4) == CFG.lr


def test_adapted_lr_rule():
    cfg = dataclasses.replace(CFG, lr=1e-3, lr_schedule="adaptive", desired_kl=0.004, lr_range=(1e-4, 2e-3))
    assert adapted_lr(cfg, 1e-3, 0.0019) == pytest.approx(1.5e-3)       # under half the target: up
    assert adapted_lr(cfg, 1e-3, 0.0021) == 1e-3                         # inside [½, 2] of it: kept
    assert adapted_lr(cfg, 1e-3, 0.0079) == 1e-3
    assert adapted_lr(cfg, 1e-3, 0.0081) == pytest.approx(1e-3 / 1.5)   # over twice: down
    assert adapted_lr(cfg, 1e-3, float("nan")) == pytest.approx(1e-3 / 1.5)
    assert adapted_lr(cfg, 1.9e-3, 0.0) == 2e-3                          # clamped to the range
    assert adapted_lr(cfg, 1.2e-4, 1.0) == 1e-4


def test_adaptive_lr_follows_the_kl_of_each_update_and_resumes_with_it():
    cfg = dataclasses.replace(CFG, lr=1e-3, lr_schedule="adaptive", epochs=2, minibatches=2)
    rng = np.random.default_rng(3)
    learner = PPOLearner(SPEC, cfg, total_updates=6, seed=0)
    policy = TorchPolicy(SPEC, learner.weights())
    history = []
    for _ in range(3):
        policy.load(learner.weights())
        history.append(learner.update(bandit_batch(policy, rng)))
    for before, after in itertools.pairwise(history):        # each update ran at the rate its predecessor set
        assert after["lr"] == pytest.approx(adapted_lr(cfg, before["lr"], before["approx_kl"]))
    assert len({m["lr"] for m in history}) > 1               # the rate moved
    for tight in (1e-7, 1.0):                                # a target far under / over the KL moves it down / up
        c = dataclasses.replace(cfg, desired_kl=tight)
        one = PPOLearner(SPEC, c, total_updates=6, seed=0)
        one.update(bandit_batch(TorchPolicy(SPEC, one.weights()), np.random.default_rng(0)))
        assert (one.lr < c.lr) if tight < 1e-3 else (one.lr > c.lr)
    twin = PPOLearner(SPEC, cfg, total_updates=6, seed=5)
    saved = io.BytesIO()
    torch.save(learner.state_dict(), saved)
    saved.seek(0)
    twin.load_state_dict(torch.load(saved, weights_only=False))
    assert twin.lr == learner.lr == pytest.approx(adapted_lr(cfg, history[-1]["lr"], history[-1]["approx_kl"]))
    expected = learner.lr
    nxt = bandit_batch(TorchPolicy(SPEC, learner.weights()), rng)
    assert twin.update(nxt)["lr"] == learner.update(nxt)["lr"] == expected    # the restored rate is used
    for k, v in learner.weights().tensors.items():
        np.testing.assert_array_equal(v, twin.weights().tensors[k], err_msg=k)


def test_weights_versioned_read_only_and_policy_matches_model():
    learner = PPOLearner(SPEC, CFG, total_updates=5, seed=0)
    w0 = learner.weights()
    assert w0.version == 0
    with pytest.raises(ValueError):
        w0.tensors["model.actor.0.weight"][0, 0] = 1.0
    train(learner, 2, seed=0)
    w2 = learner.weights()
    assert w2.version == 2
    assert {"obs_norm.mean", "obs_norm.var", "obs_norm.count"} <= set(w2.tensors)
    obs = np.random.default_rng(0).normal(size=(5, *SPEC.obs_shape)).astype(np.float32) * 3 + 5
    policy = TorchPolicy(SPEC, w2)
    with torch.no_grad():
        logits, value = learner.model(torch.from_numpy(learner.normalizer.normalize(obs)))
    np.testing.assert_allclose(policy.probs(obs), torch.softmax(logits, -1).numpy(), rtol=1e-5, atol=1e-6)
    mu, sd = learner.returns.mean[0], np.sqrt(learner.returns.var[0] + learner.returns.eps)   # value_norm
    np.testing.assert_allclose(policy.value(obs), value.numpy() * sd + mu, rtol=1e-5, atol=1e-5)


def test_no_obs_normalisation_ships_no_normaliser():
    learner = PPOLearner(SPEC, dataclasses.replace(CFG, normalize_obs=False), total_updates=2, seed=0)
    train(learner, 1, seed=0)
    assert not any(k.startswith("obs_norm.") for k in learner.weights().tensors)
    assert TorchPolicy(SPEC, learner.weights()).normalizer is None


def test_torch_policy_sampling():
    spec = PolicySpec(obs_shape=(1, 2), n_actions=4, hidden=(8,))
    learner = PPOLearner(spec, CFG, total_updates=1, seed=0)
    with torch.no_grad():   # give the policy a skewed distribution to sample from
        learner.model.actor[-1].bias.copy_(torch.tensor([2.0, 0.0, -1.0, 1.0]))
    policy = TorchPolicy(spec, learner.weights())
    obs = np.zeros((20000, 1, 2), dtype=np.float32)
    actions, logp, values = policy.act(obs, np.random.default_rng(0))
    assert actions.dtype == np.int64 and logp.dtype == np.float32 and values.dtype == np.float32
    assert actions.shape == logp.shape == values.shape == (20000,)
    probs = policy.probs(obs[:1])[0]
    np.testing.assert_allclose(np.bincount(actions, minlength=4) / len(actions), probs, atol=0.015)
    np.testing.assert_allclose(logp, np.log(probs)[actions], rtol=1e-5)
    again, _, _ = policy.act(obs[:100], np.random.default_rng(0))
    np.testing.assert_array_equal(again, actions[:100])
    greedy = TorchPolicy(spec, learner.weights(), deterministic=True)
    assert set(greedy.act(obs[:10], np.random.default_rng(0))[0]) == {0}
    with pytest.raises(ValueError, match="obs_history"):
        policy.act(np.zeros((1, 2)), np.random.default_rng(0))


def test_model_init_deterministic_and_action_sizes():
    a, b = ActorCritic((2, 3), 3, (8,), seed=5), ActorCritic((2, 3), 3, (8,), seed=5)
    assert all(torch.equal(x, y) for x, y in zip(a.parameters(), b.parameters(), strict=True))
    assert num_actions("initiator", 2) == 2 and num_actions("responder", 2) == 3
    with pytest.raises(ValueError):
        num_actions("goalie", 2)  # type: ignore[arg-type]
    assert PolicySpec.from_json(SPEC.to_json()) == SPEC
    assert PolicySpec.for_role("responder", (8, 5), 2, (32,)) == PolicySpec((8, 5), 3, (32,))


def test_update_rejects_bad_batches():
    learner = PPOLearner(SPEC, CFG, total_updates=1, seed=0)
    n = 4
    ok = dict(actions=np.zeros(n, np.int64), logp=np.zeros(n), values=np.zeros(n), rewards=np.zeros(n),
              dones=np.ones(n, bool), truncated=np.zeros(n, bool), segment_ends=np.ones(n, bool),
              bootstrap_values=np.zeros(n))
    with pytest.raises(ValueError, match="obs shape"):
        learner.update(TrajectoryBatch(obs=np.zeros((n, 2, 4)), **ok))
    ok["actions"] = np.full(n, 3)
    with pytest.raises(ValueError, match="actions"):
        learner.update(TrajectoryBatch(obs=np.zeros((n, 2, 3)), **ok))


def test_observation_normaliser():
    from learners.normalizer import RunningNormalizer
    rng = np.random.default_rng(0)
    x = rng.normal(loc=[1.0, -50.0, 3.0], scale=[2.0, 0.1, 5.0], size=(40, 4, 3))
    norm = RunningNormalizer((3,))
    np.testing.assert_array_equal(norm.normalize(x[:2]), x[:2].astype(np.float32))   # identity before data
    for chunk in np.array_split(x, 7):
        norm.update(chunk)
    flat = x.reshape(-1, 3)
    np.testing.assert_allclose(norm.mean, flat.mean(0), rtol=1e-10)
    np.testing.assert_allclose(norm.var, flat.var(0), rtol=1e-10)
    z = norm.normalize(x)
    np.testing.assert_allclose(z.reshape(-1, 3).mean(0), 0.0, atol=1e-5)
    assert np.abs(norm.normalize(np.full((1, 3), 1e6))).max() == norm.clip
    twin = RunningNormalizer((3,))
    twin.load_state_dict(norm.state_dict())
    np.testing.assert_array_equal(twin.normalize(x), z)
    with pytest.raises(ValueError):
        norm.update(np.zeros((2, 4)))


def _masked_batch(rng: np.random.Generator, policy: TorchPolicy, n: int = 96) -> TrajectoryBatch:
    batch = bandit_batch(policy, rng, n)
    mask = rng.random(n) < 0.6
    return dataclasses.replace(batch, mask=mask)


def test_masked_decisions_leave_the_loss_unchanged():
    """Actions and log-probabilities at masked steps (decisions that could not act on the body) do not move
    the update: two batches that differ only there give bitwise the same parameters."""
    learner_a = PPOLearner(SPEC, CFG, total_updates=3, seed=0)
    learner_b = PPOLearner(SPEC, CFG, total_updates=3, seed=0)
    rng = np.random.default_rng(5)
    batch = _masked_batch(rng, TorchPolicy(SPEC, learner_a.weights()))
    off = ~batch.mask
    assert off.sum() > 10 and batch.mask.sum() > 10
    scrambled = batch.actions.copy()
    scrambled[off] = (scrambled[off] + 1 + rng.integers(0, 2, off.sum())) % SPEC.n_actions
    logp = batch.logp.copy()
    logp[off] = rng.normal(-1.0, 0.5, off.sum())
    other = dataclasses.replace(batch, actions=scrambled, logp=logp)
    for _ in range(2):
        ma, mb = learner_a.update(batch), learner_b.update(other)
        assert ma == mb
    for (name, pa), pb in zip(learner_a.model.state_dict().items(), learner_b.model.state_dict().values(),
                              strict=True):
        assert torch.equal(pa, pb), name
    # ... while the same scrambling on acting steps changes the update
    learner_c = PPOLearner(SPEC, CFG, total_updates=3, seed=0)
    acting = dataclasses.replace(batch, actions=np.where(batch.mask, (batch.actions + 1) % SPEC.n_actions,
                                                         batch.actions))
    learner_c.update(acting)
    assert not torch.equal(learner_c.model.actor[-1].weight, PPOLearner(SPEC, CFG, 3, seed=0).model.actor[-1].weight)
    assert ma["acting_share"] == pytest.approx(batch.mask.mean())


def test_masked_steps_still_carry_the_value_targets():
    """Masking keeps rewards and values in GAE: the critic learns from every step."""
    cfg = dataclasses.replace(CFG, epochs=2)
    a, b = PPOLearner(SPEC, cfg, 2, seed=0), PPOLearner(SPEC, cfg, 2, seed=0)
    batch = _masked_batch(np.random.default_rng(1), TorchPolicy(SPEC, a.weights()))
    a.update(batch)
    b.update(dataclasses.replace(batch, rewards=batch.rewards + 1.0))
    assert not torch.equal(a.model.critic[-1].bias, b.model.critic[-1].bias)


def _value_batch(rng: np.random.Generator, n: int = 256) -> TrajectoryBatch:
    """One-step episodes whose ±5 return is the sign of obs feature 0 (the penalty game's reward scale)."""
    obs = rng.normal(size=(n, *SPEC.obs_shape)).astype(np.float32)
    rewards = np.where(obs[:, -1, 0] > 0, 5.0, -5.0).astype(np.float32)
    return TrajectoryBatch(obs=obs, actions=np.zeros(n, np.int64), logp=np.full(n, -np.log(3), np.float32),
                           values=np.zeros(n, np.float32), rewards=rewards, dones=np.ones(n, bool),
                           truncated=np.zeros(n, bool), segment_ends=np.ones(n, bool),
                           bootstrap_values=np.zeros(n, np.float32))


def test_value_clip_is_relative_to_the_return_scale():
    """With ±5 returns an absolute value clip of 0.2 zeroes the value gradient of nearly every sample after a
    first step; on the return scale (value_norm) the same clip is a fraction of the return std and the critic
    fits the returns faster."""
    errors = {}
    for norm in (False, True):
        rng = np.random.default_rng(0)
        cfg = dataclasses.replace(CFG, value_norm=norm, value_clip=0.2, epochs=4, minibatches=4, lr=3e-3)
        learner = PPOLearner(SPEC, cfg, total_updates=10, seed=0)
        for _ in range(4):
            batch = _value_batch(rng)
            policy = TorchPolicy(SPEC, learner.weights())
            learner.update(dataclasses.replace(batch, values=policy.value(batch.obs)))   # behaviour values
        test = _value_batch(np.random.default_rng(99))
        v = TorchPolicy(SPEC, learner.weights()).value(test.obs)
        errors[norm] = float(np.mean(np.abs(v - test.rewards)))
    assert errors[True] < 0.75 * errors[False], errors


def test_value_statistics_keep_the_critic_outputs():
    """Absorbing new return statistics rescales the critic's last layer so that its values, in return
    units, are unchanged (PopArt); the policy read from the weights agrees with the learner."""
    learner = PPOLearner(SPEC, CFG, total_updates=5, seed=0)
    learner.update(_value_batch(np.random.default_rng(0)))
    obs = np.random.default_rng(1).normal(size=(32, *SPEC.obs_shape)).astype(np.float32)
    before = TorchPolicy(SPEC, learner.weights()).value(obs)
    returns = np.random.default_rng(2).normal(3.0, 7.0, 500).astype(np.float32)
    learner._rescale_returns(returns)
    after = TorchPolicy(SPEC, learner.weights()).value(obs)
    np.testing.assert_allclose(after, before, rtol=1e-4, atol=1e-4)
    mu, sd = learner.returns.mean[0], np.sqrt(learner.returns.var[0])
    assert abs(mu) > 0.1 and sd > 3.0           # the statistics did move


def test_entropy_schedule():
    from learners.ppo import scheduled_entropy

    cfg = dataclasses.replace(CFG, entropy_coef=0.02, entropy_coef_end=0.0)
    assert [scheduled_entropy(cfg, i, 5) for i in range(5)] == pytest.approx([0.02, 0.015, 0.01, 0.005, 0.0])
    assert scheduled_entropy(dataclasses.replace(cfg, entropy_coef_end=None), 3, 5) == 0.02
    learner = PPOLearner(SPEC, cfg, total_updates=2, seed=0)
    coefs = [m["entropy_coef"] for m in train(learner, 2, seed=0)]
    assert coefs == pytest.approx([0.02, 0.0])


def test_per_row_generators_make_a_row_independent_of_its_batch():
    """One random stream per env slot: a row's sampled action depends on its own generator only."""
    spec = PolicySpec(obs_shape=(1, 2), n_actions=4, hidden=(8,))
    policy = TorchPolicy(spec, PPOLearner(spec, CFG, total_updates=1, seed=0).weights())
    obs = np.random.default_rng(0).normal(size=(6, 1, 2)).astype(np.float32)
    alone = [policy.act(obs[i:i + 1], [np.random.default_rng(100 + i)])[0][0] for i in range(6)]
    for _ in range(20):
        together = policy.act(obs, [np.random.default_rng(100 + i) for i in range(6)])[0]
        np.testing.assert_array_equal(together, alone)
    with pytest.raises(ValueError, match="generators"):
        policy.act(obs, [np.random.default_rng(0)])


def test_learner_runs_on_the_configured_device():
    learner = PPOLearner(SPEC, CFG, total_updates=1, seed=0, device="cpu")
    assert next(learner.model.parameters()).device.type == "cpu"
    train(learner, 1, seed=0)
    assert all(v.device.type == "cpu" for v in learner.state_dict()["model"].values())


def test_a_learner_started_from_trained_weights_acts_as_they_do_and_keeps_its_own_optimizer():
    """start_from (a warm-started best response): the new learner's policy is the trained one (network and
    observation / return statistics), its version moves on so workers refetch, and its optimizer and
    schedules are fresh."""
    cfg = dataclasses.replace(CFG, value_norm=True)
    trained = PPOLearner(SPEC, cfg, total_updates=10, seed=0)
    train(trained, 5, seed=0)
    fresh = PPOLearner(SPEC, cfg, total_updates=10, seed=7)
    fresh.start_from(trained.weights())
    obs = (np.random.default_rng(2).normal(size=(32, *SPEC.obs_shape)) * 3.0 + 5.0).astype(np.float32)
    np.testing.assert_allclose(TorchPolicy(SPEC, fresh.weights()).probs(obs),
                               TorchPolicy(SPEC, trained.weights()).probs(obs), atol=1e-6)
    np.testing.assert_allclose(TorchPolicy(SPEC, fresh.weights()).value(obs),
                               TorchPolicy(SPEC, trained.weights()).value(obs), atol=1e-5)
    assert fresh.version == 1 and fresh.num_updates == 0 and not fresh.optimizer.state


# ---------------------------------------------------------------------------------- privileged critic
PRIV = dataclasses.replace(SPEC, critic_dim=2)


def hidden_state_batch(policy: TorchPolicy, rng: np.random.Generator, n: int = 128) -> TrajectoryBatch:
    """One-step episodes whose reward is set by a hidden state the policy cannot see (the critic state's
    first feature), the observations pure noise: only a critic that reads the state can predict the return."""
    obs = rng.normal(size=(n, *SPEC.obs_shape)).astype(np.float32)
    state = (rng.normal(size=(n, 2)) * 2.0 + 3.0).astype(np.float32)
    actions, logp, values = policy.act(obs, rng, critic_obs=state if policy.spec.critic_dim else None)
    return TrajectoryBatch(obs=obs, actions=actions, logp=logp, values=values,
                           rewards=np.where(state[:, 0] > 3.0, 5.0, -5.0).astype(np.float32),
                           dones=np.ones(n, bool), truncated=np.zeros(n, bool), segment_ends=np.ones(n, bool),
                           bootstrap_values=np.zeros(n, np.float32),
                           critic_obs=state if policy.spec.critic_dim else None)


def test_a_privileged_critic_predicts_returns_from_the_state_the_actor_cannot_see():
    torch.set_num_threads(1)
    ev = {}
    for name, spec in (("history", SPEC), ("privileged", PRIV)):
        learner = PPOLearner(spec, CFG, total_updates=40, seed=0)
        rng = np.random.default_rng(3)
        policy = TorchPolicy(spec, learner.weights())
        for _ in range(40):
            policy.load(learner.weights())
            metrics = learner.update(hidden_state_batch(policy, rng))
        ev[name] = metrics["explained_variance"]
    assert ev["history"] < 0.2 and ev["privileged"] > 0.6, ev
    # the critic state travels with the weights: an acting policy normalises it as the learner did
    w = learner.weights()
    assert {"critic_norm.mean", "critic_norm.var", "critic_norm.count"} <= set(w.tensors)


def test_the_actor_of_a_privileged_policy_does_not_read_the_critic_state():
    rng = np.random.default_rng(0)
    learner = PPOLearner(PRIV, CFG, total_updates=1, seed=4)
    plain = PPOLearner(SPEC, CFG, total_updates=1, seed=4)
    pol, ref = TorchPolicy(PRIV, learner.weights()), TorchPolicy(SPEC, plain.weights())
    obs = rng.normal(size=(5, *SPEC.obs_shape)).astype(np.float32)
    np.testing.assert_array_equal(pol.log_probs(obs), ref.log_probs(obs))        # same actor init, same seed
    s1, s2 = rng.normal(size=(5, 2)), rng.normal(size=(5, 2)) + 4.0
    a1 = pol.act(obs, [np.random.default_rng(i) for i in range(5)], critic_obs=s1)
    a2 = pol.act(obs, [np.random.default_rng(i) for i in range(5)], critic_obs=s2)
    np.testing.assert_array_equal(a1[0], a2[0])
    np.testing.assert_array_equal(a1[1], a2[1])
    assert not np.allclose(a1[2], a2[2])                                          # the values do read it
    assert np.isnan(pol.act(obs, np.random.default_rng(0))[2]).all()              # no state: no value
    with pytest.raises(ValueError, match="critic_obs"):
        pol.value(obs)


def test_privileged_learner_refuses_a_batch_without_the_critic_state_and_resumes_exactly():
    rng = np.random.default_rng(1)
    learner = PPOLearner(PRIV, CFG, total_updates=4, seed=0)
    batch = hidden_state_batch(TorchPolicy(PRIV, learner.weights()), rng)
    with pytest.raises(ValueError, match="critic state width"):
        learner.update(dataclasses.replace(batch, critic_obs=None))
    learner.update(batch)
    twin = PPOLearner(PRIV, CFG, total_updates=4, seed=9)
    saved = io.BytesIO()                                     # through bytes, as a checkpoint file holds it
    torch.save(learner.state_dict(), saved)
    saved.seek(0)
    twin.load_state_dict(torch.load(saved, weights_only=False))
    nxt = hidden_state_batch(TorchPolicy(PRIV, learner.weights()), rng)
    learner.update(nxt)
    twin.update(nxt)
    for k, v in learner.weights().tensors.items():
        np.testing.assert_array_equal(v, twin.weights().tensors[k], err_msg=k)
