"""The reactive-protocol extras: cumulative save, class-conditional Q / σ / g_y, terminal position, read lock."""

from __future__ import annotations

import math
from dataclasses import dataclass

import pytest

from analysis import repro_reactive as rx


@dataclass
class M:
    """A stand-in for actors.matches.MatchRecord with the fields the extras read."""

    outcome: str = "goal"
    side: int = 0
    read: int = 0
    index: int = 0
    t_commit: float = 3.8
    t_contact: float = 4.0
    crossing_y: float = math.nan
    keeper_y_end: float = math.nan
    estimator_reads: tuple = ()
    aim_changes: tuple = ()
    ball_path: tuple = ()
    decoy_side: int = -1
    lateral_reads: tuple = ()


def test_cumulative_save_runs_in_episode_order() -> None:
    ms = [M("goal", index=1), M("save", index=0), M("save", index=2), M("goal", index=3)]
    assert rx.cumulative_save(ms) == pytest.approx([1.0, 0.5, 2 / 3, 0.5])
    assert rx.cumulative_save([]) == []


def test_class_conditional_q_sigma_and_g_follow_the_definition() -> None:
    # true side 0: read 0 three times (2 saves), read 1 once (no save); true side 1: read 1 twice (1 save),
    # read 0 twice (1 save); plus a match with no read and one ending outside the regions (left out)
    ms = ([M("save", 0, 0)] * 2 + [M("goal", 0, 0), M("goal", 0, 1), M("save", 1, 1), M("goal", 1, 1),
          M("save", 1, 0), M("goal", 1, 0), M("save", 0, -1), M("miss", -1, 0)])
    cc = rx.class_conditional(ms, k=2)
    assert (cc["used"], cc["left_out"]) == (8, 2)
    assert cc["Q"][0][0]["value"] == pytest.approx(0.75) and cc["Q"][1][0]["value"] == pytest.approx(0.5)
    assert cc["sigma_diag"][0]["value"] == pytest.approx(2 / 3) and cc["sigma"][0][1]["value"] == 0.0
    # g_0 = 0.75 * 2/3 + 0.25 * 0 = 0.5 ; g_1 = 0.5 * 0.5 + 0.5 * 0.5 = 0.5
    assert [g["value"] for g in cc["g"]] == pytest.approx([0.5, 0.5])
    assert (cc["g"][0]["k"], cc["g"][0]["n"]) == (2, 4)
    assert cc["fisher_p"] == pytest.approx(1.0)
    lopsided = [M("save", 0, 0)] * 10 + [M("goal", 1, 1)] * 10
    assert rx.class_conditional(lopsided, 2)["fisher_p"] < 0.001
    assert rx.class_conditional([M("save", 0, 0)], 2)["g"][1] is None
    with pytest.raises(ValueError):
        rx.class_conditional(ms, k=1)


def test_terminal_position_pairs_crossing_and_keeper_where_both_exist() -> None:
    ms = [M("save", crossing_y=0.8, keeper_y_end=0.6), M("goal", crossing_y=-0.9, keeper_y_end=0.5),
          M("fall")]
    t = rx.terminal_position(ms)
    assert t["n"] == 2 and t["mean_abs_diff_m"] == pytest.approx((0.2 + 1.4) / 2)
    assert t["points"][1] == [-0.9, 0.5, "goal"]
    assert rx.terminal_position([M()])["mean_abs_diff_m"] is None


