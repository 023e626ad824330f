"""The pure functions of the reproduction report: match statistics, the mechanism checks and report.md."""

from __future__ import annotations

import math
from dataclasses import dataclass

import pytest

from analysis import repro_report as rr
from analysis.stats import Count


@dataclass
class M:
    """A stand-in for actors.matches.MatchRecord with the fields the report reads."""

    outcome: str = "goal"
    side: int = 0
    read: int = 0
    read_how: str = "confidence"
    t_commit: float = 1.0
    t_contact: float = 4.0
    keeper_fell: bool = False
    estimator_reads: tuple = ()


def test_outcome_rates_and_read_accuracy_count_every_match() -> None:
    ms = [M("save", 0, 0), M("goal", 1, 0), M("fall", -2, -1), M("save", 1, 1)]
    rates = rr.outcome_rates(ms)
    assert (rates["save"]["k"], rates["save"]["n"]) == (2, 4)
    assert rates["fall"]["k"] == 1 and rates["miss"]["k"] == 0
    acc = rr.read_accuracy(ms, k=2)          # the fall ends in no region: not counted
    assert (acc.k, acc.n) == (2, 3)
    assert rr.read_accuracy([M(side=-1)], k=2) is None


def test_deferral_coverage_counts_only_deferred_episodes_with_contact() -> None:
    ms = [M("save", read_how="deadline"), M("goal", read_how="deadline"), M("save", read_how="confidence"),
          M("save", read_how="flight", t_contact=math.nan), M("save", read_how="", read=-1)]
    c = rr.deferral_coverage(ms)
    assert (c.k, c.n) == (2, 3)
    assert rr.deferral_coverage([M(read_how="confidence")]) is None


def test_accuracy_vs_lead_bins_by_lead_and_skips_episodes_outside_the_regions() -> None:
    a = M(side=1, estimator_reads=((0.05, 1, 0.9), (0.15, 0, 0.6), (0.55, 1, 0.99)))
    b = M(side=0, estimator_reads=((0.07, 0, 0.9), (0.12, 0, 0.8)))
    c = M(side=-1, estimator_reads=((0.05, 1, 0.9),))      # centre: no label
    curve = rr.accuracy_vs_lead([a, b, c], k=2, edges=(0.0, 0.1, 0.2, 0.5, 1.0))
    assert [(x.lo, x.count.k, x.count.n) for x in curve] == [(0.0, 2, 2), (0.1, 1, 2), (0.5, 1, 1)]
    assert curve[0].confidence == pytest.approx(0.9)
    assert curve[0].lead == pytest.approx(0.06)
    assert rr.readable_lead(curve) == pytest.approx(0.06)   # the 0.1 bin (1/2) breaks the run up to contact


def test_check_readable_passes_only_beyond_the_commitment_lead() -> None:
    curve = [rr.LeadAccuracy(i / 10, i / 10 + 0.1, i / 10 + 0.05, Count(9, 10)) for i in range(6)]
    ok = rr.check_readable(curve, tau_c=0.3)
    assert ok["status"] == "pass" and ok["readable_lead_s"] == pytest.approx(0.55)
    assert rr.check_readable(curve, tau_c=0.7)["status"] == "fail"
    assert rr.check_readable(curve, tau_c=None)["status"] == "not measured"


def test_check_beta_needs_a_resolved_fall_in_coverage() -> None:
    assert rr.check_beta([0.8, 0.9, 1.0], [Count(45, 50), None, Count(10, 50)])["status"] == "pass"
    same = rr.check_beta([0.8, 1.0], [Count(25, 50), Count(25, 50)])
    assert same["status"] == "fail" and 0.4 < same["prob_lower"] < 0.6
    assert rr.check_beta([0.8, 1.0], [Count(1, 2), None])["status"] == "not measured"


def test_estimator_check_is_not_measured_without_f() -> None:
    assert rr.check_estimator_vs_deferral({"A/nominal": {}})["status"] == "not measured"


def test_core_hours_scale_measured_cost_to_the_paper_units() -> None:
    out = rr.core_hours({"matches": {"wall_s": 100.0, "units": 50}}, {"matches": 1000, "probe": 10}, cores=2)
    assert out["phases"]["matches"]["core_hours"] == pytest.approx(100 * 2 / 50 * 1000 / 3600)
    assert out["not_timed"] == ["probe"]


