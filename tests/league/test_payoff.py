"""PayoffTable: growth, counts, rates, missing cells and the JSON round trip."""

from __future__ import annotations

import json

import numpy as np
import pytest

from league.payoff import PayoffTable


def test_grows_per_role_and_tracks_missing_cells() -> None:
    t = PayoffTable()
    assert t.shape == (0, 0) and t.missing_cells() == []
    assert t.add("initiator") == 0
    assert t.missing_cells() == []  # no responders yet: no cells
    assert t.add("responder") == 0
    assert t.missing_cells() == [(0, 0)]
    t.record(0, 0, saved=3, n=4)
    assert t.add("initiator") == 1
    assert t.add("responder") == 1
    assert t.shape == (2, 2)
    assert t.missing_cells() == [(0, 1), (1, 0), (1, 1)]
    assert t.size("initiator") == 2 and t.size("responder") == 2


def test_record_accumulates_and_rates_are_nan_where_unplayed() -> None:
    t = PayoffTable(2, 1)
    t.record(0, 0, saved=3, n=4)
    t.record(0, 0, saved=1, n=4)
    rates = t.rates()
    assert rates[0, 0] == pytest.approx(0.5)
    assert np.isnan(rates[1, 0])
    assert t.saves().tolist() == [[4], [0]]
    assert t.episodes().tolist() == [[8], [0]]


def test_record_rejects_bad_counts_and_cells() -> None:
    t = PayoffTable(1, 1)
    with pytest.raises(ValueError):
        t.record(0, 0, saved=5, n=4)
    with pytest.raises(ValueError):
        t.record(0, 0, saved=0, n=0)
    with pytest.raises(IndexError):
        t.record(1, 0, saved=0, n=1)
    with pytest.raises(TypeError):
        t.record(0, 0, saved=0.5, n=1)  # type: ignore[arg-type]
    with pytest.raises(ValueError):
        t.add("goalkeeper")  # type: ignore[arg-type]


def test_copies_do_not_alias() -> None:
    t = PayoffTable(1, 1)
    c = t.copy()
    c.record(0, 0, saved=1, n=1)
    assert t.missing_cells() == [(0, 0)]
    t.saves()[0, 0] = 99
    assert t.saves()[0, 0] == 0


def test_json_round_trip() -> None:
    t = PayoffTable(2, 3)
    t.record(0, 2, saved=7, n=8)
    t.record(1, 0, saved=0, n=8)
    blob = json.loads(json.dumps(t.to_dict()))
    back = PayoffTable.from_dict(blob)
    assert back == t
    np.testing.assert_array_equal(back.rates(), t.rates())
    assert PayoffTable.from_dict(PayoffTable().to_dict()).shape == (0, 0)
    assert PayoffTable.from_dict(PayoffTable(2, 0).to_dict()).shape == (2, 0)


def test_from_dict_rejects_malformed_blobs() -> None:
    good = PayoffTable(1, 1).to_dict()
    with pytest.raises(ValueError, match="malformed"):
        PayoffTable.from_dict({k: v for k, v in good.items() if k != "saves"})
    with pytest.raises(ValueError):
        PayoffTable.from_dict({**good, "saves": [[2]], "episodes": [[1]]})
    with pytest.raises(ValueError):
        PayoffTable.from_dict({**good, "saves": [[0.5]]})
    with pytest.raises(ValueError, match="format"):
        PayoffTable.from_dict({**good, "format": 99})


def test_jeffreys_intervals_and_wide_cells() -> None:
    t = PayoffTable(2, 2)
    t.record(0, 0, saved=4, n=8)
    t.record(0, 1, saved=40, n=80)
    t.record(1, 0, saved=0, n=8)
    lo, hi = t.intervals()
    assert lo[0, 0] == pytest.approx(0.1990, abs=1e-3) and hi[0, 0] == pytest.approx(0.8010, abs=1e-3)
    assert hi[0, 1] - lo[0, 1] < hi[0, 0] - lo[0, 0]            # more episodes, narrower
    assert lo[1, 0] == pytest.approx(0.0, abs=1e-3) and 0.1 < hi[1, 0] < 0.3
    assert np.isnan(lo[1, 1]) and np.isinf(t.halfwidths()[1, 1])
    assert t.wide_cells(0.2) == [(0, 0)]                           # unplayed cells are missing, not wide
    assert t.wide_cells(0.05) == [(0, 0), (0, 1), (1, 0)]


