"""Unitree Go2 (12 DoF): robot facts and a primitive-geometry MjSpec builder.

Numbers come from ``robots/unitree-g1-go2-facts.md`` (§2): the Menagerie ``go2.xml`` kinematic tree,
masses, CoMs, diagonal inertias, joint ranges, torque limits and collision primitives; speed limits,
passive damping and friction of the Unitree URDF/xacro.

Order conventions:

* joints, qpos and bodies: legs FL, FR, RL, RR, each hip (abduction, x), thigh (y), calf (knee, y);
* actuators here follow the same order (so ``ctrl[i]`` drives ``JOINTS[i]``) and keep Unitree's names
  (``FL_hip`` …);
* the hardware's motor order is FR, FL, RR, RL (:data:`HW_MOTOR_ORDER`); :data:`HW_MOTOR_INDEX` maps
  each hardware motor to its actuator index here, for ``deploy/``.

Inertials: mass, CoM and diagonal inertia of every body from the facts; the base's principal-axes quat
from the facts, the leg links' taken as identity (the facts do not list them; the small moment is on
each link's long axis either way). Feet: spheres r 0.022, condim 3, friction 0.8, priority 1.

PD gains (ours): hip 80 / 2, thigh 80 / 2, calf 100 / 2.5 (N·m/rad, N·m·s/rad). That is about critical
damping for a leg in the air, stiff enough that the stance sags only ~1.5 cm under its weight, and well
above legged-gym's 20 / 0.5 because the reference keeper skill tracks targets without a learned
policy. The motors' torque–speed envelope (:func:`swbc.robots.common.add_motor`) caps what any command
can get.
"""

from __future__ import annotations

from collections.abc import Sequence

import mujoco
import numpy as np

from configs.schema import RobotParams
from swbc.robots import common
from swbc.robots.common import DEFAULT_PARAMS, Inertial, Shape

G = mujoco.mjtGeom

NAME = "go2"
ROOT_BODY = "base"
FREE_JOINT = "go2_root"

#: Legs in qpos/body order, with their (x, y) signs: front/rear, left/right.
LEGS: tuple[str, ...] = ("FL", "FR", "RL", "RR")
_LEG_SIGNS = {"FL": (1.0, 1.0), "FR": (1.0, -1.0), "RL": (-1.0, 1.0), "RR": (-1.0, -1.0)}
_PARTS = ("hip", "thigh", "calf")

JOINTS: tuple[str, ...] = tuple(f"{leg}_{part}_joint" for leg in LEGS for part in _PARTS)
#: Actuator names (Unitree's), in joint order.
ACTUATORS: tuple[str, ...] = tuple(f"{leg}_{part}" for leg in LEGS for part in _PARTS)
NUM_JOINTS = len(JOINTS)
#: The robot's own motor order (Unitree SDK indices 0..11).
HW_MOTOR_ORDER: tuple[str, ...] = tuple(f"{leg}_{part}" for leg in ("FR", "FL", "RR", "RL") for part in _PARTS)
#: ``HW_MOTOR_INDEX[k]`` is the index in :data:`ACTUATORS` of hardware motor ``k``.
HW_MOTOR_INDEX: tuple[int, ...] = tuple(ACTUATORS.index(n) for n in HW_MOTOR_ORDER)

_HIP_RANGE = (-1.0472, 1.0472)
_FRONT_THIGH_RANGE = (-1.5708, 3.4907)
_REAR_THIGH_RANGE = (-0.5236, 4.5379)
_CALF_RANGE = (-2.7227, -0.83776)

#: Joint position limits (rad).
JOINT_RANGES: tuple[tuple[float, float], ...] = tuple(
    r for leg in LEGS
    for r in (_HIP_RANGE, _FRONT_THIGH_RANGE if leg[0] == "F" else _REAR_THIGH_RANGE, _CALF_RANGE))
#: Peak (stall) torques (N·m) of the motors, Unitree URDF/xacro: hip and thigh 23.7, calf 35.55. The calf
#: is the same motor as the thigh behind a further 1.5:1 reduction (23.7 × 1.5 = 35.55 N·m, 30.1 / 1.5 =
#: 20.07 rad/s: the same torque × speed product). Menagerie's MJCF lets the calf have 45.43 N·m, which no
#: speed limit of the facts matches, so the envelope uses the URDF pair (see common.add_motor).
TORQUE_LIMITS: tuple[float, ...] = (23.7, 23.7, 35.55) * 4
#: Menagerie's calf ctrlrange (N·m), higher than the URDF's; kept for reference only.
MJCF_CALF_TORQUE_LIMIT = 45.43
#: Joint speed limits (rad/s), Unitree URDF: the motors' no-load speeds in the torque–speed envelope.
VELOCITY_LIMITS: tuple[float, ...] = (30.1, 30.1, 20.07) * 4
#: Battery voltage (V): the facts' 28–33.6 V pack at full charge. Only the motors' electrical units
#: depend on it, not their envelope (see common.add_motor).
BUS_VOLTAGE = 33.6
#: Armature (kg·m²), frictionloss (N·m) of Menagerie; damping (N·m·s/rad) of the URDF xacro (small:
#: the servos' kd does the damping; Menagerie's 2 would double-count it).
ARMATURE: tuple[float, ...] = (0.01,) * NUM_JOINTS
FRICTIONLOSS = 0.2
DAMPING = 0.01
#: Position-servo stiffness (N·m/rad) and damping (N·m·s/rad).
KP: tuple[float, ...] = (80.0, 80.0, 100.0) * 4
KD: tuple[float, ...] = (2.0, 2.0, 2.5) * 4

