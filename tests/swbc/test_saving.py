"""Tests of the reference keeper skill swbc.saving.SavingSWBC (small N; the acceptance numbers are actors.check)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from actors.check_keeper import launch_shot, make_env, shot_velocity
from configs.schema import EnvConfig, SkillsConfig
from swbc.core import CommandError, KeeperCommand
from swbc.saving import READY_QPOS, SavingSWBC


@pytest.fixture(scope="module")
def env():
    e = make_env(EnvConfig(), 0.8)
    return e


def _keeper(env) -> SavingSWBC:
    k = env.keeper.inner
    assert isinstance(k, SavingSWBC)
    return k


def _shot(env, seed: int, y: float, lift: float = 0.0, wait: int = 3, revise: KeeperCommand | None = None,
          cover: float | None = None):
    env.reset(seed=seed)
    for _ in range(wait):
        env.step_commands(None, KeeperCommand("defer"))
    v, w = shot_velocity(env.cfg, y, lift, env.cfg.launch.beta * env.cfg.launch.nominal_speed)
    launch_shot(env, v, w)
    c = math.copysign(0.85, y) if cover is None else cover
    env.step_commands(None, KeeperCommand("cover", c))
    while env.agents:
        env.step_commands(None, revise)
    return env.result()


def _base(env) -> np.ndarray:
    return env.data.qpos[env.scene.go2.qpos_adr[:3]].copy()


def _up(env) -> float:
    return float(env.data.xmat[env.scene.go2.root_body][8])


@pytest.mark.parametrize("side", [1.0, -1.0], ids=["left", "right"])
def test_covers_both_sides(env, side: float) -> None:
    results = [_shot(env, seed, side * y, lift) for seed, (y, lift) in enumerate([(0.6, 0.0), (0.85, 2.0), (1.1, 0.0)])]
    assert [r.outcome for r in results] == ["save"] * 3
    for r in results:
        assert not r.keeper_fell
        assert r.max_torque_ratio <= 1.0 + 1e-9
        assert r.assist_impulse_go2 == 0.0
    assert env.keeper.max_ratio <= 1.0 + 1e-9


def test_defer_stands_centred_whole_episode(env) -> None:
    env.reset(seed=7)
    worst_up, worst_y = 1.0, 0.0
    while env.agents:
        env.step_commands(None, KeeperCommand("defer"))
        worst_up = min(worst_up, _up(env))
        worst_y = max(worst_y, abs(float(_base(env)[1])))
    assert env.result().outcome == "timeout"
    assert env.data.time >= env.cfg.timing.max_episode_s - 1e-9
    assert worst_up > 0.95 and worst_y < 0.1
    np.testing.assert_allclose(env.scene.go2.read_command(env.data)[0], READY_QPOS)


def test_snapshot_exact_mid_lunge(env) -> None:
    env.reset(seed=3)
    v, w = shot_velocity(env.cfg, 1.0, 1.0, 8.0)
    launch_shot(env, v, w)
    env.step_commands(None, KeeperCommand("cover", 0.85))
    env.step_commands(None, None)
    env.step_commands(None, None)          # 0.3 s into the lunge: airborne
    assert _keeper(env).info()["lunge_time"] > 0.2
    snap = env.snapshot()

    def finish() -> tuple[np.ndarray, str]:
        traj = []
        while env.agents:
            env.step_commands(None, None)
            traj.append(env.data.qpos.copy())
        return np.array(traj), env.result().outcome

    a, out_a = finish()
    env.restore(snap)
    b, out_b = finish()
    assert out_a == out_b
    np.testing.assert_array_equal(a, b)


def test_state_blob_is_plain_copy(env) -> None:
    k = _keeper(env)
    env.reset(seed=0)
    env.step_commands(None, KeeperCommand("cover", -0.85))
    blob = k.get_state()
    blob["last"][:] = 99.0
    assert not np.any(k.get_state()["last"] == 99.0)
    assert all(isinstance(v, (int, float, str, bool, np.ndarray)) for v in blob.values())


def test_revision_to_other_side_and_same_side(env) -> None:
    k = _keeper(env)
    # Early revision (0.1 s after the cover) to the other side: the keeper ends up on the new side.
    env.reset(seed=1)
    env.step_commands(None, KeeperCommand("cover", 0.85))
    env.step_commands(None, KeeperCommand("cover", -0.85))
    for _ in range(8):
        env.step_commands(None, None)
    assert _base(env)[1] < -0.3
    # Same-side revision keeps the running lunge (its clock goes on).
    env.reset(seed=2)
    env.step_commands(None, KeeperCommand("cover", 0.85))
    t0 = k.info()["lunge_time"]
    env.step_commands(None, KeeperCommand("cover", 1.0))
    assert k.info()["lunge_time"] == pytest.approx(t0 + 0.1)
    assert k.info()["lunge_dir"] != 0
    # Back to defer: the targets return to the ready stance.
    env.step_commands(None, KeeperCommand("defer"))
    np.testing.assert_allclose(env.scene.go2.read_command(env.data)[0], READY_QPOS)
    # A cover at the centre is the ready stance.
    env.reset(seed=4)
    env.step_commands(None, KeeperCommand("cover", 0.0))
    np.testing.assert_allclose(env.scene.go2.read_command(env.data)[0], READY_QPOS)


def _raw_command(mode, target) -> KeeperCommand:
    c = object.__new__(KeeperCommand)
    object.__setattr__(c, "mode", mode)
    object.__setattr__(c, "target_y", target)
    return c


@pytest.mark.parametrize("bad", ["cover", 0.85, None, {"mode": "cover"}, _raw_command("dive", 0.5),
                                 _raw_command("cover", math.nan), _raw_command("cover", math.inf),
                                 _raw_command("cover", "left"), _raw_command("cover", True)])
def test_bad_commands_rejected(env, bad) -> None:
    with pytest.raises(CommandError):
        _keeper(env).set_command(bad)


def test_command_validation_in_keeper_command() -> None:
    with pytest.raises(CommandError):
        KeeperCommand("dive")
    with pytest.raises(CommandError):
        KeeperCommand("cover", math.nan)


def test_factory_builds_saving_swbc() -> None:
    from actors.env import PenaltyEnv

    e = PenaltyEnv(EnvConfig(skills=SkillsConfig(shooter="hold", keeper="reference")))
    assert isinstance(e.keeper, SavingSWBC)
    assert np.all(e.keeper.assist_wrench() == 0.0)
