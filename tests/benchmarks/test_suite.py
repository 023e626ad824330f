"""python -m benchmarks: the JSON line carries every key, a failed section is reported, the reference PPO is
a PPO. Sub-benchmarks that need Ray or child processes are replaced by stand-ins here (the real run is the
README's table); the learner comparison runs for real on a tiny batch."""

from __future__ import annotations

import importlib
import json
import sys

import numpy as np
import pytest

bench = pytest.importorskip("benchmarks.__main__")


def _fake_sections(monkeypatch, fail: str | None = None) -> None:
    def make(name, keys):
        def fn(sizes):
            if name == fail:
                raise RuntimeError("boom")
            return {k: 1.5 for k in keys}
        return fn

    monkeypatch.setattr(bench, "SECTIONS", {n: (make(n, keys), keys) for n, (_, keys) in bench.SECTIONS.items()})


def test_json_line_has_every_key(monkeypatch, capsys):
    _fake_sections(monkeypatch)
    assert bench.main(["--quick", "--json"]) == 0
    out = capsys.readouterr().out.strip().splitlines()
    result = json.loads(out[-1])
    for key in bench.KEYS:
        assert result[key] == 1.5, key
    assert result["errors"] == []
    assert result["meta"]["quick"] is True
    assert result["goals_met"] == {"env.ratio >= 0.9": True, "league.ratio_ray1_local >= 0.95": True,
                                   "league.ratio_ray2_ray1 >= 1.8": False, "zenoh.rtt_p99_ms < 1.0": False}


def test_every_key_comes_from_a_section():
    owned = [k for _, keys in bench.SECTIONS.values() for k in keys]
    assert sorted(owned) == sorted(bench.KEYS)


def test_failed_section_is_null_and_exit_1(monkeypatch, capsys):
    _fake_sections(monkeypatch, fail="zenoh")
    assert bench.main(["--json"]) == 1
    cap = capsys.readouterr()
    result = json.loads(cap.out.strip().splitlines()[-1])
    assert result["zenoh.rtt_p99_ms"] is None and result["env.ratio"] == 1.5
    assert result["errors"] == ["zenoh: RuntimeError: boom"]
    assert "zenoh failed" in cap.err


def test_unknown_section_is_refused(capsys):
    with pytest.raises(SystemExit) as e:
        bench.main(["--only", "env,nope"])
    assert e.value.code == 2
    assert "unknown section(s) nope" in capsys.readouterr().err


@pytest.mark.parametrize("name", ["deferral_landscape", "deploy_latency", "env_throughput", "league_throughput",
                                  "probe_throughput", "qp_solvers", "responder_best_response"])
def test_a_bad_argument_is_one_error_line(name, monkeypatch, usage_error):
    """Each benchmark script refuses a bad argument in one line and exit 2, like every other CLI here."""
    module = importlib.import_module(f"benchmarks.{name}")
    monkeypatch.setattr(sys, "argv", [f"benchmarks/{name}.py", "--no-such-flag"])
    line = usage_error(lambda argv: module.main(), [], f"python benchmarks/{name}.py")
    assert "--no-such-flag" in line


def test_env_parts_split_the_step_and_leave_the_class_alone():
    """``env_throughput --parts``: the skills, the shooter's QP and the bookkeeping are timed on the env's own
    objects; with physics and the loop they make up the step."""
    from actors.env import PenaltyEnv
    from benchmarks.env_throughput import BOOKKEEPING, parts
    from configs.loader import load
    from configs.schema import RunConfig

    cfg = load(RunConfig, overrides=["env.skills.keeper=hold", "env.timing.max_episode_s=1.0"])
    env = PenaltyEnv(cfg.env)
    out = parts(env, [0])
    share = out["share"]
    assert out["ticks"] == round(1.0 * cfg.env.timing.control_hz)
    assert all(share[k] > 0 for k in ("shooter", "shooter_qp_solve", "keeper", "env_bookkeeping", "physics_and_loop"))
    assert share["shooter_qp_solve"] < share["shooter"]
    assert sum(share[k] for k in ("shooter", "keeper", "env_bookkeeping", "physics_and_loop")) == pytest.approx(1.0, abs=0.01)
    for cls in (type(env.shooter), type(env.keeper), PenaltyEnv):        # the wrappers sit on the instances only
        assert all(getattr(cls, n).__qualname__.startswith(cls.__name__) for n in ("act", *BOOKKEEPING)
                   if hasattr(cls, n))


def test_the_suite_refuses_a_bad_argument_in_one_line(usage_error):
    usage_error(bench.main, ["--no-such-flag"], "python -m benchmarks")


def _batch(n: int, rng: np.random.Generator):
    from learners.storage import TrajectoryBatch

    dones = rng.random(n) < 0.2
    truncated = dones & (rng.random(n) < 0.5)
    seg = rng.random(n) < 0.1
    seg[-1] = True
    return TrajectoryBatch(obs=rng.normal(size=(n, 4, 3)).astype(np.float32), actions=rng.integers(0, 3, n),
                           logp=np.full(n, np.log(1 / 3), np.float32), values=rng.normal(size=n).astype(np.float32),
                           rewards=rng.normal(size=n).astype(np.float32), dones=dones, truncated=truncated,
                           segment_ends=seg, bootstrap_values=rng.normal(size=n).astype(np.float32))


def test_reference_gae_matches_the_learners():
    from learners.storage import compute_gae

    batch = _batch(200, np.random.default_rng(0))
    adv, _ = compute_gae(batch, 0.97, 0.9)
    np.testing.assert_allclose(bench.reference_gae(batch, 0.97, 0.9), adv, rtol=1e-5, atol=1e-5)


def test_learner_vs_reference_runs_and_trains():
    from configs.schema import LearnerConfig
    from learners.model import ActorCritic, PolicySpec

    spec = PolicySpec(obs_shape=(4, 3), n_actions=3, hidden=(16, 16))
    batch = _batch(64, np.random.default_rng(1))
    r = bench.learner_vs_reference(spec, LearnerConfig(), batch, repeats=2)
    assert r["league.learner_samples_per_s"] > 0 and r["league.learner_vs_reference"] > 0
    model = ActorCritic.from_spec(spec, seed=0)
    before = [p.detach().clone() for p in model.parameters()]
    bench.reference_update(model, batch, 2, 2, 0.2, 0.99, 0.95, 1e-2, 0.5, 0.01, 0.5)
    assert any(not np.allclose(a.numpy(), b.detach().numpy()) for a, b in zip(before, model.parameters(), strict=True))
