"""``python -m deploy.certs``: existing identity files are never replaced without --force."""

from deploy.certs import main


def _tree(root):
    return {p.name: p.read_bytes() for p in sorted(root.iterdir())}


def test_an_existing_identity_is_refused_before_anything_is_written(tmp_path, capsys):
    """One line naming the file, exit 2; the other names of the call are not issued either, so that the same
    call, once fixed, runs whole (and nothing that was there changes)."""
    out = tmp_path / "certs"
    assert main(["--out", str(out), "--names", "robot-go2"]) == 0
    capsys.readouterr()
    before = _tree(out)
    assert main(["--out", str(out), "--names", "operator,robot-go2"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: ") and str(out / "robot-go2.pem") in err[0], err
    assert _tree(out) == before                                   # no operator.pem / .key issued

    fresh = tmp_path / "fresh"
    assert main(["--out", str(fresh), "--names", "operator,Bad Name"]) == 2
    assert "Bad Name" in capsys.readouterr().err and not fresh.exists()    # no CA for a refused call


def test_force_replaces_the_identity_and_keeps_the_ca(tmp_path, capsys):
    out = tmp_path / "certs"
    assert main(["--out", str(out), "--names", "robot-go2"]) == 0
    before = _tree(out)
    assert main(["--out", str(out), "--names", "robot-go2", "--force"]) == 0
    after = _tree(out)
    assert after["ca.pem"] == before["ca.pem"] and after["robot-go2.pem"] != before["robot-go2.pem"]


def test_a_ca_key_without_its_certificate_is_refused_without_advising_force(tmp_path, capsys):
    """--force replaces identity files, never the CA: a ca.key left without its ca.pem is refused with what does
    help, and --force does not get past it."""
    out = tmp_path / "certs"
    out.mkdir()
    (out / "ca.key").write_bytes(b"an earlier CA's key")
    for force in ([], ["--force"]):
        assert main(["--out", str(out), "--names", "robot-go2", *force]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and str(out / "ca.key") in err[0] and "ca.pem" in err[0], err
        assert "--force" not in err[0], err[0]
    assert _tree(out) == {"ca.key": b"an earlier CA's key"}


def test_an_existing_identity_names_force(tmp_path, capsys):
    out = tmp_path / "certs"
    assert main(["--out", str(out), "--names", "operator"]) == 0
    capsys.readouterr()
    assert main(["--out", str(out), "--names", "operator"]) == 2
    assert "use --force" in capsys.readouterr().err