# ---- what mutation testing left unchecked (docs/MUTATION.md)
def test_add_returns_the_new_index_and_appends_after_existing_members() -> None:
    t = PayoffTable()
    assert [t.add("initiator"), t.add("initiator"), t.add("responder"), t.add("responder")] == [0, 1, 0, 1]
    t.record(0, 0, saved=1, n=2)
    t.record(1, 1, saved=3, n=3)
    t.add("initiator")
    t.add("responder")
    assert t.episodes().tolist() == [[2, 0, 0], [0, 3, 0], [0, 0, 0]]


def test_negative_member_counts_are_refused_one_at_a_time() -> None:
    for shape in ((-1, 0), (0, -1)):
        with pytest.raises(ValueError, match=r"^member counts must be >= 0, got \("):
            PayoffTable(*shape)


def test_cells_just_outside_the_table_and_negative_indices_are_refused() -> None:
    t = PayoffTable(2, 3)
    for i, j in ((2, 0), (0, 3), (-1, 0), (0, -1)):
        with pytest.raises(IndexError, match=rf"^PayoffTable.record: cell \({i}, {j}\) is outside the 2x3 table$"):
            t.record(i, j, saved=0, n=1)
    assert t.episodes().sum() == 0


@pytest.mark.parametrize("name", ["i", "j", "saved", "n"])
def test_record_names_the_argument_that_is_not_an_int(name) -> None:
    args = {"i": 0, "j": 0, "saved": 0, "n": 1, name: 1.0}
    with pytest.raises(TypeError, match=rf"^PayoffTable.record: {name} must be an int, got float$"):
        PayoffTable(1, 1).record(**args)


def test_bad_counts_are_named() -> None:
    with pytest.raises(ValueError, match=r"^PayoffTable.record: need n >= 1 and 0 <= saved <= n, got saved=3, n=2$"):
        PayoffTable(1, 1).record(0, 0, saved=3, n=2)
    with pytest.raises(ValueError, match=r"^role must be one of \('initiator', 'responder'\), got 'keeper'$"):
        PayoffTable().add("keeper")  # type: ignore[arg-type]


def test_a_cell_played_once_has_a_rate_and_an_interval_and_unplayed_cells_warn_nothing() -> None:
    import warnings

    t = PayoffTable(1, 2)
    t.record(0, 0, saved=1, n=1)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        r = t.rates()
        lo, hi = t.intervals()
    assert r[0, 0] == 1.0 and np.isnan(r[0, 1])
    assert 0 < lo[0, 0] < hi[0, 0] <= 1 and np.isnan(lo[0, 1]) and np.isnan(hi[0, 1])
    d_lo, d_hi = t.intervals()
    e_lo, e_hi = t.intervals(0.95)
    np.testing.assert_array_equal(d_lo, e_lo)                           # the default level is 95 %
    np.testing.assert_array_equal(t.halfwidths(), t.halfwidths(0.95))
    assert t.halfwidths()[0, 1] == np.inf


def test_a_checkpoint_blob_of_format_1_still_loads_and_float_counts_do_not() -> None:
    blob = {"format": 1, "shape": [1, 2], "saves": [[1, 0]], "episodes": [[2, 0]]}
    t = PayoffTable.from_dict(blob)
    assert t.saves().tolist() == [[1, 0]] and t.to_dict() == blob
    with pytest.raises(ValueError, match=r"blob: counts must be integers, got dtype float64$"):
        PayoffTable.from_dict({**blob, "saves": [[1.5, 0.0]]})
