"""PolicySWBC: manifests, observation terms, standing with a zero network, snapshots, commands, factory."""

from __future__ import annotations

import hashlib
import json
import math
from pathlib import Path

import mujoco
import numpy as np
import pytest

from actors.env import PenaltyEnv
from configs.loader import load
from configs.schema import RunConfig
from swbc.core import CommandError, KeeperCommand, ShooterCommand
from swbc.hold import HoldSWBC
from swbc.policy import (
    DEMO_OBSERVATION,
    ManifestError,
    PolicySWBC,
    export_policy_manifest,
    load_manifest,
    main,
    mlp_forward,
    random_mlp,
    term_size,
)
from swbc.robots import ROBOTS, g1, go2
from swbc.scene import build_scene

ROLE = {"g1": "shooter", "go2": "keeper"}
SKILL_KEY = {"g1": "shooter", "go2": "keeper"}


def _obs_size(robot: str, terms, nj: int) -> int:
    return sum(term_size(t if isinstance(t, str) else t["name"], robot, nj) for t in terms)


def _write(out: Path, robot: str, *, zero: bool = False, seed: int = 0, hidden=(16,), control_hz: float = 50.0,
           terms=DEMO_OBSERVATION, joints=None, name: str = "policy", **kwargs) -> Path:
    nj = len(joints) if joints is not None else len(ROBOTS[robot].JOINTS)
    layers = random_mlp([_obs_size(robot, terms, nj), *hidden, nj], np.random.default_rng(seed),
                        weight_std=0.5, zero=zero)
    return export_policy_manifest(out, robot=robot, layers=layers, observation=terms, joints=joints,
                                  control_hz=control_hz, name=name, **kwargs)


def _env(*overrides: str) -> PenaltyEnv:
    return PenaltyEnv(load(RunConfig, overrides=list(overrides)).env)


def _policy_env(robot: str, manifest: Path, *extra: str) -> PenaltyEnv:
    other = "keeper" if robot == "g1" else "shooter"
    key = SKILL_KEY[robot]
    return _env(f"env.skills.{key}=policy", f"env.skills.{key}_policy={manifest}", f"env.skills.{other}=hold",
                *extra)


def _skill(env: PenaltyEnv, robot: str):
    return env.shooter if robot == "g1" else env.keeper


def _handle(env: PenaltyEnv, robot: str):
    return env.scene.g1 if robot == "g1" else env.scene.go2


# ----------------------------------------------------------------------------------------------- (1) zero net
@pytest.mark.parametrize("robot", ["go2"])     # the G1's soft PD cannot stand unbalanced (its hold is a QP stand)
def test_zero_network_holds_default_pose_like_hold(tmp_path, robot):
    manifest = _write(tmp_path, robot, zero=True)
    # No start jitter: the hold skill's targets are then exactly the stand pose, as are the zero network's.
    pol = _policy_env(robot, manifest, "env.skills.start_jitter=0.0")
    hold = _env("env.skills.shooter=hold", "env.skills.keeper=hold", "env.skills.start_jitter=0.0")
    assert isinstance(_skill(pol, robot), PolicySWBC)
    assert isinstance(_skill(hold, robot), HoldSWBC)
    pol.reset(seed=1)
    hold.reset(seed=1)
    h = _handle(pol, robot)
    stand = np.asarray(ROBOTS[robot].STAND_QPOS)
    for _ in range(10):                                   # 1 s at 10 Hz decisions
        pol.step({"initiator": 0, "responder": 0})
        hold.step({"initiator": 0, "responder": 0})
        assert np.array_equal(_skill(pol, robot).targets(), stand)
        assert np.array_equal(h.read_command(pol.data)[0], stand)
        assert np.array_equal(pol.data.qpos, hold.data.qpos)
    assert not pol.done and not np.any(_skill(pol, robot).get_state()["last_action"])

    # With the default start jitter it still stands for 1 s.
    jit = _policy_env(robot, manifest)
    jit.reset(seed=2)
    for _ in range(10):
        jit.step({"initiator": 0, "responder": 0})
    z = jit.data.qpos[h.qpos_adr[2]]
    up = jit.data.xmat[h.root_body].reshape(3, 3)[2, 2]
    assert z > ROBOTS[robot].STAND_HEIGHT - 0.06 and up > 0.98
    assert not jit.done


