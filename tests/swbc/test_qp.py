"""The whole-body QP (swbc.wbc.qp.WholeBodyQP) on a real G1 state: its constraints hold in the answer, and the
cost's pieces that it keeps between ticks (the skew maps' buffers, the constant total-force terms) follow
every call's inputs."""

from __future__ import annotations

import numpy as np
import pytest

from actors.env import PenaltyEnv
from configs.schema import EnvConfig, SkillsConfig
from swbc.robots import g1
from swbc.wbc.qp import GRAVITY, WholeBodyQP, _skew_into, skew


def test_skew_into_writes_each_points_cross_product_map() -> None:
    r = np.random.default_rng(0).normal(size=(4, 3))
    r[1, 2] = 0.0                                          # a zero keeps its sign as in skew(): −0.0 from −z
    out = np.zeros((3, 12))
    _skew_into(out, r)
    want = np.hstack([skew(p) for p in r])
    assert np.array_equal(out, want) and np.array_equal(np.signbit(out), np.signbit(want))
    f = np.random.default_rng(1).normal(size=12)
    assert np.allclose(out @ f, sum(np.cross(p, f[3 * i:3 * i + 3]) for i, p in enumerate(r)))


@pytest.fixture(scope="module")
def standing():
    """A G1 standing on both feet at the start of an episode: its dynamics and both soles as stance."""
    env = PenaltyEnv(EnvConfig(skills=SkillsConfig(shooter="reference", keeper="hold")))
    env.reset(seed=0)
    rs = env.shooter._rs
    stance = {n: (rs.frames[n].jac.copy(), rs.frames[n].rot.copy(), rs.frames[n].pos.copy()) for n in g1.FOOT_SITES}
    h = env.scene.g1
    return rs.M.copy(), rs.h.copy(), stance, rs.com.copy(), rs.mass, -h.torque_limits, h.torque_limits, env.shooter.qp


def _solve(qp: WholeBodyQP, standing, w_force: float, target: np.ndarray):
    M, h, stance, com, _, lo, hi, _ = standing
    nv = M.shape[0]
    motion = [(np.eye(nv), np.zeros(nv), 1.0)]               # keep still
    return qp.solve(M, h, stance, motion, [("force", target, w_force)], lo, hi, com)


def test_the_answer_obeys_the_floating_base_dynamics_and_the_friction_pyramids(standing) -> None:
    M, h, stance, com, mass, lo, hi, proto = standing
    qp = WholeBodyQP(proto.nv, proto.corners, proto.mu, proto.f_min, proto.f_max, proto.reg)
    sol = _solve(qp, standing, 10.0, -mass * GRAVITY)
    assert sol.ok
    gen = sum(stance[n][0].T @ np.concatenate([sol.forces[n].sum(axis=0),
                                               sum(np.cross(stance[n][1] @ c, f)
                                                   for c, f in zip(qp.corners, sol.forces[n], strict=True))])
              for n in stance)
    assert np.allclose((M @ sol.vdot + h)[:6], gen[:6], atol=1e-6)
    for f in sol.forces.values():
        assert np.all(f[:, 2] >= qp.f_min - 1e-9)
        assert np.all(np.abs(f[:, :2]) <= qp.mu * f[:, 2:] + 1e-9)
    assert np.all(sol.tau >= lo - 1e-6) and np.all(sol.tau <= hi + 1e-6)


def test_the_total_force_task_follows_its_weight_and_target_on_every_call(standing) -> None:
    """The total-force terms are kept per layout and weight: a call with another weight or target than the
    one before must not reuse the other's terms."""
    _, _, _, _, mass, _, _, proto = standing
    qp = WholeBodyQP(proto.nv, proto.corners, proto.mu, proto.f_min, proto.f_max, proto.reg)
    weight = -mass * GRAVITY
    push = weight + np.array([0.3, 0.0, 0.2]) * mass * 9.81     # asks for a forward shove and a lift

    def total(w: float, target: np.ndarray) -> np.ndarray:
        sol = _solve(qp, standing, w, target)
        assert sol.ok
        return sum(f.sum(axis=0) for f in sol.forces.values())

    weak, strong = total(1e-4, push), total(100.0, push)
    assert np.linalg.norm(strong - push) < 0.5 * np.linalg.norm(weak - push)   # the weight acts
    assert np.allclose(total(1e-4, push), weak, atol=1e-6)                    # and is not kept from before
    toward_weight = total(100.0, weight)
    assert np.linalg.norm(toward_weight - weight) < np.linalg.norm(strong - weight)   # the target acts
    assert np.allclose(total(100.0, push), strong, atol=1e-6)
