"""What a new user runs into first (issue 18.6): output paths that cannot be written, a clip
beside another subject's skeleton, a target file with several bad rows, obstacles limited
to some clips, --version, the command list, and bone positions without Python."""

from __future__ import annotations

import json
import tomllib
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

import retarget
from retarget.contacts import MAX_LISTED_ROWS, read_target_file
from retarget.errors import ConfigError
from retarget.obstacles import obstacles_from_config
from tests.conftest import ROOT, cmu_path

ASF, AMC = str(cmu_path("02.asf")), str(cmu_path("02_01.amc"))


def cli(*args):
    from retarget.cli.app import app

    return CliRunner().invoke(app, [str(a) for a in args])


def one_line_error(res, code: int = 2) -> str:
    """The command's output, checked to be a single ``error: ...`` line (no traceback)."""
    assert res.exit_code == code, res.output
    assert res.exception is None or isinstance(res.exception, SystemExit), repr(res.exception)
    lines = res.output.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), res.output
    return lines[0]


# ------------------------------------------------------------ output paths
@pytest.fixture
def a_file(tmp_path) -> Path:
    p = tmp_path / "notes.txt"
    p.write_text("the user's own file\n")
    return p


def test_run_and_render_out_naming_a_file(tmp_path, a_file):
    job = tmp_path / "job.toml"
    job.write_text(f'[input]\nclips = "{cmu_path("02_01.amc").as_posix()}"\nskeleton = "{Path(ASF).as_posix()}"\n')
    for out in (a_file, a_file / "run"):
        line = one_line_error(cli("run", job, "--out", out, "--workers", 1))
        assert line.startswith("error: --out: ") and str(a_file) in line and "is a file" in line
    line = one_line_error(cli("render", ASF, AMC, "-o", a_file, "--no-video"))
    assert line == f"error: --out/-o: {a_file} is a file, not a folder (a missing folder is made)"
    line = one_line_error(cli("render", ASF, AMC, "-o", a_file / "previews", "--no-video"))
    assert line == f"error: --out/-o: {a_file} is a file, so the folder {a_file / 'previews'} cannot be made"
    assert a_file.read_text() == "the user's own file\n"  # left alone
    assert sorted(p.name for p in tmp_path.iterdir()) == ["job.toml", "notes.txt"]  # nothing written


def test_fk_and_export_outputs_under_a_file_or_naming_a_folder(tmp_path, a_file):
    folder = tmp_path / "folder.npz"
    folder.mkdir()
    line = one_line_error(cli("fk", ASF, AMC, "-o", a_file / "fk.npz"))
    assert line == f"error: -o/--out: {a_file} is a file, so {a_file / 'fk.npz'} cannot be written"
    line = one_line_error(cli("fk", ASF, AMC, "-o", folder))
    assert line == f"error: -o/--out: {folder} is a folder; give a file name"
    assert "--csv" in one_line_error(cli("fk", ASF, AMC, "--csv", folder))
    line = one_line_error(cli("export", AMC, "-s", ASF, "--to", a_file / "clip.bvh"))
    assert line.startswith(f"error: --to: {a_file} is a file")
    folder_bvh = tmp_path / "x.bvh"
    folder_bvh.mkdir()
    assert one_line_error(cli("export", AMC, "-s", ASF, "--to", folder_bvh)) == \
        f"error: --to: {folder_bvh} is a folder; give a file name"
    assert a_file.read_text() == "the user's own file\n"
    # An existing file where a file is asked for is replaced, as before.
    old = tmp_path / "old.npz"
    old.write_bytes(b"stale")
    assert cli("fk", ASF, AMC, "-o", old, "--frames", "0").exit_code == 0
    assert np.load(old)["end"].shape == (1, 31, 3)


