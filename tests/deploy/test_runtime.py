"""The numpy policy runtime against reference computations (a torch MLP and a plain numpy one)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from deploy.export import export_bundle, read_pool_member
from deploy.keys import load_private_key, load_public_key
from deploy.policy_runtime import MlpPolicy
from deploy.verify import load_bundle


def _export(tmp_path, keys, tools, tensors, role="responder", env=None, head="categorical", hazard_step=0.0,
            **options) -> MlpPolicy:
    stem = tools.write(tmp_path / "pool", role, tensors, head=head, hazard_step=hazard_step)
    out = tmp_path / "bundle.tar"
    export_bundle(read_pool_member(stem), load_private_key(keys.private), out, env=env or tools.env(), version=1,
                  **options)
    return MlpPolicy(load_bundle(out, load_public_key(keys.public)))


def test_matches_torch_actor_with_normaliser(tmp_path, keys, tools):
    torch = pytest.importorskip("torch")
    h, d, n = tools.HISTORY, tools.FRAME, 3
    gen = torch.Generator().manual_seed(0)
    actor = torch.nn.Sequential(torch.nn.Linear(h * d, 16), torch.nn.Tanh(), torch.nn.Linear(16, 8),
                                torch.nn.Tanh(), torch.nn.Linear(8, n))
    with torch.no_grad():
        for p in actor.parameters():
            p.copy_(torch.randn(p.shape, generator=gen) * 0.6)
    rng = np.random.default_rng(0)
    mean, var = rng.normal(0, 1, d), rng.uniform(0.2, 3.0, d)
    tensors = {f"model.actor.{k}": v.detach().numpy().copy() for k, v in actor.state_dict().items()}
    tensors.update({"obs_norm.mean": mean, "obs_norm.var": var, "obs_norm.count": np.array(10.0)})
    policy = _export(tmp_path, keys, tools, tensors)

    hist = rng.normal(0, 2, (32, h, d))
    hist[0, 0, 0] = 1e6                                   # exercises the clip
    normed = np.clip((hist - mean) / np.sqrt(var + 1e-8), -10, 10).astype(np.float32)
    with torch.no_grad():
        ref = actor(torch.from_numpy(normed.reshape(32, -1))).numpy()
    np.testing.assert_allclose(policy.logits(hist), ref, rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(policy.probs(hist), torch.softmax(torch.from_numpy(ref).double(), -1).numpy(),
                               atol=1e-6)
    for i in range(4):
        assert policy.act(hist[i]).action == int(np.argmax(ref[i]))
        np.testing.assert_allclose(policy.logits(hist[i]), ref[i], rtol=1e-5, atol=1e-5)


def test_matches_numpy_reference_relu_head_without_bias(tmp_path, keys, tools):
    h, d = tools.HISTORY, tools.FRAME
    rng = np.random.default_rng(3)
    w0, b0 = rng.normal(0, 0.5, (10, h * d)).astype(np.float32), rng.normal(0, 0.5, 10).astype(np.float32)
    w1 = rng.normal(0, 0.5, (2, 10)).astype(np.float32)
    tensors = {"pi.actor.0.weight": w0, "pi.actor.0.bias": b0, "pi.actor_head.weight": w1}
    policy = _export(tmp_path, keys, tools, tensors, role="initiator", activation="relu")
    assert [lay.weight for lay in policy.manifest.network.layers] == ["actor.0.weight", "actor_head.weight"]
    hist = rng.normal(0, 1, (h, d))
    ref = np.maximum(hist.reshape(-1).astype(np.float32) @ w0.T + b0, 0) @ w1.T
    np.testing.assert_allclose(policy.logits(hist), ref, rtol=1e-6, atol=1e-6)
    assert policy.act(hist).name == f"region_{int(np.argmax(ref))}"


@pytest.mark.parametrize("activation, fn", [
    ("elu", lambda x: np.where(x > 0, x, np.exp(x) - 1)),
    ("sigmoid", lambda x: 1 / (1 + np.exp(-x))),
])
def test_other_activations(tmp_path, keys, tools, activation, fn):
    tensors = tools.tensors(3, hidden=(7,), norm=False)
    policy = _export(tmp_path, keys, tools, tensors, activation=activation)
    hist = np.random.default_rng(5).normal(0, 1, (tools.HISTORY, tools.FRAME))
    x = fn(hist.reshape(-1) @ tensors["model.actor.0.weight"].T + tensors["model.actor.0.bias"])
    ref = x @ tensors["model.actor.2.weight"].T + tensors["model.actor.2.bias"]
    np.testing.assert_allclose(policy.logits(hist), ref, rtol=1e-5, atol=1e-5)


def test_sampled_actions_follow_the_probabilities(tmp_path, keys, tools):
    tensors = tools.tensors(3, norm=False)
    for k in ("model.actor.4.weight", "model.actor.4.bias"):
        tensors[k] = tensors[k] * 0.05                    # a soft distribution
    policy = _export(tmp_path, keys, tools, tensors)
    hist = np.zeros((tools.HISTORY, tools.FRAME))
    p = policy.probs(hist)
    rng = np.random.default_rng(0)
    counts = np.bincount([policy.act(hist, greedy=False, rng=rng).action for _ in range(4000)], minlength=3)
    np.testing.assert_allclose(counts / 4000, p, atol=0.03)
    again = [policy.act(hist, greedy=False, rng=np.random.default_rng(7)).action for _ in range(2)]
    assert again[0] == again[1]
    with pytest.raises(ValueError, match="needs an rng"):
        policy.act(hist, greedy=False)


def test_bad_histories_raise(tmp_path, keys, tools):
    policy = _export(tmp_path, keys, tools, tools.tensors(3))
    with pytest.raises(ValueError, match="expects history"):
        policy.logits(np.zeros((tools.HISTORY + 1, tools.FRAME)))
    bad = np.zeros((tools.HISTORY, tools.FRAME))
    bad[1, 2] = np.nan
    with pytest.raises(ValueError, match="non-finite"):
        policy.act(bad)
    with pytest.raises(ValueError, match="one history"):
        policy.act(np.zeros((2, tools.HISTORY, tools.FRAME)))


def test_runtime_does_not_import_torch(tmp_path, make_bundle, keys):
    path = make_bundle()
    code = ("import sys, numpy as np\n"
            "from deploy.verify import load_bundle\n"
            "from deploy.keys import load_public_key\n"
            "from deploy.policy_runtime import MlpPolicy\n"
            f"p = MlpPolicy(load_bundle({str(path)!r}, load_public_key({str(keys.public)!r})))\n"
            "p.act(np.zeros((p.history_len, p.frame_dim)))\n"
            "assert 'torch' not in sys.modules, 'torch was imported'\n")
    proc = subprocess.run([sys.executable, "-c", code], cwd=Path(__file__).resolve().parents[2],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr


def test_hazard_head_bundle_gives_wait_then_side_probabilities(tmp_path, keys, tools):
    """A responder member with the wait / commit head (league runs with ``env.wait_action: keep``): the bundle
    names action 0 ``wait``, has no defer to fall back on (the guard stands) and gives π(wait) = exp(-e^u0·Δt/T),
    π(cover k) = (1 - π(wait))·softmax(u_1:)_k from a plain numpy forward pass."""
    import dataclasses

    tensors = tools.tensors(3, hidden=(9,), norm=False)
    env = dataclasses.replace(tools.env(), wait_action="keep")
    policy = _export(tmp_path, keys, tools, tensors, env=env, head="hazard", hazard_step=0.02)
    assert policy.actions == ("wait", "cover_0", "cover_1") and policy.manifest.safe_action is None
    assert policy.manifest.network.head == "hazard" and policy.manifest.network.hazard_step == 0.02
    hist = np.random.default_rng(2).normal(0, 1, (16, tools.HISTORY, tools.FRAME))
    x = np.tanh(hist.reshape(16, -1) @ tensors["model.actor.0.weight"].T + tensors["model.actor.0.bias"])
    u = x @ tensors["model.actor.2.weight"].T + tensors["model.actor.2.bias"]
    wait = np.exp(-np.exp(u[:, 0]) * 0.02)
    side = np.exp(u[:, 1:]) / np.exp(u[:, 1:]).sum(1, keepdims=True)
    ref = np.concatenate([wait[:, None], (1 - wait)[:, None] * side], axis=1)
    np.testing.assert_allclose(policy.probs(hist), ref, rtol=1e-4, atol=1e-6)


def test_manifest_refuses_a_hazard_head_without_its_step(tmp_path, keys, tools):
    from deploy.manifest import BundleError, Network

    layers = _export(tmp_path, keys, tools, tools.tensors(3)).manifest.network.layers
    with pytest.raises(BundleError, match="hazard_step must be in"):
        Network(hidden=(16, 12), activation="tanh", layers=layers, head="hazard")
    with pytest.raises(BundleError, match="head must be one of"):
        Network(hidden=(16, 12), activation="tanh", layers=layers, head="gaussian")


def test_a_bundle_with_the_intent_estimator_rebuilds_the_training_frames(tmp_path, keys, tools):
    """A keeper trained on frames with ŷ: its bundle carries the frozen estimator, the robot sends frames
    without ŷ, and the runner's decider appends ŷ itself. Fed the base frames of a real episode (hold skills),
    its history equals the env's own responder observation at every decision."""
    import dataclasses

    from actors.env import RESP_FRAME_BASE_DIM, PenaltyEnv
    from configs.loader import load
    from configs.schema import RunConfig
    from deploy.decider import Decider
    from deploy.safety import SafetyConfig
    from learners.estimator import EstimatorModel

    h = tools.HISTORY
    est = EstimatorModel((h, RESP_FRAME_BASE_DIM), 2, (8,), seed=3)
    est.normalizer.update(np.random.default_rng(0).normal(0, 2, (64, RESP_FRAME_BASE_DIM)))
    est.save(tmp_path / "est")
    env_cfg = load(RunConfig, overrides=["env.skills.shooter=hold", "env.skills.keeper=hold",
                                         f"env.timing.history_len={h}", "env.estimator="]).env
    width = RESP_FRAME_BASE_DIM + 2
    stem = tools.write(tmp_path / "pool", "responder", tools.tensors(3, in_dim=h * width, frame=width, norm=False),
                       obs_shape=(h, width))
    out = tmp_path / "go2.tar"
    export_bundle(read_pool_member(stem), load_private_key(keys.private), out, env=env_cfg, version=1,
                  estimator=tmp_path / "est")
    policy = MlpPolicy(load_bundle(out, load_public_key(keys.public)))
    assert policy.manifest.estimator is not None and policy.wire_dim == RESP_FRAME_BASE_DIM
    hist = np.random.default_rng(1).normal(0, 1, (h, RESP_FRAME_BASE_DIM))
    np.testing.assert_allclose(policy.y_hat(hist), est.predict(hist[None])[0], atol=1e-6)

    env = PenaltyEnv(dataclasses.replace(env_cfg, estimator=str(tmp_path / "est")), estimator=est)
    decider = Decider(policy, SafetyConfig())
    obs, _ = env.reset(seed=4)
    for t in range(12):
        frame = obs["responder"][-1]
        assert decider.on_frame(frame[:RESP_FRAME_BASE_DIM], stamp=0.1 * t, episode=1, estop=False) is not None
        np.testing.assert_allclose(decider.window.array(), obs["responder"], atol=1e-5)
        obs, *_ = env.step({"initiator": t % 2, "responder": 0})
    assert decider.refused == {}


def test_an_estimator_reading_member_without_its_estimator_is_refused(tmp_path, keys, tools):
    from actors.env import RESP_FRAME_BASE_DIM
    from deploy.manifest import BundleError

    h, width = tools.HISTORY, RESP_FRAME_BASE_DIM + 2
    stem = tools.write(tmp_path / "pool", "responder", tools.tensors(3, in_dim=h * width, frame=width, norm=False),
                       obs_shape=(h, width))
    with pytest.raises(BundleError, match="reads the intent estimator's ŷ; export it with the run's env.estimator"):
        export_bundle(read_pool_member(stem), load_private_key(keys.private), tmp_path / "x.tar", env=tools.env(),
                      version=1)
    assert not (tmp_path / "x.tar").exists()
