"""``retarget render`` on one clip and on a finished run's output folder."""

from __future__ import annotations

import json

import numpy as np
import pytest
from typer.testing import CliRunner

from retarget.acclaim import write_amc
from retarget.cli.app import app
from tests.conftest import cmu_path

runner = CliRunner()


@pytest.fixture(scope="module")
def clip12(sk02, walk, tmp_path_factory):
    path = tmp_path_factory.mktemp("clip") / "walk12.amc"
    write_amc(walk.take(np.arange(12)), sk02, path)
    return path


def test_bad_size_is_a_usage_error(clip12, tmp_path):
    r = runner.invoke(app, ["render", str(cmu_path("02.asf")), str(clip12), "-o", str(tmp_path), "--size", "64"])
    assert r.exit_code == 2 and "--size: expected WIDTHxHEIGHT" in r.output


def test_clip_needs_out(clip12):
    r = runner.invoke(app, ["render", str(cmu_path("02.asf")), str(clip12)])
    assert r.exit_code == 2 and "--out/-o" in r.output


def test_empty_run_folder_is_an_error(tmp_path):
    r = runner.invoke(app, ["render", str(tmp_path)])
    assert r.exit_code == 1 and "no clip folders" in r.output


@pytest.mark.render
def test_render_one_clip_with_compare(clip12, tmp_path):
    r = runner.invoke(app, ["render", str(cmu_path("02.asf")), str(clip12), "-o", str(tmp_path / "p"),
                            "--every", "4", "--size", "96x64", "--compare", str(clip12)])
    assert r.exit_code == 0, r.output
    names = sorted(p.name for p in (tmp_path / "p").iterdir())
    assert names == ["contact_sheet.png", "frame_00000.png", "frame_00004.png", "frame_00008.png", "preview.mp4"]


@pytest.mark.render
def test_render_compare_with_feet_marks_the_plants(sk02, walk, tmp_path):
    import imageio.v3 as iio

    from retarget.feet import FeetConfig, detect

    clip = tmp_path / "walk.amc"
    write_amc(walk.take(np.arange(120)), sk02, clip)
    pins = detect(sk02, walk.take(np.arange(120)), FeetConfig.from_table({"enabled": True})).pins
    assert pins  # the walk's first second has plants
    args = ["render", str(cmu_path("02.asf")), str(clip), "-o", str(tmp_path / "p"), "--every", "40",
            "--size", "160x120", "--no-video", "--compare", str(clip)]
    plain = runner.invoke(app, args)
    marked = runner.invoke(app, args[:3] + ["-o", str(tmp_path / "f")] + args[5:] + ["--feet"])
    assert plain.exit_code == 0 and marked.exit_code == 0, marked.output
    assert f"{len(pins)} foot plants found on walk.amc" in marked.output
    a, b = iio.imread(tmp_path / "p" / "frame_00000.png"), iio.imread(tmp_path / "f" / "frame_00000.png")
    # the feet add the inset (a 64 x 48 corner) and the marks
    assert (np.abs(a.astype(int) - b).sum(-1) > 40).sum() > 500


def test_a_run_folder_takes_no_feet_option(tmp_path):
    r = runner.invoke(app, ["render", str(tmp_path), "--feet"])
    assert r.exit_code == 2 and "--feet" in r.output


def _finished_run(out, clip12, skeleton_in_report: bool):
    d = out / "walk12"
    d.mkdir(parents=True)
    (d / "walk12.amc").write_bytes(clip12.read_bytes())
    frames = [{"frame": i, "status": "rolled_back" if i == 4 else "ok", "error_m": 0.0, "iterations": 1,
               "min_clearance_m": None, "reason": ""} for i in range(12)]
    report = {"clip": "walk12", "fps": 120.0, "summary": {"frames": 12, "stable": 11, "rolled_back": 1}, "frames": frames}
    toml = f'[input]\nclips = "{clip12.as_posix()}"\n[render]\nevery = 4\nsize = [96, 64]\nvideo = false\n'
    if skeleton_in_report:
        report["skeleton"] = str(cmu_path("02.asf"))
    else:
        toml = toml.replace("[input]\n", f'[input]\nskeleton = "{cmu_path("02.asf").as_posix()}"\n')
    (d / "report.json").write_text(json.dumps(report))
    (d / "pipeline.toml").write_text(toml)
    (out / "summary.json").write_text(json.dumps({"clips": [{"clip": "walk12", "status": "ok", "reason": "",
                                                             "frames": 12, "stable": 11, "rolled_back": 1}]}))
    return d


@pytest.mark.render
@pytest.mark.parametrize("skeleton_in_report", [True, False])
def test_render_run_folder(clip12, tmp_path, skeleton_in_report):
    import imageio.v3 as iio

    d = _finished_run(tmp_path / "out", clip12, skeleton_in_report)
    r = runner.invoke(app, ["render", str(tmp_path / "out")])
    assert r.exit_code == 0, r.output
    names = sorted(p.name for p in (d / "preview").iterdir())
    assert names == ["contact_sheet.png", "frame_00000.png", "frame_00004.png", "frame_00008.png"]
    four = iio.imread(d / "preview" / "frame_00004.png")
    from retarget.render.output import BORDER_RGB

    assert four.shape == (64, 96, 3) and (np.abs(four[0].astype(int) - BORDER_RGB).max(axis=1) <= 2).all()
    assert (tmp_path / "out" / "index.html").is_file()


def test_run_folder_without_skeleton_names_the_keys(clip12, tmp_path):
    d = _finished_run(tmp_path / "out", clip12, True)
    rep = json.loads((d / "report.json").read_text())
    del rep["skeleton"]
    (d / "report.json").write_text(json.dumps(rep))
    r = runner.invoke(app, ["render", str(tmp_path / "out")])
    assert r.exit_code == 2 and 'report.json "skeleton" or pipeline.toml [input] skeleton' in r.output


def test_run_folder_marks_follow_the_contact_clips_key(sk02, walk, tmp_path):
    from retarget.pipeline.rerender import decorations

    cfg = {"contacts": [{"effector": "lhand", "start": "lclavicle", "target": [0.3, 1.2, 0.5], "clips": ["02_01"]}],
           "feet": {"enabled": True, "feet": ["ltoes", "rtoes"], "start": ["lfemur", "rfemur"]}}
    _, mine, feet = decorations(cfg, tmp_path / "02_01", sk02, walk)
    _, other, _ = decorations(cfg, tmp_path / "02_03", sk02, walk)
    assert [c.effector for c in mine] == ["lhand"] and other == []
    assert feet and all(c.name.startswith("foot:") for c in feet)