def test_read_lock_is_the_last_argmax_change_and_side_fixed_the_last_aim_change() -> None:
    reads = ((1.0, 0, 0.6), (0.8, 1, 0.7), (0.6, 1, 0.8), (0.4, 0, 0.9), (0.2, 0, 0.9))
    m = M(t_contact=4.0, estimator_reads=reads, aim_changes=(3.1, 3.5, 4.2))
    assert rx.read_lock_lead(m) == pytest.approx(0.4)
    assert rx.side_fixed_lead(m) == pytest.approx(0.5)          # the change at 4.2 s comes after contact
    steady = M(estimator_reads=((0.9, 1, 0.9), (0.3, 1, 0.9)))
    assert rx.read_lock_lead(steady) == pytest.approx(0.9) and rx.side_fixed_lead(steady) == pytest.approx(4.0)
    assert math.isnan(rx.read_lock_lead(M(t_contact=math.nan, estimator_reads=reads)))
    sr = rx.state_recording([m, steady, M("fall", t_contact=math.nan, ball_path=((0.0, 0.0),))])
    assert sr["read_lock_lead_s"]["n"] == 2 and sr["read_lock_lead_s"]["mean"] == pytest.approx(0.65)
    assert (sr["locked_after_fixed"]["k"], sr["locked_after_fixed"]["n"]) == (2, 2)
    assert (sr["revised"]["k"], sr["revised"]["n"]) == (1, 2)
    assert sr["commit_lead_s"]["mean"] == pytest.approx(0.2)
    assert sr["ball_paths"] == {"fall": [[[0.0, 0.0]]]} and sr["prediction_error"] is None


def test_lateral_prediction_error_by_lead_at_the_read_lock_and_before_contact() -> None:
    """|predicted − realized crossing| per 0.1 s lead bin, at the decision nearest the read lock and at the
    last decision before contact; episodes without a crossing or lateral reads are left out."""
    reads = ((1.0, 0, 0.6), (0.45, 1, 0.7), (0.05, 1, 0.9))             # argmax locks at lead 0.45 s
    a = M(crossing_y=0.5, estimator_reads=reads, lateral_reads=((0.95, 0.0), (0.45, 0.3), (0.05, 0.6)))
    b = M(crossing_y=-0.5, estimator_reads=((0.45, 0, 0.9),), lateral_reads=((0.45, -0.2), (0.15, -0.4)))
    out = rx.lateral_prediction_error([a, b, M(crossing_y=0.2), M(lateral_reads=((0.5, 0.1),))])
    assert out["episodes"] == 2
    assert out["last_before_contact_m"]["mean"] == pytest.approx((0.1 + 0.1) / 2)
    assert out["at_read_lock_m"]["mean"] == pytest.approx((0.2 + 0.3) / 2)
    by = {r["lead_lo_s"]: r for r in out["by_lead"]}
    assert by[0.4]["n"] == 2 and by[0.4]["mean"] == pytest.approx((0.2 + 0.3) / 2)
    assert by[0.9]["n"] == 1 and by[0.9]["mean"] == pytest.approx(0.5) and by[0.7]["n"] == 0
    assert out["mean_abs_error_m"]["n"] == 5
    assert rx.lateral_prediction_error([M(crossing_y=0.1)]) is None
    assert rx.state_recording([a])["prediction_error"]["episodes"] == 1


def test_decoy_breakdown_counts_per_lean_where_the_ball_went_and_what_was_read() -> None:
    # leaning to 1: the ball ends on side 0 three times (read 1 each time), on side 1 once (read 1);
    # leaning to 0: side 1 twice, read correctly; no-decoy matches are ignored
    ms = ([M("goal", 0, 1, decoy_side=1)] * 3 + [M("save", 1, 1, decoy_side=1)]
          + [M("save", 1, 1, decoy_side=0)] * 2 + [M("save", 0, 0)])
    d = rx.decoy_breakdown(ms, 2)
    assert d["1"]["episodes"] == 4 and (d["1"]["ball_away_from_lean"]["k"], d["1"]["ball_away_from_lean"]["n"]) == (3, 4)
    assert d["1"]["read_lean_side"]["k"] == 4 and d["1"]["read_correct"]["k"] == 1
    assert d["0"]["ball_away_from_lean"]["k"] == 2 and d["0"]["read_correct"]["k"] == 2
    assert rx.decoy_breakdown([M("save", 0, 0)], 2) is None
    from analysis.repro_report import _lean_sentence

    text = _lean_sentence(d)
    assert "leaning to region 1 (4 episodes) the ball ended on the other side in 3/4" in text
    assert "read the side it leaned to in 4/4 and the right side in 1/4" in text
