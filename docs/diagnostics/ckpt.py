"""Shared by the one-off scripts in docs/diagnostics: the responder's learner from a run's checkpoint."""
from learners.io import load_learner_state
from learners.model import PolicySpec
from learners.ppo import PPOLearner


def responder_learner(run, cfg, it):
    """The keeper's PPO learner after update ``it`` of ``run`` (``checkpoints/ckpt-<it>`` must still exist)."""
    state = load_learner_state(f"{run}/checkpoints/ckpt-{it:06d}/learner-responder.safetensors")
    lrn = PPOLearner(PolicySpec.from_json(state["spec"]), cfg.learner.for_role("responder"),
                     total_updates=cfg.league.iterations)
    lrn.load_state_dict(state)
    return lrn