# ------------------------------------------------------------ clip / skeleton pairing
def test_a_clip_beside_another_subjects_lone_skeleton_needs_review(tmp_path):
    clips = tmp_path / "clips"
    clips.mkdir()
    (clips / "02_02.amc").symlink_to(cmu_path("02_01.amc"))  # subject 02 ...
    (clips / "11.asf").symlink_to(cmu_path("02.asf"))  # ... beside the only .asf, named for subject 11
    job = tmp_path / "job.toml"
    job.write_text('[input]\nclips = "clips"\n')
    warning = "skeleton 11.asf paired as the only .asf in the folder, but 02_02.amc names subject 02"
    for clips_arg in ((), ("--clips", clips / "02_02.amc")):  # a folder, or the one file
        res = cli("run", job, "--out", tmp_path / "out", "--workers", 1, "--no-resume", *clips_arg)
        assert res.exit_code == 0, res.output
        assert warning in res.output  # said where the user sees it
        (clip,) = json.loads((tmp_path / "out" / "summary.json").read_text())["clips"]
        assert (clip["status"], clip["warnings"], clip["reason"]) == ("review", [warning], warning)
        assert clip["skeleton"].endswith("11.asf")
    assert cli("run", job, "--out", tmp_path / "out", "--workers", 1, "--strict").exit_code == 1
    # With its own subject's skeleton beside it, that one is paired, without a word.
    (clips / "02.asf").symlink_to(cmu_path("02.asf"))
    res = cli("run", job, "--out", tmp_path / "out", "--workers", 1, "--strict")
    assert res.exit_code == 0, res.output
    (clip,) = json.loads((tmp_path / "out" / "summary.json").read_text())["clips"]
    assert clip["status"] == "ok" and clip["warnings"] == [] and clip["skeleton"].endswith("02.asf")


# ------------------------------------------------------------ target CSV
BAD_CSV = "frame,x,y,z\n0,0.1,0.2,0.3\n1,0.1,0.2\n2,0.1,oops,0.3\n3,0.1,0.2,0.3\n-4,0,0,0\n3,1,1,1\n5,0,0,0\n"
BAD_ROWS = ["hand.csv:3: expected 4 values frame,x,y,z, got 3: '1,0.1,0.2'", "hand.csv:4: 'oops' is not a number",
            "hand.csv:6: frame -4 must be >= 0 (frames are 0-based)", "hand.csv:7: frame 3 already given on line 5"]


def test_every_bad_row_of_a_target_file_is_reported(tmp_path):
    (tmp_path / "hand.csv").write_text(BAD_CSV)
    job = tmp_path / "job.toml"
    job.write_text(f'[input]\nclips = "{cmu_path("02_01.amc").as_posix()}"\nskeleton = "{Path(ASF).as_posix()}"\n'
                   '[[contacts]]\neffector = "lhand"\nstart = "lclavicle"\ntarget_file = "hand.csv"\n')
    line = one_line_error(cli("run", job, "--out", tmp_path / "out", "--workers", 1))
    assert line == "error: job.toml: contacts[0].target_file: 4 bad rows: " + "; ".join(BAD_ROWS)
    assert not (tmp_path / "out").exists()  # refused before any clip ran


def test_many_bad_rows_are_all_counted(tmp_path):
    n = MAX_LISTED_ROWS + 50
    p = tmp_path / "many.csv"
    p.write_text("frame,x,y,z\n" + "".join(f"{i},{i},x,0\n" for i in range(n)))
    with pytest.raises(ConfigError) as err:
        read_target_file(p, "contacts[0].target_file")
    msg = str(err.value)
    assert msg.startswith(f"contacts[0].target_file: {n} bad rows: many.csv:2: 'x' is not a number; ")
    assert msg.count("is not a number") == MAX_LISTED_ROWS  # given in full ...
    assert msg.endswith(f"; and 50 more on lines {MAX_LISTED_ROWS + 2}..{n + 1}")  # ... the rest counted


def test_frames_beyond_the_clip_are_all_reported(tmp_path):
    (tmp_path / "hand.csv").write_text("frame,x,y,z\n10,0,0,0\n400,0,0,0\n20,0,0,0\n500,0,0,0\n")
    job = tmp_path / "job.toml"
    job.write_text(f'[input]\nclips = "{cmu_path("02_01.amc").as_posix()}"\nskeleton = "{Path(ASF).as_posix()}"\n'
                   '[[contacts]]\neffector = "lhand"\nstart = "lclavicle"\ntarget_file = "hand.csv"\n')
    res = cli("run", job, "--out", tmp_path / "out", "--workers", 1)
    assert res.exit_code == 1, res.output
    (clip,) = json.loads((tmp_path / "out" / "summary.json").read_text())["clips"]
    assert clip["status"] == "failed"
    assert ("2 bad rows: hand.csv:3: frame 400 is outside clip 02_01 (343 frames: 0..342); "
            "hand.csv:5: frame 500 is outside clip 02_01 (343 frames: 0..342)") in clip["reason"]


