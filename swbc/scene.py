"""The penalty pitch: flat ground, a goal with posts and crossbar, the ball, the G1 shooter and the Go2 keeper.

Frame: x points from the ball spot to the goal, y is lateral (left positive when looking at the goal), z up.
The ball starts at the origin; the goal plane is x = ``pitch.goal_distance``.

Collision bits (MuJoCo: a pair collides if ``c1.contype & c2.conaffinity or c2.contype & c1.conaffinity``):
ground and goal frame contype 1 / conaffinity 7; robot geoms contype 2 / conaffinity 1 (so no robot
self-collision and no robot-robot contact); the ball contype 4 / conaffinity 3.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np

from configs.schema import EnvConfig, PitchConfig
from swbc.core import RobotHandle
from swbc.robots import g1, go2

GROUND_BITS = (1, 7)
BALL_BITS = (4, 3)


@dataclass(frozen=True)
class SceneInfo:
    """Ids of the scene's parts in the compiled model."""

    ball_body: int
    ball_geom: int
    ball_qpos: int          # first of 7 qpos entries of the ball's free joint
    ball_dof: int           # first of 6 dofs
    ground_geom: int
    goal_geoms: np.ndarray
    g1: RobotHandle
    go2: RobotHandle
    g1_start: tuple[float, float, float]     # x, y, yaw
    go2_start: tuple[float, float, float]


def _yaw_quat(yaw: float) -> list[float]:
    return [math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)]


def add_pitch(spec: mujoco.MjSpec, pitch: PitchConfig) -> None:
    """Ground, goal frame and ball, with the geometry of ``pitch``."""
    spec.option.timestep = 0.002
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    world = spec.worldbody
    tex = spec.add_texture(name="grass", type=mujoco.mjtTexture.mjTEXTURE_2D,
                           builtin=mujoco.mjtBuiltin.mjBUILTIN_CHECKER, width=256, height=256,
                           rgb1=[0.20, 0.45, 0.20], rgb2=[0.17, 0.40, 0.17])
    mat = spec.add_material(name="grass", texrepeat=[8, 8])
    mat.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = tex.name
    spec.visual.headlight.ambient = [0.35, 0.35, 0.35]
    spec.visual.headlight.diffuse = [0.55, 0.55, 0.55]
    for x in (0.0, pitch.goal_distance):
        world.add_light(pos=[x, 0.0, 8.0], dir=[0.0, 0.0, -1.0], diffuse=[0.6, 0.6, 0.6],
                        castshadow=False)
    ground = world.add_geom(name="ground", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[0, 0, 0.05],
                            material="grass", friction=[1.0, 0.005, 0.0001])
    ground.contype, ground.conaffinity = GROUND_BITS

    # Goal frame: two posts and a crossbar whose inner faces bound the mouth.
    gx, half, h, r = pitch.goal_distance, pitch.goal_width / 2, pitch.goal_height, pitch.post_radius
    white = [0.95, 0.95, 0.95, 1.0]
    for side, name in ((1, "post_left"), (-1, "post_right")):
        y = side * (half + r)
        g = world.add_geom(name=name, type=mujoco.mjtGeom.mjGEOM_CAPSULE, size=[r, 0, 0],
                           fromto=[gx + r, y, 0.0, gx + r, y, h + r], rgba=white)
        g.contype, g.conaffinity = GROUND_BITS
    bar = world.add_geom(name="crossbar", type=mujoco.mjtGeom.mjGEOM_CAPSULE, size=[r, 0, 0],
                         fromto=[gx + r, half + r, h + r, gx + r, -(half + r), h + r], rgba=white)
    bar.contype, bar.conaffinity = GROUND_BITS
    # Aim regions drawn on the goal plane (visual only).
    for k, c in enumerate(pitch.region_centers):
        world.add_geom(name=f"region_{k}", type=mujoco.mjtGeom.mjGEOM_BOX,
                       size=[0.005, pitch.region_half_width, h / 2], pos=[gx + 0.3, c, h / 2],
                       rgba=[0.9, 0.3 + 0.4 * (k % 2), 0.2, 0.25], contype=0, conaffinity=0, group=2)

    ball = world.add_body(name="ball", pos=[0.0, 0.0, pitch.ball_radius])
    ball.add_freejoint(name="ball_free")
    m, rad = pitch.ball_mass, pitch.ball_radius
    ball.mass = m
    ball.inertia = [2.0 / 3.0 * m * rad * rad] * 3      # thin spherical shell
    ball.ipos = [0.0, 0.0, 0.0]                          # centre of mass at the centre
    ball.iquat = [1.0, 0.0, 0.0, 0.0]
    ball.explicitinertial = True
    bg = ball.add_geom(name="ball", type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[rad, 0, 0],
                       rgba=[0.95, 0.95, 0.95, 1.0], condim=6,
                       friction=[pitch.ball_sliding_friction, 0.005, pitch.ball_rolling_friction])
    bg.contype, bg.conaffinity = BALL_BITS
    bg.mass = m


