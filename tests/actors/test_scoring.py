import math

import numpy as np
import pytest

from actors import scoring
from configs.schema import PitchConfig

P = PitchConfig()


@pytest.mark.parametrize("y,z,side", [
    (0.85, 0.3, 1), (-0.85, 0.3, 0), (0.51, 0.2, 1), (0.49, 0.2, scoring.CENTRE), (0.0, 0.5, scoring.CENTRE),
    (1.25, 0.3, scoring.CENTRE), (1.31, 0.3, scoring.OUTSIDE), (0.85, 1.05, scoring.OUTSIDE),
])
def test_classify(y, z, side):
    assert scoring.classify(y, z, P) == side


def test_interpolate_crossing():
    c = scoring.interpolate_crossing(1.0, np.array([7.0, 0.0, 0.2]), 1.1, np.array([8.0, 1.0, 0.4]), 7.5)
    assert math.isclose(c.t, 1.05) and math.isclose(c.y, 0.5) and math.isclose(c.z, 0.3)


def test_extrapolate_ballistic_and_rolling():
    # Rolling ball: straight line at rolling height.
    c = scoring.extrapolate_crossing(0.0, np.array([6.0, 0.2, 0.11]), np.array([5.0, 0.5, 0.0]), 7.5, 0.11)
    assert math.isclose(c.t, 0.3) and math.isclose(c.y, 0.35) and math.isclose(c.z, 0.11)
    # Flight: z = z0 + vz t - g t^2 / 2.
    c = scoring.extrapolate_crossing(0.0, np.array([6.5, 0.0, 0.5]), np.array([10.0, 0.0, 1.0]), 7.5, 0.11)
    assert math.isclose(c.z, 0.5 + 0.1 - 0.5 * scoring.GRAVITY * 0.01)
    assert scoring.extrapolate_crossing(0.0, np.zeros(3), np.array([-1.0, 0, 0]), 7.5, 0.11) is None


def test_reward():
    assert scoring.responder_reward("goal") == -5 and scoring.responder_reward("save") == 5
    with pytest.raises(ValueError):
        scoring.responder_reward("draw")


# ---- boundaries and constants (mutation testing found these unchecked; docs/MUTATION.md)
def test_sentinels_are_the_recorded_side_codes():
    """Sides are written into episode records and metrics: regions 0..K-1, -1 centre, -2 outside."""
    assert (scoring.CENTRE, scoring.OUTSIDE) == (-1, -2)


def test_extrapolation_uses_the_physics_gravity():
    from configs.schema import EnvConfig
    from swbc.scene import build_scene

    model, _ = build_scene(EnvConfig())
    assert scoring.GRAVITY == pytest.approx(-model.opt.gravity[2], abs=1e-12)


def test_crossing_is_immutable():
    c = scoring.Crossing(1.0, 0.0, 0.2)
    with pytest.raises(AttributeError):
        c.t = 2.0  # type: ignore[misc]


def test_mouth_edges_are_inside_and_the_bar_and_ground_line_are_as_documented():
    half = P.goal_width / 2
    assert scoring.classify(half, 0.3, P) == scoring.CENTRE              # on the post's inner face: in
    assert scoring.classify(-half, 0.3, P) == scoring.CENTRE
    assert scoring.classify(0.0, P.goal_height, P) == scoring.CENTRE     # under the bar's face: in
    assert scoring.classify(0.0, P.goal_height + 1e-9, P) == scoring.OUTSIDE
    assert scoring.classify(0.0, 0.0, P) == scoring.CENTRE               # on the ground line: in
    assert scoring.classify(0.0, -1e-9, P) == scoring.OUTSIDE
    assert scoring.in_mouth(0.0, 0.5, P) and scoring.in_mouth(0.85, 0.5, P)
    assert not scoring.in_mouth(2.0, 0.5, P) and not scoring.in_mouth(0.0, 1.5, P)


