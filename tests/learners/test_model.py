"""The actor–critic's action heads: the hazard head's probabilities, its neutrality in continuous time."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from configs.loader import load
from configs.schema import RunConfig
from learners.model import ActorCritic, PolicySpec, head_logits, policy_spec

KEEP = ["env.wait_action=keep", "learner.responder_head=hazard"]


def test_hazard_head_is_wait_with_rate_then_a_side():
    u = torch.randn(64, 3, generator=torch.Generator().manual_seed(0)) * 2.0
    p = torch.softmax(head_logits(u, "hazard", 0.05), -1).double()
    wait = torch.exp(-torch.exp(u[:, 0].double()) * 0.05)
    torch.testing.assert_close(p.sum(-1), torch.ones(64, dtype=torch.float64))
    torch.testing.assert_close(p[:, 0], wait, rtol=1e-5, atol=1e-6)
    torch.testing.assert_close(p[:, 1:] / (1 - wait)[:, None], torch.softmax(u[:, 1:].double(), -1),
                               rtol=1e-4, atol=1e-5)
    assert torch.equal(head_logits(u, "categorical", 0.0), u)


def _wait_through(cfg: RunConfig, seconds: float) -> float:
    """P(no commitment in the first ``seconds``) of a fresh responder whose actor outputs are all zero."""
    spec = policy_spec("responder", (2, 3), cfg.env, cfg.learner)
    model = ActorCritic.from_spec(spec)
    with torch.no_grad():
        model.actor[-1].weight.zero_()
        p_wait = float(torch.softmax(model.logits(torch.zeros(1, 2, 3)), -1)[0, 0])
    return p_wait ** round(seconds * cfg.env.timing.decision_hz)


@pytest.mark.parametrize("hz", [10.0, 25.0])
def test_hazard_start_is_exponential_in_time_whatever_the_decision_rate(hz):
    cfg = load(RunConfig, overrides=[*KEEP, f"env.timing.decision_hz={hz}"])
    assert _wait_through(cfg, 3.0) == pytest.approx(math.exp(-3.0 / cfg.env.timing.max_episode_s), rel=1e-4)
    flat = load(RunConfig, overrides=[f"env.timing.decision_hz={hz}"])
    assert _wait_through(flat, 3.0) < 1e-9          # a categorical start commits within a few decisions


def test_spec_round_trips_its_head_and_refuses_inconsistent_ones():
    spec = policy_spec("responder", (8, 30), load(RunConfig, overrides=KEEP).env, load(RunConfig, overrides=KEEP).learner)
    assert spec.head == "hazard" and spec.hazard_step == pytest.approx(1 / 60)
    assert PolicySpec.from_json(spec.to_json()) == spec
    old = PolicySpec((8, 30), 3, (64, 64))
    assert PolicySpec.from_json(old.to_json()) == old and "head" not in old.to_json()
    with pytest.raises(ValueError, match="hazard_step"):
        PolicySpec((8, 30), 3, head="hazard", hazard_step=0.0)
    with pytest.raises(ValueError, match="only for the hazard head"):
        PolicySpec((8, 30), 3, hazard_step=0.1)
    with pytest.raises(ValueError, match="only the responder"):
        PolicySpec.for_role("initiator", (8, 30), 2, hazard_step=0.1)


def test_evaluate_scores_actions_under_the_head():
    cfg = load(RunConfig, overrides=KEEP)
    model = ActorCritic.from_spec(policy_spec("responder", (2, 3), cfg.env, cfg.learner), seed=1)
    obs, actions = torch.randn(16, 2, 3), torch.from_numpy(np.arange(16) % 3)
    logp, _, _ = model.evaluate(obs, actions)
    ref = torch.log_softmax(head_logits(model.actor(obs.flatten(1)), "hazard", 1 / 60), -1)
    torch.testing.assert_close(logp, ref.gather(1, actions[:, None]).squeeze(1))

