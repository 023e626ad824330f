"""Joint facts of each robot and the clamps every joint command passes (runner side and robot side).

:class:`JointFacts` reads the robot constants modules (``swbc.robots.g1`` / ``go2``, the one home of the
robot facts): joint order, position ranges, speed limits, torque limits (× the config's torque scale), the
servos' gains, the standing pose and, for the Go2, the hardware motor order (the G1's motor indices are
its joint order).

:func:`clamp_command` makes any :class:`~deploy.messages.JointCommand` safe, per joint:

* non-finite entries: position → the previous setpoint (else the measured position, else the stand pose),
  velocity and torque → 0, stiffness → 0 and damping → the servo's own (that joint goes limp, damped);
* position: each step from the previous setpoint limited to ``speed limit × dt``, then into the joint range;
* velocity setpoint: within ± the speed limit;
* gains: stiffness in [0, :data:`GAIN_MARGIN` × the servo's], damping in [0, :data:`GAIN_MARGIN` × its];
* feed-forward torque: within ± the torque limit.

Calling loop (the runner before it sends; the robot process again before it applies)::

    facts = JointFacts.for_robot("go2", torque_scale=cfg.robots.torque_scale)
    safe, changed = clamp_command(facts, command, previous=last_sent, measured=state.q, dt=0.02)
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass

import numpy as np

from deploy.messages import JointCommand

#: Largest gain a command may ask for, as a multiple of the servo's own kp / kd.
GAIN_MARGIN = 2.0


class RobotFactsError(RuntimeError):
    """The robot constants module is missing or lacks a fact."""


@dataclass(frozen=True)
class JointFacts:
    """Per-joint facts in the robot's joint order (the actuator order of the built models)."""

    robot: str
    names: tuple[str, ...]
    lower: np.ndarray
    upper: np.ndarray
    velocity: np.ndarray
    torque: np.ndarray
    kp: np.ndarray
    kd: np.ndarray
    stand: np.ndarray
    hw_index: tuple[int, ...]

    @classmethod
    def for_robot(cls, robot: str, torque_scale: float = 1.0) -> JointFacts:
        """Read ``swbc.robots.<robot>``; ``torque_scale`` is the config's θ scale on the torque limits."""
        if robot not in ("g1", "go2"):
            raise RobotFactsError(f"unknown robot {robot!r}")
        m = importlib.import_module(f"swbc.robots.{robot}")
        n = len(m.JOINTS)
        ranges = np.asarray(m.JOINT_RANGES, dtype=float)
        hw = tuple(int(i) for i in getattr(m, "HW_MOTOR_INDEX", range(n)))
        if sorted(hw) != list(range(n)):
            raise RobotFactsError(f"{robot}: hardware motor order is not a permutation of the {n} joints")
        facts = cls(robot=robot, names=tuple(m.JOINTS), lower=ranges[:, 0].copy(), upper=ranges[:, 1].copy(),
                    velocity=np.asarray(m.VELOCITY_LIMITS, float), torque=np.asarray(m.TORQUE_LIMITS, float) * torque_scale,
                    kp=np.asarray(m.KP, float), kd=np.asarray(m.KD, float), stand=np.asarray(m.STAND_QPOS, float),
                    hw_index=hw)
        for name in ("lower", "upper", "velocity", "torque", "kp", "kd", "stand"):
            if getattr(facts, name).shape != (n,):
                raise RobotFactsError(f"{robot}: {name} has shape {getattr(facts, name).shape}, expected ({n},)")
        return facts

    @property
    def num_joints(self) -> int:
        return len(self.names)

    def to_hardware(self, values: np.ndarray) -> np.ndarray:
        """Per-joint values reordered into the robot's motor order (motor ``k`` gets joint ``hw_index[k]``)."""
        v = np.asarray(values)
        if v.shape[-1] != self.num_joints:
            raise ValueError(f"{self.robot}: expected {self.num_joints} values, got {v.shape[-1]}")
        return v[..., list(self.hw_index)].copy()

    def from_hardware(self, values: np.ndarray) -> np.ndarray:
        """Inverse of :meth:`to_hardware`."""
        v = np.asarray(values)
        if v.shape[-1] != self.num_joints:
            raise ValueError(f"{self.robot}: expected {self.num_joints} values, got {v.shape[-1]}")
        out = np.empty_like(v)
        out[..., list(self.hw_index)] = v
        return out

    def damping(self, q: np.ndarray) -> JointCommand:
        """The damping command: kp 0, the servos' own kd, no torque."""
        return JointCommand.damping(self.num_joints, self.kd, q)


def clamp_command(facts: JointFacts, command: JointCommand, *, previous: JointCommand | None,
                  measured: np.ndarray | None, dt: float) -> tuple[JointCommand, int]:
    """The command made safe (see the module docstring) and how many entries were changed."""
    n = facts.num_joints
    parts = [np.asarray(getattr(command, f), dtype=float) for f in ("q", "dq", "kp", "kd", "tau")]
    if any(p.shape != (n,) for p in parts):
        raise ValueError(f"{facts.robot}: a joint command has {n} entries per field")
    if not dt > 0:
        raise ValueError(f"dt must be > 0, got {dt}")
    q, dq, kp, kd, tau = parts
    if previous is not None and np.all(np.isfinite(previous.q)):
        ref = np.asarray(previous.q, float)
    elif measured is not None and np.all(np.isfinite(measured)):
        ref = np.clip(np.asarray(measured, float), facts.lower, facts.upper)
    else:
        ref = facts.stand
    bad_gain = ~(np.isfinite(kp) & np.isfinite(kd))
    out_q = np.where(np.isfinite(q), q, ref)
    if previous is not None:
        step = facts.velocity * dt
        out_q = np.clip(out_q, ref - step, ref + step)
    out_q = np.clip(out_q, facts.lower, facts.upper)
    out_dq = np.clip(np.where(np.isfinite(dq), dq, 0.0), -facts.velocity, facts.velocity)
    out_kp = np.where(bad_gain, 0.0, np.clip(np.nan_to_num(kp), 0.0, GAIN_MARGIN * facts.kp))
    out_kd = np.where(bad_gain, facts.kd, np.clip(np.nan_to_num(kd), 0.0, GAIN_MARGIN * facts.kd))
    out_tau = np.clip(np.where(np.isfinite(tau), tau, 0.0), -facts.torque, facts.torque)
    changed = sum(int(np.count_nonzero(~np.isfinite(a) | (a != b)))
                  for a, b in ((q, out_q), (dq, out_dq), (kp, out_kp), (kd, out_kd), (tau, out_tau),
                               ))
    return JointCommand(q=out_q, dq=out_dq, kp=out_kp, kd=out_kd, tau=out_tau), changed


__all__ = ["GAIN_MARGIN", "JointFacts", "RobotFactsError", "clamp_command"]
