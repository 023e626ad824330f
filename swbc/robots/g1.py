"""Unitree G1, 29 DoF (``g1_29dof_rev_1_0``): robot facts and a primitive-geometry MjSpec builder.

Numbers come from ``robots/unitree-g1-go2-facts.md`` (§1): kinematic tree, inertials, joint ranges and
torque limits of the Menagerie 29-DoF model; velocity limits of the Unitree URDF @adb48c79; armature of
the mjlab motor classes; collision primitives of the Menagerie MJX variant. Right-side bodies mirror the
left ones through the xz-plane (y ↦ −y), with the right-side values the facts list where they differ.

Every per-joint constant is a tuple in :data:`JOINTS` order (the qpos order and the actuator order):
left leg 6, right leg 6, waist yaw/roll/pitch, left arm 7, right arm 7.

PD gains (:data:`KP`, :data:`KD`) are ours, chosen for standing and kicking with a model-based skill:

* Legs: hip pitch/roll 200 / 10, hip yaw 150 / 4, knee 250 / 8 N·m/rad, N·m·s/rad (kd near critical for
  the swinging leg: hip ~0.5 kg·m², knee ~0.15 kg·m² about the joint). Ankle pitch and roll 400 / 40:
  with the feet flat the ankles must clearly exceed the whole-body gravity stiffness
  m·g·h ≈ 33 kg · 9.81 · 0.62 m ≈ 200 N·m/rad, and in single support one ankle roll alone must (80 lets
  the body roll over the stance foot); kd 40 damps the whole-body sway mode about the ankles (with 10
  it is ζ ≈ 0.1). A skill that moves the ankles fast adds kd·q̇_ref/kp to its targets. The
  implicitfast integrator keeps all of this stable at 2 ms.
* Waist 150 / 4. Arms: shoulders 60 / 2, elbow 40 / 1.5, wrist roll 20 / 1, wrist pitch/yaw 10 / 0.5.

Geometry: the MJX variant's primitive colliders (capsules and spheres), except that each foot is a
sole box, :data:`FOOT_BOX_HALF` at :data:`FOOT_BOX_POS` in the ankle_roll link, whose bottom face is the
sole patch of the facts (x −0.05…0.13 m, y ±0.03 m, 0.035 m below the ankle_roll origin), with the
foot's upper volume (:data:`FOOT_UPPER_HALF`) above it as the striking toe face. Self-contacts
are off (see :mod:`swbc.robots.common`). Visual geoms are coloured copies of the colliders plus a few
shapes (shoulder and hip motors, chest, visor).

These are stiffer than mjlab's RL gains (kp = armature·(2π·10 Hz)², e.g. 99 for the knee). The gains
are the motors' on-board PD controller (:func:`swbc.robots.common.add_motor`), which a skill feeds with
position and velocity setpoints and a feed-forward torque; the torque–speed envelope caps what any
command can get.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import mujoco
import numpy as np

from configs.schema import RobotParams
from swbc.robots import common
from swbc.robots.common import DEFAULT_PARAMS, Inertial, Quat, Shape, Vec3

G = mujoco.mjtGeom

NAME = "g1"
ROOT_BODY = "pelvis"
FREE_JOINT = "floating_base_joint"

JOINTS: tuple[str, ...] = (
    "left_hip_pitch_joint", "left_hip_roll_joint", "left_hip_yaw_joint",
    "left_knee_joint", "left_ankle_pitch_joint", "left_ankle_roll_joint",
    "right_hip_pitch_joint", "right_hip_roll_joint", "right_hip_yaw_joint",
    "right_knee_joint", "right_ankle_pitch_joint", "right_ankle_roll_joint",
    "waist_yaw_joint", "waist_roll_joint", "waist_pitch_joint",
    "left_shoulder_pitch_joint", "left_shoulder_roll_joint", "left_shoulder_yaw_joint",
    "left_elbow_joint", "left_wrist_roll_joint", "left_wrist_pitch_joint", "left_wrist_yaw_joint",
    "right_shoulder_pitch_joint", "right_shoulder_roll_joint", "right_shoulder_yaw_joint",
    "right_elbow_joint", "right_wrist_roll_joint", "right_wrist_pitch_joint", "right_wrist_yaw_joint",
)
#: Actuator names: the joint names (as in Menagerie), same order.
ACTUATORS: tuple[str, ...] = JOINTS
NUM_JOINTS = len(JOINTS)


@dataclass(frozen=True)
class Motor:
    """A Unitree motor class: peak torque (N·m), URDF speed limit (rad/s), reflected armature (kg·m²)."""

    name: str
    torque: float
    velocity: float
    armature: float


#: Motor classes (mjlab ``g1_constants.py``; armature = r0 (g1 g2)² + r1 g2² + r2). Waist roll/pitch
#: and the ankles are 4-bar linkages driven by two 5020 motors: twice the 5020 torque and armature, and
#: the URDF @adb48c79 speed limit 37 rad/s.
M7520_14 = Motor("7520-14", 88.0, 32.0, 0.01017752004)
M7520_22 = Motor("7520-22", 139.0, 20.0, 0.025101925)
M5020 = Motor("5020", 25.0, 37.0, 0.003609725)
M5020X2 = Motor("2x5020", 50.0, 37.0, 0.00721945)
M4010 = Motor("4010", 5.0, 22.0, 0.00425)

# Per-joint facts for one limb side (left ranges) and the waist: motor, range (rad), kp, kd.
_LEG = (
    ("hip_pitch", M7520_14, (-2.5307, 2.8798), 200.0, 10.0),
    ("hip_roll", M7520_22, (-0.5236, 2.9671), 200.0, 10.0),
    ("hip_yaw", M7520_14, (-2.7576, 2.7576), 150.0, 4.0),
    ("knee", M7520_22, (-0.087267, 2.8798), 250.0, 8.0),
    ("ankle_pitch", M5020X2, (-0.87267, 0.5236), 100.0, 10.0),
    ("ankle_roll", M5020X2, (-0.2618, 0.2618), 100.0, 10.0),
)
_WAIST = (
    ("waist_yaw", M7520_14, (-2.618, 2.618), 150.0, 4.0),
    ("waist_roll", M5020X2, (-0.52, 0.52), 150.0, 4.0),
    ("waist_pitch", M5020X2, (-0.52, 0.52), 150.0, 4.0),
)
_ARM = (
    ("shoulder_pitch", M5020, (-3.0892, 2.6704), 60.0, 2.0),
    ("shoulder_roll", M5020, (-1.5882, 2.2515), 60.0, 2.0),
    ("shoulder_yaw", M5020, (-2.618, 2.618), 60.0, 2.0),
    ("elbow", M5020, (-1.0472, 2.0944), 40.0, 1.5),
    ("wrist_roll", M5020, (-1.97222, 1.97222), 20.0, 1.0),
    ("wrist_pitch", M4010, (-1.61443, 1.61443), 10.0, 0.5),
    ("wrist_yaw", M4010, (-1.61443, 1.61443), 10.0, 0.5),
)
# Joints about x (roll) and z (yaw) get mirrored ranges on the right side.
_MIRRORED = ("roll", "yaw")


def _rows() -> list[tuple[str, Motor, tuple[float, float], float, float]]:
    rows = []
    for group, sides in ((_LEG, ("left", "right")), (_WAIST, ("",)), (_ARM, ("left", "right"))):
        for side in sides:
            for short, motor, (lo, hi), kp, kd in group:
                if side == "right" and any(k in short for k in _MIRRORED):
                    lo, hi = -hi, -lo
                name = f"{side}_{short}_joint" if side else f"{short}_joint"
                rows.append((name, motor, (lo, hi), kp, kd))
    return rows


_ROWS = _rows()
if tuple(r[0] for r in _ROWS) != JOINTS:
    raise RuntimeError("g1 joint table out of JOINTS order")

#: Joint position limits (rad).
JOINT_RANGES: tuple[tuple[float, float], ...] = tuple(r[2] for r in _ROWS)
#: Peak (stall) torques (N·m) of the motors at torque_scale 1.
TORQUE_LIMITS: tuple[float, ...] = tuple(r[1].torque for r in _ROWS)
#: Joint speed limits (rad/s), Unitree URDF @adb48c79: the motors' no-load speeds in the torque–speed
#: envelope (see common.add_motor), so no motor can drive its joint faster.
VELOCITY_LIMITS: tuple[float, ...] = tuple(r[1].velocity for r in _ROWS)
#: Battery voltage (V): the facts' 13-string pack (54 V charger), nominal 48 V. Only the motors'
#: electrical units depend on it, not their envelope.
BUS_VOLTAGE = 48.0
#: Reflected rotor inertia (kg·m²) per joint.
ARMATURE: tuple[float, ...] = tuple(r[1].armature for r in _ROWS)
#: Motor class per joint.
MOTOR_CLASSES: tuple[str, ...] = tuple(r[1].name for r in _ROWS)
#: Position-servo stiffness (N·m/rad) and damping (N·m·s/rad).
KP: tuple[float, ...] = tuple(r[3] for r in _ROWS)
KD: tuple[float, ...] = tuple(r[4] for r in _ROWS)
#: Joint dry friction (N·m): 0.1 as in the Menagerie MJX model (g1.xml uses 0.3). The lower value
#: keeps the servos' dead band small where the gains are low: 0.3 / kp 10 would leave the wrists a
#: 0.03 rad band in which they do not move; 0.1 leaves 0.01 rad.
FRICTIONLOSS = 0.1
#: Passive joint damping (N·m·s/rad): none, as in Menagerie; the servos' kd supplies the damping.
DAMPING = 0.0

_LEG_STAND = (-0.1, 0.0, 0.0, 0.3, -0.2, 0.0)
#: Standing joint angles: Menagerie's ``home`` (knees bent 0.3 rad, arms relaxed with elbows at 1.28).
STAND_QPOS: tuple[float, ...] = (
    *_LEG_STAND, *_LEG_STAND,
    0.0, 0.0, 0.0,
    0.2, 0.2, 0.0, 1.28, 0.0, 0.0, 0.0,
    0.2, -0.2, 0.0, 1.28, 0.0, 0.0, 0.0,
)
#: Pelvis height (m) at which the soles of both feet touch z = 0 in :data:`STAND_QPOS` (upright).
STAND_HEIGHT = 0.784202

#: Sole contact box (half-sizes) and its centre in ankle_roll_link: x −0.05…0.13, y ±0.03, bottom
#: 0.035 m below the ankle_roll origin.
FOOT_BOX_HALF: Vec3 = (0.09, 0.03, 0.008)
FOOT_BOX_POS: Vec3 = (0.04, 0.0, -0.027)
SOLE_DEPTH = 0.035
#: The foot's upper volume above the sole box (the shoe of the real foot): x −0.02…0.13, top 0.009 m above
#: the ankle_roll origin, so the toe face is 4.4 cm tall. It sits 16 mm above the sole and never carries
#: the stance; it is what a toe kick strikes the ball with.
FOOT_UPPER_HALF: Vec3 = (0.075, 0.03, 0.014)
FOOT_UPPER_POS: Vec3 = (0.055, 0.0, -0.005)
#: Sliding friction of the soles (× RobotParams.foot_friction_scale); the feet have priority 1, so
#: this value, not the ground's, is used in foot contacts.
FOOT_FRICTION = 1.0

FOOT_BODIES: tuple[str, str] = ("left_ankle_roll_link", "right_ankle_roll_link")


def sole_corners(margin: float = 0.85) -> np.ndarray:
    """The corners of the sole patch in the sole-site frame (x ±0.09, y ±0.03 about the site at the patch's
    centre), shrunk by ``margin``: the contact points a whole-body controller may load, kept off the
    edges so that the centre of pressure never reaches them."""
    sx, sy = FOOT_BOX_HALF[0] * margin, FOOT_BOX_HALF[1] * margin
    return np.array([[x, y, 0.0] for x in (-sx, sx) for y in (-sy, sy)])
FOOT_GEOMS: tuple[str, str] = ("left_foot_box", "right_foot_box")
#: Sole-centre sites on the ankle_roll links.
FOOT_SITES: tuple[str, str] = ("left_foot", "right_foot")
IMU_SITES: tuple[str, str] = ("imu_in_pelvis", "imu_in_torso")
PALM_SITES: tuple[str, str] = ("left_palm", "right_palm")
TORSO_BODY = "torso_link"

#: Whole-robot mass (kg) from the facts.
TOTAL_MASS = 33.341

_DARK = (0.16, 0.16, 0.18, 1.0)
_SILVER = (0.72, 0.73, 0.76, 1.0)
_BLACK = (0.05, 0.05, 0.06, 1.0)
_VISOR = (0.05, 0.10, 0.20, 1.0)
_COLLISION_RGBA = (0.9, 0.45, 0.15, 0.35)


@dataclass(frozen=True)
class _Link:
    """One body: placement in its parent, its hinge, inertial and shapes (collision named, visual)."""

    name: str
    parent: str
    pos: Vec3
    quat: Quat | None
    joint: str
    axis: Vec3
    inertial: Inertial
    collision: tuple[tuple[str, Shape], ...] = ()
    visual: tuple[tuple[Shape, tuple[float, float, float, float]], ...] = ()
    sites: tuple[tuple[str, Vec3], ...] = ()


def _cap(r: float, a: Vec3, b: Vec3) -> Shape:
    return Shape(G.mjGEOM_CAPSULE, (r,), fromto=(*a, *b))


def _side(pos: Vec3, s: float) -> Vec3:
    return (pos[0], s * pos[1], pos[2])


def _pick(left: Quat, right: Quat | None, s: float) -> Quat:
    """Left quat, or the facts' right-side quat (or the mirrored left one when the facts give none)."""
    if s > 0:
        return left
    return right if right is not None else common.mirror_quat(left)


