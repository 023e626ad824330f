"""Meta-solvers and NashConv on small matrix games with known equilibria."""

from __future__ import annotations

import numpy as np
import pytest

from configs.schema import LeagueConfig
from league.meta import (
    META_SOLVERS,
    UNPLAYED_VALUE,
    MetaStrategy,
    game_value,
    make_meta_solver,
    nash,
    nashconv,
    prepare_payoffs,
    project_to_simplex,
    replicator,
    uniform,
)

# Keeper saves iff it guesses the shooter's side: matching pennies in save rates.
PENNIES = np.array([[1.0, 0.0], [0.0, 1.0]])
# Interior equilibrium: initiator x = (4/11, 7/11), responder y = (5/11, 6/11), value 0.5454...
INTERIOR = np.array([[0.9, 0.2], [0.3, 0.7]])
# Rock-paper-scissors as save rates: responder j beats initiator i when j == i + 1 (mod 3).
RPS = 0.5 + 0.5 * np.array([[0.0, 1.0, -1.0], [-1.0, 0.0, 1.0], [1.0, -1.0, 0.0]])


def test_nash_matching_pennies_is_half_half() -> None:
    s = nash(PENNIES)
    np.testing.assert_allclose(s.initiator, [0.5, 0.5], atol=1e-9)
    np.testing.assert_allclose(s.responder, [0.5, 0.5], atol=1e-9)
    assert nashconv(PENNIES, s) == pytest.approx(0.0, abs=1e-9)
    assert game_value(PENNIES, s) == pytest.approx(0.5)


def test_nash_interior_2x2_and_rps() -> None:
    s = nash(INTERIOR)
    np.testing.assert_allclose(s.initiator, [4 / 11, 7 / 11], atol=1e-9)
    np.testing.assert_allclose(s.responder, [5 / 11, 6 / 11], atol=1e-9)
    r = nash(RPS)
    np.testing.assert_allclose(r.initiator, [1 / 3] * 3, atol=1e-9)
    np.testing.assert_allclose(r.responder, [1 / 3] * 3, atol=1e-9)


def test_nash_gives_dominated_strategies_zero_weight() -> None:
    # Initiator row 2 concedes more saves than row 0 against every responder (dominated for the minimiser);
    # responder column 2 saves less than column 0 against every initiator (dominated for the maximiser).
    p = np.array([[0.8, 0.3, 0.1], [0.2, 0.7, 0.1], [0.9, 0.8, 0.5]])
    s = nash(p)
    assert s.initiator[2] == 0.0
    assert s.responder[2] == 0.0
    assert nashconv(p, s) == pytest.approx(0.0, abs=1e-9)


def test_nash_rectangular_and_single_cell() -> None:
    s = nash(np.array([[0.3]]))
    assert s.initiator.tolist() == [1.0] and s.responder.tolist() == [1.0]
    p = np.array([[0.1, 0.9, 0.5]])  # one initiator: the responder takes the best column
    s = nash(p)
    np.testing.assert_allclose(s.responder, [0.0, 1.0, 0.0], atol=1e-9)


def test_replicator_approaches_interior_nash_deterministically() -> None:
    a = replicator(INTERIOR, steps=2000, lr=0.1)
    b = replicator(INTERIOR, steps=2000, lr=0.1)
    np.testing.assert_array_equal(a.initiator, b.initiator)
    np.testing.assert_allclose(a.initiator, [4 / 11, 7 / 11], atol=0.01)
    np.testing.assert_allclose(a.responder, [5 / 11, 6 / 11], atol=0.01)
    assert nashconv(INTERIOR, a) < 0.01
    assert nashconv(INTERIOR, a) < nashconv(INTERIOR, uniform(INTERIOR))


def test_replicator_starves_a_dominated_strategy() -> None:
    p = np.array([[0.8, 0.3], [0.2, 0.7], [0.9, 0.8]])
    s = replicator(p, steps=2000, lr=0.1)
    assert s.initiator[2] < 0.02


def test_uniform_is_fictitious_self_play() -> None:
    s = uniform(np.zeros((3, 2)))
    np.testing.assert_allclose(s.initiator, [1 / 3] * 3)
    np.testing.assert_allclose(s.responder, [0.5, 0.5])


def test_nashconv_hand_worked_values() -> None:
    # x = (1, 0), y = (1, 0): value 1; the responder cannot gain (max of x^T P = 1), the initiator switches to
    # row 1 and concedes 0 (min of P y = 0): NashConv = 0 + 1 = 1.
    pure = MetaStrategy(initiator=np.array([1.0, 0.0]), responder=np.array([1.0, 0.0]))
    assert nashconv(PENNIES, pure) == pytest.approx(1.0)
    # x = (3/4, 1/4), y = (1/2, 1/2): value 1/2; x^T P = (3/4, 1/4) so the responder gains 1/4;
    # P y = (1/2, 1/2) so the initiator gains 0: NashConv = 1/4.
    mixed = MetaStrategy(initiator=np.array([0.75, 0.25]), responder=np.array([0.5, 0.5]))
    assert game_value(PENNIES, mixed) == pytest.approx(0.5)
    assert nashconv(PENNIES, mixed) == pytest.approx(0.25)
    assert nashconv(INTERIOR, uniform(INTERIOR)) > 0.0


