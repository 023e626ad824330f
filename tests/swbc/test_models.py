"""Tests of the code-built robot models (swbc.robots.g1, swbc.robots.go2) and the swbc.models CLI."""

from __future__ import annotations

import json
import math
from types import ModuleType

import mujoco
import numpy as np
import pytest

from configs.schema import RobotParams
from swbc import models
from swbc.robots import common, g1, go2

ROBOTS = [g1, go2]
IDS = ["g1", "go2"]
# (nq, nv, nu, facts' total mass in kg)
EXPECTED = {"g1": (36, 35, 29, 33.341), "go2": (19, 18, 12, 15.206)}


def _compile(robot: ModuleType, params: RobotParams = common.DEFAULT_PARAMS) -> mujoco.MjModel:
    return robot.build(params=params).compile()


def _joint_ids(model: mujoco.MjModel, robot: ModuleType) -> list[int]:
    return [model.joint(name).id for name in robot.JOINTS]


@pytest.mark.parametrize("robot", ROBOTS, ids=IDS)
def test_dof_counts_and_mass(robot: ModuleType) -> None:
    model = _compile(robot)
    nq, nv, nu, mass = EXPECTED[robot.NAME]
    assert (model.nq, model.nv, model.nactuator) == (nq, nv, nu)
    assert model.body_mass.sum() == pytest.approx(mass, rel=0.02)
    assert model.body_mass.sum() == pytest.approx(robot.TOTAL_MASS, rel=1e-3)


@pytest.mark.parametrize("robot", ROBOTS, ids=IDS)
def test_joint_order_ranges_limits_and_gains(robot: ModuleType) -> None:
    model = _compile(robot)
    jids = _joint_ids(model, robot)
    # qpos order = JOINTS order, after the 7 free-joint entries
    assert [model.jnt_qposadr[j] for j in jids] == list(range(7, 7 + len(robot.JOINTS)))
    assert model.joint(0).name == robot.FREE_JOINT and model.jnt_type[0] == mujoco.mjtJoint.mjJNT_FREE
    assert model.body(1).name == robot.ROOT_BODY
    np.testing.assert_allclose(model.jnt_range[jids], np.array(robot.JOINT_RANGES))
    np.testing.assert_allclose(model.dof_armature[model.jnt_dofadr[jids]], robot.ARMATURE)
    np.testing.assert_allclose(model.dof_frictionloss[model.jnt_dofadr[jids]], robot.FRICTIONLOSS)
    assert [model.actuator(i).name for i in range(model.nactuator)] == list(robot.ACTUATORS)
    assert list(model.actuator_trnid[:, 0]) == jids
    # three inputs per motor (pos, vel, ff), laid out actuator by actuator
    assert list(model.actuator_ctrlnum) == [3] * len(robot.JOINTS)
    assert list(model.actuator_ctrladr) == list(range(0, 3 * len(robot.JOINTS), 3))
    limits = np.array(robot.TORQUE_LIMITS)
    np.testing.assert_allclose(model.actuator_forcerange, np.stack([-limits, limits], axis=1))
    speeds = [models.no_load_speed(model, i) for i in range(model.nactuator)]
    np.testing.assert_allclose(speeds, robot.VELOCITY_LIMITS)
    for table in (robot.TORQUE_LIMITS, robot.VELOCITY_LIMITS, robot.ARMATURE, robot.KP, robot.KD,
                  robot.STAND_QPOS, robot.JOINT_RANGES):
        assert len(table) == len(robot.JOINTS)
    for (lo, hi), q in zip(robot.JOINT_RANGES, robot.STAND_QPOS, strict=True):
        assert lo < q < hi