def _leg(side: str) -> list[_Link]:
    s = 1.0 if side == "left" else -1.0
    p = side
    X, Y, Z = (1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0)
    knee_inertia = (0.0113804, 0.0112778, 0.00146458) if s > 0 else (0.011374, 0.0112843, 0.00146452)
    return [
        _Link(f"{p}_hip_pitch_link", ROOT_BODY, (0.0, s * 0.064452, -0.1027), None, f"{p}_hip_pitch_joint", Y,
              Inertial(1.35, _side((0.002741, 0.047791, -0.02606), s),
                       _pick((0.954862, 0.293964, 0.0302556, 0.030122),
                             (0.954862, -0.293964, 0.0302556, -0.030122), s),
                       (0.00181517, 0.00153422, 0.00116212)),
              visual=((Shape(G.mjGEOM_CYLINDER, (0.05, 0.03), (0.0, s * 0.035, -0.02),
                             (0.707107, 0.707107, 0.0, 0.0)), _DARK),)),
        _Link(f"{p}_hip_roll_link", f"{p}_hip_pitch_link", (0.0, s * 0.052, -0.030465),
              (0.996179, 0.0, -0.0873386, 0.0), f"{p}_hip_roll_joint", X,
              Inertial(1.52, _side((0.029812, -0.001045, -0.087934), s),
                       _pick((0.977808, -1.97119e-05, 0.205576, -0.0403793),
                             (0.977808, 1.97119e-05, 0.205576, 0.0403793), s),
                       (0.00254986, 0.00241169, 0.00148755)),
              collision=((f"{p}_hip_collision", _cap(0.06, (0.02, 0.0, 0.0), (0.02, 0.0, -0.08))),)),
        _Link(f"{p}_hip_yaw_link", f"{p}_hip_roll_link", (0.025001, 0.0, -0.12412), None, f"{p}_hip_yaw_joint", Z,
              Inertial(1.702, _side((-0.057709, -0.010981, -0.15078), s),
                       _pick((0.600598, 0.15832, 0.223482, 0.751181),
                             (0.751181, 0.223482, 0.15832, 0.600598), s),
                       (0.00776166, 0.00717575, 0.00160139)),
              collision=((f"{p}_thigh_collision", _cap(0.055, (0.0, 0.0, -0.03), (-0.06, 0.0, -0.17))),)),
        _Link(f"{p}_knee_link", f"{p}_hip_yaw_link", (-0.078273, s * 0.0021489, -0.17734),
              (0.996179, 0.0, 0.0873386, 0.0), f"{p}_knee_joint", Y,
              Inertial(1.932, _side((0.005457, 0.003964, -0.12074), s),
                       _pick((0.923418, -0.0327699, 0.0158246, 0.382067),
                             (0.923439, 0.0345276, 0.0116333, -0.382012), s),
                       knee_inertia),
              collision=((f"{p}_shin_collision", _cap(0.045, (0.01, 0.0, 0.0), (0.01, 0.0, -0.15))),
                         (f"{p}_linkage_brace_collision", _cap(0.03, (0.01, 0.0, -0.2), (0.01, 0.0, -0.28))))),
        _Link(f"{p}_ankle_pitch_link", f"{p}_knee_link", (0.0, s * -9.4445e-05, -0.30001), None,
              f"{p}_ankle_pitch_joint", Y,
              Inertial(0.074, (-0.007269, 0.0, 0.011137), _pick((0.603053, 0.369225, 0.369225, 0.603053), None, s),
                       (1.89e-05, 1.40805e-05, 6.9195e-06)),
              visual=((Shape(G.mjGEOM_CYLINDER, (0.02, 0.02), (0.0, 0.0, 0.0), (0.707107, 0.707107, 0.0, 0.0)),
                       _DARK),)),
        _Link(f"{p}_ankle_roll_link", f"{p}_ankle_pitch_link", (0.0, 0.0, -0.017558), None,
              f"{p}_ankle_roll_joint", X,
              Inertial(0.608, (0.026505, 0.0, -0.016425),
                       _pick((-0.000481092, 0.728482, -0.000618967, 0.685065),
                             (0.000481092, 0.728482, 0.000618967, 0.685065), s),
                       (0.00167218, 0.0016161, 0.000217621)),
              collision=((f"{p}_foot_box", Shape(G.mjGEOM_BOX, FOOT_BOX_HALF, FOOT_BOX_POS)),
                         (f"{p}_foot_upper", Shape(G.mjGEOM_BOX, FOOT_UPPER_HALF, FOOT_UPPER_POS))),
              sites=((f"{p}_foot", (FOOT_BOX_POS[0], 0.0, -SOLE_DEPTH)),)),
    ]


