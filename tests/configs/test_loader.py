import dataclasses
import subprocess
import sys

import pytest

from configs.loader import ConfigError, dump, load
from configs.schema import RunConfig


def test_defaults_are_the_paper_numbers():
    c = load(RunConfig)
    assert c.env.pitch.goal_distance == 7.5
    assert c.env.pitch.region_centers == (-0.85, 0.85)
    assert c.env.timing.substeps == 10 and c.env.timing.controls_per_decision == 5
    assert c.env.launch.beta == 0.8


@pytest.mark.parametrize("override,key", [
    ("env.launch.beta=0", "env.launch.beta"),
    ("env.launch.beta=-1", "env.launch.beta"),
    ("env.pitch.num_regions=1", "env.pitch.num_regions"),
    ("env.timing.physics_dt=0.003", "env.timing.physics_dt"),
    ("env.nonsense=1", "env.nonsense"),
    ("learner.lr=fast", "learner.lr"),
    ("learner.responder_defer_bias=3", "learner.responder_defer_bias"),     # gone: no hand-set prior
    ("learner.device=gpu", "learner.device"),
    ("learner.placement=cluster", "learner.placement"),
    ("league.max_cell_halfwidth=0", "league.max_cell_halfwidth"),
    ("league.max_cell_episodes=2", "league.max_cell_episodes"),
    ("league.meta_solver=best", "league.meta_solver"),
    ("learner.responder_entropy_scale=-1", "learner.responder_entropy_scale"),
    ("learner.desired_kl=0", "learner.desired_kl"),
    ("learner.lr_range=[0.01,0.001]", "learner.lr_range"),
    ("learner.lr_schedule=adaptive learner.lr=0.05", "learner.lr"),
])
def test_bad_values_name_the_key(override, key):
    with pytest.raises(ConfigError) as err:
        load(RunConfig, overrides=override.split())
    assert err.value.key == key


def test_yaml_errors_name_the_file(tmp_path):
    p = tmp_path / "bad.yaml"
    p.write_text("env:\n  pitch:\n    num_regions: 1\n    region_centers: [0.0]\n")
    with pytest.raises(ConfigError) as err:
        load(RunConfig, p)
    assert str(p) in str(err.value) and "env.pitch.num_regions" in str(err.value)
    with pytest.raises(ConfigError, match="not found"):
        load(RunConfig, tmp_path / "missing.yaml")


def test_round_trip(tmp_path):
    c = load(RunConfig, overrides=["learner.hidden=[16, 8]", "seed=3"])
    dump(c, tmp_path / "c.yaml")
    assert load(RunConfig, tmp_path / "c.yaml") == c


def test_cli_exits_2_with_one_line(tmp_path):
    p = tmp_path / "bad.yaml"
    p.write_text("env:\n  launch:\n    beta: -0.5\n")
    proc = subprocess.run([sys.executable, "-m", "actors.episode", "--config", str(p), "--json"],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2
    lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and "env.launch.beta" in lines[0] and str(p) in lines[0]
    assert proc.stdout == ""


def test_hazard_head_needs_a_keeping_wait():
    with pytest.raises(ConfigError, match="learner.responder_head.*wait_action: keep"):
        load(RunConfig, overrides=["learner.responder_head=hazard"])
    assert load(RunConfig, overrides=["learner.responder_head=hazard", "env.wait_action=keep"]).env.wait_action == "keep"


def test_the_responder_entropy_scale_scales_the_responders_coefficients_only():
    c = load(RunConfig, overrides=["learner.entropy_coef=0.02", "learner.entropy_coef_end=0.01",
                                   "learner.responder_entropy_scale=0.5"]).learner
    keeper, shooter = c.for_role("responder"), c.for_role("initiator")
    assert (keeper.entropy_coef, keeper.entropy_coef_end) == (0.01, 0.005)
    assert shooter == c and (shooter.entropy_coef, shooter.entropy_coef_end) == (0.02, 0.01)
    assert dataclasses.replace(keeper, entropy_coef=0.02, entropy_coef_end=0.01) == c     # nothing else moves
    constant = load(RunConfig, overrides=["learner.entropy_coef=0.02", "learner.responder_entropy_scale=0"])
    assert constant.learner.for_role("responder").entropy_coef == 0.0
    assert constant.learner.for_role("responder").entropy_coef_end is None
    assert load(RunConfig).learner.for_role("responder") == load(RunConfig).learner       # 1.0: unchanged
    with pytest.raises(ValueError, match="role"):
        c.for_role("keeper")
