"""DIC-Map timing against hand-worked grids: persistent commitment, η crossing, readability, Δ̂."""

from __future__ import annotations

import pytest
from scipy.stats import beta

from analysis.commitment import (
    BranchCell,
    Read,
    capability_table,
    commitment_time,
    deferral_lead,
    eta_crossing,
    eta_sensitivity,
    reachable_sets,
    readability,
    separation_at,
    spare_time_margin,
    timing_margin,
)
from analysis.stats import Count

TIMES = (0.0, 0.1, 0.2, 0.3, 0.4, 0.5)
T_CONTACT = 0.5


def _cells(left: list[int], right: list[int], n: int = 20) -> list[BranchCell]:
    cells = [BranchCell(t, "L", Count(k, n), "aim-L") for t, k in zip(TIMES, left, strict=True)]
    cells += [BranchCell(t, "R", Count(k, n), "aim-R") for t, k in zip(TIMES, right, strict=True)]
    return cells


# L drops from 0.95 to 0; R stays high until the end
LEFT = [19, 18, 15, 6, 1, 0]
RIGHT = [20, 20, 19, 19, 18, 17]


def test_capability_table_and_reachable_sets() -> None:
    table = capability_table(_cells(LEFT, RIGHT))
    assert table.times == TIMES
    assert table.outcomes == ("L", "R")
    assert table.estimate[:, 0].tolist() == pytest.approx([0.95, 0.9, 0.75, 0.3, 0.05, 0.0])
    ci = table.interval(3, "L")
    lo, hi = beta.ppf([0.025, 0.975], 6.5, 14.5)
    assert (ci.value, ci.lo, ci.hi) == pytest.approx((0.3, lo, hi))
    sets = reachable_sets(table, 0.5)
    assert sets == tuple([frozenset({"L", "R"})] * 3 + [frozenset({"R"})] * 3)
    with pytest.raises(ValueError):
        table.estimate[0, 0] = 0.0  # read-only


def test_capability_takes_sup_over_continuations() -> None:
    cells = [
        BranchCell(0.0, "L", Count(5, 10), "late-switch"),
        BranchCell(0.0, "L", Count(8, 10), "early-switch"),
        BranchCell(0.0, "L", Count(4, 5), "other"),  # same rate, smaller n: not kept
    ]
    table = capability_table(cells)
    assert table.estimate[0, 0] == pytest.approx(0.8)
    assert table.counts[0][0] == Count(8, 10)


def test_capability_table_rejects_holes() -> None:
    cells = [
        BranchCell(0.0, "L", Count(1, 2)),
        BranchCell(0.1, "L", Count(1, 2)),
        BranchCell(0.0, "R", Count(1, 2)),
    ]
    with pytest.raises(ValueError, match="'R' at t=0.1"):
        capability_table(cells)
    with pytest.raises(ValueError, match="no branch cells"):
        capability_table([])


def test_commitment_by_persistent_loss() -> None:
    table = capability_table(_cells(LEFT, RIGHT))
    res = commitment_time(table, ["L", "R"], eta=0.5, horizon=T_CONTACT)
    assert res.t_c == pytest.approx(0.3)
    assert res.lead == pytest.approx(0.2)
    assert res.index == 3 and res.committed
    assert res.last_all_reachable == pytest.approx(0.2)
    assert res.lost == frozenset({"L"})
    assert res.transient_losses == ()
    # a stricter threshold commits earlier: 0.75 < 0.8 at t = 0.2
    assert commitment_time(table, ["L", "R"], eta=0.8, horizon=T_CONTACT).t_c == pytest.approx(0.2)
    # a set that stays reachable: t^c = T
    never = commitment_time(table, ["R"], eta=0.5, horizon=0.6, t_contact=T_CONTACT)
    assert never.t_c == 0.6 and not never.committed and never.lost == frozenset()
    assert never.lead == pytest.approx(-0.1)


def test_transient_loss_is_not_commitment() -> None:
    dip = [19, 8, 15, 6, 1, 0]  # L dips below η at t = 0.1 and recovers at t = 0.2
    table = capability_table(_cells(dip, RIGHT))
    res = commitment_time(table, ["L", "R"], eta=0.5, horizon=T_CONTACT)
    assert res.t_c == pytest.approx(0.3)
    assert res.transient_losses == (0.1,)


def test_lost_from_the_start() -> None:
    table = capability_table(_cells([5, 4, 3, 2, 1, 0], RIGHT))
    res = commitment_time(table, ["L", "R"], eta=0.5, horizon=T_CONTACT)
    assert res.t_c == 0.0 and res.last_all_reachable is None and res.index == 0


def test_commitment_time_validation() -> None:
    table = capability_table(_cells(LEFT, RIGHT))
    with pytest.raises(ValueError, match="horizon"):
        commitment_time(table, ["L"], 0.5, horizon=0.4)
    with pytest.raises(ValueError, match="eta"):
        commitment_time(table, ["L"], 0.0, horizon=0.5)
    with pytest.raises(ValueError, match="not in capability table"):
        commitment_time(table, ["centre"], 0.5, horizon=0.5)
    with pytest.raises(ValueError, match="empty"):
        commitment_time(table, [], 0.5, horizon=0.5)


