"""Whole penalties over Zenoh between the sim robot process and two runner processes, on loopback:
agreement with the in-process episode, the same under mutual TLS and access control, and a runner killed
mid-episode leaving its robot in damping within two control periods.

The paced runs use a quarter of real time (``pace 4``: 80 ms of wall clock per 20 ms control tick): on the
shared 2-core test machine, with the whole suite and other work running, the G1's QP skill tick has a tail
of tens of ms, and two late ticks in a row rightly damp a robot. Watchdog and staleness run on robot time,
so the 2-period bound is the same claim at any pace (real-time runs: docs/RESULTS.md)."""

from __future__ import annotations

import dataclasses
import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from deploy.match import Match, demo_bundles

pytest.importorskip("zenoh")
pytestmark = [pytest.mark.slow, pytest.mark.timeout(600)]
REPO = Path(__file__).resolve().parents[2]
PACE = "4"


def _match_cli(*args: str) -> dict:
    proc = subprocess.run([sys.executable, "-m", "deploy.match", "--backend", "sim", "--demo-policies", "--json", *args],
                          cwd=REPO, capture_output=True, text=True, timeout=400)
    assert proc.returncode == 0, proc.stderr[-2000:]
    return json.loads(proc.stdout.strip().splitlines()[-1])


def test_match_over_zenoh_equals_the_in_process_episode():
    out = _match_cli("--seed", "3")
    assert out["over_zenoh"] is True and out["outcome"] in ("goal", "save", "miss", "fall", "timeout")
    agree = out["agreement"]
    assert agree["late_answers"] == 0
    assert agree["within_tolerance"], agree
    assert out["match"]["decisions"] > 10 and out["match"]["actions"] == out["reference"]["actions"]
    assert out["match"]["bodies"]["go2"]["damping_ticks"] == 0 and out["match"]["bodies"]["g1"]["damping_ticks"] == 0


def test_match_with_mutual_tls_and_access_control():
    """The shipped ACLs allow exactly the flows a match needs (the positive side of the security tests)."""
    out = _match_cli("--seed", "5", "--tls", "--pace", PACE)
    assert out["tls"] is True and out["over_zenoh"] is True
    assert out["match"]["bodies"]["go2"]["damping_ticks"] == 0
    assert out["agreement"]["same"]["outcome"]


def test_sigkill_runner_mid_episode_damps_its_robot_within_two_control_periods(tmp_path):
    bundles, pub = demo_bundles(tmp_path / "demo", seed=11)
    with Match(tmp_path / "work", bundles, pub, seed=11, pace=float(PACE)) as m:
        m.start()
        m.arm()
        time.sleep(4.0)                                   # about 1 s of robot time in
        m.procs["runner-go2"].popen.send_signal(signal.SIGKILL)
        result = m.result(300.0)
    go2, g1 = result["bodies"]["go2"], result["bodies"]["g1"]
    dt = 0.02
    assert go2["damping_reason"] == "WATCHDOG"
    assert go2["last_fresh_time"] is not None and go2["first_damping_time"] is not None
    assert go2["last_fresh_time"] > 0.5                     # it was killed mid-episode, not before it
    assert go2["first_damping_time"] - go2["last_fresh_time"] <= 2 * dt + 1e-9
    assert go2["first_damping_time"] - go2["last_fresh_time"] >= 2 * dt - 1e-9     # not sooner: one late tick holds
    assert g1["damping_ticks"] == 0, g1                      # the other robot's runner is alive


def test_bundles_reading_another_frame_width_are_refused_before_the_match():
    from types import SimpleNamespace

    from configs.schema import RunConfig
    from deploy.manifest import BundleError, ObsLayout
    from deploy.match import check_layouts
    from league.run import policy_specs

    cfg = RunConfig()
    specs = policy_specs(cfg)

    def fake(role, dim_change=0, estimator=None):
        h, d = specs[role].obs_shape
        obs = ObsLayout(history_len=h, frame_dim=d + dim_change, fields=tuple(f"f{i}" for i in range(d + dim_change)),
                        low=(-1e9,) * (d + dim_change), high=(1e9,) * (d + dim_change))
        return SimpleNamespace(manifest=SimpleNamespace(obs=obs, estimator=estimator))

    check_layouts({"g1": fake("initiator"), "go2": fake("responder")}, cfg)      # the env's layout passes
    with pytest.raises(BundleError, match="go2's bundle reads"):
        check_layouts({"g1": fake("initiator"), "go2": fake("responder", -3)}, cfg)
    with pytest.raises(BundleError, match="g1's bundle reads"):
        check_layouts({"g1": fake("initiator", -1), "go2": fake("responder")}, cfg)
    # a keeper trained with the estimator's ŷ: its run config names one, but the robot side sends no ŷ
    trained = RunConfig(env=dataclasses.replace(cfg.env, estimator="runs/estimator"))
    with pytest.raises(BundleError, match="reads the intent estimator's ŷ"):
        check_layouts({"g1": fake("initiator"), "go2": fake("responder", cfg.env.pitch.num_regions)}, trained)
    check_layouts({"g1": fake("initiator"), "go2": fake("responder")}, trained)
    k = cfg.env.pitch.num_regions              # ... and one whose bundle carries the estimator: the runner adds ŷ
    check_layouts({"g1": fake("initiator"), "go2": fake("responder", k, estimator=SimpleNamespace(num_sides=k))}, trained)


@pytest.mark.parametrize("planted", ["ca.pem", "robot-g1.pem"])
def test_certificates_already_in_the_work_folder_are_refused_with_advice_deploy_match_can_take(
        tmp_path, monkeypatch, capsys, planted):
    """--tls makes a fresh CA and identities in WORK/certs. Files already there (here: planted after the
    empty-folder check, as a second writer would) are refused in one line, and the advice names only what
    deploy.match has: it has no --force (the deploy.certs wording it used to pass on)."""
    import re

    import deploy.match

    work = tmp_path / "work"

    def demo_and_a_second_writer(where, seed):
        out = demo_bundles(where, seed)
        (where / "certs").mkdir()
        (where / "certs" / planted).write_bytes(b"someone else's certificate")
        return out

    monkeypatch.setattr(deploy.match, "demo_bundles", demo_and_a_second_writer)
    code = deploy.match.main(["--backend", "sim", "--seed", "1", "--demo-policies", "--tls", "--work-dir", str(work)])
    err = [ln for ln in capsys.readouterr().err.splitlines() if ln.strip()]
    assert code == 2 and len(err) == 1 and err[0].startswith("error: "), err
    assert str(work / "certs" / planted) in err[0] and "--work-dir" in err[0], err[0]
    flags = {s for a in deploy.match._parser()._actions for s in a.option_strings}
    assert set(re.findall(r"--[a-z][a-z-]*", err[0])) <= flags, err[0]
    assert (work / "certs" / planted).read_bytes() == b"someone else's certificate"