def test_probe_summary_pools_the_revision_columns() -> None:
    dic = {"t_c_lead_s": {"value": 0.2, "lo": 0.1, "hi": 0.3, "censored": "none"}, "sep_at_tc_m": 0.4,
           "eta_sensitivity": {"span_s": 0.05},
           "capability": {"leads_s": [0.1, 0.5], "separation_m": [0.5, 0.3], "episodes": [4, 4],
                          "outcomes": ["0->0", "0->1", "1->0", "1->1"],
                          "counts": [["2/2", "0/2", "1/2", "2/2"], ["2/2", "2/2", "2/2", "2/2"]]},
           "run": {"nominal_episodes": 4, "rollouts": 30}}
    s = rr.probe_summary(dic, [])
    assert [(r["lead_s"], r["k"], r["n"]) for r in s["capability_rows"]] == [(0.5, 4, 4), (0.1, 1, 4)]
    assert s["tau_c_s"] == 0.2 and s["estimator_acc_at_0.5"] is None


def test_beta_table_uses_the_given_tau_c_for_delta_hat() -> None:
    maps = {0.8: {"tau_d": 0.05, "M_G": 0.1, "pc": None}, 1.0: {"tau_d": 0.15, "M_G": 0.0}}
    replay = {0.8: [M("save", read_how="deadline")], 1.0: [M("goal", read_how="deadline")]}
    t = rr.beta_table([0.8, 1.0], maps, replay, tau_c=0.2, latency=0.1)
    assert t["delta_hat"] == pytest.approx([0.25, 0.15])
    assert [c["k"] for c in t["coverage"]] == [1, 0]


def _results() -> dict:
    cnt = rr.count_json(Count(3, 4))
    row = {"episodes": 4, "read_accuracy": cnt, "deferred": cnt, "uncommitted_at_contact": cnt,
           "deferral_coverage": cnt, "save": cnt, "goal": cnt, "miss": None, "fall": None, "timeout": None,
           "keeper_fell": cnt, "mean_commit_lead_s": 0.2}
    return {
        "run": {"budget": "tiny", "command": "python -m analysis.reproduce --budget tiny --out X", "commit": "abc",
                "wall_s": 10.0, "workers": 1, "backend": "serial", "machine": "test"},
        "estimator": {"path": "e", "trained_here": True, "num_train": 1, "num_val": 1, "val_accuracy": 0.5},
        "probe": {"tau_c_s": 0.2, "tau_c_lo": 0.1, "tau_c_hi": 0.3, "tau_c_censored": "none", "sep_at_tc_m": 0.4,
                  "eta_span_s": 0.05, "capability_rows": [], "estimator_acc_at_0.5": cnt,
                  "logistic_acc_at_0.5": 1.0, "nominal_episodes": 2, "rollouts": 10},
        "readability": {"bins": [], "readable_lead_s": None, "episodes": 0},
        "beta_replay": {"betas": [0.8, 1.0], "M_G": [0.1, None], "tau_d": [0.1, None],
                        "tau_d_censored": [False, False], "delta_hat": [0.2, None],
                        "interventional_pc": [cnt, None], "coverage": [cnt, None]},
        "responders": {f"{a}/{b}": row for a in "AD" for b in ("nominal", "feint")},
        "feint": {"deferral": cnt, "follow_early_read": cnt, "fisher_p": 1.0},
        "checks": {"a_readable_before_commitment": rr.check_readable([], 0.2),
                   "b_beta_lowers_coverage": rr.check_beta([0.8, 1.0], [Count(3, 4), None]),
                   "c_estimator_vs_deferral": rr.check_estimator_vs_deferral({})},
        "cost": rr.core_hours({"matches": {"wall_s": 5.0, "units": 5}}, {"matches": 10}, 1),
        "not_built": list(rr.NOT_BUILT),
    }


def test_render_markdown_names_the_checks_the_paper_and_what_is_missing() -> None:
    r = _results()
    r["sentences"] = rr.differences(r)
    md = rr.render_markdown(r)
    assert "python -m analysis.reproduce --budget tiny" in md and "Commit: `abc`" in md
    assert "0.741 (n = 58)" in md and "0.750 [" in md and "(3/4)" in md
    assert "**fail**" in md and md.count("**not measured**") == 2
    assert "Feint:" in md and "no difference" in md
    for item in rr.NOT_BUILT:
        assert item in md


