"""Body-grounded scoring: the terminal side Y from where the ball crosses the goal plane.

Pure functions of realized ball states, never of commands. ``side`` is an aim-region index 0..K-1,
``CENTRE`` for a crossing inside the mouth but outside every region, ``OUTSIDE`` for a crossing outside
the mouth (wide or over the bar).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from configs.schema import PitchConfig

CENTRE = -1
OUTSIDE = -2
GRAVITY = 9.81

OUTCOMES = ("goal", "save", "miss", "fall", "timeout")


@dataclass(frozen=True)
class Crossing:
    """Where (y, z) and when (t) the ball centre reaches the goal plane."""

    t: float
    y: float
    z: float


def classify(y: float, z: float, pitch: PitchConfig) -> int:
    """Aim region of a crossing point; CENTRE inside the mouth between regions; OUTSIDE otherwise."""
    if abs(y) > pitch.goal_width / 2 or z > pitch.goal_height or z < 0:
        return OUTSIDE
    for k, c in enumerate(pitch.region_centers):
        if abs(y - c) <= pitch.region_half_width:
            return k
    return CENTRE


def in_mouth(y: float, z: float, pitch: PitchConfig) -> bool:
    return classify(y, z, pitch) != OUTSIDE


def interpolate_crossing(t0: float, p0: np.ndarray, t1: float, p1: np.ndarray, plane_x: float) -> Crossing:
    """Linear interpolation of the crossing between two sampled ball positions straddling ``plane_x``."""
    dx = p1[0] - p0[0]
    a = 0.0 if dx == 0 else (plane_x - p0[0]) / dx
    a = min(max(a, 0.0), 1.0)
    p = p0 + a * (p1 - p0)
    return Crossing(t=t0 + a * (t1 - t0), y=float(p[1]), z=float(p[2]))


def extrapolate_crossing(t: float, pos: np.ndarray, vel: np.ndarray, plane_x: float,
                         radius: float) -> Crossing | None:
    """Where a free flight from (pos, vel) at time t would cross ``plane_x`` (gravity, ground bounce-free roll).

    Used for a blocked ball: its flight just before the block decides its side. The flight is ballistic
    until it reaches the ground (z = radius), then it rolls straight on. None if it moves away from the goal.
    """
    vx = float(vel[0])
    if vx <= 1e-6:
        return None
    dt = (plane_x - float(pos[0])) / vx
    if dt < 0:
        return None
    z0, vz = float(pos[2]), float(vel[2])
    # Time until the ball's centre falls back to rolling height.
    disc = vz * vz + 2 * GRAVITY * max(z0 - radius, 0.0)
    t_land = (vz + math.sqrt(disc)) / GRAVITY
    z = z0 + vz * dt - 0.5 * GRAVITY * dt * dt if dt < t_land else radius
    return Crossing(t=t + dt, y=float(pos[1] + vel[1] * dt), z=float(max(z, radius)))


def responder_reward(outcome: str) -> float:
    """+5 for the responder unless the ball went in (−5); the initiator gets the negative."""
    if outcome not in OUTCOMES:
        raise ValueError(f"unknown outcome {outcome!r}")
    return -5.0 if outcome == "goal" else 5.0
