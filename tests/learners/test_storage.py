"""TrajectoryBatch, RolloutBuffer and GAE."""

from __future__ import annotations

import numpy as np
import pytest

from learners.storage import RolloutBuffer, TrajectoryBatch, compute_gae


def make_batch(rewards, values, dones, segment_ends, truncated=None, bootstrap=None, obs_shape=(2, 3)):
    n = len(rewards)
    return TrajectoryBatch(
        obs=np.arange(n * obs_shape[0] * obs_shape[1], dtype=np.float32).reshape(n, *obs_shape),
        actions=np.zeros(n, dtype=np.int64),
        logp=np.zeros(n),
        values=np.asarray(values),
        rewards=np.asarray(rewards),
        dones=np.asarray(dones, dtype=bool),
        truncated=np.zeros(n, dtype=bool) if truncated is None else np.asarray(truncated, dtype=bool),
        segment_ends=np.asarray(segment_ends, dtype=bool),
        bootstrap_values=np.zeros(n) if bootstrap is None else np.asarray(bootstrap),
    )


def test_gae_hand_computed_with_done_in_the_middle():
    # Episode A = steps 0–1 (terminal after 1); episode B = steps 2–4, cut by the segment end (bootstrap 2.0).
    gamma, lam = 0.9, 0.8
    batch = make_batch(rewards=[1.0, 2.0, 0.0, 1.0, 3.0], values=[0.5, 1.0, 0.2, 0.4, 0.6],
                       dones=[0, 1, 0, 0, 0], segment_ends=[0, 0, 0, 0, 1], bootstrap=[9.0, 9.0, 9.0, 9.0, 2.0])
    # δ_t = r_t + γ V_next − V_t:
    # δ0 = 1 + 0.9·1.0 − 0.5 = 1.4     δ1 = 2 + 0 − 1.0 = 1.0 (terminal: no bootstrap, the 9.0 is ignored)
    # δ2 = 0 + 0.9·0.4 − 0.2 = 0.16    δ3 = 1 + 0.9·0.6 − 0.4 = 1.14    δ4 = 3 + 0.9·2.0 − 0.6 = 4.2
    # A_t = δ_t + γλ A_{t+1} with γλ = 0.72, reset at the done:
    expected_adv = np.array([1.4 + 0.72 * 1.0, 1.0, 0.16 + 0.72 * (1.14 + 0.72 * 4.2), 1.14 + 0.72 * 4.2, 4.2])
    adv, ret = compute_gae(batch, gamma, lam)
    np.testing.assert_allclose(adv, expected_adv, rtol=1e-6)
    np.testing.assert_allclose(ret, expected_adv + batch.values, rtol=1e-6)
    assert adv.dtype == np.float32 and ret.dtype == np.float32


def test_gae_truncation_bootstraps_but_terminal_does_not():
    batch_trunc = make_batch(rewards=[1.0, 1.0], values=[0.0, 0.0], dones=[1, 1], truncated=[1, 0],
                             segment_ends=[0, 1], bootstrap=[5.0, 5.0])
    adv, _ = compute_gae(batch_trunc, gamma=0.5, lam=1.0)
    np.testing.assert_allclose(adv, [1.0 + 0.5 * 5.0, 1.0])


def test_gae_monte_carlo_limit():
    # γ = λ = 1 and zero values: advantages are the undiscounted reward-to-go within each episode.
    batch = make_batch(rewards=[1, 2, 3, 4, 5], values=[0] * 5, dones=[0, 0, 1, 0, 1], segment_ends=[0, 0, 0, 0, 1])
    adv, ret = compute_gae(batch, 1.0, 1.0)
    np.testing.assert_allclose(adv, [6, 5, 3, 9, 5])
    np.testing.assert_allclose(ret, adv)


def test_concatenation_keeps_segments_independent():
    a = make_batch([1, 0, 2], [0.1, 0.2, 0.3], [0, 0, 0], [0, 0, 1], bootstrap=[0, 0, 1.5])
    b = make_batch([0, 3], [0.5, 0.4], [0, 1], [0, 1])
    joined = TrajectoryBatch.concatenate([a, b])
    assert len(joined) == 5 and joined.obs.shape == (5, 2, 3)
    adv_joined, _ = compute_gae(joined, 0.99, 0.95)
    adv_sep = np.concatenate([compute_gae(a, 0.99, 0.95)[0], compute_gae(b, 0.99, 0.95)[0]])
    np.testing.assert_array_equal(adv_joined, adv_sep)


def test_rollout_buffer_layout_and_last_values():
    buf = RolloutBuffer(num_envs=2, capacity=3, obs_shape=(1, 2))
    for t in range(3):
        obs = np.full((2, 1, 2), t, dtype=np.float32) + np.array([0.0, 10.0], dtype=np.float32)[:, None, None]
        dones = np.array([t == 1, False])
        buf.add(obs, actions=[t, t], logp=[0, 0], values=[0.0, 0.0], rewards=[1.0, 2.0], dones=dones)
    assert buf.full
    with pytest.raises(RuntimeError):
        buf.add(np.zeros((2, 1, 2)), [0, 0], [0, 0], [0, 0], [0, 0], [False, False])
    batch = buf.to_batch(last_values=np.array([7.0, 8.0]))
    # env-major: env 0's three steps, then env 1's.
    np.testing.assert_array_equal(batch.obs[:, 0, 0], [0, 1, 2, 10, 11, 12])
    np.testing.assert_array_equal(batch.segment_ends, [0, 0, 1, 0, 0, 1])
    np.testing.assert_array_equal(batch.dones, [0, 1, 0, 0, 0, 0])
    np.testing.assert_array_equal(batch.bootstrap_values, [0, 0, 7, 0, 0, 8])
    adv, _ = compute_gae(batch, 1.0, 1.0)
    np.testing.assert_allclose(adv, [2, 1, 1 + 7, 2 + 2 + 2 + 8, 2 + 2 + 8, 2 + 8])
    buf.clear()
    assert buf.step == 0


def test_rollout_buffer_last_step_done_keeps_zero_bootstrap():
    buf = RolloutBuffer(num_envs=1, capacity=1, obs_shape=(1, 1))
    buf.add(np.zeros((1, 1, 1)), [0], [0.0], [0.0], [1.0], [True])
    batch = buf.to_batch(last_values=np.array([100.0]))
    assert batch.bootstrap_values[0] == 0.0
    assert compute_gae(batch, 0.9, 0.9)[0][0] == pytest.approx(1.0)


@pytest.mark.parametrize("change, message", [
    ({"truncated": [1, 0]}, "truncated"),
    ({"segment_ends": [1, 0]}, "last step"),
    ({"values": [0.0]}, "values"),
])
def test_batch_validation(change, message):
    kwargs = {"rewards": [0, 0], "values": [0, 0], "dones": [0, 0], "segment_ends": [0, 1]}
    kwargs.update(change)
    with pytest.raises(ValueError, match=message):
        make_batch(**kwargs)


def test_concatenate_rejects_mismatched_shapes():
    a = make_batch([0], [0], [1], [1], obs_shape=(2, 3))
    b = make_batch([0], [0], [1], [1], obs_shape=(2, 4))
    with pytest.raises(ValueError, match="obs shape"):
        TrajectoryBatch.concatenate([a, b])
    with pytest.raises(ValueError):
        TrajectoryBatch.concatenate([])