#: Standing joint angles (Menagerie ``home``): hip 0, thigh 0.9, calf −1.8 on every leg.
STAND_QPOS: tuple[float, ...] = (0.0, 0.9, -1.8) * 4
#: Base height (m) at which the four foot spheres touch z = 0 in :data:`STAND_QPOS` (base level).
STAND_HEIGHT = 0.288373

FOOT_RADIUS = 0.022
FOOT_POS = (-0.002, 0.0, -0.213)
#: Sliding friction of the feet (× RobotParams.foot_friction_scale), Menagerie's rubber 0.8; the feet
#: have priority 1, so this value, not the ground's, is used in foot contacts.
FOOT_FRICTION = 0.8
FOOT_GEOMS: tuple[str, ...] = tuple(f"{leg}_foot" for leg in LEGS)
FOOT_SITES: tuple[str, ...] = tuple(f"{leg}_foot_site" for leg in LEGS)
FOOT_BODIES: tuple[str, ...] = tuple(f"{leg}_calf" for leg in LEGS)
IMU_SITE = "imu"

#: Whole-robot mass (kg) from the facts: base 6.921 + 4 × 2.071352.
TOTAL_MASS = 15.206

BODIES: tuple[str, ...] = (ROOT_BODY, *(f"{leg}_{part}" for leg in LEGS for part in _PARTS))

_BASE_INERTIAL = Inertial(6.921, (0.021112, 0.0, -0.005366), (-0.000543471, 0.713435, -0.00173769, 0.700719),
                          (0.107027, 0.0980771, 0.0244531))

_LIGHT = (0.80, 0.81, 0.83, 1.0)
_DARK = (0.14, 0.14, 0.16, 1.0)
_BLACK = (0.04, 0.04, 0.05, 1.0)
_LENS = (0.05, 0.12, 0.25, 1.0)
_COLLISION_RGBA = (0.2, 0.5, 0.9, 0.35)

_X_AXIS = (1.0, 0.0, 0.0)
_Y_AXIS = (0.0, 1.0, 0.0)
_ROT_X90 = (0.707107, 0.707107, 0.0, 0.0)   # cylinder axis along y
_ROT_Y90 = (0.707107, 0.0, 0.707107, 0.0)   # box x along z


def _leg_links(leg: str) -> list[tuple[str, str, tuple[float, float, float], str, tuple[float, float, float],
                                        Inertial, list[tuple[str, Shape, tuple[float, float, float, float]]]]]:
    """(body, parent, pos, joint, axis, inertial, shapes) of one leg; a shape name "" is visual only."""
    sx, sy = _LEG_SIGNS[leg]
    ident = common.IDENTITY_QUAT  # the facts give no per-leg inertial quats: principal axes = body axes
    front_left = leg == "FL"
    calf_upper = Shape(G.mjGEOM_CYLINDER, (0.012 if front_left else 0.013, 0.06),
                       (0.008 if front_left else 0.01, 0.0, -0.06),
                       (0.994493, 0.0, -0.104807, 0.0) if front_left else (0.995004, 0.0, -0.0998334, 0.0))
    return [
        (f"{leg}_hip", ROOT_BODY, (sx * 0.1934, sy * 0.0465, 0.0), f"{leg}_hip_joint", _X_AXIS,
         Inertial(0.678, (sx * -0.0054, sy * 0.00194, -0.000105), ident, (0.00088403, 0.000596003, 0.000479967)),
         [(f"{leg}_hip_collision", Shape(G.mjGEOM_CYLINDER, (0.046, 0.02), (0.0, sy * 0.08, 0.0), _ROT_X90), _DARK)]),
        (f"{leg}_thigh", f"{leg}_hip", (0.0, sy * 0.0955, 0.0), f"{leg}_thigh_joint", _Y_AXIS,
         Inertial(1.152, (-0.00374, sy * -0.0223, -0.0327), ident, (0.00594973, 0.00584149, 0.000878787)),
         [(f"{leg}_thigh_collision", Shape(G.mjGEOM_BOX, (0.1065, 0.01225, 0.017), (0.0, 0.0, -0.1065), _ROT_Y90),
           _LIGHT)]),
        (f"{leg}_calf", f"{leg}_thigh", (0.0, 0.0, -0.213), f"{leg}_calf_joint", _Y_AXIS,
         Inertial(0.241352, (0.00629595, sy * -0.000622121, -0.141417), ident, (0.0014901, 0.00146356, 5.31397e-05)),
         [(f"{leg}_calf_upper", calf_upper, _DARK),
          (f"{leg}_calf_lower", Shape(G.mjGEOM_CYLINDER, (0.011, 0.0325), (0.02, 0.0, -0.148),
                                      (0.999688, 0.0, 0.0249974, 0.0)), _DARK),
          (f"{leg}_foot", Shape(G.mjGEOM_SPHERE, (FOOT_RADIUS,), FOOT_POS), _BLACK)]),
    ]


