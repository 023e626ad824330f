"""RolloutWorker: one random stream per env slot, masks of decisions that cannot act, scripted shooters."""

from __future__ import annotations

import numpy as np
import pytest

from actors.rollout import CollectRequest, EvalRequest, Mixture, PolicyRef, RolloutWorker
from actors.workers import Stored
from configs.loader import load
from configs.schema import RunConfig
from learners.model import PolicySpec
from learners.ppo import PPOLearner

HOLD = ["env.skills.shooter=hold", "env.skills.keeper=hold", "env.timing.max_episode_s=1.0",
        "env.timing.history_len=2"]


def _cfg(extra=()):
    return load(RunConfig, "configs/smoke.yaml", [*HOLD, *extra])


def _policy(worker: RolloutWorker, role: str, seed: int, learner: str = "live") -> PolicyRef:
    spec: PolicySpec = worker.specs[role]
    w = PPOLearner(spec, _cfg().learner, total_updates=1, seed=seed).weights()
    return PolicyRef(role, -1 if learner else 0, 0, Stored(value=w), learner=learner)


def _request(worker, episodes=5, explore=0.0):
    live = _policy(worker, "initiator", 1)
    opp = _policy(worker, "responder", 2, learner="")
    return CollectRequest("initiator", episodes, seed=7, live=live, opponents=Mixture.of(opp), explore_std=explore)


def test_episodes_do_not_depend_on_how_many_envs_a_worker_steps():
    """One random stream per env slot: the same request gives the same episodes, in index order, with 1 or 3
    envs per worker (the live policy acts on batches of different sizes)."""
    cfg = _cfg()
    batches = []
    for n_envs in (1, 3):
        worker = RolloutWorker(cfg.env, cfg.learner, num_envs=n_envs)
        head, batch = worker.collect(_request(worker))
        batches.append((head, batch))
    (h1, b1), (h3, b3) = batches
    np.testing.assert_array_equal(b1.actions, b3.actions)
    np.testing.assert_array_equal(b1.obs, b3.obs)
    np.testing.assert_allclose(b1.logp, b3.logp, atol=1e-6)
    assert [e.responder_actions for e in h1.episodes] == [e.responder_actions for e in h3.episodes]
    assert h1.steps == len(b1) and b1.segment_ends.sum() == 5


def test_exploration_offsets_are_drawn_per_episode_and_stored():
    cfg = _cfg()
    worker = RolloutWorker(cfg.env, cfg.learner, num_envs=2)
    _, batch = worker.collect(_request(worker, episodes=3, explore=2.0))
    assert batch.logit_offsets.shape == (len(batch), 2)
    starts = np.flatnonzero(np.r_[True, batch.segment_ends[:-1]])
    for a, b in zip(starts, [*starts[1:], len(batch)], strict=True):
        assert np.all(batch.logit_offsets[a:b] == batch.logit_offsets[a])    # constant within an episode
    assert len({tuple(batch.logit_offsets[a]) for a in starts}) == 3
    _, plain = worker.collect(_request(worker, episodes=3))
    assert plain.logit_offsets.shape == (len(plain), 0)


@pytest.fixture(scope="module")
def kicked():
    """Real skills: one episode with a kick (the shooter's decisions after contact cannot act)."""
    cfg = load(RunConfig, "configs/smoke.yaml", ["env.timing.history_len=2"])
    worker = RolloutWorker(cfg.env, cfg.learner, num_envs=1)
    return worker, worker.collect(_request(worker, episodes=1))


def test_decisions_after_contact_are_masked(kicked):
    worker, (head, batch) = kicked
    ep = head.episodes[0]
    assert np.isfinite(ep.t_contact)
    decision_t = np.arange(len(batch)) / worker.cfg.timing.decision_hz
    np.testing.assert_array_equal(batch.mask, decision_t <= ep.t_contact)
    assert 0 < batch.mask.sum() < len(batch)


def test_scripted_shooters_and_mixtures():
    cfg = _cfg()
    worker = RolloutWorker(cfg.env, cfg.learner, num_envs=1)
    keeper = _policy(worker, "responder", 3, learner="")
    nominal = Mixture.of(PolicyRef("initiator", scripted="nominal"))
    res = worker.evaluate(EvalRequest(nominal, Mixture.of(keeper), episodes=6, seed=1, record=2))
    assert res.n == 6 and len(res.recordings) == 2
    aims = [{r.shooter_target for r in rec[1:]} for rec in res.recordings]
    assert all(len(a) == 1 for a in aims)                           # one aim per episode
    feint = Mixture.of(PolicyRef("initiator", scripted="feint", switch_decision=3))
    rec = worker.evaluate(EvalRequest(feint, Mixture.of(keeper), episodes=1, seed=1, record=1)).recordings[0]
    targets = [r.shooter_target for r in rec]
    assert targets[1] != targets[4] and len(set(targets[4:])) == 1   # one switch, at decision 3
    with pytest.raises(ValueError):
        PolicyRef("responder", scripted="nominal")
    with pytest.raises(ValueError, match="swapped"):
        worker.evaluate(EvalRequest(Mixture.of(keeper), nominal, episodes=1, seed=0))


