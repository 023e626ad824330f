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


def _keeper(worker: RolloutWorker, cfg: RunConfig, bias: tuple[float, ...] | None, version: int) -> PolicyRef:
    """The responder's live policy at ``version`` (workers cache weights by version); ``bias`` sets its hazard
    head's output bias (weights zeroed): u0 = -20 never commits, [20, 20, -20] commits at once to region 0."""
    import torch

    learner = PPOLearner(worker.specs["responder"], cfg.learner, total_updates=1, seed=0)
    if bias is not None:
        with torch.no_grad():
            learner.model.actor[-1].weight.zero_()
            learner.model.actor[-1].bias.copy_(torch.tensor(bias))
    return PolicyRef("responder", -1, version, Stored(value=learner.weights()), learner="live")


def _segments(batch) -> list[slice]:
    ends = np.flatnonzero(batch.segment_ends)
    return [slice(int(a), int(b) + 1) for a, b in zip(np.r_[0, ends[:-1] + 1], ends, strict=True)]


@pytest.fixture(scope="module")
def struck():
    cfg = load(RunConfig, "configs/smoke.yaml", ["env.timing.history_len=2"])
    return cfg, RolloutWorker(cfg.env, cfg.learner, num_envs=2)


def _branched(worker, keeper, episodes=3, branches=2, seed=5):
    nominal = Mixture.of(PolicyRef("initiator", scripted="nominal"))
    return worker.collect(CollectRequest("responder", episodes, seed=seed, live=keeper, opponents=nominal,
                                         strike_branches=branches))


def test_strike_branches_replay_a_ready_keepers_episode_from_the_strike(struck):
    """Real skills, a keeper that never commits (so every replay acts as the episode did): each episode is
    followed by B segments that start at one of its post-strike decisions, where the shooter could no longer
    act, and repeat its rest bit-exactly (the snapshot restores physics, skills, bookkeeping and the env's
    noise); the stats hold the episodes only, the physics steps count the branches too."""
    cfg, worker = struck
    head, batch = _branched(worker, _keeper(worker, cfg, (-20.0, 0.0, 0.0), 1))
    segs = _segments(batch)
    assert len(head.episodes) == 3 and head.branches == 3 * 2 and len(segs) == 3 + 3 * 2
    assert head.sim_steps > sum(e.sim_steps for e in head.episodes) and head.branch_sim_steps > 0
    assert head.branch_saves == 2 * sum(e.saved for e in head.episodes)
    for e, ep in enumerate(head.episodes):
        main, tails = segs[3 * e], segs[3 * e + 1: 3 * e + 3]
        assert main.stop - main.start == len(ep.responder_actions)
        for tail in tails:
            n = tail.stop - tail.start
            assert 0 < n < len(ep.responder_actions) and batch.mask[tail.start]
            strike = main.stop - n
            for f in ("obs", "rewards", "dones", "actions"):
                np.testing.assert_array_equal(getattr(batch, f)[tail], getattr(batch, f)[strike:main.stop])
        # the first branched decision is the first after the shooter's last that could act: the strike
        assert len(ep.responder_actions) - n == pytest.approx(ep.t_contact * cfg.env.timing.decision_hz, abs=3)


def test_a_keeper_committed_before_the_strike_is_not_branched(struck):
    cfg, worker = struck
    head, batch = _branched(worker, _keeper(worker, cfg, (20.0, 20.0, -20.0), 2))
    assert head.branches == 0 and head.branch_sim_steps == 0 and batch.segment_ends.sum() == 3
    assert all(e.responder_in_force()[0] == 1 for e in head.episodes)


def test_strike_branches_do_not_depend_on_how_many_envs_a_worker_steps(struck):
    cfg, _ = struck
    out = []
    for n_envs in (1, 3):
        worker = RolloutWorker(cfg.env, cfg.learner, num_envs=n_envs)
        out.append(_branched(worker, _keeper(worker, cfg, None, 3), episodes=4, branches=3, seed=9))
    (h1, b1), (h3, b3) = out
    assert h1.branches == h3.branches > 0
    np.testing.assert_array_equal(b1.segment_ends, b3.segment_ends)
    np.testing.assert_array_equal(b1.actions, b3.actions)
    np.testing.assert_array_equal(b1.obs, b3.obs)


def test_each_strike_branch_samples_from_its_own_stream(struck):
    """Branch b of episode i draws from a mix of the episode's seed and b: not the episode's own stream (the
    replays would then copy its choices) nor another branch's."""
    from actors.rollout import _Slot, _Strike, episode_seed

    cfg, worker = struck
    slot = _Slot(worker.envs[0])
    slot.obs, _ = slot.env.reset(seed=1)
    strike = _Strike(slot.env.snapshot(), slot.obs, {"initiator": False, "responder": True}, {}, {}, [], [])
    draws = []
    for b in (0, 1):
        RolloutWorker._begin_branch(slot, 2, b, strike, seed=5)
        draws.append(slot.rng.random(4))
    episode = np.random.default_rng(episode_seed(5, 2)).random(4)
    assert not np.array_equal(draws[0], draws[1]) and not np.array_equal(draws[0], episode)


def test_strike_branches_are_for_the_responder_only(struck):
    cfg, worker = struck
    live = _policy(worker, "initiator", 1)
    with pytest.raises(ValueError, match="strike_branches"):
        worker.collect(CollectRequest("initiator", 1, seed=0, live=live, strike_branches=1,
                                      opponents=Mixture.of(_policy(worker, "responder", 2, learner=""))))