def build(spec: mujoco.MjSpec | None = None, *, params: RobotParams = DEFAULT_PARAMS,
          pos: Sequence[float] = (0.0, 0.0, STAND_HEIGHT), yaw: float = 0.0) -> mujoco.MjSpec:
    """Add the Go2 to ``spec.worldbody`` and return the spec.

    The base gets a free joint :data:`FREE_JOINT` and is placed at ``pos`` turned by ``yaw`` about z
    (this is also the free joint's qpos0). ``params`` scales the torque limits, every mass and inertia,
    and the feet's sliding friction. With ``spec=None`` a new spec with a ground plane, 2 ms timestep
    and implicitfast integrator is made, so the robot can be simulated alone.
    """
    ms = params.mass_scale
    spec, base = common.floating_root(spec, ROOT_BODY, FREE_JOINT, pos, yaw, _BASE_INERTIAL, ms)
    base_shapes = [
        ("go2_trunk", Shape(G.mjGEOM_BOX, (0.1881, 0.04675, 0.057)), _LIGHT),
        ("go2_head_upper", Shape(G.mjGEOM_CYLINDER, (0.05, 0.045), (0.285, 0.0, 0.01)), _LIGHT),
        ("go2_head_lower", Shape(G.mjGEOM_SPHERE, (0.047,), (0.293, 0.0, -0.06)), _DARK),
    ]
    for name, shape, rgba in base_shapes:
        common.add_shape(base, shape, name=name, collide=True, rgba=_COLLISION_RGBA)
        common.add_shape(base, shape, collide=False, rgba=rgba)
    # Visual only: the front sensor face and a dark back panel.
    common.add_shape(base, Shape(G.mjGEOM_BOX, (0.012, 0.035, 0.02), (0.335, 0.0, -0.02)), collide=False, rgba=_LENS)
    common.add_shape(base, Shape(G.mjGEOM_BOX, (0.12, 0.035, 0.004), (-0.02, 0.0, 0.058)), collide=False, rgba=_DARK)
    base.add_site(name=IMU_SITE, pos=[-0.02557, 0.0, 0.04232], size=[0.01, 0.0, 0.0])

    bodies = {ROOT_BODY: base}
    index = 0
    for leg in LEGS:
        for body_name, parent, body_pos, joint, axis, inertial, shapes in _leg_links(leg):
            body = common.add_body(bodies[parent], body_name, body_pos, None, inertial, ms)
            bodies[body_name] = body
            common.add_hinge(spec, body, joint, axis, JOINT_RANGES[index], armature=ARMATURE[index],
                             frictionloss=FRICTIONLOSS, damping=DAMPING)
            index += 1
            for name, shape, rgba in shapes:
                is_foot = name in FOOT_GEOMS
                common.add_shape(body, shape, name=name, collide=True, rgba=_COLLISION_RGBA,
                                 friction=FOOT_FRICTION * params.foot_friction_scale if is_foot else 1.0,
                                 priority=1 if is_foot else 0, condim=3)
                common.add_shape(body, shape, collide=False, rgba=rgba)
            if body_name.endswith("_calf"):
                body.add_site(name=f"{leg}_foot_site", pos=list(FOOT_POS), size=[0.01, 0.0, 0.0])

    for i, joint in enumerate(JOINTS):
        common.add_motor(spec, ACTUATORS[i], joint, kp=KP[i], kd=KD[i],
                         peak_torque=TORQUE_LIMITS[i] * params.torque_scale, no_load_speed=VELOCITY_LIMITS[i],
                         voltage=BUS_VOLTAGE)
    return spec


def stand_qpos(pos: Sequence[float] = (0.0, 0.0, STAND_HEIGHT), yaw: float = 0.0) -> np.ndarray:
    """The robot's 19 qpos entries standing: free joint at ``pos`` turned by ``yaw``, then :data:`STAND_QPOS`."""
    return np.concatenate([common.free_joint_qpos(pos, yaw), np.asarray(STAND_QPOS)])