# ----------------------------------------------------------------------------------------------- (2) obs terms
ALL_TERMS = ({"name": "base_lin_vel", "scale": 2.0}, "base_ang_vel", "projected_gravity", "joint_pos_rel",
             "joint_vel", "last_action", {"name": "command", "scale": [1.0, 0.5]},
             {"name": "phase", "frequency_hz": 1.25}, "ball_pos_b", "ball_lin_vel_b")
SUBSET = ["RR_calf", "FL_hip_joint", "FR_thigh_joint", "RL_thigh"]       # joint and actuator names, any order


@pytest.fixture
def go2_policy(tmp_path):
    nj = len(SUBSET)
    size = _obs_size("go2", ALL_TERMS, nj)
    rng = np.random.default_rng(4)
    default = [-1.7, 0.05, 0.85, 1.0]
    manifest = _write(tmp_path, "go2", terms=ALL_TERMS, joints=SUBSET, default_joint_pos=default,
                      action_scale=[0.3, 0.2, 0.25, 0.1], obs_mean=rng.normal(0, 0.1, size),
                      obs_var=rng.uniform(0.5, 2.0, size), obs_clip=4.0, action_clip=1.5)
    model, scene = build_scene(load(RunConfig).env)
    data = mujoco.MjData(model)
    skill = PolicySWBC.from_manifest(scene.go2, manifest, role="keeper")
    return model, data, scene, skill


def test_observation_terms_match_mujoco(go2_policy):
    model, data, scene, skill = go2_policy
    h = scene.go2
    spec = skill.spec
    mujoco.mj_resetData(model, data)
    data.qpos[h.qpos_adr] = go2.stand_qpos((7.0, 0.1, go2.STAND_HEIGHT), math.pi)
    mujoco.mj_forward(model, data)
    skill.reset(model, data, np.random.default_rng(0))
    terms = dict(skill.observation_terms(model, data))
    assert np.allclose(terms["projected_gravity"], [0.0, 0.0, -1.0], atol=1e-12)   # upright base
    assert np.allclose(terms["base_lin_vel"], 0.0) and np.allclose(terms["phase"], [0.0, 1.0])
    assert np.array_equal(terms["command"], [0.0, 0.0])                             # defer by default

    # An arbitrary pose and velocity.
    rng = np.random.default_rng(1)
    quat = rng.normal(size=4)
    data.qpos[h.qpos_adr[3:7]] = quat / np.linalg.norm(quat)
    data.qpos[h.qpos_adr[7:]] += rng.normal(0.0, 0.2, 12)
    data.qvel[h.dof_adr] = rng.normal(0.0, 1.0, 18)
    data.qpos[scene.ball_qpos:scene.ball_qpos + 3] = [1.0, -0.5, 0.3]
    data.qvel[scene.ball_dof:scene.ball_dof + 6] = rng.normal(0.0, 3.0, 6)
    data.time = 0.3
    mujoco.mj_forward(model, data)
    skill.set_command(KeeperCommand("cover", 0.4))
    terms = dict(skill.observation_terms(model, data))
    rot = data.xmat[h.root_body].reshape(3, 3)
    vel = np.zeros(6)
    mujoco.mj_objectVelocity(model, data, mujoco.mjtObj.mjOBJ_XBODY, h.root_body, vel, 1)   # [ang, lin], local
    idx = [go2.JOINTS.index(j) for j in spec.joints]
    assert spec.joints == ("RR_calf_joint", "FL_hip_joint", "FR_thigh_joint", "RL_thigh_joint")
    assert np.allclose(terms["base_ang_vel"], vel[:3], atol=1e-10)
    assert np.allclose(terms["base_lin_vel"], vel[3:], atol=1e-10)
    assert np.allclose(terms["projected_gravity"], rot.T @ [0.0, 0.0, -1.0], atol=1e-12)
    assert np.allclose(terms["joint_pos_rel"], h.joint_qpos(data)[idx] - spec.default_joint_pos)
    assert np.allclose(terms["joint_vel"], h.joint_qvel(data)[idx])
    assert np.array_equal(terms["command"], [1.0, 0.4])
    a = 2 * math.pi * 1.25 * 0.3
    assert np.allclose(terms["phase"], [math.sin(a), math.cos(a)])
    ball = data.xpos[scene.ball_body]
    assert np.allclose(terms["ball_pos_b"], rot.T @ (ball - data.xpos[h.root_body]), atol=1e-12)
    assert np.allclose(terms["ball_lin_vel_b"], rot.T @ data.qvel[scene.ball_dof:scene.ball_dof + 3])
    assert np.array_equal(terms["last_action"], np.zeros(4))

    # Scale, normaliser and clip; then the action written to the actuators.
    raw = np.concatenate([v * t.scale for t, (_, v) in zip(spec.terms, skill.observation_terms(model, data),
                                                           strict=True)])
    expect = np.clip((raw - spec.obs_mean) / np.sqrt(spec.obs_var + spec.obs_epsilon), -4.0, 4.0)
    obs = skill.observation(model, data)
    assert obs.shape == (spec.obs_size,) and np.allclose(obs, expect)
    skill.act(model, data)
    action = np.clip(mlp_forward(spec.layers, obs), -1.5, 1.5)
    assert np.allclose(skill.get_state()["last_action"], action)
    targets = np.asarray(go2.STAND_QPOS, dtype=float)
    targets[idx] = spec.default_joint_pos + spec.action_scale * action
    lo, hi = model.jnt_range[h.joint_ids].T
    assert np.allclose(h.read_command(data)[0], np.clip(targets, lo, hi))
    assert np.allclose(dict(skill.observation_terms(model, data))["last_action"], action)