def _trunk() -> list[_Link]:
    Y, Z, X = (0.0, 1.0, 0.0), (0.0, 0.0, 1.0), (1.0, 0.0, 0.0)
    return [
        _Link("waist_yaw_link", ROOT_BODY, (0.0, 0.0, 0.0), None, "waist_yaw_joint", Z,
              Inertial(0.214, (0.003494, 0.000233, 0.018034), (0.289697, 0.591001, -0.337795, 0.672821),
                       (0.000163531, 0.000107714, 0.000102205)),
              visual=((Shape(G.mjGEOM_CYLINDER, (0.05, 0.02), (0.0, 0.0, 0.02)), _DARK),)),
        _Link("waist_roll_link", "waist_yaw_link", (-0.0039635, 0.0, 0.044), None, "waist_roll_joint", X,
              Inertial(0.086, (0.0, 2.3e-05, 0.0), (0.5, 0.5, -0.5, 0.5), (8.245e-06, 7.079e-06, 6.339e-06))),
        _Link(TORSO_BODY, "waist_roll_link", (0.0, 0.0, 0.0), None, "waist_pitch_joint", Y,
              Inertial(7.818, (0.00203158, 0.000339683, 0.184568), (0.999803, -6.03319e-05, 0.0198256, 0.00131986),
                       (0.121847, 0.109825, 0.0273735)),
              collision=(("torso_collision", _cap(0.09, (0.01, 0.0, 0.08), (0.01, 0.0, 0.2))),
                         ("head_collision", Shape(G.mjGEOM_SPHERE, (0.06,), (0.0, 0.0, 0.43)))),
              visual=((Shape(G.mjGEOM_BOX, (0.07, 0.12, 0.1), (0.0, 0.0, 0.2)), _SILVER),
                      (Shape(G.mjGEOM_CYLINDER, (0.03, 0.02), (0.0, 0.0, 0.35)), _DARK),
                      (Shape(G.mjGEOM_BOX, (0.012, 0.045, 0.02), (0.05, 0.0, 0.435)), _VISOR)),
              sites=(("imu_in_torso", (-0.03959, -0.00224, 0.14792)),)),
    ]