# ------------------------------------------------------------ [[obstacles]] clips
FAR_PLANE = '[[obstacles]]\nplane = { point = [0, -5, 0], normal = [0, 1, 0] }\nname = "deep"\n'


def test_obstacle_clips_limit_it_to_those_clips(tmp_path):
    clips = tmp_path / "clips"
    clips.mkdir()
    for f in ("02.asf", "02_01.amc", "02_03.amc"):
        (clips / f).symlink_to(cmu_path(f))
    # a contact to solve (clearance is measured where the solver works), and a plane 5 m
    # below the floor that touches nothing: only its clearance tells where it was
    pin = '[[contacts]]\neffector = "lhand"\nstart = "lclavicle"\nframes = [10, 12]\npin = true\nblend_frames = 0\n'
    for patterns, has in (('["02_0[3-9]"]', "02_03"), ('["02_01", "90_*"]', "02_01")):
        job = tmp_path / "job.toml"
        job.write_text('[input]\nclips = "clips"\n' + pin + FAR_PLANE + f"clips = {patterns}\n")
        res = cli("run", job, "--out", tmp_path / "out", "--workers", 1)
        assert res.exit_code == 0, res.output
        rows = {c["clip"]: c for c in json.loads((tmp_path / "out" / "summary.json").read_text())["clips"]}
        assert set(rows) == {"02_01", "02_03"} and not any(r["resumed"] for r in rows.values())
        other = ({"02_01", "02_03"} - {has}).pop()
        assert rows[other]["min_clearance_m"] is None  # no obstacle in this clip
        frames = json.loads((tmp_path / "out" / other / "report.json").read_text())["frames"]
        assert all(f["min_clearance_m"] is None for f in frames)
        assert 5.0 < rows[has]["min_clearance_m"] < 7.0  # the body is above the floor, the plane 5 m below it


@pytest.mark.parametrize("value", ['"02_01"', "[]", '[""]', "[3]"])
def test_obstacle_clips_must_be_a_list_of_names(tmp_path, value):
    job = tmp_path / "job.toml"
    job.write_text(f'[input]\nclips = "{cmu_path("02_01.amc").as_posix()}"\nskeleton = "{Path(ASF).as_posix()}"\n'
                   + FAR_PLANE + f"clips = {value}\n")
    line = one_line_error(cli("run", job, "--out", tmp_path / "out", "--workers", 1))
    assert line.startswith("error: job.toml: obstacles[0].clips: must be a list of clip names or patterns")


def test_obstacles_from_config_takes_a_clip(tmp_path):
    tables = [{"sphere": {"center": [0, 1, 0], "radius": 0.1}, "name": "a", "clips": ["02_*"]},
              {"sphere": {"center": [0, 1, 0], "radius": 0.1}, "name": "b"},
              {"sphere": {"center": [0, 1, 0], "radius": 0.1}, "name": "c", "clips": ["90_02"]}]
    assert [o.name for o in obstacles_from_config(tables, tmp_path, clip="02_01")] == ["a", "b"]
    assert [o.name for o in obstacles_from_config(tables, tmp_path, clip="90_02")] == ["b", "c"]
    assert [o.name for o in obstacles_from_config(tables, tmp_path)] == ["a", "b", "c"]  # no clip named


# ------------------------------------------------------------ --version, help
def test_version():
    res = cli("--version")
    assert res.exit_code == 0
    version = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["version"]
    assert res.output == f"retarget {version}\n" and retarget.__version__ == version


def test_top_level_help_gives_whole_command_descriptions():
    from retarget.cli.app import app

    res = cli("--help")
    assert res.exit_code == 0
    commands = res.output.split("Commands:")[1]
    assert "..." not in commands and "…" not in commands
    flat = " ".join(commands.split())  # the description column wraps
    for command in app.registered_commands:
        assert f"{command.name} {' '.join(command.short_help.split())}" in flat
    assert "--version" in res.output


