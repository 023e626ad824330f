"""PSROLoop on matrix games: fake oracles pick pure strategies, a fake evaluator reads the game matrix."""

from __future__ import annotations

import json
from collections.abc import Mapping
from pathlib import Path

import numpy as np
import pytest

from configs.schema import LeagueConfig
from league.meta import MetaStrategy
from league.payoff import Role
from league.pool import LocalPolicyPool, PolicyPool
from league.psro import IterationStats, MatchEvaluator, OracleSnapshot, OracleTrainer, PSROLoop

# Save rates of rock-paper-scissors: responder action b beats initiator action a when b == a + 1 (mod 3).
RPS = 0.5 + 0.5 * np.array([[0.0, 1.0, -1.0], [-1.0, 0.0, 1.0], [1.0, -1.0, 0.0]])


def _action(pool: PolicyPool, role: Role, member_id: int) -> int:
    return int(pool.get(role, member_id).weights["action"][0])


class MatrixEvaluator:
    """Plays members by looking their pure actions up in the game matrix (exact for even n)."""

    def __init__(self, pool: PolicyPool, game: np.ndarray) -> None:
        self.pool, self.game, self.calls = pool, game, 0

    def evaluate(self, initiator_id: int, responder_id: int, n: int) -> tuple[int, int]:
        self.calls += 1
        rate = self.game[_action(self.pool, "initiator", initiator_id), _action(self.pool, "responder", responder_id)]
        return round(rate * n), n


class CyclingTrainer:
    """Each snapshot is the next pure action of each role: 0, 1, 2, 0, ..."""

    def __init__(self) -> None:
        self.actions = {"initiator": 0, "responder": 0}
        self.trained: list[int] = []

    def train(self, iteration: int, meta_strategy: MetaStrategy) -> None:
        self.trained.append(iteration)
        for role in self.actions:
            self.actions[role] = iteration % 3

    def snapshot(self) -> Mapping[Role, OracleSnapshot]:
        return {role: OracleSnapshot(weights={"action": np.array([a], dtype=np.int64)}, weights_version=len(self.trained),
                                     obs_shape=(1,), action_shape=(1,))
                for role, a in self.actions.items()}  # type: ignore[misc]


class BestResponseTrainer(CyclingTrainer):
    """An exact PSRO oracle: each role's next policy is a pure best response to the opponent's meta-mixture."""

    def __init__(self, pool: PolicyPool, game: np.ndarray) -> None:
        super().__init__()
        self.pool, self.game = pool, game

    def train(self, iteration: int, meta_strategy: MetaStrategy) -> None:
        self.trained.append(iteration)
        init_dist = np.zeros(self.game.shape[0])
        for i, p in enumerate(meta_strategy.initiator):
            init_dist[_action(self.pool, "initiator", i)] += p
        resp_dist = np.zeros(self.game.shape[1])
        for j, p in enumerate(meta_strategy.responder):
            resp_dist[_action(self.pool, "responder", j)] += p
        self.actions = {"initiator": int(np.argmin(self.game @ resp_dist)),
                        "responder": int(np.argmax(init_dist @ self.game))}


def _loop(tmp_path: Path, trainer_cls: type, **cfg: object) -> tuple[PSROLoop, LocalPolicyPool]:
    pool = LocalPolicyPool(tmp_path / "pool")
    trainer = trainer_cls(pool, RPS) if trainer_cls is BestResponseTrainer else trainer_cls()
    evaluator = MatrixEvaluator(pool, RPS)
    config = LeagueConfig(**{"meta_solver": "nash", "snapshot_every": 1, "eval_episodes": 8,  # type: ignore[arg-type]
                             "max_cell_halfwidth": 1.0, **cfg})
    return PSROLoop(config, pool, trainer, evaluator), pool


def test_fakes_satisfy_the_protocols(tmp_path: Path) -> None:
    pool = LocalPolicyPool(tmp_path)
    assert isinstance(CyclingTrainer(), OracleTrainer)
    assert isinstance(MatrixEvaluator(pool, RPS), MatchEvaluator)


def test_three_named_steps_fill_the_game_and_nash_is_uniform(tmp_path: Path) -> None:
    loop, pool = _loop(tmp_path, CyclingTrainer, iterations=2, archive_every=100)
    first = loop.initialize()
    assert first is not None and first.iteration == 0 and first.added == ("initiator-0000", "responder-0000")
    assert first.cells_evaluated == 1
    history = loop.run()
    assert [s.iteration for s in history] == [0, 1, 2]
    assert pool.payoffs.shape == (3, 3) and pool.payoffs.missing_cells() == []
    np.testing.assert_allclose(pool.payoffs.rates(), RPS)
    last = history[-1]
    np.testing.assert_allclose(last.meta_strategy.initiator, [1 / 3] * 3, atol=1e-9)
    np.testing.assert_allclose(last.meta_strategy.responder, [1 / 3] * 3, atol=1e-9)
    assert last.restricted_nashconv == pytest.approx(0.0, abs=1e-9)
    assert last.meta_value == pytest.approx(0.5)
    assert [s.cells_evaluated for s in history] == [1, 3, 5]  # only the new row and column each time
    assert loop.evaluator.calls == 9  # type: ignore[attr-defined]
    assert [m.parent_id for m in pool.members("responder")] == [None, 0, 1]
    assert [m.learner_iteration for m in pool.members("initiator")] == [0, 1, 2]
    # NashConv is measured on each iteration's empirical game, which the nash solver solves exactly.
    assert all(s.restricted_nashconv == pytest.approx(0.0, abs=1e-9) for s in history)


