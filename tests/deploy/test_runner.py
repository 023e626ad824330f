"""The runner over an in-process bus: event-driven decisions that carry their frame, joint commands that
carry their state, the persisted e-stop, bundle swaps only at a safe state, a safe last command, CLI errors."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import mujoco
import numpy as np
import pytest

from deploy.bridge import LocalBridge, LocalBus
from deploy.install import BundleStore
from deploy.keys import load_public_key
from deploy.messages import Channel, Command, CommandFlag, JointCommand, RobotState, StateFlag
from deploy.mj_adapter import state_values
from deploy.runner import Runner
from deploy.verify import load_bundle
from swbc.robots import go2
from swbc.scene import build_scene, place_robot

pytestmark = pytest.mark.timeout(120)
REPO = Path(__file__).resolve().parents[2]


@pytest.fixture
def rig(make_bundle, keys, tmp_path, tools):
    bundle = load_bundle(make_bundle(), load_public_key(keys.public), robot="go2")
    bus = LocalBus()
    runner_side, world = LocalBridge(bus), LocalBridge(bus)
    runner = Runner("go2", bundle, runner_side, state_dir=tmp_path / "state")
    runner.start()
    for ch in (Channel.CMD, Channel.JOINT_CMD):
        world.subscribe("go2", ch)
    model, scene = build_scene(tools.env())
    data = mujoco.MjData(model)
    place_robot(model, data, scene.go2, go2, *scene.go2_start)
    mujoco.mj_forward(model, data)
    fields = state_values(model, data, scene.go2, scene, scene.g1)
    yield runner, world, fields, bundle
    runner_side.close()
    world.close()


def _state(world, fields, t: float, flags=StateFlag.ARMED, episode=1, frame_seq=0) -> int:
    return world.send("go2", Channel.STATE, RobotState(**fields).values(), flags=int(flags), stamp=t,
                      ref_seq=frame_seq, episode=episode)


def test_frames_and_states_are_answered_with_their_sequence_and_stamp(rig):
    runner, world, fields, _ = rig
    frame = np.zeros(runner.policy.frame_dim)
    fseq = world.send("go2", Channel.OBS, frame, stamp=0.0, episode=1)
    cmds = world.poll("go2", Channel.CMD)
    assert len(cmds) == 1 and (cmds[0].msg.ref_seq, cmds[0].msg.ref_stamp, cmds[0].msg.episode) == (fseq, 0.0, 1)
    assert Command.from_message(cmds[0].msg).action == runner.policy.act(np.zeros((4, 5))).action
    sseq = _state(world, fields, 0.0, StateFlag.ARMED | StateFlag.EPISODE_START, frame_seq=fseq)
    joints = world.poll("go2", Channel.JOINT_CMD)
    assert len(joints) == 1 and (joints[0].msg.ref_seq, joints[0].msg.ref_stamp) == (sseq, 0.0)
    jc = JointCommand.from_values(joints[0].msg.values, 12)
    assert np.all(np.isfinite(jc.values())) and np.all(jc.kp > 0)
    world.send("go2", Channel.OBS, np.full(runner.policy.frame_dim, 1e30), stamp=0.1, episode=1)
    assert world.poll("go2", Channel.CMD) == [] and runner.decider.refused["range"] == 1
    assert len(runner.latency_s) == 1


def test_stale_frames_give_the_safe_command_once(rig):
    runner, world, fields, _ = rig
    world.send("go2", Channel.OBS, np.zeros(runner.policy.frame_dim), stamp=0.0, episode=1)
    world.poll("go2", Channel.CMD)
    for k in range(1, 16):                                  # states run on; frames have stopped
        _state(world, fields, 0.02 * k)
    cmds = [Command.from_message(d.msg) for d in world.poll("go2", Channel.CMD)]
    assert len(cmds) == 1 and cmds[0].flags == CommandFlag.SAFE | CommandFlag.WATCHDOG and cmds[0].action == 0


def test_estop_is_persisted_and_survives_a_runner_restart(rig, tmp_path):
    runner, world, fields, bundle = rig
    world.send_estop("go2")
    assert runner.estop.engaged and (tmp_path / "state" / "estop.json").exists()
    world.send("go2", Channel.OBS, np.zeros(runner.policy.frame_dim), stamp=0.0, episode=1)
    cmd = Command.from_message(world.poll("go2", Channel.CMD)[0].msg)
    assert cmd.flags & CommandFlag.ESTOP and cmd.safe
    again = Runner("go2", bundle, LocalBridge(LocalBus()), state_dir=tmp_path / "state")
    assert again.estop_engaged


def test_bundle_swaps_only_at_a_safe_state(rig, make_bundle, keys):
    runner, world, fields, _ = rig
    newer = load_bundle(make_bundle(name="v2.tar", version=2, seed=3), load_public_key(keys.public))
    _state(world, fields, 0.0, StateFlag.ARMED | StateFlag.EPISODE_START)
    assert runner.offer_bundle(newer) is False and runner.bundle.manifest.version == 1
    _state(world, fields, 0.02, StateFlag.ARMED)
    assert runner.bundle.manifest.version == 1
    _state(world, fields, 0.04, StateFlag.DAMPING)             # the robot is not armed: safe to swap
    assert runner.bundle.manifest.version == 2


def test_stop_sends_the_safe_command_last_and_no_more_joint_commands(rig):
    runner, world, fields, _ = rig
    world.send("go2", Channel.OBS, np.zeros(runner.policy.frame_dim), stamp=0.0, episode=1)
    _state(world, fields, 0.0, StateFlag.ARMED | StateFlag.EPISODE_START)
    last = runner.stop()
    assert last.safe and last.action == runner.policy.manifest.safe_action
    cmds = world.poll("go2", Channel.CMD)
    assert Command.from_message(cmds[-1].msg).safe
    world.poll("go2", Channel.JOINT_CMD)
    _state(world, fields, 0.02)
    assert world.poll("go2", Channel.JOINT_CMD) == []


def _run(args: list[str]) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "deploy.runner", *args], cwd=REPO, capture_output=True, text=True,
                          timeout=120)


def test_cli_bad_input_exits_2_with_one_line(make_bundle, keys, other_keys, tmp_path):
    store = tmp_path / "store"
    v2 = make_bundle(name="v2.tar", version=2)
    BundleStore(store, robot="go2").install(v2, load_public_key(keys.public))
    cases = [
        (["--robot", "go2", "--pubkey", str(other_keys.public), "--store", str(store)], "signed by key"),
        (["--robot", "go2", "--pubkey", str(keys.public), "--store", str(store), "--bundle",
          str(make_bundle(name="v1.tar", version=1))], "older than the installed version 2"),
        (["--robot", "g1", "--pubkey", str(keys.public), "--store", str(store)], "belongs to robot go2"),
        (["--robot", "go2", "--pubkey", str(keys.public), "--store", str(store), "--listen", "tcp/0.0.0.0:7447"],
         "wildcard"),
        (["--robot", "go2", "--pubkey", str(keys.public)], "--store"),
    ]
    for args, needle in cases:
        proc = _run(args)
        lines = proc.stderr.strip().splitlines()
        assert proc.returncode == 2 and len(lines) == 1 and needle in lines[0], (args, proc.stderr)