# ------------------------------------------------------------ positions without Python
def test_fk_csv_matches_the_npz(tmp_path):
    res = cli("fk", ASF, AMC, "-o", tmp_path / "fk.npz", "--csv", tmp_path / "fk.csv", "--frames", "0,100-102")
    assert res.exit_code == 0, res.output
    d = np.load(tmp_path / "fk.npz")
    lines = (tmp_path / "fk.csv").read_text().splitlines()
    assert lines[0] == "frame,bone,x,y,z" and len(lines) == 1 + 4 * 31
    rows = [line.split(",") for line in lines[1:]]
    assert [int(r[0]) for r in rows[::31]] == [0, 100, 101, 102]
    assert [r[1] for r in rows[:31]] == d["bones"].tolist()
    xyz = np.array([[float(v) for v in r[2:]] for r in rows]).reshape(4, 31, 3)
    np.testing.assert_allclose(xyz, d["end"], atol=5e-7)  # metres, to 1e-6


def test_fk_csv_of_one_bone_is_a_target_file(tmp_path):
    res = cli("fk", ASF, AMC, "--csv", tmp_path / "lhand.csv", "--bone", "lhand", "--frames", "100-160")
    assert res.exit_code == 0, res.output
    assert not (tmp_path / "fk.npz").exists()
    frames, targets, _ = read_target_file(tmp_path / "lhand.csv", "contacts[0].target_file")
    assert frames.tolist() == list(range(100, 161))
    assert cli("fk", ASF, AMC, "-o", tmp_path / "fk.npz").exit_code == 0
    d = np.load(tmp_path / "fk.npz")
    np.testing.assert_allclose(targets, d["end"][100:161, list(d["bones"]).index("lhand")], atol=5e-7)
    # The file as it is holds the hand where the input has it: a pipeline that uses it
    # solves nothing away, every contact frame is met.
    job = tmp_path / "job.toml"
    job.write_text(f'[input]\nclips = "{Path(AMC).as_posix()}"\nskeleton = "{Path(ASF).as_posix()}"\n'
                   '[[contacts]]\neffector = "lhand"\nstart = "lclavicle"\ntarget_file = "lhand.csv"\n')
    res = cli("run", job, "--out", tmp_path / "out", "--workers", 1, "--strict")
    assert res.exit_code == 0, res.output
    (record,) = json.loads((tmp_path / "out" / "02_01" / "report.json").read_text())["summary"]["contacts"]
    assert record["frames"] == record["met"] == 61 + 2 * 5  # the window and its blend frames
    assert "--bone" in one_line_error(cli("fk", ASF, AMC, "--csv", tmp_path / "x.csv", "--bone", "lhnad"))
    assert "--csv" in one_line_error(cli("fk", ASF, AMC, "-o", tmp_path / "x.npz", "--bone", "lhand"))
    assert "--csv" in one_line_error(cli("fk", ASF, AMC))


def test_inspect_frame_prints_bone_positions_in_metres(tmp_path):
    assert cli("fk", ASF, AMC, "-o", tmp_path / "fk.npz", "--frames", "100").exit_code == 0
    d = np.load(tmp_path / "fk.npz")
    res = cli("inspect", ASF, AMC, "--frame", 100)
    assert res.exit_code == 0, res.output
    table = res.output.split("frame 100 (0-based)")[1].splitlines()[2:]
    assert [row.split()[0] for row in table] == d["bones"].tolist()
    values = np.array([[float(v) for v in row.split()[1:]] for row in table])  # (B, 6) start, end [m]
    np.testing.assert_allclose(values[:, :3], d["start"][0], atol=5e-5)
    np.testing.assert_allclose(values[:, 3:], d["end"][0], atol=5e-5)
    line = one_line_error(cli("inspect", ASF, AMC, "--frame", 343))
    assert "frame 343 is outside the clip (0..342" in line
    assert "needs a clip" in one_line_error(cli("inspect", ASF, "--frame", 0))
