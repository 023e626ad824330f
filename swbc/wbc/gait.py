"""Walking references: footsteps, a divergent-component-of-motion (DCM) plan over them, swing curves.

The CoM is planned with the linear inverted pendulum (LIPM) c̈ = ω² (c − p), ω = √(g / z_c), where p is
the zero-moment point (ZMP). Its divergent component ξ = c + ċ / ω obeys ξ̇ = ω (ξ − p), so for a ZMP
that is piecewise linear in time the DCM has a closed form on every piece, and a backward pass from the
final rest point (ξ = p at the end) gives the reference ξ_ref(t) that keeps the CoM bounded. The ZMP
path (:class:`ZmpPath`) is built from the footsteps: it rests on each stance foot during single support
and moves linearly from one foot to the next during double support.

Nothing here is robot-specific or stateful: the skill rebuilds the path from its current footsteps at
every control tick (a footstep that follows the aim moves the whole reference).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

GRAVITY = 9.81


@dataclass(frozen=True)
class ZmpPath:
    """A piecewise-linear ZMP: knot times ``t`` (ascending, n) and knot points ``p`` (n × 2); constant
    before the first and after the last knot."""

    t: np.ndarray
    p: np.ndarray

    def at(self, time: float) -> np.ndarray:
        t, p = self.t, self.p
        if time <= t[0]:
            return p[0].copy()
        if time >= t[-1]:
            return p[-1].copy()
        i = int(np.searchsorted(t, time, side="right")) - 1
        a = (time - t[i]) / max(t[i + 1] - t[i], 1e-9)
        return (1.0 - a) * p[i] + a * p[i + 1]


def dcm_knots(path: ZmpPath, omega: float) -> np.ndarray:
    """DCM at every knot of ``path`` (n × 2), from the backward pass ending at rest on the last knot.

    On a piece of duration T with ZMP p(s) = p0 + (p1 − p0) s / T, the DCM is
    ξ(s) = p(s) + ṗ/ω + (ξ(0) − p0 − ṗ/ω) e^{ωs}; solving for ξ(0) given ξ(T) gives the recursion.
    """
    t, p = path.t, path.p
    xi = np.empty_like(p)
    xi[-1] = p[-1]
    for i in range(len(t) - 2, -1, -1):
        T = t[i + 1] - t[i]
        if T <= 1e-9:
            xi[i] = xi[i + 1]
            continue
        pd = (p[i + 1] - p[i]) / T
        xi[i] = p[i] + pd / omega + (xi[i + 1] - p[i + 1] - pd / omega) * math.exp(-omega * T)
    return xi


def dcm_at(path: ZmpPath, knots: np.ndarray, omega: float, time: float) -> tuple[np.ndarray, np.ndarray]:
    """(ξ_ref, ξ̇_ref) at ``time`` from the knot DCMs of :func:`dcm_knots`."""
    t, p = path.t, path.p
    if time >= t[-1]:
        return knots[-1].copy(), np.zeros(2)
    if time <= t[0]:
        # before the path starts the ZMP is held at p[0]: ξ̇ = ω (ξ − p0), backward from the first knot
        xi = p[0] + (knots[0] - p[0]) * math.exp(-omega * (t[0] - time))
        return xi, omega * (xi - p[0])
    i = int(np.searchsorted(t, time, side="right")) - 1
    T = max(t[i + 1] - t[i], 1e-9)
    s = time - t[i]
    pd = (p[i + 1] - p[i]) / T
    ps = p[i] + pd * s
    xi = ps + pd / omega + (knots[i] - p[i] - pd / omega) * math.exp(omega * s)
    return xi, omega * (xi - ps)


def quintic(p0: np.ndarray, v0: np.ndarray, a0: np.ndarray, p1: np.ndarray, v1: np.ndarray, a1: np.ndarray,
            T: float) -> np.ndarray:
    """Coefficients (6 × d, ascending powers) of the quintic through (p0, v0, a0) at 0 and (p1, v1, a1) at T."""
    T = max(T, 1e-6)
    c0, c1, c2 = p0, v0, 0.5 * a0
    T2, T3 = T * T, T * T * T
    r0 = p1 - (c0 + c1 * T + c2 * T2)
    r1 = v1 - (c1 + 2.0 * c2 * T)
    r2 = a1 - 2.0 * c2
    c3 = (10.0 * r0 - 4.0 * r1 * T + 0.5 * r2 * T2) / T3
    c4 = (-15.0 * r0 + 7.0 * r1 * T - r2 * T2) / (T3 * T)
    c5 = (6.0 * r0 - 3.0 * r1 * T + 0.5 * r2 * T2) / (T3 * T2)
    return np.array([c0, c1, c2, c3, c4, c5])


def poly_eval(c: np.ndarray, s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(value, first, second derivative) of the polynomial ``c`` (ascending powers) at ``s``."""
    pw = np.array([1.0, s, s * s, s ** 3, s ** 4, s ** 5])
    d1 = np.array([0.0, 1.0, 2 * s, 3 * s * s, 4 * s ** 3, 5 * s ** 4])
    d2 = np.array([0.0, 0.0, 2.0, 6 * s, 12 * s * s, 20 * s ** 3])
    return pw @ c, d1 @ c, d2 @ c


def lipm_omega(com_height: float) -> float:
    return math.sqrt(GRAVITY / com_height)
