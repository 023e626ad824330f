"""``python -m actors.keeper_design``'s output file."""

from actors import keeper_design


def test_an_existing_json_is_refused_before_the_search(tmp_path, monkeypatch, capsys):
    """The result of minutes of search is not replaced by the next one: one line naming it, exit 2."""
    out = tmp_path / "dive.json"
    out.write_bytes(b'{"poses": "an earlier search"}')

    def search(*args, **kwargs):
        raise AssertionError("searched for a --json it must refuse")

    monkeypatch.setattr(keeper_design, "search", search)
    assert keeper_design.main(["--json", str(out), "--generations", "1"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: ") and str(out) in err[0], err
    assert out.read_bytes() == b'{"poses": "an earlier search"}'


def test_a_bad_argument_is_one_error_line_not_the_usage(tmp_path, monkeypatch, usage_error):
    """Both argparse's own refusals and the range check after it (ap.error) are one line, exit 2, before any search."""
    def search(*args, **kwargs):
        raise AssertionError("searched with arguments it must refuse")

    monkeypatch.setattr(keeper_design, "search", search)
    prog = "python -m actors.keeper_design"
    assert "--population" in usage_error(keeper_design.main, ["--population", "2"], prog)
    assert "--minutes" in usage_error(keeper_design.main, ["--minutes", "ten"], prog)
    assert "--sigma" in usage_error(keeper_design.main, ["--json", str(tmp_path / "d.json"), "--sigma", "0"], prog)
    assert not (tmp_path / "d.json").exists()


def test_a_new_json_is_written(tmp_path, monkeypatch, capsys):
    result = {"poses": [[0.0] * 12] * 3, "durations": [0.1, 0.1, 0.1], "score": 1.0, "rescore": 1.0,
              "rescore_outcomes": {}}
    monkeypatch.setattr(keeper_design, "search", lambda *args, **kwargs: result)
    out = tmp_path / "dive.json"
    assert keeper_design.main(["--json", str(out)]) == 0
    assert out.is_file() and '"score": 1.0' in out.read_text()

