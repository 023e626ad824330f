from pathlib import Path

import pytest

from configs.loader import load
from configs.schema import RunConfig

CONFIGS = sorted(p for p in Path("configs").glob("*.yaml"))


@pytest.mark.parametrize("path", CONFIGS, ids=lambda p: p.name)
def test_shipped_configs_load(path):
    cfg = load(RunConfig, path)
    assert cfg.env.pitch.num_regions >= 2


def test_make_run_trains_the_estimator_the_default_config_names():
    """`make run` trains an estimator only where configs/default.yaml looks for one, with that config."""
    make = Path("Makefile").read_text()
    line = next(ln for ln in make.splitlines() if ln.startswith("ESTIMATOR :="))
    assert line.split(":=")[1].strip() == load(RunConfig, "configs/default.yaml").env.estimator
    assert "learners.estimator --config configs/default.yaml --out $(ESTIMATOR)" in make


def test_paper_betas():
    assert load(RunConfig, "configs/paper_v1.yaml").env.launch.beta == 0.8
    assert load(RunConfig, "configs/paper_v2.yaml").env.launch.beta == 0.9


@pytest.mark.parametrize("path", CONFIGS, ids=lambda p: p.name)
def test_shipped_configs_carry_no_hand_set_responder_prior(path):
    """The responder starts neutral everywhere: no key of a shipped config biases its first policy."""
    assert "defer_bias" not in path.read_text()