def test_reactive_shooter_revises_away_from_an_early_dive():
    """Real skills: against a keeper that dives toward region 0 at once, the reactive initiator ends every
    episode aiming at region 1, revising in those that drew region 0."""
    import torch

    cfg = load(RunConfig, "configs/smoke.yaml", ["env.timing.history_len=2"])
    worker = RolloutWorker(cfg.env, cfg.learner, num_envs=1)
    learner = PPOLearner(worker.specs["responder"], cfg.learner, total_updates=1, seed=0)
    with torch.no_grad():                          # hazard head: commit at once (u0), to region 0
        learner.model.actor[-1].bias.copy_(torch.tensor([20.0, 20.0, -20.0]))
    keeper = PolicyRef("responder", 0, 0, Stored(value=learner.weights()))
    reactive = Mixture.of(PolicyRef("initiator", scripted="reactive"))
    res = worker.evaluate(EvalRequest(reactive, Mixture.of(keeper), episodes=4, seed=2, record=4))
    centers = cfg.env.pitch.region_centers
    finals = [rec[-1].shooter_target for rec in res.recordings]
    firsts = [rec[0].shooter_target for rec in res.recordings]
    assert finals == [centers[1]] * 4, (firsts, finals)
    assert centers[0] in firsts                     # at least one episode drew the keeper's side and revised


def test_self_play_returns_both_roles_batches_of_the_same_episodes():
    """With ``opponent_learns`` the responder's steps come back too; the episodes are those of a plain
    request whose opponent is the same responder policy (each slot draws from its own stream in the same
    order), and the responder's batch holds its actions and acting masks."""
    cfg = _cfg()
    worker = RolloutWorker(cfg.env, cfg.learner, num_envs=2)
    live = _policy(worker, "initiator", 1)
    plain_head, plain = worker.collect(_request(worker, episodes=4))
    head, batches = worker.collect(CollectRequest("initiator", 4, seed=7, live=live, opponent_learns=True,
                                                  opponents=Mixture.of(_policy(worker, "responder", 2))))
    assert set(batches) == {"initiator", "responder"}
    np.testing.assert_array_equal(batches["initiator"].actions, plain.actions)
    np.testing.assert_array_equal(batches["initiator"].obs, plain.obs)
    assert [e.outcome for e in head.episodes] == [e.outcome for e in plain_head.episodes]
    resp = batches["responder"]
    assert len(resp) == len(batches["initiator"]) and resp.segment_ends.sum() == 4
    np.testing.assert_array_equal(resp.actions, [a for e in head.episodes for a in e.responder_actions])
    np.testing.assert_array_equal(resp.mask, [a for e in head.episodes for a in e.responder_acting])
    assert resp.obs.shape[1:] == worker.specs["responder"].obs_shape


def test_a_learning_opponent_must_be_one_learned_policy():
    cfg = _cfg()
    worker = RolloutWorker(cfg.env, cfg.learner, num_envs=1)
    two = Mixture(((0.5, _policy(worker, "responder", 2)), (0.5, _policy(worker, "responder", 3, learner=""))))
    with pytest.raises(ValueError, match="one learned policy"):
        worker.collect(CollectRequest("initiator", 1, seed=7, live=_policy(worker, "initiator", 1),
                                      opponents=two, opponent_learns=True))


def test_a_privileged_critic_reads_the_simulator_state_and_leaves_the_actions_alone():
    """learner.critic privileged: the batch carries each decision's simulator state (with the aim in force,
    which the shooter's own delayed frames may not show yet), the values are the critic's on it, and the
    actions are those of the same actor with a history critic."""
    from actors.env import CRITIC_STATE_DIM, INIT_FRAME_DIM
    from learners.ppo import TorchPolicy

    out = {}
    for critic in ("history", "privileged"):
        cfg = _cfg([f"learner.critic={critic}"])
        worker = RolloutWorker(cfg.env, cfg.learner, num_envs=2)
        head, batch = worker.collect(_request(worker, episodes=3))
        out[critic] = (worker, batch)
    (_, plain), (worker, priv) = out["history"], out["privileged"]
    assert plain.critic_obs.shape == (len(plain), 0) and priv.critic_obs.shape == (len(priv), CRITIC_STATE_DIM)
    np.testing.assert_array_equal(plain.actions, priv.actions)
    np.testing.assert_array_equal(plain.logp, priv.logp)
    live = TorchPolicy(worker.specs["initiator"], _request(worker).live.weights.get())
    np.testing.assert_allclose(priv.values, live.value(priv.obs, priv.critic_obs), atol=1e-6)
    assert not np.allclose(priv.values, plain.values)
    centers = np.asarray(worker.cfg.pitch.region_centers)
    first = slice(0, int(np.flatnonzero(priv.segment_ends)[0]) + 1)
    aim_in_force = priv.critic_obs[first][1:, INIT_FRAME_DIM - 2]
    acted = priv.mask[first][:-1]
    np.testing.assert_allclose(aim_in_force[acted], centers[priv.actions[first][:-1][acted]])
