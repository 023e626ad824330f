"""analysis.dicmap: Algorithm 1 end to end on the smoke config, its early return, and the CLI's input checks.

The smoke config uses PD-hold robots and a scripted kick (commitment ~0.25 s before contact). A hold keeper
never moves, so the plain CLI run ends at "timing not certified"; the full path runs with a test-double
keeper that slides its base laterally toward the covered point at a capped speed (``SlidingKeeper``).
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import mujoco
import numpy as np
import pytest

from actors.env import PenaltyEnv
from analysis import dicmap
from analysis.commitment import BranchCell, Read
from analysis.stats import Count
from configs.schema import EnvConfig
from swbc.core import KeeperCommand, StateBlob
from swbc.hold import HoldSWBC

ROOT = Path(__file__).resolve().parents[2]
SMOKE = str(ROOT / "configs" / "dicmap_smoke.yaml")
KEYS = ("t_c_lead_s", "sep_at_tc_m", "capability", "readability", "tau_d", "M_G", "delta_hat", "timing_certified",
        "p1", "p2", "pc", "r", "mu_bar", "expl", "Q", "g", "fisher_p", "channel")


class SlidingKeeper(HoldSWBC):
    """Test double: holds its stance and slides its base toward a covered point at ``speed`` m/s."""

    def __init__(self, handle, speed: float) -> None:
        super().__init__(handle, KeeperCommand)
        self.speed = speed
        self._home = 0.0

    def reset(self, model: mujoco.MjModel, data: mujoco.MjData, rng: np.random.Generator) -> None:
        super().reset(model, data, rng)
        self._home = float(data.qpos[self.handle.qpos_adr[1]])

    def act(self, model: mujoco.MjModel, data: mujoco.MjData) -> None:
        super().act(model, data)
        cmd = self._command
        goal = cmd.target_y if cmd is not None and cmd.mode == "cover" else self._home
        adr = self.handle.qpos_adr[1]
        step = self.speed * 0.02
        data.qpos[adr] += float(np.clip(goal - data.qpos[adr], -step, step))

    def get_state(self) -> StateBlob:
        return {**super().get_state(), "home": self._home}

    def set_state(self, state: StateBlob) -> None:
        super().set_state(state)
        self._home = float(state["home"])


def sliding_env(speed: float):
    def make(cfg: EnvConfig) -> PenaltyEnv:
        env = PenaltyEnv(cfg)
        env.keeper = SlidingKeeper(env.scene.go2, speed)
        return env
    return make


def _run(args, **kw):
    return subprocess.run([sys.executable, "-m", "analysis.dicmap", *args], capture_output=True, text=True,
                          timeout=120, cwd=ROOT, **kw)


def test_full_path_writes_every_key_and_figure(tmp_path, capsys):
    out = tmp_path / "run"
    assert dicmap.main(["--config", SMOKE, "--out", str(out)], env_factory=sliding_env(2.0)) == 0
    data = json.loads((out / "dicmap.json").read_text())
    for key in KEYS:
        assert key in data, key
    assert data["status"] == "certified" and data["timing_certified"] is True
    assert data["t_c_lead_s"]["value"] == pytest.approx(0.25, abs=1e-6)      # scripted: between 0.3 and 0.2
    assert data["t_c_lead_s"]["lo"] <= 0.25 <= data["t_c_lead_s"]["hi"]
    assert data["tau_d"] < 0 and data["delta_hat"] > 0 and data["M_G"] > 0
    # Saves are scored by where the ball goes: this fake keeper is a standing Go2 sliding sideways, and
    # the smoke kick's ball mostly rides up over its back into the goal, so the cells' rates are not
    # asserted here (tests/analysis/test_reduced_game.py checks the reduced game on given counts).
    assert data["p1"]["n"] == data["p2"]["n"] == data["pc"]["n"] == 4
    assert data["mu_bar"] is None or (0.5 <= data["mu_bar"] <= 1.0 and data["expl"] >= 0.0)
    assert np.allclose(np.sum(data["Q"], axis=0), 1.0) and len(data["g"]) == 2
    assert 0.0 <= data["fisher_p"] <= 1.0 and data["channel"] in ("estimator-mediated", "allocation+estimator")
    names = {p.name for p in out.glob("*.png")}
    assert names >= {"capability_vs_lead.png", "capability_vs_separation.png", "readability_vs_lead.png",
                     "posterior_panels.png"}
    assert set(data["figures"]) == names
    err = capsys.readouterr().err
    assert "continuation probe:" in err and "rollouts" in err


def test_slow_keeper_returns_early_through_the_pipeline(tmp_path):
    out = tmp_path / "slow"
    # a keeper this slow must commit ~0.5 s before contact: tau_d > tau_c + latency = 0.25 s
    args = ["env.timing.initiator_delay_s=0.0", "dicmap.defer_leads_s=[0.8, 0.6, 0.4, 0.2]",
            "dicmap.branch_leads_s=[0.3, 0.2]"]
    assert dicmap.main(["--config", SMOKE, "--out", str(out), *args], env_factory=sliding_env(0.4)) == 0
    data = json.loads((out / "dicmap.json").read_text())
    assert data["status"] == "timing not certified" and data["timing_certified"] is False
    # Too slow to cover from any tried lead (tau_d undefined), or covering only from too early a lead.
    assert (data["tau_d"] is None and "tau_d undefined" in data["timing_reason"]) or \
        (data["delta_hat"] <= 0 and "delta_hat" in data["timing_reason"])
    assert data["p1"] is None and data["channel"] is None
    assert not (out / "posterior_panels.png").exists()


def _timing_inputs(tau_d_lead: float, latency: float) -> dicmap.TimingInputs:
    bins = tuple(dicmap.LeadBin(v, v, 0.5 + v, 10) for v in (0.5, 0.4, 0.3, 0.2))
    cells = []
    for b, revise in zip(bins, (10, 9, 2, 0), strict=True):
        for i in (0, 1):
            for y in (0, 1):
                cells.append(BranchCell(-b.lead, f"{i}->{y}", Count(10 if i == y else revise, 10), f"switch-{y}"))
    cap = dicmap.CapabilityData(bins, tuple(cells), ("0->0", "0->1", "1->0", "1->1"))
    dbins = tuple(dicmap.LeadBin(v, v, 0.5, 10) for v in (0.6, tau_d_lead, tau_d_lead - 0.1))
    deferral = dicmap.DeferralData(dbins, (Count(10, 10), Count(8, 10), Count(1, 10)), (1.5, 1.0, 0.9))
    reads = tuple(Read(b.lead, 1, 1) for b in bins)
    return dicmap.TimingInputs(cap, reads, deferral, 0.9, latency, 0.5, (0.3, 0.7))


def test_algorithm_gate_on_synthetic_inputs():
    def never() -> dicmap.CoverageAnalysis:
        raise AssertionError("the coverage step must not run when timing is not certified")

    # tau_c = 0.3 + (0.2 - 0.5)/(0.2 - 0.9) * 0.1 ~ 0.357 s; tau_d = 0.5 s; latency 0.1 → delta < 0
    timing = dicmap.analyse_timing(_timing_inputs(0.5, 0.1))
    assert timing.crossing.lead == pytest.approx(0.3 + 0.1 * 0.3 / 0.7) and timing.tau_d == 0.5
    assert timing.margin.delta < 0 and not timing.certified
    res = dicmap.algorithm_1(timing, never, _timing_inputs(0.5, 0.1).capability,
                             _timing_inputs(0.5, 0.1).deferral, 2)
    data = dicmap.report_json(res)
    assert data["status"] == dicmap.NOT_CERTIFIED and data["p1"] is None and data["timing_certified"] is False
    assert data["timing_classification"] == "initiator-can-react"
    ok = dicmap.analyse_timing(_timing_inputs(0.0, 0.1))
    assert ok.certified and ok.margin.delta == pytest.approx(ok.crossing.lead + 0.1)
    assert ok.m_g == pytest.approx(0.9 - 1.0)


def test_cli_smoke_config_with_hold_keeper(tmp_path):
    out = tmp_path / "hold"
    proc = _run(["--config", SMOKE, "--out", str(out)])
    assert proc.returncode == 0, proc.stderr
    data = json.loads((out / "dicmap.json").read_text())
    for key in KEYS:
        assert key in data, key
    assert data["status"] == "timing not certified" and "tau_d undefined" in data["timing_reason"]
    assert (out / "capability_vs_lead.png").exists() and (out / "config.yaml").exists()
    assert "[dicmap" in proc.stderr
    again = _run(["--config", SMOKE, "--out", str(out)])                 # no overwrite without --force
    assert again.returncode == 2 and "--force" in again.stderr and len(again.stderr.strip().splitlines()) == 1


@pytest.mark.parametrize("args,needle", [
    (["dicmap.eta=1.5"], "dicmap.eta"),
    (["dicmap.nonsense=1"], "dicmap.nonsense"),
    (["dicmap.kick=scripted", "env.skills.shooter=reference"], "dicmap.kick"),
    (["dicmap.scripted_contact_s=1.05"], "dicmap.scripted_contact_s"),
])
def test_bad_config_exits_2_with_one_line(tmp_path, args, needle):
    proc = _run(["--config", SMOKE, "--out", str(tmp_path / "x"), *args])
    assert proc.returncode == 2
    lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and needle in lines[0]
    assert not (tmp_path / "x").exists()


def test_missing_config_file_exits_2(tmp_path):
    proc = _run(["--config", str(tmp_path / "nope.yaml"), "--out", str(tmp_path / "x")])
    assert proc.returncode == 2 and "not found" in proc.stderr


def test_a_bad_argument_is_one_error_line_not_the_usage(tmp_path, usage_error):
    assert "--out" in usage_error(dicmap.main, ["--config", SMOKE], "python -m analysis.dicmap")
    assert "--froce" in usage_error(dicmap.main, ["--out", str(tmp_path / "x"), "--froce"], "python -m analysis.dicmap")
    assert not (tmp_path / "x").exists()