def test_g1_facts_spot_checks() -> None:
    i = g1.JOINTS.index
    assert g1.TORQUE_LIMITS[i("left_knee_joint")] == 139.0
    assert g1.TORQUE_LIMITS[i("waist_yaw_joint")] == 88.0
    assert g1.TORQUE_LIMITS[i("right_wrist_yaw_joint")] == 5.0
    assert g1.VELOCITY_LIMITS[i("left_ankle_pitch_joint")] == 37.0
    assert g1.VELOCITY_LIMITS[i("right_hip_roll_joint")] == 20.0
    assert g1.JOINT_RANGES[i("left_hip_roll_joint")] == (-0.5236, 2.9671)
    assert g1.JOINT_RANGES[i("right_hip_roll_joint")] == (-2.9671, 0.5236)
    assert g1.JOINT_RANGES[i("right_shoulder_roll_joint")] == (-2.2515, 1.5882)
    assert g1.ARMATURE[i("left_knee_joint")] == pytest.approx(0.025101925)
    model = _compile(g1)
    leg = [b for b in range(model.nbody) if model.body(b).name.startswith("left_")
           and "shoulder" not in model.body(b).name and "elbow" not in model.body(b).name
           and "wrist" not in model.body(b).name]
    assert model.body_mass[leg].sum() == pytest.approx(7.186, abs=1e-3)


def test_g1_right_side_mirrors_left() -> None:
    """Right-side inertias are the left ones reflected through the xz-plane (knee within 1 %, per facts)."""
    model = _compile(g1)
    reflect = np.diag([1.0, -1.0, 1.0])

    def inertia(b: int) -> np.ndarray:
        rot = np.zeros(9)
        mujoco.mju_quat2Mat(rot, model.body_iquat[b])
        rot = rot.reshape(3, 3)
        return rot @ np.diag(model.body_inertia[b]) @ rot.T

    for b in range(model.nbody):
        name = model.body(b).name
        if not name.startswith("left_"):
            continue
        r = model.body(name.replace("left_", "right_", 1)).id
        np.testing.assert_allclose(reflect @ inertia(b) @ reflect, inertia(r), atol=0.01 * np.abs(inertia(b)).max())
        np.testing.assert_allclose(reflect @ model.body_ipos[b], model.body_ipos[r], atol=1e-9)
        np.testing.assert_allclose(reflect @ model.body_pos[b], model.body_pos[r], atol=2e-5)
        assert model.body_mass[b] == model.body_mass[r]


def test_go2_orders() -> None:
    assert go2.JOINTS[:3] == ("FL_hip_joint", "FL_thigh_joint", "FL_calf_joint")
    assert go2.ACTUATORS[3:6] == ("FR_hip", "FR_thigh", "FR_calf")
    assert go2.HW_MOTOR_ORDER[:3] == ("FR_hip", "FR_thigh", "FR_calf")
    assert go2.HW_MOTOR_ORDER[9:] == ("RL_hip", "RL_thigh", "RL_calf")
    assert [go2.ACTUATORS[k] for k in go2.HW_MOTOR_INDEX] == list(go2.HW_MOTOR_ORDER)
    assert go2.TORQUE_LIMITS[:3] == (23.7, 23.7, 35.55)
    assert go2.JOINT_RANGES[7] == (-0.5236, 4.5379)   # RL thigh (rear range)


@pytest.mark.parametrize("robot", ROBOTS, ids=IDS)
def test_params_scale_torque_mass_inertia_and_foot_friction(robot: ModuleType) -> None:
    base = _compile(robot)
    scaled = _compile(robot, RobotParams(torque_scale=0.5, mass_scale=1.2, foot_friction_scale=0.7))
    np.testing.assert_allclose(scaled.actuator_forcerange, 0.5 * base.actuator_forcerange)
    # a stronger or weaker motor of the same speed: the no-load speed does not move
    np.testing.assert_allclose([models.no_load_speed(scaled, i) for i in range(scaled.nactuator)],
                               robot.VELOCITY_LIMITS)
    np.testing.assert_allclose(scaled.body_mass, 1.2 * base.body_mass)
    np.testing.assert_allclose(scaled.body_inertia, 1.2 * base.body_inertia)
    feet = [base.geom(name).id for name in robot.FOOT_GEOMS]
    np.testing.assert_allclose(scaled.geom_friction[feet, 0], 0.7 * base.geom_friction[feet, 0])
    np.testing.assert_allclose(base.geom_friction[feet, 0], robot.FOOT_FRICTION)
    others = [g for g in range(base.ngeom) if g not in feet]
    np.testing.assert_allclose(scaled.geom_friction[others], base.geom_friction[others])
    # the feet win the friction mix against the ground
    assert (base.geom_priority[feet] > base.geom_priority[base.geom(common.GROUND_NAME).id]).all()