def _row(read_k: int, save_k: int, n: int = 100) -> dict:
    return {"read_accuracy": rr.count_json(Count(read_k, n)), "save": rr.count_json(Count(save_k, n))}


def test_estimator_vs_deferral_needs_comparable_read_gains_and_a_resolved_save_gain() -> None:
    rows = {"A/reactive": _row(35, 24), "D/reactive": _row(73, 25), "F/reactive": _row(72, 47)}
    ok = rr.check_estimator_vs_deferral(rows)
    assert ok["status"] == "pass" and ok["comparable_read_gains"]
    assert ok["save_gain_estimator"] == pytest.approx(0.23)
    rows["F/reactive"] = _row(72, 26)           # same read gain, no save gain: fails
    assert rr.check_estimator_vs_deferral(rows)["status"] == "fail"
    rows["F/reactive"] = _row(40, 47)           # save gain but no comparable read gain: fails
    assert rr.check_estimator_vs_deferral(rows)["status"] == "fail"


def test_render_markdown_shows_e_and_the_reactive_extras() -> None:
    from analysis import repro_reactive as rx

    r = _results()
    row = r["responders"]["A/nominal"]
    for name in "ADEF":
        r["responders"][f"{name}/reactive"] = {**row, "revisions_per_episode": 0.5}
    ms = [M("save", 0, 0), M("goal", 1, 0), M("save", 1, 1)]
    for m in ms:
        m.index, m.crossing_y, m.keeper_y_end, m.aim_changes, m.ball_path = 0, 0.8, 0.5, (), ((0.0, 0.0),)
        m.estimator_reads = ((0.5, 0, 0.9), (0.3, m.side, 0.9))
    r["reactive"] = {name: rx.reactive_extras(ms, 2) for name in "EF"}
    r["sentences"] = rr.differences(r)
    md = rr.render_markdown(r)
    e_row = next(line for line in md.splitlines() if line.startswith("| E | 1050"))
    assert "not built" not in e_row and "(3/4)" in e_row
    assert "Channel at responder commitment" in md and "g_L 0.591" in md
    assert "| F | 3 (0) | y=0: 1.000" in md                   # Q_00 = 1/1
    assert "Terminal keeper position" in md and "| E | 3 | 0.300 |" in md
    assert "**State recording (F):**" in md and "Lateral prediction error: not measured" in md
    assert "revised before contact in 0/3 F episodes" in md
    assert "**Decoy (E vs D):**" in md
    assert "responder E" not in "".join(rr.NOT_BUILT)


def test_league_sentence_says_whether_the_keeper_saved_from_its_ready_stance():
    base = {"p1": "3/4", "p2": "1/10"}
    never = rr.league_table_sentence({**base, "runs": {"v1": {"pC": "0/6"}, "v2": {"pC": "0/2"}}})
    assert "still ready in 8 (36%), saving 0/8" in never and "uniform bound" in never
    waited = rr.league_table_sentence({**base, "runs": {"v1": {"pC": "5/6"}}})
    assert "saving 5/6 from there" in waited and "uniform bound" not in waited and "mostly read" in waited
    seldom = rr.league_table_sentence({**base, "runs": {"v1": {"pC": "1/6"}}})
    assert "seldom saved" in seldom and "mostly" not in seldom
    half = rr.league_table_sentence({**base, "runs": {"v1": {"pC": "3/6"}}})
    assert "about as often as not" in half and "seldom" not in half and "mostly" not in half


def test_the_lateral_prediction_error_line_gives_our_numbers_or_says_why_there_are_none():
    from analysis.repro_reactive import lateral_prediction_error

    @dataclass
    class _M:
        crossing_y: float
        lateral_reads: tuple
        estimator_reads: tuple = ((0.3, 1, 0.9),)
        t_contact: float = 4.0

    err = lateral_prediction_error([_M(0.5, ((0.35, 0.2), (0.05, 0.45))), _M(-0.5, ((0.35, -0.1), (0.05, -0.4)))])
    line = rr._lateral_sentence({"prediction_error": err})
    assert "0.075 ± 0.035 m (n = 2) at the last decision before contact" in line
    assert "0.350 ± 0.071 m (n = 2) 0.3–0.4 s before contact" in line
    none = rr._lateral_sentence({"prediction_error": None, "prediction_error_why": "no lateral head"})
    assert none == "Lateral prediction error: not measured (no lateral head)."
