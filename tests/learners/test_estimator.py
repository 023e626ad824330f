"""The base intent estimator f_ω."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from configs.schema import LearnerConfig
from learners.estimator import (
    META_FILE,
    WEIGHTS_FILE,
    EstimatorLoadError,
    EstimatorModel,
    main,
    split_indices,
    train_estimator,
)

CFG = LearnerConfig(estimator_hidden=(16,), estimator_epochs=15, estimator_lr=1e-2, estimator_batch_size=64)


def synthetic(num_episodes: int = 60, steps: int = 6, history: int = 4, obs_dim: int = 3, k: int = 3, seed: int = 0):
    """Episodes whose side Y sets the level of feature 0 (noisy per frame, clear over the history), plus an
    irrelevant feature with a large offset (the normaliser must cope). Every step is one labelled history."""
    rng = np.random.default_rng(seed)
    levels = np.linspace(-1.0, 1.0, k)
    histories, labels, groups = [], [], []
    for ep in range(num_episodes):
        y = int(rng.integers(k))
        for _ in range(steps):
            h = rng.normal(scale=0.4, size=(history, obs_dim))
            h[:, 0] += levels[y]
            h[:, 1] += 50.0
            histories.append(h)
            labels.append(y)
            groups.append(ep)
    return np.array(histories, dtype=np.float32), np.array(labels), np.array(groups)


def test_learns_separable_problem_and_round_trips(tmp_path):
    x, y, g = synthetic()
    model = train_estimator(x, y, CFG, num_sides=3, seed=0, groups=g)
    assert model.report is not None
    assert model.report.val_accuracy > 0.9
    assert model.report.num_train + model.report.num_val == len(y)
    probs = model.predict(x[:10])
    assert probs.shape == (10, 3) and probs.dtype == np.float32
    np.testing.assert_allclose(probs.sum(axis=1), 1.0, rtol=1e-5)

    out = model.save(tmp_path / "est")
    assert sorted(p.name for p in out.iterdir()) == [META_FILE, WEIGHTS_FILE]
    meta = json.loads((out / META_FILE).read_text())
    assert meta["obs_shape"] == [4, 3] and meta["num_sides"] == 3 and meta["hidden"] == [16]
    assert meta["report"]["val_accuracy"] == model.report.val_accuracy
    loaded = EstimatorModel.load(out)
    np.testing.assert_array_equal(loaded.predict(x), model.predict(x))
    assert loaded.report == model.report and loaded.num_sides == 3


def test_deterministic_in_seed():
    x, y, g = synthetic(num_episodes=20)
    a = train_estimator(x, y, CFG, num_sides=3, seed=4, groups=g)
    b = train_estimator(x, y, CFG, num_sides=3, seed=4, groups=g)
    np.testing.assert_array_equal(a.predict(x), b.predict(x))


def test_split_holds_out_whole_episodes():
    groups = np.repeat(np.arange(10), 5)
    train, val = split_indices(len(groups), 0.3, np.random.default_rng(0), groups)
    assert set(groups[train]).isdisjoint(groups[val])
    assert len(set(groups[val])) == 3 and len(train) + len(val) == 50
    with pytest.raises(ValueError):
        split_indices(5, 0.2, np.random.default_rng(0), np.zeros(5))


def test_bad_inputs():
    x, y, _ = synthetic(num_episodes=4)
    with pytest.raises(ValueError, match="labels"):
        train_estimator(x, y + 5, CFG, num_sides=3)
    with pytest.raises(ValueError, match="histories"):
        train_estimator(x[:, 0], y, CFG, num_sides=3)
    with pytest.raises(ValueError, match="histories"):
        train_estimator(x, y, CFG, num_sides=3).predict(x[:, :2])


def test_load_errors(tmp_path):
    x, y, g = synthetic(num_episodes=6)
    model = train_estimator(x, y, dataclasses.replace(CFG, estimator_epochs=1), num_sides=3, groups=g)
    with pytest.raises(EstimatorLoadError, match="not found"):
        EstimatorModel.load(tmp_path / "nowhere")

    d = model.save(tmp_path / "truncated")
    data = (d / WEIGHTS_FILE).read_bytes()
    (d / WEIGHTS_FILE).write_bytes(data[: len(data) // 3])
    with pytest.raises(EstimatorLoadError):
        EstimatorModel.load(d)

    d = model.save(tmp_path / "flipped")
    raw = bytearray((d / WEIGHTS_FILE).read_bytes())
    raw[-2] ^= 0xFF
    (d / WEIGHTS_FILE).write_bytes(bytes(raw))
    with pytest.raises(EstimatorLoadError, match="hash"):
        EstimatorModel.load(d)

    d = model.save(tmp_path / "badjson")
    (d / META_FILE).write_text("{not json")
    with pytest.raises(EstimatorLoadError, match="metadata"):
        EstimatorModel.load(d)

    d = model.save(tmp_path / "missingweights")
    (d / WEIGHTS_FILE).unlink()
    with pytest.raises(EstimatorLoadError, match="not found"):
        EstimatorModel.load(d)
    assert issubclass(EstimatorLoadError, ValueError)


def _cli_inputs(tmp_path, episodes: int, config_text: str):
    """(data.npz of synthetic histories, run.yaml with ``config_text``, an --out path) in ``tmp_path``."""
    x, y, g = synthetic(num_episodes=episodes, k=2)
    data = tmp_path / "data.npz"
    np.savez(data, histories=x, labels=y, groups=g)
    config = tmp_path / "run.yaml"
    config.write_text(config_text)
    return data, config, tmp_path / "est"


def test_main_trains_from_npz(tmp_path, capsys):
    data, config, out = _cli_inputs(tmp_path, 30, "seed: 1\nlearner:\n  estimator_epochs: 10\n  estimator_lr: 0.01\n")
    assert main(["--config", str(config), "--out", str(out), "--data", str(data),
                 "learner.estimator_hidden=[8]"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["val_accuracy"] > 0.9
    loaded = EstimatorModel.load(out)
    assert loaded.hidden == (8,) and loaded.num_sides == 2

    fresh = tmp_path / "est2"
    assert main(["--config", str(config), "--out", str(fresh)]) == 2        # no data source
    assert "no --data given" in capsys.readouterr().err
    with pytest.raises(SystemExit) as exit_info:                              # config error: exit 2
        main(["--config", str(config), "--out", str(fresh), "learner.estimator_epochs=0"])
    assert exit_info.value.code == 2


def test_main_refuses_an_out_that_holds_an_estimator_before_collecting(tmp_path, capsys):
    """A second training into the same --out (the directory a run's env.estimator names) is one line naming
    the file, exit 2, before the data collection starts; the trained estimator stays byte for byte."""
    data, config, out = _cli_inputs(tmp_path, 10, "learner:\n  estimator_epochs: 2\n")
    assert main(["--config", str(config), "--out", str(out), "--data", str(data)]) == 0
    capsys.readouterr()
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    assert sorted(before) == sorted([META_FILE, WEIGHTS_FILE])

    def collect(cfg, seed):
        raise AssertionError("collected data for an --out it must refuse")

    assert main(["--config", str(config), "--out", str(out)], collect=collect) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: ") and str(out / META_FILE) in err[0], err
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before

    (out / META_FILE).unlink()                 # half an estimator is still one: the weights are not replaced
    assert main(["--config", str(config), "--out", str(out), "--data", str(data)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and str(out / WEIGHTS_FILE) in err[0], err
    assert {p.name: p.read_bytes() for p in out.iterdir()} == {WEIGHTS_FILE: before[WEIGHTS_FILE]}

    not_a_dir = tmp_path / "file"
    not_a_dir.write_bytes(b"not a directory")
    assert main(["--config", str(config), "--out", str(not_a_dir), "--data", str(data)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and f"--out {not_a_dir} exists and is not a directory" in err[0], err
    assert not_a_dir.read_bytes() == b"not a directory"


def test_main_refuses_an_existing_save_data_file_before_collecting(tmp_path, capsys):
    config = tmp_path / "run.yaml"
    config.write_text("learner:\n  estimator_epochs: 2\n")
    saved = tmp_path / "data.npz"
    saved.write_bytes(b"minutes of collected rollouts")

    def collect(cfg, seed):
        raise AssertionError("collected data for a --save-data it must refuse")

    out = tmp_path / "est"
    assert main(["--config", str(config), "--out", str(out), "--save-data", str(saved)], collect=collect) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: ") and str(saved) in err[0], err
    assert saved.read_bytes() == b"minutes of collected rollouts"
    assert not out.exists()


def test_main_uses_the_collector(tmp_path, capsys):
    x, y, g = synthetic(num_episodes=10, k=2)
    config = tmp_path / "run.yaml"
    config.write_text("learner:\n  estimator_epochs: 2\n")
    seen = []

    def collect(cfg, seed):
        from learners.estimator import EstimatorData
        seen.append((cfg.env.pitch.num_regions, seed))
        return EstimatorData(x, y, g)

    assert main(["--config", str(config), "--out", str(tmp_path / "e"), "learner.estimator_samples=all"],
                collect=collect) == 0
    assert seen == [(2, 0)]
    meta = json.loads((tmp_path / "e" / META_FILE).read_text())
    assert meta["data"] == {"source": "collection", "samples": "all", "revision_prob": 0.0, "episodes": 200}


def test_main_records_a_data_file_as_such(tmp_path):
    x, y, g = synthetic(num_episodes=10, k=2)
    np.savez(tmp_path / "d.npz", histories=x, labels=y, groups=g)
    config = tmp_path / "run.yaml"
    config.write_text("learner:\n  estimator_epochs: 2\n")
    assert main(["--config", str(config), "--out", str(tmp_path / "e"), "--data", str(tmp_path / "d.npz")]) == 0
    meta = json.loads((tmp_path / "e" / META_FILE).read_text())
    assert meta["data"] == {"source": "file", "file": str(tmp_path / "d.npz")}


def test_the_lateral_head_learns_the_crossing_point_and_leaves_the_side_classifier_as_it_was(tmp_path):
    """Crossing points that feature 2 carries (y = 0.8 · level, per episode): the lateral head predicts them
    well on held-out episodes, survives a save / load, and the side classifier is bitwise the one trained
    without crossings (its own init and minibatch order)."""
    x, y, g = synthetic()
    rng = np.random.default_rng(5)
    cross = rng.uniform(-1.0, 1.0, size=g.max() + 1)[g]
    x = x.copy()
    x[:, :, 2] += cross[:, None]                                     # the crossing shows in feature 2
    cross[g == 3] = np.nan                                           # one episode without a known crossing
    plain = train_estimator(x, y, CFG, num_sides=3, seed=0, groups=g)
    model = train_estimator(x, y, CFG, num_sides=3, seed=0, groups=g, crossings=cross)
    np.testing.assert_array_equal(model.predict(x), plain.predict(x))
    assert not plain.has_lateral and model.has_lateral
    spread = float(np.nanmean(np.abs(cross - np.nanmean(cross))))
    assert model.report.lateral_val_mae < 0.35 * spread, (model.report, spread)
    loaded = EstimatorModel.load(model.save(tmp_path / "est"))
    np.testing.assert_array_equal(loaded.predict_lateral(x[:20]), model.predict_lateral(x[:20]))
    assert loaded.report == model.report
    with pytest.raises(ValueError, match="no lateral head"):
        plain.predict_lateral(x[:2])
    with pytest.raises(ValueError, match="crossings must have shape"):
        train_estimator(x, y, CFG, num_sides=3, groups=g, crossings=cross[:-1])