@pytest.mark.parametrize("robot", ROBOTS, ids=IDS)
def test_collision_filtering_and_primitive_geoms(robot: ModuleType) -> None:
    model = _compile(robot)
    ground = model.geom(common.GROUND_NAME).id
    assert (model.geom_contype[ground], model.geom_conaffinity[ground]) == (1, 3)
    assert model.opt.timestep == 0.002 and model.opt.integrator == mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    primitives = {mujoco.mjtGeom.mjGEOM_SPHERE, mujoco.mjtGeom.mjGEOM_CAPSULE, mujoco.mjtGeom.mjGEOM_BOX,
                  mujoco.mjtGeom.mjGEOM_CYLINDER}
    n_collision = 0
    for g in range(model.ngeom):
        if g == ground:
            continue
        assert int(model.geom_type[g]) in {int(p) for p in primitives}
        pair = (model.geom_contype[g], model.geom_conaffinity[g])
        if pair == (0, 0):
            assert model.geom_group[g] == common.VISUAL_GROUP
        else:
            assert pair == (common.ROBOT_CONTYPE, common.ROBOT_CONAFFINITY)
            assert model.geom_group[g] == common.COLLISION_GROUP and model.geom(g).name
            n_collision += 1
    assert n_collision >= 12
    for name in robot.FOOT_GEOMS:
        assert model.geom_condim[model.geom(name).id] == 3
    for name in robot.FOOT_SITES:
        model.site(name)


def test_both_robots_in_one_spec_have_unique_names() -> None:
    spec = g1.build()
    go2.build(spec, pos=(7.0, 0.5, go2.STAND_HEIGHT), yaw=math.pi)
    model = spec.compile()
    assert (model.nq, model.nv, model.nactuator) == (36 + 19, 35 + 18, 29 + 12)
    for obj, count in ((mujoco.mjtObj.mjOBJ_BODY, model.nbody), (mujoco.mjtObj.mjOBJ_JOINT, model.njnt),
                       (mujoco.mjtObj.mjOBJ_ACTUATOR, model.nactuator), (mujoco.mjtObj.mjOBJ_SITE, model.nsite),
                       (mujoco.mjtObj.mjOBJ_GEOM, model.ngeom)):
        names = [mujoco.mj_id2name(model, obj, i) for i in range(count)]
        named = [n for n in names if n]
        assert len(named) == len(set(named)), f"duplicate names among {obj}"
    g1_names = {model.body(i).name for i in range(model.nbody)}
    assert set(g1.BODIES) <= g1_names and set(go2.BODIES) <= g1_names
    # the robots never collide with each other: robot geoms only touch contype-1 geoms (ground, ball)
    robot = model.geom_contype == common.ROBOT_CONTYPE
    assert not (model.geom_contype[robot][:, None] & model.geom_conaffinity[robot][None, :]).any()
    # stand_qpos placed into the joint scene
    data = mujoco.MjData(model)
    data.qpos[:36] = g1.stand_qpos()
    data.qpos[36:] = go2.stand_qpos((7.0, 0.5, go2.STAND_HEIGHT), math.pi)
    mujoco.mj_kinematics(model, data)
    np.testing.assert_allclose(data.xpos[model.body(go2.ROOT_BODY).id], (7.0, 0.5, go2.STAND_HEIGHT), atol=1e-9)
    x_axis = data.xmat[model.body(go2.ROOT_BODY).id].reshape(3, 3)[:, 0]
    np.testing.assert_allclose(x_axis, (-1.0, 0.0, 0.0), atol=1e-9)


def test_degree_compiler_spec_still_gets_radian_ranges() -> None:
    spec = mujoco.MjSpec()          # MJCF default: angles in degrees
    assert spec.compiler.degree
    model = go2.build(spec).compile()
    np.testing.assert_allclose(model.jnt_range[_joint_ids(model, go2)], np.array(go2.JOINT_RANGES))


