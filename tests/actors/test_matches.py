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
