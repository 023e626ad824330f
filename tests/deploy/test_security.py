"""Authenticated transport across processes (mutual TLS + access control with the shipped json5 configs):
an unauthenticated peer, a peer with a certificate from another CA and a peer with the wrong identity cannot
publish observations, commands, bundles or e-stop for a robot; the configured identities can (positive
controls, so each refusal is seen against a path that works)."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from deploy.bridge import ZenohBridge
from deploy.bundle_topic import push_bundle
from deploy.certs import CertAuthority
from deploy.cli import CliError
from deploy.install import BundleStore
from deploy.keys import load_public_key
from deploy.match import Proc, free_port
from deploy.messages import Channel
from deploy.zenoh_config import SHIPPED_DIR, ZenohOptions, build_config

pytest.importorskip("zenoh")
pytestmark = [pytest.mark.slow, pytest.mark.timeout(300)]
IDENTITIES = ("robot-go2", "runner-go2", "operator", "runner-g1", "robot-g1")
REPO = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def pki(tmp_path_factory) -> Path:
    """Shipped configs beside a good CA's certs; a second CA's certs with the same names in evil/."""
    root = tmp_path_factory.mktemp("pki")
    good = CertAuthority.create(root / "certs")
    for name in IDENTITIES:
        good.issue(name)
        shutil.copy(SHIPPED_DIR / f"{name}.json5", root / f"{name}.json5")
    (root / "evil").mkdir()
    evil = CertAuthority.create(root / "evil" / "certs", name="attacker-ca")
    for name in IDENTITIES:
        evil.issue(name)
        shutil.copy(SHIPPED_DIR / f"{name}.json5", root / "evil" / f"{name}.json5")
    return root


def _session(pki: Path, name: str, connect: str, *, evil: bool = False, plain: bool = False) -> ZenohBridge:
    if plain:
        plain_ep = connect.replace("tls/localhost", "tcp/127.0.0.1")       # plain TCP to the TLS port
        return ZenohBridge(build_config(ZenohOptions(listen=(f"tcp/127.0.0.1:{free_port()}",), connect=(plain_ep,))))
    folder = pki / "evil" if evil else pki
    return ZenohBridge(build_config(ZenohOptions(config_file=folder / f"{name}.json5",
                                                 listen=(f"tls/127.0.0.1:{free_port()}",), connect=(connect,))))


def _attackers(pki: Path, connect: str, wrong_identity: str) -> dict[str, ZenohBridge]:
    return {"unauthenticated": _session(pki, "operator", connect, plain=True),
            "wrong certificate": _session(pki, "operator", connect, evil=True),
            "wrong identity": _session(pki, wrong_identity, connect)}


def _wait(pred, timeout_s: float = 10.0) -> bool:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if pred():
            return True
        time.sleep(0.05)
    return pred()


def test_runner_refuses_foreign_observations_estop_and_bundles(pki, tmp_path, make_bundle, keys):
    store = tmp_path / "store"
    BundleStore(store, robot="go2").install(make_bundle(name="v1.tar", version=1), load_public_key(keys.public))
    port = free_port()
    runner = Proc("runner", ["deploy.runner", "--robot", "go2", "--pubkey", str(keys.public), "--store", str(store),
                             "--state-dir", str(tmp_path / "state"), "--zenoh-config", str(pki / "runner-go2.json5"),
                             "--listen", f"tls/127.0.0.1:{port}", "--connect", f"tls/localhost:{free_port()}"])
    connect = f"tls/localhost:{port}"
    body = observer = None
    attackers: dict[str, ZenohBridge] = {}
    try:
        runner.wait_line("ready", 120)
        body = _session(pki, "robot-go2", connect)                 # the configured body identity
        body.subscribe("go2", Channel.CMD)
        assert _wait(lambda: len(body.peers()) >= 1) and body.wait_for_subscriber("go2", Channel.OBS, 10)
        attackers = _attackers(pki, connect, wrong_identity="runner-g1")
        time.sleep(1.0)
        assert attackers["unauthenticated"].peers() == [] and attackers["wrong certificate"].peers() == []
        assert len(attackers["wrong identity"].peers()) >= 1       # it connects, but may not publish
        frame = np.zeros(5)
        for a in attackers.values():
            for k in range(3):
                a.send("go2", Channel.OBS, frame, stamp=10.0 + k, episode=7)
                a.send("go2", Channel.STATE, np.zeros(65), stamp=10.0 + k, episode=7)
            a.send_estop("go2")
            a.send_estop("all")
        time.sleep(1.0)
        assert body.poll("go2", Channel.CMD) == [], "a foreign frame was answered"
        assert not (tmp_path / "state" / "estop.json").exists(), "a foreign e-stop was taken"
        wrong = ZenohOptions(config_file=pki / "runner-g1.json5", listen=(f"tls/127.0.0.1:{free_port()}",),
                             connect=(connect,))
        with pytest.raises(CliError, match="no runner answered"):         # its query is dropped by the ACL
            push_bundle(wrong, "go2", make_bundle(name="v2.tar", version=2).read_bytes(), timeout_s=3)
        assert BundleStore(store).installed().version == 1
        # positive controls: the body's frame is answered, the operator's bundle installs, its e-stop latches
        body.send("go2", Channel.OBS, frame, stamp=0.0, episode=1)
        assert _wait(lambda: len(body.poll("go2", Channel.CMD)) == 1)
        op = ZenohOptions(config_file=pki / "operator.json5", listen=(f"tls/127.0.0.1:{free_port()}",), connect=(connect,))
        ok, line = push_bundle(op, "go2", make_bundle(name="v3.tar", version=3).read_bytes(), timeout_s=20)
        assert ok and "installed go2 v3" in line
        refused, line = push_bundle(op, "go2", make_bundle(name="v2b.tar", version=2, seed=5).read_bytes(), timeout_s=20)
        assert not refused and "older than the installed version 3" in line
        cli = subprocess.run([sys.executable, "-m", "deploy.bundle", "push", "--bundle",
                              str(make_bundle(name="v1b.tar", version=1, seed=6)), "--robot", "go2", "--zenoh-config",
                              str(pki / "operator.json5"), "--listen", f"tls/127.0.0.1:{free_port()}", "--connect",
                              connect], cwd=REPO, capture_output=True, text=True, timeout=120)
        lines = cli.stderr.strip().splitlines()
        assert cli.returncode == 2 and len(lines) == 1 and "older than the installed version 3" in lines[0], cli.stderr
        assert BundleStore(store).installed().version == 3
        log = [json.loads(x) for x in (store / "install.log").read_text().splitlines()]
        assert log[-1]["event"] == "refused"
        observer = _session(pki, "operator", connect)
        assert _wait(lambda: observer.wait_for_subscriber("go2", Channel.ESTOP, 1.0))
        observer.send_estop("go2")
        assert _wait(lambda: (tmp_path / "state" / "estop.json").exists())
    finally:
        for b in [*attackers.values(), body, observer]:
            if b is not None:
                b.close()
        runner.stop()
    assert any("bundle refused" in line for line in runner.err)


def test_robot_refuses_foreign_commands_arm_and_estop(pki, tmp_path):
    port = free_port()
    state_dir = tmp_path / "state"
    robot = Proc("robot", ["deploy.robot", "--backend", "sim", "--robot", "go2", "--state-dir", str(state_dir),
                           "--zenoh-config", str(pki / "robot-go2.json5"), "--listen", f"tls/127.0.0.1:{port}",
                           "--arm-timeout", "120", "--json"])
    connect = f"tls/localhost:{port}"
    attackers: dict[str, ZenohBridge] = {}
    runner = operator = None
    try:
        _wait(lambda: any("waiting for the operator" in x for x in robot.err), 120)
        attackers = _attackers(pki, connect, wrong_identity="runner-g1")
        runner = _session(pki, "runner-go2", connect)              # the configured runner identity
        assert _wait(lambda: runner.wait_for_subscriber("go2", Channel.JOINT_CMD, 1.0), 20)
        time.sleep(1.0)
        jc = np.zeros(5 * 12)
        for a in attackers.values():
            for k in range(3):
                a.send("go2", Channel.JOINT_CMD, jc, ref_seq=k + 1, ref_stamp=100.0 + k)
                a.send("go2", Channel.CMD, [1.0, 1.0], ref_seq=k + 1)
            a.send("go2", Channel.ARM, [1.0])
            a.send_estop("go2")
        time.sleep(1.0)
        assert not (state_dir / "go2" / "estop.json").exists(), "a foreign e-stop was taken"
        for k in range(2):                                         # positive control: the runner's commands arrive
            runner.send("go2", Channel.JOINT_CMD, jc, ref_seq=k + 1, ref_stamp=float(k))
        runner.send("go2", Channel.CMD, [0.0, 1.0], ref_seq=1)
        operator = _session(pki, "operator", connect)
        assert _wait(lambda: operator.wait_for_subscriber("go2", Channel.ESTOP, 1.0), 20)
        operator.send_estop("go2")
        assert _wait(lambda: (state_dir / "go2" / "estop.json").exists())
    finally:
        robot.stop()
        for b in [*attackers.values(), runner, operator]:
            if b is not None:
                b.close()
    summary = json.loads(next(x for x in robot.out if x.startswith('{"summary"')))["summary"]["go2"]
    assert summary["received"].get("joint_cmd") == 2 and summary["received"].get("cmd") == 1
    assert summary["received"].get("arm", 0) == 0 and summary["received"].get("estop") == 1
    assert summary["armed"] is False and summary["estop"] is True
