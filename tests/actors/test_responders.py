"""Scripted responders A/D read only their observation frame: confidence, a visible deadline, the ball."""

from __future__ import annotations

import numpy as np
import pytest

from actors.env import RESP_FRAME_BASE_DIM
from actors.responders import SPECS, Responder, ResponderSpec, ball_side

CENTERS = (-0.85, 0.85)


def frame(y_hat=(0.5, 0.5), pelvis=(-1.0, 0.0), ball_v=(0.0, 0.0, 0.0), ball_p=(0.0, 0.0, 0.11)) -> np.ndarray:
    f = np.zeros(RESP_FRAME_BASE_DIM + 2)
    f[1:4], f[4:7] = ball_p, ball_v
    f[7:10] = (*pelvis, 0.7)
    f[RESP_FRAME_BASE_DIM:] = y_hat
    return f


def test_a_commits_once_confident_and_then_holds_its_read() -> None:
    a = Responder(SPECS["A"], CENTERS, 7.5)
    assert a.decide(frame((0.6, 0.4)), 0.1).mode == "defer"
    cmd = a.decide(frame((0.1, 0.9)), 0.2)
    assert (cmd.mode, cmd.target_y, a.read, a.how, a.t_commit) == ("cover", 0.85, 1, "confidence", 0.2)
    assert a.decide(frame((1.0, 0.0)), 0.3).target_y == 0.85          # one commitment per episode
    a.begin()
    assert a.read == -1 and a.how == ""


def test_d_ignores_confidence_and_waits_for_the_pelvis_deadline() -> None:
    d = Responder(SPECS["D"], CENTERS, 7.5)
    assert d.decide(frame((0.0, 1.0), pelvis=(-0.5, 0.0)), 1.0).mode == "defer"
    cmd = d.decide(frame((0.9, 0.1), pelvis=(-0.2, 0.05)), 1.1)
    assert (cmd.target_y, d.how) == (-0.85, "deadline")


def test_ball_flight_read_extrapolates_to_the_goal_plane() -> None:
    f = frame(ball_p=(1.0, 0.1, 0.2), ball_v=(8.0, 1.0, 0.5))      # y at x = 7.5: 0.1 + 6.5/8 = 0.91
    assert ball_side(f, CENTERS, 7.5) == 1
    r = Responder(ResponderSpec("late", np.inf, "ball"), CENTERS, 7.5)
    assert r.decide(frame((0.9, 0.1)), 0.1).mode == "defer"
    assert r.decide(f, 0.2).target_y == 0.85 and r.how == "flight"
    never = Responder(SPECS["defer"], CENTERS, 7.5)
    assert never.decide(f, 0.2).mode == "defer" and never.read == -1


def test_bad_specs_are_refused() -> None:
    with pytest.raises(ValueError):
        ResponderSpec("x", 0.8, "guess")
    with pytest.raises(ValueError):
        ResponderSpec("x", 0.8, "ball", deadline_m=-1)


def init_frame(keeper_y: float, can_act: bool = True) -> np.ndarray:
    f = np.zeros(21)
    f[16], f[20] = keeper_y, float(can_act)
    return f[None, None, :]                # [batch 1, history 1, frame]


def test_reactive_initiator_revises_away_from_the_keeper_while_it_can_act() -> None:
    from actors.scripted import ReactiveInitiator

    r = ReactiveInitiator(2, CENTERS)
    r.region = 1
    assert r.act(init_frame(0.05), None)[0][0] == 1           # keeper barely moved
    assert r.act(init_frame(-0.3), None)[0][0] == 1           # keeper moving away from the aim
    assert r.act(init_frame(0.3, can_act=False), None)[0][0] == 1   # body committed: no revision
    assert r.act(init_frame(0.3), None)[0][0] == 0 and r.revisions == 1
    with pytest.raises(ValueError):
        ReactiveInitiator(2, (0.0,))


def test_e_leans_toward_its_decoy_side_until_the_deadline_then_covers() -> None:
    e = Responder(SPECS["E"], CENTERS, 7.5)
    e.begin(decoy_side=1)
    cmd = e.decide(frame((0.0, 1.0), pelvis=(-0.5, 0.0)), 1.0)
    assert (cmd.mode, cmd.target_y, e.read) == ("decoy", 0.85, -1)           # confidence does not commit E
    cmd = e.decide(frame((0.9, 0.1), pelvis=(-0.2, 0.05)), 1.1)
    assert (cmd.mode, cmd.target_y, e.how) == ("cover", -0.85, "deadline")
    with pytest.raises(ValueError):
        e.begin(decoy_side=2)
    d = Responder(SPECS["D"], CENTERS, 7.5)
    assert d.decide(frame((0.0, 1.0), pelvis=(-0.5, 0.0)), 1.0).mode == "defer" and d.decoy_side == -1


class _Reads:
    """A stand-in estimator: always reads region 1 with confidence 0.9."""

    num_classes = 2

    def predict(self, histories: np.ndarray) -> np.ndarray:
        return np.tile([0.1, 0.9], (len(histories), 1))


def test_e_moves_the_keeper_base_before_its_deadline_and_covers_at_it() -> None:
    """Physics: the nominal G1 run-up against E leaning toward region 0 (-y); the estimator reads region 1."""
    from actors.env import PenaltyEnv
    from configs.schema import EnvConfig
    from swbc.core import ShooterCommand

    env = PenaltyEnv(EnvConfig(), estimator=_Reads())
    e = Responder(SPECS["E"], CENTERS, env.cfg.pitch.goal_distance)
    e.begin(decoy_side=0)
    obs, _ = env.reset(seed=500)
    y0 = float(env.data.qpos[env.scene.go2.qpos_adr[1]])
    while env.agents and e.read < 0:
        assert env.can_act()["responder"]                  # never committed (airborne) before the deadline
        cmd = e.decide(obs["responder"][-1], float(env.data.time))
        obs, *_ = env.step_commands(ShooterCommand(CENTERS[1]), cmd)
    y_at_read = float(env.state.log[-1].go2_base[1])        # the base when E read
    assert e.how == "deadline" and e.read == 1
    assert y_at_read - y0 < -0.05                          # the decoy moved the base toward region 0
    for _ in range(5):
        obs, *_ = env.step_commands(ShooterCommand(CENTERS[1]), e.decide(obs["responder"][-1], env.data.time))
    assert env.keeper.info()["dive_dir"] != 0
    assert float(env.data.qpos[env.scene.go2.qpos_adr[1]]) > y_at_read + 0.1     # it dives toward region 1
