"""Zenoh configuration rules and real sessions on loopback: multicast off, no wildcard listeners, the shipped
json5 configs, and the e-stop's priority as a subscriber receives it."""

from __future__ import annotations

import json
import time
from pathlib import Path

import pytest

from deploy.bridge import QOS, ZenohBridge
from deploy.cli import CliError
from deploy.messages import Channel
from deploy.zenoh_config import SHIPPED_DIR, ZenohOptions, build_config

zenoh = pytest.importorskip("zenoh")
pytestmark = pytest.mark.timeout(60)


def _get(cfg, key):
    return json.loads(cfg.get_json(key))


def test_multicast_scouting_is_off_whatever_the_file_says(tmp_path: Path):
    f = tmp_path / "c.json5"
    f.write_text('{ mode: "peer", scouting: { multicast: { enabled: true } }, listen: { endpoints: ["tcp/127.0.0.1:0"] } }')
    assert _get(build_config(ZenohOptions(config_file=f)), "scouting/multicast/enabled") is False
    assert _get(build_config(ZenohOptions()), "scouting/multicast/enabled") is False


def test_default_endpoint_is_loopback_and_wildcards_are_refused(tmp_path: Path):
    assert _get(build_config(ZenohOptions()), "listen/endpoints") == ["tcp/127.0.0.1:7447"]
    for ep in ("tcp/0.0.0.0:7447", "tls/[::]:7447"):
        with pytest.raises(CliError, match="wildcard"):
            build_config(ZenohOptions(listen=(ep,)))
    f = tmp_path / "c.json5"
    f.write_text('{ mode: "peer" }')                       # Zenoh's own default would listen on [::]
    assert _get(build_config(ZenohOptions(config_file=f)), "listen/endpoints") == ["tcp/127.0.0.1:7447"]


def test_bad_config_files_are_one_line(tmp_path: Path):
    f = tmp_path / "c.json5"
    f.write_text("{ bogus: 1 }")
    with pytest.raises(CliError, match="invalid"):
        build_config(ZenohOptions(config_file=f))
    f.write_text('{ transport: { link: { tls: { root_ca_certificate: "certs/nowhere.pem" } } } }')
    with pytest.raises(CliError, match="nowhere.pem does not exist"):
        build_config(ZenohOptions(config_file=f))


@pytest.mark.parametrize("path", sorted(SHIPPED_DIR.glob("*.json5")), ids=lambda p: p.name)
def test_shipped_configs(path: Path):
    cfg = zenoh.Config.from_json5(path.read_text())
    assert _get(cfg, "scouting/multicast/enabled") is False
    assert all(ep.split("/")[1].startswith(("127.0.0.1", "localhost")) for ep in _get(cfg, "listen/endpoints"))
    if path.name != "local.json5":
        tls = _get(cfg, "transport/link/tls")
        assert tls["enable_mtls"] is True and tls["root_ca_certificate"] == "certs/ca.pem"
        acl = _get(cfg, "access_control")
        assert acl["enabled"] is True and acl["default_permission"] == "deny"
        assert all(ep.startswith("tls/") for ep in _get(cfg, "listen/endpoints"))


def test_estop_travels_at_real_time_priority_and_blocks(free_port):
    """The receiving side sees the e-stop's priority (breakage: e-stop at background priority)."""
    port = free_port()
    listener = zenoh.open(build_config(ZenohOptions(listen=(f"tcp/127.0.0.1:{port}",))))
    got: list = []
    sub = listener.declare_subscriber("penalty/**", lambda s: got.append((str(s.key_expr), s.priority,
                                                                          s.congestion_control)))
    try:
        with ZenohBridge(build_config(ZenohOptions(listen=(f"tcp/127.0.0.1:{free_port()}",),
                                                   connect=(f"tcp/127.0.0.1:{port}",)))) as op:
            assert op.wait_for_subscriber("go2", Channel.ESTOP, 10.0)
            op.send_estop("go2")
            op.send("go2", Channel.HEARTBEAT, [0.0] * 7)
            end = time.monotonic() + 5
            while len(got) < 2 and time.monotonic() < end:
                time.sleep(0.02)
        prio = {k: p for k, p, _ in got}
        assert prio["penalty/go2/estop"] == zenoh.Priority.REAL_TIME
        assert prio["penalty/go2/heartbeat"] != zenoh.Priority.REAL_TIME
        assert dict((k, c) for k, _, c in got)["penalty/go2/estop"] == zenoh.CongestionControl.BLOCK
        assert QOS[Channel.ESTOP] == ("BLOCK", "REAL_TIME")
    finally:
        sub.undeclare()
        listener.close()
