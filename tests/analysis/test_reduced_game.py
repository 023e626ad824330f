"""Theorem 1 against hand-worked cases and an LP on Γ; the Jeffreys posterior against Table II; the CLI."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from analysis.reduced_game import (
    SymmetricCoverage,
    ceiling,
    ceiling_draws,
    check_concentration,
    coverage_matrix,
    exploitability,
    gain_draws,
    main,
    posterior,
    solve,
    solve_matrix_game,
)
from analysis.stats import Count

ROOT = Path(__file__).resolve().parents[2]

# (p1, p2, pc, K) → (V*, r, mu_bar, regime), worked by hand
CASES = [
    ((0.8, 0.2, 0.4, 2), (0.5, 1 / 3, 0.5, "uniform")),  # r = 0.2/0.6; V* = 0.2 + 0.6/2
    ((0.8, 0.2, 0.5, 2), (0.5, 0.5, 0.5, "uniform")),  # r = 1/K exactly
    ((0.8, 0.2, 0.65, 2), (0.65, 0.75, 0.75, "partial")),  # r = 0.45/0.6; V* = pC
    ((0.8, 0.2, 0.8, 2), (0.8, 1.0, 1.0, "pure")),  # pC = p1
    ((0.9, 0.3, 0.6, 3), (0.6, 0.5, 0.5, "partial")),  # r = 0.3/0.6 > 1/3
    ((0.9, 0.3, 0.4, 3), (0.5, 1 / 6, 1 / 3, "uniform")),  # V* = 0.3 + 0.6/3
    ((0.762, 0.667, 0.741, 2), (0.741, 0.074 / 0.095, 0.074 / 0.095, "partial")),  # paper v1 point values
]


@pytest.mark.parametrize(("params", "expected"), CASES)
def test_ceiling_hand_worked(params: tuple[float, float, float, int], expected: tuple) -> None:
    sol = solve(*params)
    value, r, mu_bar, regime = expected
    assert (sol.value, sol.r, sol.mu_bar) == pytest.approx((value, r, mu_bar))
    assert sol.regime == regime


@pytest.mark.parametrize(
    ("params", "m", "expl"),
    [
        ((0.8, 0.2, 0.4, 2), 0.8, 0.18),  # max(0.4, 0.2 + 0.6·0.8) − 0.5
        ((0.8, 0.2, 0.4, 2), 0.5, 0.0),
        ((0.8, 0.2, 0.65, 2), 0.9, 0.09),  # 0.74 − 0.65
        ((0.8, 0.2, 0.65, 2), 0.75, 0.0),  # on the ceiling
        ((0.8, 0.2, 0.65, 2), 0.7, 0.0),  # inside the optimal set
        ((0.8, 0.2, 0.8, 2), 1.0, 0.0),  # pure play allowed
        ((0.9, 0.3, 0.6, 3), 0.8, 0.18),  # 0.78 − 0.6
        ((0.9, 0.3, 0.4, 3), 1.0, 0.4),  # 0.9 − 0.5
    ],
)
def test_exploitability_hand_worked(params: tuple[float, float, float, int], m: float, expl: float) -> None:
    assert exploitability(SymmetricCoverage(*params), m) == pytest.approx(expl, abs=1e-12)


@pytest.mark.parametrize(
    ("params", "message"),
    [
        ((1.2, 0.2, 0.5, 2), "p1: probability"),
        ((0.8, -0.1, 0.5, 2), "p2: probability"),
        ((0.8, 0.2, float("nan"), 2), "pc: must be a finite"),
        ((0.8, 0.5, 0.4, 2), "p2 <= pc <= p1"),
        ((0.8, 0.2, 0.9, 2), "p2 <= pc <= p1"),
        ((0.5, 0.5, 0.5, 2), "p2 < p1"),
        ((0.8, 0.2, 0.5, 1), "K >= 2"),
        ((0.8, 0.2, 0.5, 2.0), "integer"),
    ],
)
def test_coverage_validation(params: tuple, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        SymmetricCoverage(*params)


def test_concentration_validation() -> None:
    cov = SymmetricCoverage(0.8, 0.2, 0.65, 3)
    assert check_concentration(1 / 3, 3) == pytest.approx(1 / 3)
    with pytest.raises(ValueError, match="1/K"):
        exploitability(cov, 0.3)
    with pytest.raises(ValueError, match="1/K"):
        exploitability(cov, 1.01)


def test_coverage_matrix_layout() -> None:
    sigma = coverage_matrix(SymmetricCoverage(0.8, 0.2, 0.65, 2))
    np.testing.assert_allclose(sigma, [[0.8, 0.2], [0.2, 0.8], [0.65, 0.65]])


def test_solve_matrix_game_textbook() -> None:
    pennies = solve_matrix_game(np.array([[1.0, -1.0], [-1.0, 1.0]]))
    assert pennies.value == pytest.approx(0.0, abs=1e-9)
    np.testing.assert_allclose(pennies.row, [0.5, 0.5], atol=1e-9)
    np.testing.assert_allclose(pennies.col, [0.5, 0.5], atol=1e-9)
    rps = solve_matrix_game(np.array([[0.0, -1.0, 1.0], [1.0, 0.0, -1.0], [-1.0, 1.0, 0.0]]))
    assert rps.value == pytest.approx(0.0, abs=1e-9)
    np.testing.assert_allclose(rps.col, [1 / 3] * 3, atol=1e-9)
    dominant = solve_matrix_game(np.array([[3.0, 2.0], [1.0, 0.0]]))  # row 0 dominates, col 1 dominates
    assert dominant.value == pytest.approx(2.0)
    with pytest.raises(ValueError):
        solve_matrix_game(np.array([1.0, 2.0]))


def _cases_for_lp() -> list[SymmetricCoverage]:
    rng = np.random.default_rng(7)
    covs = [SymmetricCoverage(*params) for params, _ in CASES]
    for _ in range(20):
        k = int(rng.integers(2, 5))
        p2, p1 = np.sort(rng.uniform(0.0, 1.0, 2))
        covs.append(SymmetricCoverage(float(p1), float(p2), float(rng.uniform(p2, p1)), k))
    return covs


@pytest.mark.parametrize("cov", _cases_for_lp())
def test_lp_on_full_game_matches_theorem_one(cov: SymmetricCoverage) -> None:
    sol = ceiling(cov)
    sigma = coverage_matrix(cov)
    lp = solve_matrix_game(sigma)
    assert lp.value == pytest.approx(sol.value, abs=1e-8)
    # the initiator's LP strategy lies in the optimal set {m(mu) <= mu_bar}
    assert lp.col.max() <= sol.mu_bar + 1e-7
    # and the optimal set is exactly {m <= mu_bar}: best-response value max_b sigma(b,.)·mu = V* + Expl(m)
    k = cov.k
    for m in np.linspace(1 / k, 1.0, 7):
        mu = np.full(k, (1 - m) / (k - 1))
        mu[0] = m
        best_response = float((sigma @ mu).max())
        assert best_response == pytest.approx(sol.value + exploitability(cov, float(m)), abs=1e-12)
        assert (best_response <= sol.value + 1e-12) == (m <= sol.mu_bar + 1e-12)


def test_vectorised_draw_functions() -> None:
    p1 = np.array([0.8, 0.8, 0.8])
    p2 = np.array([0.2, 0.2, 0.2])
    pc = np.array([0.1, 0.65, 0.95])  # below p2, interior, above p1
    r, mu = ceiling_draws(p1, p2, pc, 2)
    np.testing.assert_allclose(r, [0.0, 0.75, 1.0])
    np.testing.assert_allclose(mu, [0.5, 0.75, 1.0])
    np.testing.assert_allclose(gain_draws(p1, p2, pc, 0.9, 2), [0.74 - 0.5, 0.09, 0.0], atol=1e-12)
    with pytest.raises(ValueError, match="p2 < p1"):
        ceiling_draws(p2, p1, pc, 2)


def test_posterior_concentrates_on_point_values_with_large_n() -> None:
    res = posterior(Count(8000, 10000), Count(6500, 10000), Count(2000, 10000), m=0.9, draws=20_000, seed=1)
    assert res.run_a.mu_bar.median == pytest.approx(0.75, abs=0.005)
    assert res.run_a.gain.median == pytest.approx(0.09, abs=0.005)
    assert res.run_a.p_m_gt_mu == 1.0
    assert res.acceptance == 1.0 and res.draws == 20_000
    assert res.run_b is None and res.compare is None


def test_posterior_is_seeded_and_rejects_p2_ge_p1() -> None:
    a = posterior(Count(1, 2), Count(1, 2), Count(1, 2), m=0.6, draws=5000, seed=3)
    b = posterior(Count(1, 2), Count(1, 2), Count(1, 2), m=0.6, draws=5000, seed=3)
    assert a == b
    assert a.acceptance == pytest.approx(0.5, abs=0.03)  # p1, p2 iid: P(p2 < p1) = 1/2
    with pytest.raises(ValueError, match="nearly impossible"):
        posterior(Count(0, 500), Count(1, 2), Count(500, 500), m=0.6, draws=1000)
    with pytest.raises(ValueError, match="both pc_b and m_b"):
        posterior(Count(1, 2), Count(1, 2), Count(1, 2), m=0.6, pc_b=Count(1, 2))


def test_posterior_paper_table_two_anchor() -> None:
    """Table II: v1 (pC = 43/58, m = 0.850) and v2 (pC = 24/36, m = 0.917) with p1 = 16/21, p2 = 2/3."""
    res = posterior(
        Count(16, 21),
        Count(43, 58),
        Count(2, 3),
        m=0.850,
        pc_b=Count(24, 36),
        m_b=0.917,
        draws=40_000,
        seed=0,
    )
    v1, v2, c = res.run_a, res.run_b, res.compare
    assert v2 is not None and c is not None
    assert v1.mu_bar.median == pytest.approx(0.86, abs=0.03)
    assert (v1.mu_bar.lo, v1.mu_bar.hi) == pytest.approx((0.50, 1.00), abs=0.01)
    assert v1.gain.median == pytest.approx(0.0, abs=0.005)
    assert v1.gain.hi == pytest.approx(0.112, abs=0.02)
    assert v1.p_m_gt_mu == pytest.approx(0.51, abs=0.04)
    assert v2.mu_bar.median == pytest.approx(0.57, abs=0.04)
    assert (v2.mu_bar.lo, v2.mu_bar.hi) == pytest.approx((0.50, 1.00), abs=0.01)
    assert v2.gain.median == pytest.approx(0.042, abs=0.015)
    assert v2.gain.hi == pytest.approx(0.191, abs=0.02)
    assert v2.p_m_gt_mu == pytest.approx(0.78, abs=0.04)
    assert c.p_pc_lower == pytest.approx(0.78, abs=0.04)
    assert c.p_gain_higher == pytest.approx(0.74, abs=0.04)
    # the paper's 0.87 "lower ceiling" counts ties (both ceilings clipped at 1/K or 1) as lower
    assert c.p_mu_not_higher == pytest.approx(0.87, abs=0.04)
    assert c.p_mu_lower == pytest.approx(0.54, abs=0.04)


# ------------------------------------------------------------------------------------------------ CLI
def _cli(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "analysis.reduced_game", *args],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=60,
    )


def test_cli_solve_json() -> None:
    out = _cli("solve", "--p1", "0.8", "--p2", "0.2", "--pc", "0.65", "--k", "2", "--m", "0.9", "--json")
    assert out.returncode == 0, out.stderr
    data = json.loads(out.stdout)
    assert set(data) == {"value", "r", "mu_bar", "regime", "expl"}
    assert (data["value"], data["r"], data["mu_bar"], data["expl"]) == pytest.approx((0.65, 0.75, 0.75, 0.09))
    assert data["regime"] == "partial"


def test_cli_posterior_json_two_runs() -> None:
    out = _cli(
        "posterior", "--p1", "16/21", "--pc", "43/58", "--p2", "2/3", "--m", "0.85",
        "--pc-b", "24/36", "--m-b", "0.917", "--draws", "20000", "--seed", "0", "--json",
    )  # fmt: skip
    assert out.returncode == 0, out.stderr
    data = json.loads(out.stdout)
    assert {"mu_bar", "gain", "p_m_gt_mu", "run_b", "compare"} <= set(data)
    for run in (data, data["run_b"]):
        assert set(run["mu_bar"]) == set(run["gain"]) == {"median", "lo", "hi"}
    assert {"p_pc_lower", "p_mu_lower", "p_gain_higher"} <= set(data["compare"])
    assert data["run_b"]["p_m_gt_mu"] == pytest.approx(0.78, abs=0.04)


@pytest.mark.parametrize(
    ("args", "line"),
    [
        (
            ["posterior", "--p1", "5/3", "--pc", "43/58", "--p2", "2/3", "--m", "0.85"],
            "error: --p1: k=5 > n=3",
        ),
        (["posterior", "--p1", "16/21", "--pc", "4/0", "--p2", "2/3", "--m", "0.85"], "error: --pc: n=0"),
        (
            ["solve", "--p1", "1.2", "--p2", "0.2", "--pc", "0.5"],
            "error: --p1: probability must lie in [0, 1]",
        ),
        (["solve", "--p1", "0.8", "--p2", "0.2", "--pc", "0.5", "--k", "1"], "error: --k: need K >= 2"),
    ],
)
def test_cli_bad_values_exit_two_subprocess(args: list[str], line: str) -> None:
    out = _cli(*args)
    assert out.returncode == 2
    assert out.stdout == ""
    assert out.stderr.strip().splitlines() == [out.stderr.strip()]  # one line
    assert out.stderr.startswith(line)
    assert "Traceback" not in out.stderr


@pytest.mark.parametrize(
    ("args", "fragment"),
    [
        (["posterior", "--p1", "16/21", "--pc", "x/58", "--p2", "2/3", "--m", "0.85"], "--pc: malformed"),
        (
            ["posterior", "--p1", "16/21", "--pc", "43/58", "--p2=-1/3", "--m", "0.85"],
            "--p2: k=-1 is negative",
        ),
        (["posterior", "--p1", "16/21", "--pc", "43/58", "--p2", "2/3", "--m", "0.3"], "--m: concentration"),
        (["posterior", "--p1", "1/2", "--pc", "1/2", "--p2", "1/2", "--m", "0.8", "--pc-b", "1/2"], "--m-b"),
        (["posterior", "--p1", "1/2", "--pc", "1/2", "--p2", "1/2", "--m", "0.8", "--draws", "1"], "--draws"),
        (["solve", "--p1", "0.8", "--p2", "0.5", "--pc", "0.4"], "p2 <= pc <= p1"),
        (["solve", "--p1", "0.8", "--p2", "0.2", "--pc", "0.5", "--m", "0.2"], "--m: concentration"),
    ],
)
def test_cli_bad_values_exit_two_in_process(
    args: list[str], fragment: str, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(args) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and fragment in err and err.count("\n") == 1


def test_cli_argparse_errors_exit_two() -> None:
    out = _cli("solve", "--p1", "0.8")
    assert out.returncode == 2 and "required" in out.stderr
    with pytest.raises(SystemExit) as exc:
        main(["solve", "--p1", "0.8", "--p2", "0.2", "--pc", "0.5", "--k", "two"])
    assert exc.value.code == 2


def test_cli_argparse_errors_are_one_error_line_not_the_usage(usage_error) -> None:
    prog = "python -m analysis.reduced_game"
    assert "cmd" in usage_error(main, [], prog)
    assert "--p2" in usage_error(main, ["solve", "--p1", "0.8"], f"{prog} solve")
    assert "--k" in usage_error(main, ["solve", "--p1", "0.8", "--p2", "0.2", "--pc", "0.5", "--k", "two"],
                                f"{prog} solve")


def test_cli_text_summary(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["solve", "--p1", "0.8", "--p2", "0.2", "--pc", "0.4", "--m", "0.8"]) == 0
    text = capsys.readouterr().out
    assert "regime = uniform" in text and "Expl(m=0.800) = 0.1800" in text
    assert main(["posterior", "--p1", "16/21", "--pc", "43/58", "--p2", "2/3", "--m", "0.85",
                 "--pc-b", "24/36", "--m-b", "0.917", "--draws", "2000"]) == 0  # fmt: skip
    text = capsys.readouterr().out
    assert "run a" in text and "run b" in text and "b vs a" in text