def _arm(side: str) -> list[_Link]:
    s = 1.0 if side == "left" else -1.0
    p = side
    X, Y, Z = (1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0)
    return [
        _Link(f"{p}_shoulder_pitch_link", TORSO_BODY, (0.0039563, 0.10022 if s > 0 else -0.10021, 0.24778),
              _pick((0.990264, 0.139201, 1.38722e-05, -9.86868e-05), None, s), f"{p}_shoulder_pitch_joint", Y,
              Inertial(0.718, _side((0.0, 0.035892, -0.011628), s),
                       _pick((0.654152, 0.0130458, -0.326267, 0.68225), (0.68225, -0.326267, 0.0130458, 0.654152), s),
                       (0.000465864, 0.000432842, 0.000406394)),
              visual=((Shape(G.mjGEOM_CYLINDER, (0.03, 0.025), (0.0, s * 0.04, -0.01), (0.707107, 0.0, 0.707107, 0.0)),
                       _DARK),)),
        _Link(f"{p}_shoulder_roll_link", f"{p}_shoulder_pitch_link", (0.0, s * 0.038, -0.013831),
              (0.990268, -s * 0.139172, 0.0, 0.0), f"{p}_shoulder_roll_joint", X,
              Inertial(0.643, _side((-0.000227, 0.00727, -0.063243), s),
                       _pick((0.701256, -0.0196223, -0.00710317, 0.712604),
                             (0.712604, -0.00710317, -0.0196223, 0.701256), s),
                       (0.000691311, 0.000618011, 0.000388977)),
              visual=((Shape(G.mjGEOM_CYLINDER, (0.03, 0.015), (-0.004, s * 0.006, -0.053)), _SILVER),)),
        _Link(f"{p}_shoulder_yaw_link", f"{p}_shoulder_roll_link", (0.0, s * 0.00624, -0.1032), None,
              f"{p}_shoulder_yaw_joint", Z,
              Inertial(0.734, _side((0.010773, -0.002949, -0.072009), s),
                       _pick((0.716879, -0.0964829, -0.0679942, 0.687134),
                             (0.687134, -0.0679942, -0.0964829, 0.716879), s),
                       (0.00106187, 0.00103217, 0.000400661)),
              collision=((f"{p}_shoulder_yaw_collision", _cap(0.035, (0.0, 0.0, -0.08), (0.0, 0.0, 0.05))),)),
        _Link(f"{p}_elbow_link", f"{p}_shoulder_yaw_link", (0.015783, 0.0, -0.080518), None, f"{p}_elbow_joint", Y,
              Inertial(0.6, _side((0.064956, 0.004454, -0.010062), s),
                       _pick((0.541765, 0.636132, 0.388821, 0.388129), (0.388129, 0.388821, 0.636132, 0.541765), s),
                       (0.000443035, 0.000421612, 0.000259353)),
              collision=((f"{p}_elbow_yaw_collision", _cap(0.035, (-0.01, 0.0, -0.01), (0.08, 0.0, -0.01))),)),
        _Link(f"{p}_wrist_roll_link", f"{p}_elbow_link", (0.1, s * 0.00188791, -0.01), None, f"{p}_wrist_roll_joint", X,
              Inertial(0.085445, _side((0.0171394, 0.000537591, 4.8864e-07), s),
                       _pick((0.575338, 0.411667, -0.574906, 0.411094), (0.411667, 0.575338, -0.411094, 0.574906), s),
                       (5.48211e-05, 4.96646e-05, 3.57798e-05))),
        _Link(f"{p}_wrist_pitch_link", f"{p}_wrist_roll_link", (0.038, 0.0, 0.0), None, f"{p}_wrist_pitch_joint", Y,
              Inertial(0.48405, _side((0.0229999, -0.00111685, -0.00111658), s),
                       _pick((0.249998, 0.661363, 0.293036, 0.643608), (0.643608, 0.293036, 0.661363, 0.249998), s),
                       (0.000430353, 0.000429873, 0.000164648)),
              collision=((f"{p}_wrist_collision", _cap(0.035, (-0.01, 0.0, 0.0), (0.06, 0.0, 0.0))),)),
        _Link(f"{p}_wrist_yaw_link", f"{p}_wrist_pitch_link", (0.046, 0.0, 0.0), None, f"{p}_wrist_yaw_joint", Z,
              Inertial(0.254576, _side((0.0708244, 0.000191745, 0.00161742), s),
                       _pick((0.510571, 0.526295, 0.468078, 0.493188), (0.493188, 0.468078, 0.526295, 0.510571), s),
                       (0.000646113, 0.000559993, 0.000147566)),
              collision=((f"{p}_hand_collision", _cap(0.035, (0.07, 0.0, 0.0), (0.15, -s * 0.02, 0.0))),),
              sites=((f"{p}_palm", (0.08, 0.0, 0.0)),)),
    ]