def test_targets_clamped_to_joint_ranges(tmp_path):
    big = random_mlp([3, 12], np.random.default_rng(0))
    big[0][1][:] = 100.0                                  # every action far beyond any joint limit
    manifest = export_policy_manifest(tmp_path, robot="go2", layers=big, observation=["projected_gravity"])
    env = _policy_env("go2", manifest)
    env.reset(seed=0)
    env.step({"initiator": 0, "responder": 0})
    assert np.array_equal(env.scene.go2.read_command(env.data)[0], [hi for _, hi in go2.JOINT_RANGES])


# ----------------------------------------------------------------------------------------------- (3) errors
def _edit(key_path: list, value=None, delete: bool = False):
    def apply(doc: dict) -> None:
        node = doc
        for k in key_path[:-1]:
            node = node[k]
        if delete:
            del node[key_path[-1]]
        else:
            node[key_path[-1]] = value
    return apply


BAD = {
    "bad sha256": (_edit(["weights", "sha256"], "0" * 64), "weights.sha256"),
    "unknown robot": (_edit(["robot"], "h1"), "robot"),
    "unknown term": (_edit(["observation", "terms", 0], {"name": "base_height"}), "observation.terms[0].name"),
    "first layer shape": (lambda d: d["observation"]["terms"].append({"name": "base_ang_vel"}),
                          "network.layers[0][0]"),
    "unknown key": (_edit(["action", "gain"], 3.0), "action.gain"),
    "missing key": (_edit(["action", "scale"], delete=True), "action.scale"),
    "version": (_edit(["format_version"], 2), "format_version"),
    "unknown joint": (_edit(["action", "joints", 0], "FL_knee_joint"), "action.joints[0]"),
    "default out of range": (_edit(["action", "default_joint_pos", 2], 0.0), "action.default_joint_pos[2]"),
    "activation": (_edit(["network", "layers", 0, 2], "gelu"), "network.layers[0][2]"),
    "missing tensor": (_edit(["network", "layers", 1, 0], "nope"), "network.layers[1][0]"),
    "phase without frequency": (_edit(["observation", "terms", 7], {"name": "phase"}),
                                "observation.terms[7].frequency_hz"),
    "rate does not divide": (_edit(["control_hz"], 30.0), "control_hz"),
    "scale length": (_edit(["action", "scale"], [0.1, 0.2]), "action.scale"),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_manifest_errors_name_file_and_key(tmp_path, case):
    manifest = _write(tmp_path, "go2")
    mutate, key = BAD[case]
    doc = json.loads(manifest.read_text())
    mutate(doc)
    manifest.write_text(json.dumps(doc))
    _, scene = build_scene(load(RunConfig).env)
    with pytest.raises(ManifestError) as err:
        PolicySWBC.from_manifest(scene.go2, str(manifest), role="keeper")
    assert err.value.key == key
    assert str(manifest) in str(err.value) and key in str(err.value)
    assert isinstance(err.value, ValueError)


def test_missing_files_and_bad_weights(tmp_path):
    with pytest.raises(ManifestError, match="not found") as err:
        load_manifest(tmp_path / "absent.json")
    assert err.value.key == "manifest"
    manifest = _write(tmp_path, "go2")
    weights = tmp_path / "policy.safetensors"
    weights.write_bytes(b"not a safetensors file")
    doc = json.loads(manifest.read_text())
    doc["weights"]["sha256"] = hashlib.sha256(weights.read_bytes()).hexdigest()
    manifest.write_text(json.dumps(doc))
    with pytest.raises(ManifestError) as err:
        load_manifest(manifest)
    assert err.value.key == "weights.file"
    weights.unlink()
    with pytest.raises(ManifestError, match="not found") as err:
        load_manifest(manifest)
    assert err.value.key == "weights.file"
    manifest.write_text("{not json")
    with pytest.raises(ManifestError, match="JSON"):
        load_manifest(manifest)


def test_export_refuses_a_network_that_does_not_fit(tmp_path):
    layers = random_mlp([5, 12], np.random.default_rng(0))      # projected_gravity gives 3, not 5
    with pytest.raises(ManifestError, match=r"network\.layers\[0\]\[0\]"):
        export_policy_manifest(tmp_path, robot="go2", layers=layers, observation=["projected_gravity"])


def test_role_and_rate_mismatches(tmp_path):
    _, scene = build_scene(load(RunConfig).env)
    g1_manifest = _write(tmp_path, "g1", name="g1")
    with pytest.raises(ManifestError, match="drives 'go2'") as err:
        PolicySWBC.from_manifest(scene.go2, g1_manifest, role="keeper")
    assert err.value.key == "robot" and str(g1_manifest) in str(err.value)
    with pytest.raises(ValueError, match="plays shooter"):
        PolicySWBC.from_manifest(scene.g1, g1_manifest, role="keeper")
    # The factory passes the env's control rate: a 50 Hz network in a 100 Hz env runs every 2nd tick ...
    env = _policy_env("go2", _write(tmp_path, "go2"), "env.timing.control_hz=100")
    assert env.keeper.decimation == 2
    env.reset(seed=0)
    env.step({"initiator": 0, "responder": 0})
    # ... and a network faster than the env's ticks cannot be honoured.
    with pytest.raises(ValueError):
        _policy_env("go2", _write(tmp_path, "go2"), "env.timing.control_hz=25")


# ----------------------------------------------------------------------------------------------- (4) snapshots
@pytest.mark.parametrize("policy_hz", [50.0, 25.0])
def test_snapshot_restore_is_bit_identical(tmp_path, policy_hz):
    g1_manifest = _write(tmp_path, "g1", seed=1, control_hz=policy_hz, name="g1", action_scale=0.05)
    go2_manifest = _write(tmp_path, "go2", seed=2, control_hz=policy_hz, name="go2", action_scale=0.1)
    env = _env("env.skills.shooter=policy", f"env.skills.shooter_policy={g1_manifest}",
               "env.skills.keeper=policy", f"env.skills.keeper_policy={go2_manifest}")
    assert env.keeper.decimation == int(50 / policy_hz)
    env.reset(seed=5)
    for k in range(3):
        env.step_commands(ShooterCommand(0.1 * k), KeeperCommand("cover", -0.2 * k))
    snap = env.snapshot()
    plan = [(ShooterCommand(0.5), KeeperCommand("defer")), (None, KeeperCommand("cover", 0.7)), (None, None),
            (ShooterCommand(-0.3), None), (None, None)]
    trace = []
    for s, k in plan:
        if not env.agents:
            break
        env.step_commands(s, k)
        trace.append((env.data.qpos.copy(), env.data.ctrl.copy(), env.shooter.get_state(), env.keeper.get_state()))
    assert len(trace) >= 3
    env.restore(snap)
    for (s, k), (q, ctrl, s_state, k_state) in zip(plan, trace, strict=False):
        env.step_commands(s, k)
        assert np.array_equal(q, env.data.qpos) and np.array_equal(ctrl, env.data.ctrl)
        for got, want in ((env.shooter.get_state(), s_state), (env.keeper.get_state(), k_state)):
            assert np.array_equal(got["last_action"], want["last_action"])
            assert got["ticks"] == want["ticks"] and got["command"] == want["command"]
    assert np.any(trace[-1][3]["last_action"] != 0.0)


def test_state_roundtrip_is_plain_and_copied(go2_policy):
    model, data, _, skill = go2_policy
    mujoco.mj_forward(model, data)
    skill.reset(model, data, np.random.default_rng(0))
    skill.set_command(KeeperCommand("cover", -0.6))
    skill.act(model, data)
    state = skill.get_state()
    assert state["command"] == {"mode": "cover", "target_y": -0.6}
    state["last_action"][:] = 9.0                          # a copy, not the skill's own array
    assert not np.any(skill.get_state()["last_action"] == 9.0)
    fresh = skill.get_state()
    skill.reset(model, data, np.random.default_rng(0))
    skill.set_state(fresh)
    again = skill.get_state()
    assert again["command"] == fresh["command"] and np.array_equal(again["last_action"], fresh["last_action"])


# ----------------------------------------------------------------------------------------------- (5) commands
def test_wrong_command_type_is_rejected(tmp_path):
    _, scene = build_scene(load(RunConfig).env)
    shooter = PolicySWBC.from_manifest(scene.g1, _write(tmp_path, "g1", name="g1"), role="shooter")
    keeper = PolicySWBC.from_manifest(scene.go2, _write(tmp_path, "go2", name="go2"), role="keeper")
    with pytest.raises(CommandError):
        shooter.set_command(KeeperCommand("cover", 0.3))
    with pytest.raises(CommandError):
        keeper.set_command(ShooterCommand(0.3))
    with pytest.raises(CommandError):
        keeper.set_command({"mode": "cover", "target_y": 0.3})
    shooter.set_command(ShooterCommand(0.85))
    assert np.array_equal(shooter.command_vector(), [0.85])


# ----------------------------------------------------------------------------------------------- (6) factory, CLI
def test_factory_builds_policy_skills(tmp_path):
    manifest = _write(tmp_path, "go2")
    env = _env("env.skills.shooter=hold", "env.skills.keeper=policy", f"env.skills.keeper_policy={manifest}")
    assert isinstance(env.keeper, PolicySWBC) and env.keeper.role == "keeper"
    assert env.keeper.spec.path == manifest
    env.reset(seed=0)
    env.step({"initiator": 1, "responder": 2})
    assert env.keeper.get_state()["command"] == {"mode": "cover", "target_y": env.cfg.pitch.region_centers[1]}
    doc = json.loads(manifest.read_text())
    doc["observation"]["terms"][0]["name"] = "base_lin_acc"
    manifest.write_text(json.dumps(doc))
    with pytest.raises(ManifestError, match="base_lin_acc"):
        _env("env.skills.keeper=policy", f"env.skills.keeper_policy={manifest}")


def test_cli_make_demo_and_check(tmp_path, capsys):
    assert main(["make-demo", "--robot", "g1", "--out", str(tmp_path), "--hidden", "8"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["robot"] == "g1" and summary["num_joints"] == len(g1.JOINTS)
    assert main(["check", str(tmp_path / "g1_demo.json")]) == 0
    capsys.readouterr()
    assert main(["check", str(tmp_path / "absent.json")]) == 2
    assert "manifest error" in capsys.readouterr().err


def test_cli_bad_arguments_are_one_error_line_not_the_usage(tmp_path, usage_error):
    """The top-level parser and each subcommand's (argparse builds those as the same class) refuse in one line."""
    prog = "python -m swbc.policy"
    assert "cmd" in usage_error(main, [], prog)
    assert "unfold" in usage_error(main, ["unfold"], prog)
    line = usage_error(main, ["make-demo", "--robot", "h1", "--out", str(tmp_path / "demo")], f"{prog} make-demo")
    assert "--robot" in line and not (tmp_path / "demo").exists()
    assert "manifest" in usage_error(main, ["check"], f"{prog} check")