def test_best_response_psro_converges_on_rps(tmp_path: Path) -> None:
    loop, pool = _loop(tmp_path, BestResponseTrainer, iterations=6, archive_every=100)
    history = loop.run()
    covered = {_action(pool, "initiator", m.member_id) for m in pool.members("initiator")}
    assert covered == {0, 1, 2}
    strategy = history[-1].meta_strategy
    dist = np.zeros(3)
    for i, p in enumerate(strategy.initiator):
        dist[_action(pool, "initiator", i)] += p
    np.testing.assert_allclose(dist, [1 / 3] * 3, atol=1e-9)
    assert history[-1].restricted_nashconv == pytest.approx(0.0, abs=1e-9)


def test_snapshot_every_and_archive(tmp_path: Path) -> None:
    loop, pool = _loop(tmp_path, CyclingTrainer, iterations=4, snapshot_every=2, archive_every=4)
    history = loop.run()
    assert [s.added for s in history] == [("initiator-0000", "responder-0000"), (), ("initiator-0001",
                                          "responder-0001"), (), ("initiator-0002", "responder-0002")]
    assert loop.trainer.trained == [1, 2, 3, 4]  # type: ignore[attr-defined]
    assert pool.archive("initiator") == (0, 2) and pool.archive("responder") == (0, 2)
    assert [e.iteration for e in pool.archive_entries()] == [0, 0, 4, 4]
    # Newest responder (action 1 at iteration 4) against archived initiators (actions 0 and 1): (1 + 0.5) / 2.
    assert history[-1].responder_vs_archive == pytest.approx(0.75)
    # Newest initiator (action 1) against archived responders (actions 0 and 1): (0 + 0.5) / 2.
    assert history[-1].initiator_vs_archive == pytest.approx(0.25)


@pytest.mark.parametrize("solver", ["uniform", "replicator"])
def test_other_solvers_run(tmp_path: Path, solver: str) -> None:
    loop, _ = _loop(tmp_path, CyclingTrainer, iterations=2, meta_solver=solver, replicator_steps=500)
    last = loop.run()[-1]
    np.testing.assert_allclose(last.meta_strategy.initiator, [1 / 3] * 3, atol=0.02)
    assert last.restricted_nashconv < 0.05


def test_state_dict_round_trip_resumes(tmp_path: Path) -> None:
    loop, _ = _loop(tmp_path, CyclingTrainer, iterations=3)
    loop.initialize()
    loop.step()
    state = json.loads(json.dumps(loop.state_dict()))
    reopened = LocalPolicyPool(tmp_path / "pool")
    resumed = PSROLoop(loop.config, reopened, CyclingTrainer(), MatrixEvaluator(reopened, RPS))
    resumed.load_state_dict(state)
    assert resumed.iteration == 1
    assert [s.to_dict() for s in resumed.history] == [s.to_dict() for s in loop.history]
    np.testing.assert_allclose(resumed.meta_strategy.initiator, loop.meta_strategy.initiator)
    history = resumed.run()
    assert [s.iteration for s in history] == [0, 1, 2, 3]
    assert IterationStats.from_dict(history[-1].to_dict()).restricted_nashconv == history[-1].restricted_nashconv


def test_wide_cells_are_replayed_until_their_intervals_are_narrow(tmp_path: Path) -> None:
    """A cell whose Jeffreys half-width exceeds max_cell_halfwidth is played eval_episodes more, before the
    meta-solve, until it does not (or reaches max_cell_episodes); decided cells (rates 0 and 1) are not."""
    loop, pool = _loop(tmp_path, CyclingTrainer, iterations=1, max_cell_halfwidth=0.2, max_cell_episodes=64)
    loop.run()
    table = pool.payoffs
    n, hw = table.episodes(), table.halfwidths()
    assert (hw <= 0.2).all()
    even = np.isclose(RPS[:2, :2], 0.5)      # members play actions 0 and 1
    assert (n[even] == 24).all()                 # 4/8 -> 8/16 -> 12/24: half-width 0.32, 0.23, 0.19
    assert (n[~even] == 8).all()                 # 0/8 and 8/8 are narrow at once
    lo, hi = table.intervals()
    assert np.all(lo < hi) and np.all(lo[even] < 0.5) and np.all(hi[even] > 0.5)
    capped, pool2 = _loop(tmp_path / "capped", CyclingTrainer, iterations=1, max_cell_halfwidth=0.05,
                          max_cell_episodes=16)
    capped.run()
    assert pool2.payoffs.episodes().max() == 16      # replay stops at the cap


def test_bad_evaluator_results_are_rejected(tmp_path: Path) -> None:
    class Broken:
        def evaluate(self, initiator_id: int, responder_id: int, n: int) -> tuple[int, int]:
            return (n + 1, n)

    pool = LocalPolicyPool(tmp_path)
    loop = PSROLoop(LeagueConfig(), pool, CyclingTrainer(), Broken())
    with pytest.raises(ValueError, match="saved <= n"):
        loop.initialize()