_PELVIS_INERTIAL = Inertial(3.813, (0.0, 0.0, -0.07605), (1.0, 0.0, -0.000399148, 0.0),
                            (0.010549, 0.0093089, 0.0079184))
_PELVIS_COLLISION = Shape(G.mjGEOM_SPHERE, (0.07,), (0.0, 0.0, -0.08))
# Children are listed after their parents, in qpos order.
_LINKS: tuple[_Link, ...] = (*_leg("left"), *_leg("right"), *_trunk(), *_arm("left"), *_arm("right"))
if tuple(link.joint for link in _LINKS) != JOINTS:
    raise RuntimeError("g1 link table out of JOINTS order")

#: All body names, root first.
BODIES: tuple[str, ...] = (ROOT_BODY, *(link.name for link in _LINKS))


def _visual_rgba(link_name: str) -> tuple[float, float, float, float]:
    if "ankle_roll" in link_name:
        return _BLACK
    if any(k in link_name for k in ("hip_roll", "knee", "shoulder_yaw", "wrist", "torso")):
        return _SILVER
    return _DARK


def build(spec: mujoco.MjSpec | None = None, *, params: RobotParams = DEFAULT_PARAMS,
          pos: Sequence[float] = (0.0, 0.0, STAND_HEIGHT), yaw: float = 0.0) -> mujoco.MjSpec:
    """Add the G1 to ``spec.worldbody`` and return the spec.

    The pelvis gets a free joint :data:`FREE_JOINT` and is placed at ``pos`` turned by ``yaw`` about z
    (this is also the free joint's qpos0). ``params`` scales the torque limits, every mass and inertia,
    and the soles' sliding friction. With ``spec=None`` a new spec with a ground plane, 2 ms timestep
    and implicitfast integrator is made, so the robot can be simulated alone.
    """
    ms = params.mass_scale
    spec, root = common.floating_root(spec, ROOT_BODY, FREE_JOINT, pos, yaw, _PELVIS_INERTIAL, ms)
    common.add_shape(root, _PELVIS_COLLISION, name="pelvis_collision", collide=True, rgba=_COLLISION_RGBA)
    common.add_shape(root, Shape(G.mjGEOM_CAPSULE, (0.055,), fromto=(0.0, -0.075, -0.075, 0.0, 0.075, -0.075)),
                     collide=False, rgba=_DARK)
    root.add_site(name="imu_in_pelvis", pos=[0.04525, 0.0, -0.08339], size=[0.01, 0.0, 0.0])

    bodies = {ROOT_BODY: root}
    for i, link in enumerate(_LINKS):
        body = common.add_body(bodies[link.parent], link.name, link.pos, link.quat, link.inertial, ms)
        bodies[link.name] = body
        common.add_hinge(spec, body, link.joint, link.axis, JOINT_RANGES[i], armature=ARMATURE[i],
                         frictionloss=FRICTIONLOSS, damping=DAMPING)
        for name, shape in link.collision:
            is_foot = name in FOOT_GEOMS
            common.add_shape(body, shape, name=name, collide=True, rgba=_COLLISION_RGBA,
                             friction=FOOT_FRICTION * params.foot_friction_scale if is_foot else 1.0,
                             priority=1 if is_foot else 0, condim=3)
            common.add_shape(body, shape, collide=False, rgba=_visual_rgba(link.name))
        for shape, rgba in link.visual:
            common.add_shape(body, shape, collide=False, rgba=rgba)
        for name, site_pos in link.sites:
            body.add_site(name=name, pos=list(site_pos), size=[0.01, 0.0, 0.0])

    for i, joint in enumerate(JOINTS):
        common.add_motor(spec, ACTUATORS[i], joint, kp=KP[i], kd=KD[i],
                         peak_torque=TORQUE_LIMITS[i] * params.torque_scale, no_load_speed=VELOCITY_LIMITS[i],
                         voltage=BUS_VOLTAGE)
    return spec


def stand_qpos(pos: Sequence[float] = (0.0, 0.0, STAND_HEIGHT), yaw: float = 0.0) -> np.ndarray:
    """The robot's 36 qpos entries standing: free joint at ``pos`` turned by ``yaw``, then :data:`STAND_QPOS`."""
    return np.concatenate([common.free_joint_qpos(pos, yaw), np.asarray(STAND_QPOS)])
