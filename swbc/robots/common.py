"""Shared pieces of the two robot builders (:mod:`swbc.robots.g1`, :mod:`swbc.robots.go2`).

Both builders describe their robot as plain data (bodies with explicit inertials, hinge joints,
primitive geoms, sites) and hand it to the helpers here, so the MjSpec calls live in one place and the
two robots get the same conventions:

* every body carries an explicit inertial (mass, CoM, principal-axes quat, diagonal inertia), scaled by
  ``RobotParams.mass_scale``; geoms never contribute mass;
* collision geoms are primitives with ``contype=2, conaffinity=1`` (see :data:`ROBOT_CONTYPE`): they
  touch the ground (contype 1) and the ball but never the robot itself or the other robot;
* visual geoms are in group 1 with ``contype=conaffinity=0``; collision geoms are in group 3, so the
  default renderer shows the coloured visual shapes only;
* actuators are DC motors (MuJoCo's native ``dcmotor``, see :func:`add_motor`) with an on-board PD
  controller and three control inputs each, in this order: position setpoint, velocity setpoint and
  feed-forward torque (Unitree's LowCmd q, dq, tau). The torque they deliver is bounded by the motor's
  torque–speed envelope, evaluated by MuJoCo at every physics step.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import mujoco
import numpy as np

from configs.schema import RobotParams

Vec3 = tuple[float, float, float]
Quat = tuple[float, float, float, float]

#: contype / conaffinity of every robot collision geom.
ROBOT_CONTYPE = 2
ROBOT_CONAFFINITY = 1
#: contype / conaffinity / friction of the ground plane of a standalone spec.
GROUND_CONTYPE = 1
GROUND_CONAFFINITY = 3
GROUND_FRICTION = 1.0
GROUND_NAME = "floor"
#: Physics timestep of a standalone spec (500 Hz, as the game's physics).
TIMESTEP = 0.002

VISUAL_GROUP = 1
COLLISION_GROUP = 3

IDENTITY_QUAT: Quat = (1.0, 0.0, 0.0, 0.0)
#: The nominal parameters θ (every scale 1); the builders' default.
DEFAULT_PARAMS = RobotParams()


@dataclass(frozen=True)
class Inertial:
    """A body's inertial: mass (kg), CoM ``pos`` and principal-axes ``quat`` in the body frame, and the
    principal moments ``diaginertia`` (kg·m²)."""

    mass: float
    pos: Vec3
    quat: Quat
    diaginertia: Vec3


@dataclass(frozen=True)
class Shape:
    """A primitive geom. ``size`` follows MuJoCo (sphere r; capsule/cylinder r, half-length; box
    half-sizes). A capsule given by ``fromto`` ignores ``pos``/``quat``."""

    type: mujoco.mjtGeom
    size: tuple[float, ...]
    pos: Vec3 = (0.0, 0.0, 0.0)
    quat: Quat = IDENTITY_QUAT
    fromto: tuple[float, float, float, float, float, float] | None = None


def mirror_quat(q: Quat) -> Quat:
    """The rotation mirrored through the body's xz-plane (y ↦ −y): (w, x, y, z) ↦ (w, −x, y, −z)."""
    return (q[0], -q[1], q[2], -q[3])


def yaw_quat(yaw: float) -> Quat:
    """Quaternion (w, x, y, z) of a rotation by ``yaw`` rad about the world z axis."""
    return (math.cos(yaw / 2.0), 0.0, 0.0, math.sin(yaw / 2.0))


def free_joint_qpos(pos: Sequence[float], yaw: float) -> np.ndarray:
    """The 7 qpos entries (position, then quaternion) of a free joint at ``pos`` turned by ``yaw``."""
    if len(pos) != 3:
        raise ValueError(f"pos must have 3 entries, got {len(pos)}")
    return np.concatenate([np.asarray(pos, dtype=float), np.asarray(yaw_quat(yaw))])


def new_spec() -> mujoco.MjSpec:
    """An empty spec with a ground plane, 0.002 s timestep and the implicitfast integrator."""
    spec = mujoco.MjSpec()
    spec.compiler.degree = False
    spec.option.timestep = TIMESTEP
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    spec.worldbody.add_geom(
        name=GROUND_NAME, type=mujoco.mjtGeom.mjGEOM_PLANE, size=[0.0, 0.0, 0.05],
        contype=GROUND_CONTYPE, conaffinity=GROUND_CONAFFINITY, friction=[GROUND_FRICTION, 0.005, 0.0001],
        rgba=[0.25, 0.45, 0.25, 1.0])
    spec.worldbody.add_light(name="robots_sun", pos=[0.0, 0.0, 4.0], dir=[0.0, 0.0, -1.0],
                             type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL)
    return spec


def floating_root(spec: mujoco.MjSpec | None, name: str, joint: str, pos: Sequence[float], yaw: float,
                  inertial: Inertial, mass_scale: float) -> tuple[mujoco.MjSpec, mujoco.MjsBody]:
    """A robot's root body with a free joint, at ``pos`` turned by ``yaw`` about z, in ``spec``'s worldbody
    (a new :func:`new_spec` when ``spec`` is None); returns (spec, root body)."""
    if spec is None:
        spec = new_spec()
    if len(pos) != 3:
        raise ValueError(f"pos must have 3 entries, got {len(pos)}")
    root = add_body(spec.worldbody, name, pos, yaw_quat(yaw), inertial, mass_scale)
    root.add_freejoint(name=joint)
    return spec, root


