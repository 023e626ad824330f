"""Base-estimator data from nominal rollouts: real PD-hold physics with a scripted kick at decision 3.

The reference shooting skill is not in the tree yet, so a PenaltyEnv subclass launches the ball ballistically
(``launch_ball``) at decision 3 toward a function of the shooter's current command. Labels must follow where
the ball really went, samples must stop at contact, and unusable episodes must be dropped.
"""

import json
import runpy
import sys

import numpy as np
import pytest

from actors import scoring
from actors.env import RESP_FRAME_BASE_DIM, PenaltyEnv
from actors.estimator_data import collect_estimator_data
from configs.loader import load
from configs.schema import RunConfig
from learners.estimator import EstimatorModel, load_data, main

HOLD = ["env.skills.shooter=hold", "env.skills.keeper=hold"]
KICK_DECISION = 3


class ScriptedKickEnv(PenaltyEnv):
    """Hold skills; right after decision ``KICK_DECISION`` the ball is launched toward ``aim(target_y)``."""

    def __init__(self, cfg, aim=lambda y: y):
        super().__init__(cfg)
        self.aim = aim
        self.kicked_at: list[float] = []       # the shooter's command when the ball left, per episode
        self.switches: list[int] = []

    def step(self, actions):
        out = super().step(actions)
        st = self.state
        if self.agents and st.decision == KICK_DECISION and not st.launched:
            p = self.cfg.pitch
            speed, z = 8.0, 0.3
            dt = p.goal_distance / speed
            y = self.aim(st.shooter_cmd.target_y)
            self.launch_ball(np.array([speed, y / dt, (z - p.ball_radius + 0.5 * scoring.GRAVITY * dt * dt) / dt]))
            self.kicked_at.append(st.shooter_cmd.target_y)
        if not self.agents:
            self.switches.append(st.switches)
        return out


def run_cfg(*overrides):
    return load(RunConfig, overrides=[*HOLD, *overrides])


def region_of(y, cfg):
    return int(np.argmin(np.abs(np.array(cfg.env.pitch.region_centers) - y)))


def test_labels_are_realized_sides_and_samples_stop_at_contact():
    cfg = run_cfg()
    env = ScriptedKickEnv(cfg.env)
    lines = []
    data = collect_estimator_data(cfg, seed=5, episodes=8, env=env, progress=lines.append)
    assert data.histories.shape == (8 * KICK_DECISION, cfg.env.timing.history_len, RESP_FRAME_BASE_DIM)
    assert data.histories.dtype == np.float32
    assert list(np.unique(data.groups)) == list(range(8))
    assert all((data.groups == g).sum() == KICK_DECISION for g in range(8))
    per_episode = [int(data.labels[data.groups == g][0]) for g in range(8)]
    assert per_episode == [region_of(y, cfg) for y in env.kicked_at]
    assert set(per_episode) == {0, 1}                              # the aim is drawn per episode
    assert len(lines) == 1 and "8/8 episodes" in lines[0] and "24 histories" in lines[0]
    again = collect_estimator_data(cfg, seed=5, episodes=8, env=ScriptedKickEnv(cfg.env), progress=None)
    assert np.array_equal(again.histories, data.histories) and np.array_equal(again.labels, data.labels)


def test_label_follows_the_ball_not_the_command():
    cfg = run_cfg()
    env = ScriptedKickEnv(cfg.env, aim=lambda y: -y)               # the ball goes to the other region
    data = collect_estimator_data(cfg, seed=1, episodes=4, env=env, progress=None)
    per_episode = [int(data.labels[data.groups == g][0]) for g in range(4)]
    assert per_episode == [1 - region_of(y, cfg) for y in env.kicked_at]


def test_unusable_episodes_are_dropped_and_all_decisions_option():
    cfg = run_cfg("learner.estimator_samples=all")
    env = ScriptedKickEnv(cfg.env, aim=lambda y: y if y > 0 else -2.0)   # region 0 kicks go wide
    lines = []
    data = collect_estimator_data(cfg, seed=2, episodes=6, env=env, progress=lines.append)
    kept = [g for g, y in enumerate(env.kicked_at) if y > 0]
    assert 0 < len(kept) < 6
    assert list(np.unique(data.groups)) == kept and set(data.labels) == {1}
    assert all((data.groups == g).sum() > KICK_DECISION for g in kept)   # decisions after contact too
    assert f"miss/outside: {6 - len(kept)}" in lines[-1]


def test_revisions_before_contact_only():
    cfg = run_cfg("learner.estimator_revision_prob=1.0")
    env = ScriptedKickEnv(cfg.env)
    data = collect_estimator_data(cfg, seed=3, episodes=4, env=env, progress=None)
    assert sum(env.switches) > 0                                   # the aim was revised...
    per_episode = [int(data.labels[data.groups == g][0]) for g in range(4)]
    assert per_episode == [region_of(y, cfg) for y in env.kicked_at]   # ...and frozen from the kick on


def test_no_kick_no_data():
    cfg = run_cfg()
    with pytest.raises(ValueError, match="no usable estimator samples from 2 episodes"):
        collect_estimator_data(cfg, seed=0, episodes=2, progress=None)   # PD-hold never touches the ball
    with pytest.raises(ValueError, match="at least 1 episode"):
        collect_estimator_data(cfg, seed=0, episodes=0)


def test_cli_trains_from_collected_data(tmp_path, capsys):
    config = tmp_path / "run.yaml"
    config.write_text("seed: 3\nlearner:\n  estimator_epochs: 5\n  estimator_episodes: 6\n")

    def collect(cfg, seed):
        return collect_estimator_data(cfg, seed, env=ScriptedKickEnv(cfg.env))

    out, saved = tmp_path / "est", tmp_path / "data.npz"
    assert main(["--config", str(config), "--out", str(out), "--save-data", str(saved), *HOLD], collect=collect) == 0
    report = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert report["num_train"] + report["num_val"] == 6 * KICK_DECISION
    model = EstimatorModel.load(out)
    assert model.obs_shape == (8, RESP_FRAME_BASE_DIM) and model.num_sides == 2
    assert load_data(saved).histories.shape == (6 * KICK_DECISION, 8, RESP_FRAME_BASE_DIM)


@pytest.mark.filterwarnings("ignore:'learners.estimator' found in sys.modules:RuntimeWarning")
def test_module_entry_wires_the_env_collector(tmp_path, monkeypatch, capsys):
    """``python -m learners.estimator`` without --data collects from the env (here: hold skills, so no kicks).

    Runs the module's ``__main__`` block in-process (as ``-m`` does), which saves re-importing torch and MuJoCo.
    """
    config = tmp_path / "run.yaml"
    config.write_text("learner:\n  estimator_episodes: 2\n")
    monkeypatch.setattr(sys, "argv", ["learners.estimator", "--config", str(config), "--out",
                                      str(tmp_path / "est"), *HOLD])
    with pytest.raises(SystemExit) as exit_info:
        runpy.run_module("learners.estimator", run_name="__main__", alter_sys=True)
    assert exit_info.value.code == 1
    err = capsys.readouterr().err
    assert "estimator data: 2/2 episodes" in err
    assert "no usable estimator samples" in err and "timeout/outside: 2" in err
    assert not (tmp_path / "est").exists()