def test_region_edge_belongs_to_the_region():
    p = PitchConfig(region_centers=(-0.75, 0.75), region_half_width=0.25)     # exact binary fractions
    assert scoring.classify(1.0, 0.3, p) == 1 and scoring.classify(0.5, 0.3, p) == 1
    assert scoring.classify(-1.0, 0.3, p) == 0
    assert scoring.classify(0.5 - 2 ** -20, 0.3, p) == scoring.CENTRE


def test_interpolation_clamps_to_the_segment_and_survives_a_vertical_segment():
    p0, p1 = np.array([7.0, 0.0, 0.2]), np.array([7.0, 1.0, 0.4])
    c = scoring.interpolate_crossing(1.0, p0, 1.1, p1, 7.5)              # dx = 0: the first sample
    assert (c.t, c.y, c.z) == (1.0, 0.0, 0.2)
    c = scoring.interpolate_crossing(1.0, np.array([6.0, 0.0, 0.2]), 1.1, np.array([7.0, 1.0, 0.4]), 7.5)
    assert math.isclose(c.t, 1.1) and (c.y, c.z) == (1.0, 0.4)          # plane beyond p1: p1
    c = scoring.interpolate_crossing(1.0, np.array([8.0, 0.0, 0.2]), 1.1, np.array([9.0, 1.0, 0.4]), 7.5)
    assert (c.t, c.y, c.z) == (1.0, 0.0, 0.2)                           # plane before p0: p0
    c = scoring.interpolate_crossing(0.0, np.array([7.0, 0.0, 0.2]), 0.4, np.array([9.0, 2.0, 0.6]), 7.5)
    assert math.isclose(c.t, 0.1) and math.isclose(c.y, 0.5) and math.isclose(c.z, 0.3)   # a = 0.25


def test_extrapolation_keeps_the_clock_and_starts_on_the_plane():
    c = scoring.extrapolate_crossing(2.0, np.array([6.0, 0.2, 0.11]), np.array([5.0, 0.5, 0.0]), 7.5, 0.11)
    assert math.isclose(c.t, 2.3)                                        # t + dt, not dt
    c = scoring.extrapolate_crossing(2.0, np.array([7.5, 0.2, 0.3]), np.array([5.0, 0.5, 0.0]), 7.5, 0.11)
    assert c is not None and (c.t, c.y, c.z) == (2.0, 0.2, 0.3)          # already on the plane: here, now
    assert scoring.extrapolate_crossing(0.0, np.array([6.0, 0, 0.2]), np.array([1e-6, 0, 0]), 7.5, 0.11) is None
    assert scoring.extrapolate_crossing(0.0, np.array([6.0, 0, 0.2]), np.array([2e-6, 0, 0]), 7.5, 0.11) is not None
    assert scoring.extrapolate_crossing(0.0, np.array([8.0, 0, 0.2]), np.array([1.0, 0, 0]), 7.5, 0.11) is None


def test_a_falling_ball_is_ballistic_until_it_lands():
    # from rest at 0.5 m: lands (centre at 0.11 m) after sqrt(2 g 0.39) / g = 0.282 s
    c = scoring.extrapolate_crossing(0.0, np.array([5.5, 0.0, 0.5]), np.array([10.0, 0.0, 0.0]), 7.5, 0.11)
    assert math.isclose(c.z, 0.5 - 0.5 * 9.81 * 0.2 ** 2)
    c = scoring.extrapolate_crossing(0.0, np.array([4.5, 0.0, 0.5]), np.array([10.0, 0.0, 0.0]), 7.5, 0.11)
    assert c.z == 0.11                                                   # 0.3 s: rolling


def test_unknown_outcome_is_named():
    with pytest.raises(ValueError, match=r"^unknown outcome 'draw'$"):
        scoring.responder_reward("draw")


def test_every_outcome_has_a_reward():
    assert [scoring.responder_reward(o) for o in ("goal", "save", "miss", "fall", "timeout")] == \
        [-5.0, 5.0, 5.0, 5.0, 5.0]
