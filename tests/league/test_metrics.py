"""Physical-trace metrics: concentration, revisions, coverage cells by the keeper's body at contact."""

from __future__ import annotations

import math
from dataclasses import fields

import pytest

from actors.env import EpisodeResult
from actors.rollout import EpisodeStats, keeper_class
from configs.schema import PitchConfig
from league.metrics import episode_metrics

PITCH = PitchConfig()


def _ep(outcome: str, side: int, keeper: str, switches: int = 0, actions=(), t_contact=math.nan) -> EpisodeStats:
    return EpisodeStats(outcome, side, 0, 0, switches, len(actions), 100, tuple(actions), (True,) * len(actions),
                        keeper, t_contact, 10.0)


def test_counts_and_rates():
    eps = ([_ep("save", 0, "matched", 2)] * 3 + [_ep("goal", 0, "other", 4)] * 2 + [_ep("goal", 1, "ready")]
           + [_ep("save", 1, "ready")] * 3 + [_ep("miss", -2, "")] + [_ep("goal", -1, "")] * 2
           + [_ep("save", -1, "")])
    m = episode_metrics(eps, 2)
    assert (m["centre_balls"]["k"], m["centre_balls"]["n"]) == (1, 3)   # between the regions; not the miss
    assert m["episodes"] == 13
    assert (m["save_rate"]["k"], m["save_rate"]["n"]) == (8, 13)       # a miss counts for the keeper
    assert m["save_rate"]["lo"] < 8 / 13 < m["save_rate"]["hi"]
    assert m["outcomes"] == {"goal": 5, "save": 7, "miss": 1, "fall": 0, "timeout": 0}
    assert m["concentration_m"] == pytest.approx(5 / 9)              # sides 0 x5, 1 x4; the miss is left out
    assert m["side_counts"] == [5, 4]
    assert m["revisions_per_episode"] == pytest.approx((3 * 2 + 2 * 4) / 13)
    cells = m["coverage_cells"]
    assert (cells["p1"]["k"], cells["p1"]["n"]) == (3, 3)
    assert (cells["p2"]["k"], cells["p2"]["n"]) == (0, 2)
    assert (cells["pC"]["k"], cells["pC"]["n"]) == (3, 4)


def test_wait_and_read_shares():
    # contact at 1.0 s (decision 10): decisions 0..9 before, 10..12 in the read window
    waiting = _ep("save", 1, "ready", actions=[0] * 10 + [2, 2, 2, 0], t_contact=1.0)
    eager = _ep("goal", 0, "other", actions=[2] * 10 + [1, 2, 2, 2], t_contact=1.0)
    m = episode_metrics([waiting, eager], 2)
    assert m["responder_wait"] == pytest.approx(10 / 20)
    assert m["responder_read"] == pytest.approx(4 / 6)      # covers of the ball's side (1 + side) in the window
    assert episode_metrics([], 2)["save_rate"]["value"] is None


def test_keeping_waits_count_by_the_command_in_force():
    """Under ``env.wait_action: keep`` a wait after a cover keeps the cover: one read at contact followed by
    waits covers the ball's side through the window, and waits after an early cover are not waiting."""
    import dataclasses

    late = dataclasses.replace(_ep("save", 1, "ready", actions=[0] * 10 + [2, 0, 0, 0], t_contact=1.0),
                               wait_keeps=True)
    early = dataclasses.replace(_ep("goal", 0, "other", actions=[0] * 5 + [2] + [0] * 8, t_contact=1.0),
                                wait_keeps=True)
    assert late.responder_in_force() == (0,) * 10 + (2, 2, 2, 2)
    m = episode_metrics([late, early], 2)
    assert m["responder_wait"] == pytest.approx(15 / 20)
    assert m["responder_read"] == pytest.approx(3 / 6)       # the early dive covered side 1, the ball went to 0
    deferred = dataclasses.replace(late, wait_keeps=False)    # the same actions under defer: back to ready
    assert episode_metrics([deferred], 2)["responder_read"] == pytest.approx(1 / 3)


def _result(y: float, vy: float, side: int) -> EpisodeResult:
    # Every field not named here gets a neutral value of its type, so new result fields need no edit here.
    given = dict(seed=0, beta=0.8, outcome="goal", side=side, crossing_y=0.0, crossing_z=0.1, ball_speed=8.0,
                 contact_speed=3.0, t_contact=2.2, t_cross=3.2, t_block=math.nan, keeper_fell=False,
                 keeper_contact_y=y, keeper_contact_vy=vy)
    neutral = {"int": 0, "float": 0.0, "bool": False, "str": "", "int | None": None}
    rest = {f.name: neutral[str(f.type)] for f in fields(EpisodeResult) if f.name not in given}
    return EpisodeResult(**given, **rest)


@pytest.mark.parametrize("y,vy,side,want", [
    (0.0, 0.0, 0, "ready"), (-0.003, 0.05, 1, "ready"),       # still in its stance
    (-0.03, -0.8, 0, "matched"), (0.02, 0.75, 1, "matched"),   # pushing off toward the ball's side
    (-0.6, 0.0, 1, "other"), (0.3, 0.9, 0, "other"),           # down on / flying to the other side
    (0.0, 0.0, -2, ""), (math.nan, math.nan, 0, ""),          # no region / no contact
])
def test_keeper_class_from_the_base_motion(y, vy, side, want):
    assert keeper_class(_result(y, vy, side), PITCH) == want