def _lowest_sole_z(model: mujoco.MjModel, data: mujoco.MjData, feet: tuple[str, ...]) -> float:
    lowest = math.inf
    for name in feet:
        g = model.geom(name).id
        size, rot, centre = model.geom_size[g], data.geom_xmat[g].reshape(3, 3), data.geom_xpos[g]
        if model.geom_type[g] == mujoco.mjtGeom.mjGEOM_SPHERE:
            lowest = min(lowest, centre[2] - size[0])
        else:
            corners = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]) * size
            lowest = min(lowest, float((centre + corners @ rot.T)[:, 2].min()))
    return lowest


@pytest.mark.parametrize("robot", ROBOTS, ids=IDS)
def test_stand_height_puts_soles_on_the_ground(robot: ModuleType) -> None:
    model = _compile(robot)
    data = mujoco.MjData(model)
    data.qpos[:] = robot.stand_qpos()
    mujoco.mj_kinematics(model, data)
    for name in robot.FOOT_GEOMS:   # every foot touches the ground, none sinks into it
        assert abs(_lowest_sole_z(model, data, (name,))) < 1e-4


@pytest.mark.parametrize("robot", ROBOTS, ids=IDS)
def test_stands_for_5s(robot: ModuleType) -> None:
    """The Go2 stands on its motors' PD holding the stand pose; the G1 (whose PD is soft, the whole-body
    QP does its balancing) stands with its standing skill. Both stay level, in place and settle."""
    from swbc.scene import robot_handle
    from swbc.standing import StandingSWBC

    model = _compile(robot)
    data = mujoco.MjData(model)
    data.qpos[:] = robot.stand_qpos((0.3, -0.2, robot.STAND_HEIGHT), 0.4)
    data.ctrl[0::3] = robot.STAND_QPOS
    mujoco.mj_forward(model, data)
    skill = None
    if robot is g1:
        skill = StandingSWBC(robot_handle(model, g1), control_hz=50.0)
        skill.reset(model, data, np.random.default_rng(0))
    upper = model.body(g1.TORSO_BODY if robot is g1 else go2.ROOT_BODY).id
    heights, uprights = [], []
    for i in range(2500):                                   # 5 s at 2 ms, the skill at 50 Hz
        if skill is not None and i % 10 == 0:
            mujoco.mj_forward(model, data)
            skill.act(model, data)
        mujoco.mj_step(model, data)
        heights.append(data.qpos[2])
        uprights.append(data.xmat[upper][8])                # z-component of the body's z axis
    heights = np.array(heights)
    assert np.all(np.abs(heights - robot.STAND_HEIGHT) < 0.03)
    assert min(uprights) > math.cos(math.radians(5.0))
    assert np.linalg.norm(data.qpos[:2] - (0.3, -0.2)) < 0.03
    assert np.abs(heights[-500:] - heights[-1]).max() < 2e-3    # settled, not rocking
    np.testing.assert_allclose(data.qpos[7:], robot.STAND_QPOS, atol=0.1)
    assert np.abs(data.qvel).max() < 0.05


def _spin_up(robot: ModuleType, params: RobotParams, joint: int, steps: int) -> tuple[np.ndarray, np.ndarray]:
    """Float the robot in zero gravity, hold every other joint with its motor's PD, and drive one joint
    with a feed-forward torque far above its motor's peak from rest at one end of its range; return
    (joint speed, delivered torque) after every step, until ``steps`` or until the joint nears the other
    end of its range."""
    model = _compile(robot, params)
    model.opt.gravity[:] = 0.0
    data = mujoco.MjData(model)
    data.qpos[:] = robot.stand_qpos()
    rng = model.jnt_range[_joint_ids(model, robot)[joint]]
    data.qpos[7 + joint] = rng[0] + 0.02
    dof, adr = 6 + joint, int(model.actuator_ctrladr[joint])
    data.ctrl[:] = 0.0
    data.ctrl[0::3] = data.qpos[7:7 + len(robot.JOINTS)]
    speeds, torques = [], []
    for _ in range(steps):
        data.ctrl[adr:adr + 2] = data.qpos[7 + joint], data.qvel[dof]   # this joint's PD asks for nothing
        data.ctrl[adr + 2] = 10.0 * robot.TORQUE_LIMITS[joint] * params.torque_scale
        mujoco.mj_step(model, data)
        speeds.append(data.qvel[dof])
        torques.append(data.actuator_force[joint])
        if data.qpos[7 + joint] > rng[1] - 0.3:
            break
    return np.array(speeds), np.array(torques)


