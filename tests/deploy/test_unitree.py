"""The unitree backend's mapping (LowCmd / LowState), tested against the model and Unitree's published
layout, with plain stand-in message objects (unitree_sdk2py is not needed for the mapping)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from configs.schema import EnvConfig
from deploy.joints import JointFacts
from deploy.messages import JointCommand
from deploy.mj_adapter import KD_PRM, KP_PRM
from deploy.unitree import GO2_SERVO_MODE, MOTOR_SLOTS, fill_low_cmd, read_low_state
from swbc.scene import build_scene

pytestmark = pytest.mark.timeout(120)
REPO = Path(__file__).resolve().parents[2]


def _low_cmd(robot: str) -> SimpleNamespace:
    motors = [SimpleNamespace(mode=0, q=0.0, dq=0.0, kp=0.0, kd=0.0, tau=0.0) for _ in range(MOTOR_SLOTS[robot])]
    return SimpleNamespace(motor_cmd=motors)


@pytest.mark.parametrize("robot", ["go2", "g1"])
def test_low_cmd_motor_k_drives_the_models_joint(robot):
    model, scene = build_scene(EnvConfig())
    handle = scene.go2 if robot == "go2" else scene.g1
    f = JointFacts.for_robot(robot)
    n = f.num_joints
    # a distinct value per joint, so the test sees which joint each motor got
    cmd = JointCommand(q=np.arange(n) * 0.01, dq=np.arange(n) * 0.1, kp=f.kp, kd=f.kd, tau=np.arange(n) * 0.5)
    low = fill_low_cmd(robot, f, cmd, _low_cmd(robot))
    joint_names = [model.joint(int(j)).name for j in handle.joint_ids]
    if robot == "go2":
        sdk_order = [f"{leg}_{p}_joint" for leg in ("FR", "FL", "RR", "RL") for p in ("hip", "thigh", "calf")]
    else:
        sdk_order = joint_names                    # G1 SDK index k = the model's k-th joint
    for k, name in enumerate(sdk_order):
        j = joint_names.index(name)
        m = low.motor_cmd[k]
        assert (m.q, m.dq, m.tau) == (pytest.approx(0.01 * j), pytest.approx(0.1 * j), pytest.approx(0.5 * j))
        assert m.kp == pytest.approx(model.actuator_gainprm[handle.actuator_ids[j], KP_PRM])
        assert m.kd == pytest.approx(model.actuator_gainprm[handle.actuator_ids[j], KD_PRM])
        assert m.mode == (GO2_SERVO_MODE if robot == "go2" else 1)
    assert all(m.mode == 0 for m in low.motor_cmd[n:])      # unused slots untouched


def test_low_state_comes_back_in_joint_order():
    f = JointFacts.for_robot("go2")
    q = np.linspace(-1, 1, 12)
    hw = f.to_hardware(q)
    motors = [SimpleNamespace(q=v, dq=2 * v, tau_est=3 * v) for v in hw]
    unused = [SimpleNamespace(q=9.0, dq=9.0, tau_est=9.0)] * (MOTOR_SLOTS["go2"] - 12)
    msg = SimpleNamespace(motor_state=motors + unused,
                          imu_state=SimpleNamespace(quaternion=[1.0, 0, 0, 0], gyroscope=[0.1, 0.2, 0.3]))
    rq, rdq, rtau, quat, gyro = read_low_state(f, msg)
    np.testing.assert_allclose(rq, q)
    np.testing.assert_allclose(rdq, 2 * q)
    np.testing.assert_allclose(rtau, 3 * q)
    assert quat.tolist() == [1.0, 0, 0, 0] and gyro.tolist() == [0.1, 0.2, 0.3]


def test_missing_sdk_is_one_clear_line_and_exit_2(tmp_path):
    code = ("import importlib.abc, sys\n"
            "class B(importlib.abc.MetaPathFinder):\n"
            "    def find_spec(self, name, path, target=None):\n"
            "        if name.split('.')[0] == 'unitree_sdk2py': raise ImportError(name=name)\n"
            "sys.meta_path.insert(0, B())\n"
            "from deploy.robot import main\n"
            f"sys.exit(main(['--backend', 'unitree', '--robot', 'go2', '--state-dir', {str(tmp_path)!r}]))\n")
    proc = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True, timeout=120,
                          env={**os.environ, "PYTHONPATH": str(REPO)})
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "unitree_sdk2py" in lines[0] and lines[0].startswith("error: ")
