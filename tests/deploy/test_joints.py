"""Joint facts against the compiled models, and the clamps every joint command passes."""

from __future__ import annotations

import numpy as np
import pytest

from configs.schema import EnvConfig
from deploy.joints import GAIN_MARGIN, JointFacts, clamp_command
from deploy.messages import JointCommand
from deploy.mj_adapter import KD_PRM, KP_PRM
from swbc.scene import build_scene

pytestmark = pytest.mark.timeout(120)


@pytest.fixture(scope="module")
def scene():
    return build_scene(EnvConfig())


@pytest.mark.parametrize("robot", ["g1", "go2"])
def test_facts_match_the_compiled_model(scene, robot):
    """Order, ranges, torque limits and gains as the physics sees them (not the constants against themselves)."""
    model, info = scene
    handle = info.g1 if robot == "g1" else info.go2
    f = JointFacts.for_robot(robot)
    joint_names = [model.joint(int(j)).name for j in handle.joint_ids]
    act_joint = [model.joint(int(model.actuator_trnid[a, 0])).name for a in handle.actuator_ids]
    assert list(f.names) == joint_names == act_joint
    assert list(handle.ctrl_adr) == [int(model.actuator_ctrladr[a]) for a in handle.actuator_ids]
    np.testing.assert_allclose(f.lower, model.jnt_range[handle.joint_ids, 0])
    np.testing.assert_allclose(f.upper, model.jnt_range[handle.joint_ids, 1])
    np.testing.assert_allclose(f.torque, model.actuator_forcerange[handle.actuator_ids, 1])
    np.testing.assert_allclose(f.kp, model.actuator_gainprm[handle.actuator_ids, KP_PRM])
    np.testing.assert_allclose(f.kd, model.actuator_gainprm[handle.actuator_ids, KD_PRM])
    np.testing.assert_allclose(f.velocity, handle.velocity_limits)       # the motors' no-load speeds
    assert np.all(f.velocity > 0) and np.all(f.lower < f.upper)


def test_go2_motor_order_is_fr_fl_rr_rl():
    """Unitree's Go2 motor order (facts §2.4: FR, FL, RR, RL × hip, thigh, calf), against the joint names."""
    f = JointFacts.for_robot("go2")
    motors = [f.names[i] for i in f.hw_index]
    expected = [f"{leg}_{part}_joint" for leg in ("FR", "FL", "RR", "RL") for part in ("hip", "thigh", "calf")]
    assert motors == expected
    v = np.arange(12.0)
    np.testing.assert_array_equal(f.from_hardware(f.to_hardware(v)), v)
    assert f.to_hardware(v)[0] == f.names.index("FR_hip_joint")


def test_g1_motor_order_is_its_joint_order():
    """The G1's SDK indices 0..28 run left leg, right leg, waist yaw/roll/pitch, left arm, right arm."""
    f = JointFacts.for_robot("g1")
    assert f.hw_index == tuple(range(29))
    assert f.names[0] == "left_hip_pitch_joint" and f.names[12] == "waist_yaw_joint"
    assert f.names[15] == "left_shoulder_pitch_joint" and f.names[28] == "right_wrist_yaw_joint"


def _cmd(f: JointFacts, **over) -> JointCommand:
    n = f.num_joints
    base = dict(q=f.stand.copy(), dq=np.zeros(n), kp=f.kp.copy(), kd=f.kd.copy(), tau=np.zeros(n))
    base.update(over)
    return JointCommand(**base)


def test_clamps_nan_and_out_of_range_never_pass():
    f = JointFacts.for_robot("go2")
    n = f.num_joints
    rng = np.random.default_rng(0)
    prev = _cmd(f)
    for _ in range(200):
        wild = rng.choice([np.nan, np.inf, -np.inf, 1e9, -1e9, 0.0, 1.0], size=(5, n))
        cmd = JointCommand(q=wild[0], dq=wild[1], kp=wild[2], kd=wild[3], tau=wild[4])
        out, changed = clamp_command(f, cmd, previous=prev, measured=f.stand, dt=0.02)
        for name in ("q", "dq", "kp", "kd", "tau"):
            assert np.all(np.isfinite(getattr(out, name))), name
        assert np.all(out.q >= f.lower) and np.all(out.q <= f.upper)
        assert np.all(np.abs(out.q - prev.q) <= f.velocity * 0.02 + 1e-12)
        assert np.all(np.abs(out.dq) <= f.velocity) and np.all(np.abs(out.tau) <= f.torque)
        assert np.all((out.kp >= 0) & (out.kp <= GAIN_MARGIN * f.kp)) and np.all((out.kd >= 0) & (out.kd <= GAIN_MARGIN * f.kd))
        assert changed > 0
        prev = out


def test_clamp_leaves_a_valid_command_alone_and_limits_speed():
    f = JointFacts.for_robot("g1")
    ok = _cmd(f)
    out, changed = clamp_command(f, ok, previous=ok, measured=f.stand, dt=0.02)
    assert changed == 0 and np.array_equal(out.q, ok.q)
    jump = _cmd(f, q=np.clip(f.stand + 1.0, f.lower, f.upper))
    out, changed = clamp_command(f, jump, previous=ok, measured=f.stand, dt=0.02)
    np.testing.assert_allclose(np.abs(out.q - ok.q), np.minimum(np.abs(jump.q - ok.q), f.velocity * 0.02))
    nan_gain = _cmd(f, kp=np.full(f.num_joints, np.nan))
    out, _ = clamp_command(f, nan_gain, previous=ok, measured=f.stand, dt=0.02)
    assert np.all(out.kp == 0) and np.array_equal(out.kd, f.kd)        # that joint goes limp, damped
