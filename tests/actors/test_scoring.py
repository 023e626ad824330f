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