def test_unplayed_cells_read_as_half() -> None:
    p = np.array([[1.0, np.nan], [0.0, 1.0]])
    np.testing.assert_array_equal(prepare_payoffs(p), [[1.0, UNPLAYED_VALUE], [0.0, 1.0]])
    s = nash(p)
    assert nashconv(p, s) == pytest.approx(0.0, abs=1e-9)
    assert np.isnan(p[0, 1])  # the input is not modified


def test_invalid_inputs_raise() -> None:
    with pytest.raises(ValueError, match="2-D"):
        nash(np.zeros(3))
    with pytest.raises(ValueError, match="infinite"):
        nash(np.array([[np.inf]]))
    with pytest.raises(ValueError, match="sum to 1"):
        MetaStrategy(initiator=np.array([0.5, 0.4]), responder=np.array([1.0]))
    with pytest.raises(ValueError, match="does not match"):
        nashconv(PENNIES, MetaStrategy(initiator=np.array([1.0]), responder=np.array([1.0])))


def test_meta_strategy_is_read_only_and_round_trips() -> None:
    src = np.array([0.25, 0.75])
    s = MetaStrategy(initiator=src, responder=np.array([1.0]))
    src[0] = 0.9
    assert s.initiator[0] == 0.25
    with pytest.raises(ValueError):
        s.initiator[0] = 0.5
    back = MetaStrategy.from_dict(s.to_dict())
    np.testing.assert_array_equal(back.initiator, s.initiator)


def test_registry_binds_config() -> None:
    assert set(META_SOLVERS) == {"uniform", "nash", "replicator"}
    assert make_meta_solver(LeagueConfig(meta_solver="nash")) is nash
    solve = make_meta_solver(LeagueConfig(meta_solver="replicator", replicator_steps=10, replicator_lr=0.05))
    expected = replicator(INTERIOR, steps=10, lr=0.05)
    np.testing.assert_array_equal(solve(INTERIOR).initiator, expected.initiator)


def test_simplex_projection() -> None:
    x = project_to_simplex(np.array([0.8, 0.6, -0.2]))
    np.testing.assert_allclose(x, [0.6, 0.4, 0.0])
    y = project_to_simplex(np.array([2.0, -1.0]), floor=0.1)
    np.testing.assert_allclose(y, [0.9, 0.1])


# ---- what mutation testing left unchecked (docs/MUTATION.md)
def test_an_unplayed_cell_is_an_even_save_rate() -> None:
    assert prepare_payoffs(np.array([[np.nan]]))[0, 0] == 0.5


def test_mixtures_are_renormalised_exactly_and_name_their_role() -> None:
    s = MetaStrategy(initiator=np.array([0.5, 0.5 + 5e-7]), responder=np.array([1.0 - 5e-7]))
    assert abs(s.initiator.sum() - 1.0) < 1e-15 and abs(s.responder.sum() - 1.0) < 1e-15
    assert isinstance(s.responder, np.ndarray) and not s.responder.flags.writeable
    for bad, what in (([[0.5, 0.5]], "non-empty 1-D"), ([], "non-empty 1-D"), ([np.nan, 1.0], "finite"),
                      ([1.5, -0.5], "non-negative"), ([0.5, 0.4], "sum to 1")):
        with pytest.raises(ValueError, match=rf"^responder mixture must .*{what}"):
            MetaStrategy(initiator=np.array([1.0]), responder=np.array(bad, dtype=float))
        with pytest.raises(ValueError, match=r"^initiator mixture"):
            MetaStrategy(initiator=np.array(bad, dtype=float), responder=np.array([1.0]))


def test_meta_strategy_fields_cannot_be_rebound() -> None:
    s = MetaStrategy(initiator=np.array([1.0]), responder=np.array([1.0]))
    with pytest.raises(AttributeError):
        s.initiator = np.array([1.0])  # type: ignore[misc]


def test_payoff_matrices_without_rows_or_columns_are_refused() -> None:
    for shape in ((0, 2), (2, 0)):
        with pytest.raises(ValueError, match=r"^payoff matrix must be 2-D with at least one row and column"):
            prepare_payoffs(np.zeros(shape))
    with pytest.raises(ValueError, match=r"^payoff matrix holds an infinite value$"):
        prepare_payoffs(np.array([[0.5, -np.inf]]))


def test_nash_strategies_sum_to_one_exactly() -> None:
    for p in (PENNIES, INTERIOR, RPS, np.array([[0.3, 0.9, 0.1], [0.8, 0.2, 0.6]])):
        s = nash(p)
        assert abs(s.initiator.sum() - 1.0) < 1e-12 and abs(s.responder.sum() - 1.0) < 1e-12