@pytest.mark.parametrize("robot,joint", [(g1, g1.JOINTS.index("right_knee_joint")),
                                         (g1, g1.JOINTS.index("left_hip_pitch_joint")),
                                         (go2, go2.JOINTS.index("FL_calf_joint"))], ids=["g1-knee", "g1-hip", "go2-calf"])
def test_motor_torque_falls_with_speed_along_the_envelope(robot: ModuleType, joint: int) -> None:
    """A motor driving its joint delivers at most τ_peak (1 − ω/ω_0): at rest the peak, less and less as
    the joint speeds up, and it never drives the joint past its no-load speed (the facts' speed limit)."""
    peak, w0 = robot.TORQUE_LIMITS[joint], robot.VELOCITY_LIMITS[joint]
    speeds, torques = _spin_up(robot, RobotParams(), joint, 150)
    assert torques[0] == pytest.approx(peak, rel=0.02)
    assert np.all(torques <= peak + 1e-9)
    # on the line: the torque at each step matches the envelope at the speed the step started from
    envelope = peak * (1.0 - np.r_[0.0, speeds[:-1]] / w0)
    moving = speeds[:-1] > 0.2 * w0
    np.testing.assert_allclose(torques[1:][moving[:]], np.minimum(peak, envelope[1:][moving]), rtol=0.05, atol=0.5)
    assert speeds.max() <= w0 * (1.0 + 1e-6)
    assert torques[-1] < 0.6 * peak and speeds[-1] > 0.4 * w0


def test_torque_scale_scales_the_envelope_not_the_speed() -> None:
    joint = g1.JOINTS.index("right_knee_joint")
    _, weak = _spin_up(g1, RobotParams(torque_scale=0.5), joint, 3)
    _, strong = _spin_up(g1, RobotParams(torque_scale=1.5), joint, 3)
    assert weak[0] == pytest.approx(0.5 * g1.TORQUE_LIMITS[joint], rel=0.02)
    assert strong[0] == pytest.approx(1.5 * g1.TORQUE_LIMITS[joint], rel=0.02)


@pytest.mark.parametrize("robot", ROBOTS, ids=IDS)
def test_stand_qpos_free_joint(robot: ModuleType) -> None:
    q = robot.stand_qpos((1.0, 2.0, 3.0), math.pi / 2)
    assert q.shape == (7 + len(robot.JOINTS),)
    np.testing.assert_allclose(q[:7], (1.0, 2.0, 3.0, math.cos(math.pi / 4), 0.0, 0.0, math.sin(math.pi / 4)))
    np.testing.assert_allclose(q[7:], robot.STAND_QPOS)
    with pytest.raises(ValueError):
        robot.stand_qpos((1.0, 2.0), 0.0)


def test_cli_json(capsys: pytest.CaptureFixture[str]) -> None:
    assert models.main(["--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert set(info) == {"g1", "go2"}
    for name, robot in (("g1", g1), ("go2", go2)):
        nq, nv, nu, mass = EXPECTED[name]
        entry = info[name]
        assert (entry["nq"], entry["nv"], entry["nu"]) == (nq, nv, nu)
        assert entry["mass"] == pytest.approx(mass, rel=0.02)
        assert entry["joints"] == list(robot.JOINTS)
        assert [a["name"] for a in entry["actuators"]] == list(robot.ACTUATORS)
        assert [a["joint"] for a in entry["actuators"]] == list(robot.JOINTS)
        assert [a["torque_limit"] for a in entry["actuators"]] == pytest.approx(list(robot.TORQUE_LIMITS))


def test_cli_table(capsys: pytest.CaptureFixture[str]) -> None:
    assert models.main([]) == 0
    out = capsys.readouterr().out
    assert "g1: nq=36 nv=35 nu=29" in out and "go2: nq=19 nv=18 nu=12" in out and "FR_calf" in out


def test_cli_bad_argument_is_one_error_line_not_the_usage(usage_error) -> None:
    assert "--jsn" in usage_error(models.main, ["--jsn"], "python -m swbc.models")
