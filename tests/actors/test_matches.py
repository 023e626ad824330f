"""What a match record takes from the env's decision log: effective aim changes and the ball's path."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest

from actors.matches import _aim_changes, _ball_path


def rec(t: float, aim: float, ball=(0.0, 0.0, 0.11)) -> SimpleNamespace:
    return SimpleNamespace(t=t, shooter_target=aim, ball_pos=np.array(ball))


def test_aim_changes_are_the_decisions_whose_logged_target_changed() -> None:
    log = [rec(0.0, 0.85), rec(0.1, 0.85), rec(0.2, -0.85), rec(0.3, -0.85), rec(0.4, 0.85)]
    assert _aim_changes(log) == pytest.approx((0.2, 0.4))
    assert _aim_changes(log[:1]) == ()


def test_ball_path_starts_at_the_last_decision_before_contact_and_ends_at_the_crossing() -> None:
    log = [rec(0.0, 0.0), rec(0.1, 0.0), rec(0.2, 0.0, (1.0, 0.1, 0.2)), rec(0.3, 0.0, (3.0, 0.3, 0.3))]
    assert _ball_path(log, 0.15, 7.5, 0.8) == ((0.0, 0.0), (1.0, 0.1), (3.0, 0.3), (7.5, 0.8))
    assert _ball_path(log, 0.15, 7.5, math.nan)[-1] == (3.0, 0.3)
    assert _ball_path(log, math.nan, 7.5, 0.8) == ()


def test_a_match_records_the_lateral_head_at_every_decision_before_contact(tmp_path) -> None:
    """Real physics, one nominal kick against responder A: with an estimator that has a lateral head the
    record holds its prediction at each decision before contact (the leads of the side reads), equal to the
    head applied to that decision's history; an estimator without the head records none."""
    from actors.env import RESP_FRAME_BASE_DIM
    from actors.matches import MatchJob, MatchWorker
    from configs.loader import load
    from configs.schema import RunConfig
    from learners.estimator import EstimatorModel

    cfg = load(RunConfig, "configs/smoke.yaml", ["env.estimator="])
    shape = (cfg.env.timing.history_len, RESP_FRAME_BASE_DIM)
    with_head = EstimatorModel(shape, 2, (8,), seed=1, lateral=True).save(tmp_path / "lat")
    without = EstimatorModel(shape, 2, (8,), seed=1).save(tmp_path / "plain")
    worker = MatchWorker(cfg.env, {"base": str(with_head), "plain": str(without)})
    job = MatchJob("test", 0, seed=11, initiator="nominal", responder="A", beta=0.8, keep_histories=True)
    rec_ = worker.run(job)
    assert math.isfinite(rec_.t_contact) and len(rec_.lateral_reads) == len(rec_.estimator_reads) > 10
    assert [lead for lead, _ in rec_.lateral_reads] == [lead for lead, _, _ in rec_.estimator_reads]
    expected = worker.models["base"].predict_lateral(rec_.histories)
    np.testing.assert_allclose([y for _, y in rec_.lateral_reads], expected, atol=1e-6)
    assert worker.run(MatchJob("test", 0, seed=11, initiator="nominal", responder="A", beta=0.8,
                               estimator="plain")).lateral_reads == ()


def test_a_learned_initiator_plays_from_its_own_policy_and_a_wrong_layout_is_refused(tmp_path) -> None:
    """A league shooter whose policy puts all its mass on region 1 kicks every decision there (real
    physics): the ball ends in region 1 and its aim never changes; a policy for other frames is refused."""
    import dataclasses

    import torch

    from actors.env import INIT_FRAME_DIM, RESP_FRAME_BASE_DIM
    from actors.matches import MatchJob, MatchWorker
    from configs.loader import load
    from configs.schema import RunConfig
    from learners.estimator import EstimatorModel
    from learners.model import policy_spec
    from learners.ppo import PPOLearner

    cfg = load(RunConfig, "configs/smoke.yaml", ["env.estimator="])
    est = EstimatorModel((cfg.env.timing.history_len, RESP_FRAME_BASE_DIM), 2, (8,), seed=1).save(tmp_path / "e")

    spec = policy_spec("initiator", (cfg.env.timing.history_len, INIT_FRAME_DIM), cfg.env, cfg.learner)
    learner = PPOLearner(spec, cfg.learner, total_updates=1, seed=0)
    with torch.no_grad():
        learner.model.actor[-1].bias.copy_(torch.tensor([-30.0, 30.0]))
    tensors = dict(learner.weights().tensors)
    worker = MatchWorker(cfg.env, {"base": str(est)}, {"league": (spec.to_json(), tensors)})
    # seed 5 draws region 0 for a scripted shooter: only the learned policy sends this ball to region 1
    rec_ = worker.run(MatchJob("test", 0, seed=5, initiator="league", responder="D", beta=0.8))
    assert rec_.side == 1 and rec_.aim_changes == () and math.isfinite(rec_.t_contact)
    wrong = dataclasses.replace(spec, obs_shape=(spec.obs_shape[0] + 1, spec.obs_shape[1]))
    with pytest.raises(ValueError, match="reads"):
        MatchWorker(cfg.env, {"base": str(est)}, {"league": (wrong.to_json(), tensors)})