def test_eta_crossing_interpolates_the_joint_curve() -> None:
    table = capability_table(_cells(LEFT, RIGHT))
    cr = eta_crossing(table, ["L", "R"], 0.5, T_CONTACT)
    # min curve is L: 0.75 at t=0.2, 0.30 at t=0.3 → t* = 0.2 + 0.25/0.45 · 0.1
    t_star = 0.2 + 0.25 / 0.45 * 0.1
    assert cr.t == pytest.approx(t_star)
    assert cr.lead == pytest.approx(T_CONTACT - t_star)
    assert cr.censored == "none"

    def crossing(values: list[float]) -> float:
        i = max(j for j, v in enumerate(values) if v >= 0.5)
        return TIMES[i] + (values[i] - 0.5) / (values[i] - values[i + 1]) * (TIMES[i + 1] - TIMES[i])

    lo_curve = [float(beta.ppf(0.025, k + 0.5, 20 - k + 0.5)) for k in LEFT]
    hi_curve = [float(beta.ppf(0.975, k + 0.5, 20 - k + 0.5)) for k in LEFT]
    assert cr.lead_hi == pytest.approx(T_CONTACT - crossing(lo_curve))
    assert cr.lead_lo == pytest.approx(T_CONTACT - crossing(hi_curve))
    assert cr.lead_lo < cr.lead < cr.lead_hi


def test_eta_crossing_censoring() -> None:
    table = capability_table(_cells(LEFT, RIGHT))
    never = eta_crossing(table, ["R"], 0.5, T_CONTACT, horizon=0.6)
    assert never.censored == "never-lost" and never.t == 0.6
    early = capability_table(_cells([5, 4, 3, 2, 1, 0], RIGHT))
    assert eta_crossing(early, ["L"], 0.5, T_CONTACT).censored == "lost-before-grid"


def test_eta_sensitivity_on_a_linear_curve() -> None:
    # C_t(L) = 1 − 2t exactly on the grid → crossing t* = (1 − η)/2, lead = 0.5 − (1 − η)/2
    table = capability_table(_cells([10, 8, 6, 4, 2, 0], [10] * 6, n=10))
    sens = eta_sensitivity(table, ["L", "R"], T_CONTACT)
    assert sens.etas[0] == pytest.approx(0.3) and sens.etas[-1] == pytest.approx(0.7) and len(sens.etas) == 9
    for eta, lead in zip(sens.etas, sens.leads, strict=True):
        assert lead == pytest.approx(T_CONTACT - (1 - eta) / 2)
    assert sens.span == pytest.approx(0.2)
    assert eta_sensitivity(table, ["L"], T_CONTACT, etas=[0.5]).span == 0.0


def test_separation_at() -> None:
    times = [0.0, 0.1, 0.2, 0.3]
    sep = [1.0, 0.8, 0.6, 0.4]
    assert separation_at(0.25, times, sep) == pytest.approx(0.5)
    assert separation_at(0.0, times, sep) == pytest.approx(1.0)
    with pytest.raises(ValueError, match="outside"):
        separation_at(0.35, times, sep)
    with pytest.raises(ValueError, match="ascending"):
        separation_at(0.1, [0.0, 0.2, 0.1], [1.0, 0.8, 0.6])
    with pytest.raises(ValueError, match="3 values for 4 times"):
        separation_at(0.1, times, sep[:3])


def test_readability() -> None:
    reads = [Read(0.5, "L", "L")] * 4 + [Read(0.5, "R", "L"), Read(0.2, "L", "L")] + [Read(0.2, "R", "R")] * 4
    curve = readability(reads)
    assert curve.leads == (0.2, 0.5)
    assert curve.counts == (Count(5, 5), Count(4, 5))
    assert curve.accuracy[1].value == pytest.approx(0.8)
    assert curve.accuracy[0].lo < 1.0 == curve.accuracy[0].value
    with pytest.raises(ValueError):
        readability([])


def test_deferral_lead_and_spare_time() -> None:
    leads = [0.3, 0.2, 0.1, 0.0, -0.1, -0.2]
    cover = [Count(10, 10), Count(10, 10), Count(9, 10), Count(7, 10), Count(6, 10), Count(2, 10)]
    assert deferral_lead(leads, cover) == pytest.approx(-0.1)
    assert deferral_lead(leads, cover, eta=0.8) == pytest.approx(0.1)
    with pytest.raises(ValueError, match="undefined"):
        deferral_lead(leads, [Count(0, 10)] * 6)
    with pytest.raises(ValueError, match="cover cells"):
        deferral_lead(leads, cover[:2])
    assert spare_time_margin(0.9375, 0.8075) == pytest.approx(0.13)


def test_timing_margin_classification() -> None:
    # paper, beta = 0.8: tau^c = 0.29 s, l = 0.1 s and Δ̂ = 0.542 s imply tau^d = -0.152 s
    ok = timing_margin(0.29, -0.152, 0.1)
    assert ok.delta == pytest.approx(0.542)
    assert ok.classification == "no-reaction" and ok.status == "certified"
    assert ok.certified and not ok.initiator_can_react
    react = timing_margin(0.29, 0.5, 0.1)  # tau^d − l = 0.4 > tau^c
    assert react.delta == pytest.approx(-0.11)
    assert react.classification == "initiator-can-react" and react.status == "timing not certified"
    assert react.initiator_can_react
    edge = timing_margin(0.29, 0.39, 0.1)
    assert edge.delta == 0.0 and edge.classification == "boundary" and edge.status == "timing not certified"
    with pytest.raises(ValueError, match="latency"):
        timing_margin(0.29, 0.1, -0.1)
