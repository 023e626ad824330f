"""The ``unitree`` backend: joint commands to Unitree's LowCmd and LowState back, over unitree_sdk2py.

unitree_sdk2py is an optional import (:func:`load_sdk`; missing → :class:`SdkMissing`, one line). The mapping
is done here and nowhere else:

* motor order: Go2 motors are FR, FL, RR, RL × (hip, thigh, calf) (``swbc.robots.go2.HW_MOTOR_INDEX``);
  G1 motors 0..28 are its joints in the model's order. :class:`~deploy.joints.JointFacts` reorders;
* each motor gets ``mode`` (Go2 0x01 servo; G1 1 = enable, ``mode_pr`` 0 = pitch/roll), ``q``, ``dq``,
  ``kp``, ``kd``, ``tau`` from the clamped :class:`~deploy.messages.JointCommand` (damping: kp 0, kd > 0);
  Go2 LowCmd carries head 0xFE 0xEF and level_flag 0xFF; both get their CRC;
* LowState: ``motor_state[i].q``, ``dq``, ``tau_est`` and the IMU quaternion (w, x, y, z) and gyroscope.

The hardware gives no base position and no ball: the state this backend publishes has zeros there and no
``OTHER_KNOWN`` flag, so the separation zone (which needs both robots' positions) keeps the robot in damping
unless it runs with ``--separation 0`` (one robot on a bench) or a localisation source is added.

Calling loop (:mod:`deploy.robot` ``--backend unitree``, each control tick)::

    body = UnitreeBody("go2", facts, network_interface="eth0")     # SdkMissing if unitree_sdk2py is absent
    q, dq, tau, quat, gyro = body.read()                            # joint order
    body.write(guard_output.command)                                # LowCmd in motor order
"""

from __future__ import annotations

import importlib
import threading
from types import ModuleType
from typing import Any

import numpy as np

from deploy.joints import JointFacts
from deploy.messages import JointCommand

#: Motor slots in each robot's LowCmd (Go2: 20 of which 12 are used; G1: 35 of which 29).
MOTOR_SLOTS = {"go2": 20, "g1": 35}
GO2_SERVO_MODE = 0x01
G1_ENABLE = 1
G1_MODE_PR = 0


class SdkMissing(RuntimeError):
    """unitree_sdk2py is not installed."""


def load_sdk() -> dict[str, ModuleType]:
    """The unitree_sdk2py modules this backend uses (:class:`SdkMissing`, one line, if absent)."""
    names = {"channel": "unitree_sdk2py.core.channel", "default": "unitree_sdk2py.idl.default",
             "go": "unitree_sdk2py.idl.unitree_go.msg.dds_", "hg": "unitree_sdk2py.idl.unitree_hg.msg.dds_",
             "crc": "unitree_sdk2py.utils.crc"}
    try:
        return {k: importlib.import_module(v) for k, v in names.items()}
    except ImportError as exc:
        raise SdkMissing(f"the unitree backend needs unitree_sdk2py, which is not installed ({exc.name} missing): "
                         f"pip install unitree_sdk2py (and cyclonedds)") from None


def new_low_cmd(robot: str, sdk: dict[str, ModuleType]) -> Any:
    """A zeroed LowCmd of ``robot``'s message family with the header fields set."""
    if robot == "go2":
        cmd = sdk["default"].unitree_go_msg_dds__LowCmd_()
        cmd.head[0], cmd.head[1] = 0xFE, 0xEF
        cmd.level_flag = 0xFF
        cmd.gpio = 0
        return cmd
    cmd = sdk["default"].unitree_hg_msg_dds__LowCmd_()
    cmd.mode_pr = G1_MODE_PR
    return cmd


def fill_low_cmd(robot: str, facts: JointFacts, command: JointCommand, cmd: Any) -> Any:
    """Write ``command`` (joint order) into ``cmd.motor_cmd`` (motor order); unused slots stay zero."""
    mode = GO2_SERVO_MODE if robot == "go2" else G1_ENABLE
    fields = {name: facts.to_hardware(getattr(command, name)) for name in ("q", "dq", "kp", "kd", "tau")}
    for k in range(facts.num_joints):
        m = cmd.motor_cmd[k]
        m.mode = mode
        m.q, m.dq = float(fields["q"][k]), float(fields["dq"][k])
        m.kp, m.kd = float(fields["kp"][k]), float(fields["kd"][k])
        m.tau = float(fields["tau"][k])
    return cmd


def read_low_state(facts: JointFacts, msg: Any) -> tuple[np.ndarray, ...]:
    """(q, dq, tau, quaternion wxyz, gyroscope) in joint order from a LowState message."""
    n = facts.num_joints
    motors = [msg.motor_state[k] for k in range(n)]
    q = facts.from_hardware(np.array([m.q for m in motors], dtype=float))
    dq = facts.from_hardware(np.array([m.dq for m in motors], dtype=float))
    tau = facts.from_hardware(np.array([m.tau_est for m in motors], dtype=float))
    quat = np.array(list(msg.imu_state.quaternion), dtype=float)
    gyro = np.array(list(msg.imu_state.gyroscope), dtype=float)
    return q, dq, tau, quat, gyro


class UnitreeBody:
    """One robot's motors through unitree_sdk2py (``rt/lowcmd`` out, ``rt/lowstate`` in)."""

    def __init__(self, robot: str, facts: JointFacts, network_interface: str | None = None) -> None:
        self.sdk = load_sdk()
        self.robot, self.facts = robot, facts
        ch = self.sdk["channel"]
        if network_interface:
            ch.ChannelFactoryInitialize(0, network_interface)
        else:
            ch.ChannelFactoryInitialize(0)
        family = self.sdk["go" if robot == "go2" else "hg"]
        self._crc = self.sdk["crc"].CRC()
        self._pub = ch.ChannelPublisher("rt/lowcmd", family.LowCmd_)
        self._pub.Init()
        self._lock = threading.Lock()
        self._state: Any = None
        self._sub = ch.ChannelSubscriber("rt/lowstate", family.LowState_)
        self._sub.Init(self._on_state, 10)
        self._cmd = new_low_cmd(robot, self.sdk)

    def _on_state(self, msg: Any) -> None:
        with self._lock:
            self._state = msg
            if self.robot == "g1" and hasattr(msg, "mode_machine"):
                self._cmd.mode_machine = msg.mode_machine

    def read(self) -> tuple[np.ndarray, ...] | None:
        """The latest LowState in joint order, or None before the first one."""
        with self._lock:
            msg = self._state
        return None if msg is None else read_low_state(self.facts, msg)

    def write(self, command: JointCommand) -> None:
        with self._lock:
            cmd = fill_low_cmd(self.robot, self.facts, command, self._cmd)
            cmd.crc = self._crc.Crc(cmd)
            self._pub.Write(cmd)


__all__ = ["MOTOR_SLOTS", "SdkMissing", "UnitreeBody", "fill_low_cmd", "load_sdk", "new_low_cmd", "read_low_state"]
