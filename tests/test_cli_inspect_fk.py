"""``retarget inspect`` and ``retarget fk`` through typer's CliRunner."""

from __future__ import annotations

import numpy as np
from typer.testing import CliRunner

from retarget.acclaim import read_amc, read_asf
from retarget.cli.app import app
from retarget.kinematics import motion_fk
from tests.conftest import cmu_path

runner = CliRunner()


def test_inspect_lists_bones_and_clip():
    r = runner.invoke(app, ["inspect", str(cmu_path("02.asf")), str(cmu_path("02_01.amc"))])
    assert r.exit_code == 0, r.output
    assert "31 bones" in r.output and "0.056444 m per unit" in r.output
    assert "lfemur" in r.output and "(-160 20) (-70 70) (-60 70)" in r.output
    assert "343 frames" in r.output and "2.858 s" in r.output


def test_fk_writes_design_arrays(tmp_path):
    out = tmp_path / "fk.npz"
    r = runner.invoke(app, ["fk", str(cmu_path("02.asf")), str(cmu_path("02_01.amc")), "-o", str(out), "--frames", "0,10,99"])
    assert r.exit_code == 0, r.output
    d = np.load(out)
    assert d["bones"].shape == (31,) and d["bones"][0] == "root"
    assert d["parents"].dtype.kind == "i" and d["parents"][0] == -1
    np.testing.assert_array_equal(d["frames"], [0, 10, 99])
    assert d["start"].shape == (3, 31, 3) and d["end"].shape == (3, 31, 3) and d["rotation"].shape == (3, 31, 3, 3)
    sk = read_asf(cmu_path("02.asf"))
    pose = motion_fk(sk, read_amc(cmu_path("02_01.amc"), sk).take([0, 10, 99]))
    np.testing.assert_allclose(d["end"], pose.end * sk.metres_per_unit, atol=1e-12)
    r = runner.invoke(app, ["fk", str(cmu_path("02.asf")), str(cmu_path("02_01.amc")), "-o", str(out), "--units", "file"])
    assert r.exit_code == 0
    assert np.load(out)["end"].shape == (343, 31, 3)
    np.testing.assert_allclose(np.load(out)["end"][99], pose.end[2], atol=1e-12)


def test_bad_input_is_one_line_exit_1(tmp_path):
    bad = tmp_path / "bad.amc"
    bad.write_text(":FULLY-SPECIFIED\n:DEGREES\n1\nroot 0 0 0 0 0 0\nlfemur 1 2\n")
    r = runner.invoke(app, ["fk", str(cmu_path("02.asf")), str(bad), "-o", str(tmp_path / "x.npz")])
    assert r.exit_code == 1
    assert r.output.strip() == "error: bad.amc:5: 'lfemur' needs 3 values, got 2"
    assert "Traceback" not in r.output
    assert not (tmp_path / "x.npz").exists()
    r = runner.invoke(app, ["inspect", str(tmp_path / "missing.asf")])
    assert r.exit_code == 1 and "no such file" in r.output


def test_bad_frames_option_is_usage_error(tmp_path):
    r = runner.invoke(app, ["fk", str(cmu_path("02.asf")), str(cmu_path("02_01.amc")), "-o", str(tmp_path / "x.npz"),
                            "--frames", "0,400"])
    assert r.exit_code == 2 and "frame 400 is outside the clip (0..342)" in r.output


def test_help_texts_keep_their_brackets():
    out = " ".join(runner.invoke(app, ["run", "--help"]).output.split())  # unwrap
    assert "overrides [input] clips" in out and "[default: CPU count]" in out