def shooter_start(pitch: PitchConfig, u_distance: float, u_bearing: float, u_heading: float
                  ) -> tuple[float, float, float]:
    """The shooter's start (x, y, yaw) for three uniform draws in [0, 1] (0.5, 0.5, 0.5: the nominal start):
    a distance in ``pitch.shooter_distance`` behind the ball at a bearing within ±``shooter_bearing``,
    shifted by ``shooter_lateral``, heading toward the goal within ±``shooter_heading``."""
    lo, hi = pitch.shooter_distance
    dist = lo + (hi - lo) * u_distance
    bearing = pitch.shooter_bearing * (2.0 * u_bearing - 1.0)
    heading = pitch.shooter_heading * (2.0 * u_heading - 1.0)
    return (-dist * math.cos(bearing), dist * math.sin(bearing) + pitch.shooter_lateral, heading)


def build_scene(cfg: EnvConfig) -> tuple[mujoco.MjModel, SceneInfo]:
    """Compile the whole scene for ``cfg`` and return the model with its :class:`SceneInfo`."""
    spec = mujoco.MjSpec()
    spec.modelname = "penalty"
    add_pitch(spec, cfg.pitch)
    spec.option.timestep = cfg.timing.physics_dt
    g1_start = shooter_start(cfg.pitch, 0.5, 0.5, 0.5)
    go2_start = (cfg.pitch.goal_distance - cfg.pitch.keeper_x_offset, 0.0, cfg.pitch.keeper_yaw)
    g1.build(spec, params=cfg.robots, pos=(g1_start[0], g1_start[1], g1.STAND_HEIGHT), yaw=g1_start[2])
    go2.build(spec, params=cfg.robots, pos=(go2_start[0], go2_start[1], go2.STAND_HEIGHT), yaw=go2_start[2])
    for name, root in (("ball_touch_g1", g1.ROOT_BODY), ("ball_touch_go2", go2.ROOT_BODY)):
        # "found" (1 if any contact between the ball and the robot's subtree): cheaper than scanning contacts.
        spec.add_sensor(name=name, type=mujoco.mjtSensor.mjSENS_CONTACT, objtype=mujoco.mjtObj.mjOBJ_GEOM,
                        objname="ball", reftype=mujoco.mjtObj.mjOBJ_XBODY, refname=root, intprm=[1, 0, 1])
    model = spec.compile()
    info = SceneInfo(
        ball_body=model.body("ball").id,
        ball_geom=model.geom("ball").id,
        ball_qpos=int(model.jnt_qposadr[model.joint("ball_free").id]),
        ball_dof=int(model.jnt_dofadr[model.joint("ball_free").id]),
        ground_geom=model.geom("ground").id,
        goal_geoms=np.array([model.geom(n).id for n in ("post_left", "post_right", "crossbar")]),
        g1=robot_handle(model, g1),
        go2=robot_handle(model, go2),
        g1_start=g1_start,
        go2_start=go2_start,
    )
    return model, info


def robot_handle(model: mujoco.MjModel, robot) -> RobotHandle:
    """Collect the addresses of ``robot`` (a module of :mod:`swbc.robots`) in ``model``."""
    root = model.body(robot.ROOT_BODY).id
    bodies = np.array([b for b in range(model.nbody) if _has_ancestor(model, b, root)])
    free = int(model.body_jntadr[root])
    joint_ids = np.array([model.joint(n).id for n in robot.JOINTS])
    act_ids = np.array([model.actuator(n).id for n in robot.ACTUATORS])
    qpos = [int(model.jnt_qposadr[free]) + i for i in range(7)] + [int(model.jnt_qposadr[j]) for j in joint_ids]
    dof = [int(model.jnt_dofadr[free]) + i for i in range(6)] + [int(model.jnt_dofadr[j]) for j in joint_ids]
    geoms = np.array([g for g in range(model.ngeom) if model.geom_bodyid[g] in set(bodies.tolist())])
    return RobotHandle(
        name=robot.NAME,
        root_body=root,
        qpos_adr=np.array(qpos),
        dof_adr=np.array(dof),
        actuator_ids=act_ids,
        joint_ids=joint_ids,
        body_ids=bodies,
        geom_ids=geoms,
        torque_limits=model.actuator_forcerange[act_ids, 1].copy(),
        velocity_limits=np.asarray(robot.VELOCITY_LIMITS, dtype=float),
        ctrl_adr=model.actuator_ctrladr[act_ids].astype(int),
        total_mass=float(model.body_subtreemass[root]),
    )


def _has_ancestor(model: mujoco.MjModel, body: int, root: int) -> bool:
    while body > 0:
        if body == root:
            return True
        body = int(model.body_parentid[body])
    return False


def place_robot(model: mujoco.MjModel, data: mujoco.MjData, handle: RobotHandle, robot,
                x: float, y: float, yaw: float, jitter: np.ndarray | None = None) -> None:
    """Put ``robot`` in its stand pose at (x, y, yaw), optionally with joint/pose jitter added."""
    q = robot.stand_qpos((x, y, robot.STAND_HEIGHT), yaw)
    if jitter is not None:
        q = q.copy()
        q[0:2] += jitter[0:2]
        q[7:] += jitter[2:]
        lo = model.jnt_range[handle.joint_ids, 0]
        hi = model.jnt_range[handle.joint_ids, 1]
        q[7:] = np.clip(q[7:], lo, hi)
    data.qpos[handle.qpos_adr] = q
    data.qvel[handle.dof_adr] = 0.0
    handle.write_command(data, q[7:])