def add_body(parent: mujoco.MjsBody, name: str, pos: Sequence[float], quat: Sequence[float] | None,
             inertial: Inertial, mass_scale: float) -> mujoco.MjsBody:
    """Add a child body with an explicit inertial; mass and inertia are multiplied by ``mass_scale``."""
    body = parent.add_body(name=name, pos=list(pos), quat=list(quat or IDENTITY_QUAT))
    body.explicitinertial = True
    body.mass = inertial.mass * mass_scale
    body.ipos = list(inertial.pos)
    body.iquat = list(inertial.quat)
    body.inertia = [v * mass_scale for v in inertial.diaginertia]
    return body


def add_hinge(spec: mujoco.MjSpec, body: mujoco.MjsBody, name: str, axis: Sequence[float],
              limits: tuple[float, float], *, armature: float, frictionloss: float,
              damping: float) -> mujoco.MjsJoint:
    """Add a limited hinge joint at the body origin; ``limits`` are in rad (converted to degrees when
    the spec's compiler reads angles in degrees, MJCF's default)."""
    scale = 180.0 / math.pi if spec.compiler.degree else 1.0
    return body.add_joint(
        name=name, type=mujoco.mjtJoint.mjJNT_HINGE, axis=list(axis), range=[v * scale for v in limits],
        limited=mujoco.mjtLimited.mjLIMITED_TRUE, armature=armature, frictionloss=frictionloss,
        damping=damping)


def add_shape(body: mujoco.MjsBody, shape: Shape, *, name: str = "", collide: bool, rgba: Sequence[float],
              friction: float = 1.0, priority: int = 0, condim: int = 3) -> mujoco.MjsGeom:
    """Add ``shape`` to ``body`` as a collision geom (group 3, robot contype/conaffinity) or, with
    ``collide=False``, as a massless visual geom (group 1, no contacts)."""
    geom = body.add_geom(type=shape.type, rgba=list(rgba))
    if name:
        geom.name = name
    size = list(shape.size) + [0.0] * (3 - len(shape.size))
    geom.size = size
    if shape.fromto is not None:
        geom.fromto = list(shape.fromto)
    else:
        geom.pos = list(shape.pos)
        geom.quat = list(shape.quat)
    if collide:
        geom.group = COLLISION_GROUP
        geom.contype = ROBOT_CONTYPE
        geom.conaffinity = ROBOT_CONAFFINITY
        geom.condim = condim
        geom.priority = priority
        geom.friction = [friction, 0.005, 0.0001]
    else:
        geom.group = VISUAL_GROUP
        geom.contype = 0
        geom.conaffinity = 0
        geom.mass = 0.0
    return geom


def envelope_limits(peak_torque: np.ndarray, no_load_speed: np.ndarray, speed: np.ndarray
                    ) -> tuple[np.ndarray, np.ndarray]:
    """(lowest, highest) torque a motor of :func:`add_motor` can deliver at joint ``speed`` (arrays)."""
    hi = np.minimum(peak_torque, peak_torque * (1.0 - speed / no_load_speed))
    lo = np.maximum(-peak_torque, -peak_torque * (1.0 + speed / no_load_speed))
    return lo, hi


#: Inputs of every robot actuator, in ctrl order (see :func:`add_motor`).
MOTOR_INPUTS = ("pos", "vel", "ff")


def add_motor(spec: mujoco.MjSpec, name: str, joint: str, *, kp: float, kd: float, peak_torque: float,
              no_load_speed: float, voltage: float) -> mujoco.MjsActuator:
    """A joint motor: MuJoCo's ``dcmotor`` with inputs ``pos vel ff`` and its on-board PD controller.

    The controller asks for ``tau = kp (pos - q) + kd (vel - qdot) + ff`` and drives the terminal voltage
    that delivers it, clamped to ``±voltage``; the winding current is limited to the peak torque. With
    ``nominal = (voltage, peak_torque, no_load_speed)`` (MuJoCo derives K = voltage / no_load_speed and
    R = K · voltage / peak_torque) that gives the linear torque–speed envelope of a voltage-limited DC
    motor with a current limit, for joint speed ω:

        τ ≤ min(τ_peak, τ_peak (1 − ω / ω_0))     τ ≥ max(−τ_peak, −τ_peak (1 + ω / ω_0))

    so a motor driving along its motion loses torque linearly with speed and has none left at ω_0 (it
    cannot drive the joint faster than ω_0), while braking against the motion it still has τ_peak.
    Assumption (the facts give one torque and one speed per motor, no curve): the stall torque equals
    the facts' peak torque and the no-load speed the facts' (URDF) speed limit — the shape of the DC-motor
    models that Isaac Lab's ``DCMotor`` and PhysX's performance envelope use. ``voltage`` only sets the
    electrical units; the envelope in joint space depends on (τ_peak, ω_0) alone.
    """
    if peak_torque <= 0 or no_load_speed <= 0 or voltage <= 0:
        raise ValueError(f"{name}: peak torque, no-load speed and voltage must be > 0, got "
                         f"{peak_torque}, {no_load_speed}, {voltage}")
    act = spec.add_actuator(name=name, target=joint)
    act.trntype = mujoco.mjtTrn.mjTRN_JOINT
    act.set_to_dcmotor(motorconst=[0.0, 0.0], resistance=0.0, nominal=[voltage, peak_torque, no_load_speed],
                       saturation=[peak_torque, 0.0, 0.0], controller=[kp, 0.0, kd, 0.0, 0.0, voltage],
                       ctrlspec=int(mujoco.mjtCtrlInput.mjINPUT_POS | mujoco.mjtCtrlInput.mjINPUT_VEL
                                    | mujoco.mjtCtrlInput.mjINPUT_FF))
    act.ctrllimited = mujoco.mjtLimited.mjLIMITED_FALSE
    return act
