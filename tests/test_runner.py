"""`retarget run` end to end on real CMU clips: failures, exactness, workers, resume, safety."""

from __future__ import annotations

import json
import os
import shutil
import socket
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from retarget.acclaim import read_amc, read_asf
from retarget.cli.app import app
from retarget.pipeline import prepare, run_job
from retarget.pipeline.outputs import MARKER
from tests.conftest import cmu_path

CLIPS = ("02_01.amc", "02_03.amc", "02_04.amc")


def make_clips(root: Path) -> Path:
    """02_01, 02_03, 02_04 (symlinks) and 02_09.amc, a copy of 02_03 with a broken line."""
    d = root / "clips"
    d.mkdir()
    for f in ("02.asf",) + CLIPS:
        (d / f).symlink_to(cmu_path(f))
    lines = cmu_path("02_03.amc").read_bytes().split(b"\n")
    lines[200] = b"lfemur 1.0 oops 2.0\r"
    (d / "02_09.amc").write_bytes(b"\n".join(lines))
    return d


@pytest.fixture(scope="module")
def clips(tmp_path_factory):
    return make_clips(tmp_path_factory.mktemp("runner"))


def pipeline(dirpath: Path, body: str = "", name: str = "job.toml") -> Path:
    p = dirpath / name
    p.write_text('[input]\nclips = "clips"\n' + body)
    return p


def run(*args) -> "object":
    return CliRunner().invoke(app, ["run", *map(str, args)])


def strip_timings(report: dict) -> dict:
    report = json.loads(json.dumps(report))
    report["summary"].pop("seconds", None)
    return report


def outputs(out: Path) -> dict:
    """Every clip's files, with the timing fields of reports removed."""
    got = {}
    for d in sorted(p for p in out.iterdir() if (p / MARKER).is_file()):
        got[d.name + "/amc"] = (d / f"{d.name}.amc").read_bytes()
        got[d.name + "/toml"] = (d / "pipeline.toml").read_bytes()
        got[d.name + "/report"] = strip_timings(json.loads((d / "report.json").read_text()))
    return got


@pytest.fixture(scope="module")
def plain_run(clips):
    """One in-process run of the no-contact pipeline over the four clips."""
    root = clips.parent
    out = root / "out1"
    res = run(pipeline(root), "--out", out, "--workers", 1)
    return res, out


def test_corrupt_clip_fails_others_complete(plain_run):
    res, out = plain_run
    assert res.exit_code == 1, res.output
    summary = json.loads((out / "summary.json").read_text())
    by = {c["clip"]: c for c in summary["clips"]}
    assert set(by) == {"02_01", "02_03", "02_04", "02_09"}
    assert by["02_09"]["status"] == "failed"
    assert by["02_09"]["reason"] == "02_09.amc:201: expected a number, found 'oops'"
    for c in ("02_01", "02_03", "02_04"):
        assert by[c]["status"] == "ok" and by[c]["reason"] == ""
        assert (out / c / MARKER).is_file()
    assert by["02_01"]["frames"] == 343 and by["02_04"]["frames"] == 483
    assert summary["counts"] == {"clips": 4, "ok": 3, "review": 0, "failed": 1, "resumed": 0,
                                 "frames": 343 + 173 + 483}
    assert not (out / "02_09" / MARKER).exists()
    assert "[4/4]" in res.output and "02_09 failed: 02_09.amc:201" in res.output
    assert "4 clips: 3 ok, 0 review, 1 failed; outputs in" in res.output


def test_without_contacts_the_output_is_the_input_exactly(plain_run, sk02):
    _, out = plain_run
    for clip in CLIPS:
        name = clip[:-4]
        a = read_amc(cmu_path(clip), sk02)
        b = read_amc(out / name / clip, sk02)
        assert np.array_equal(a.angles, b.angles) and np.array_equal(a.root, b.root)
        rep = json.loads((out / name / "report.json").read_text())
        assert rep["clip"] == name and rep["summary"]["frames"] == a.n_frames == len(rep["frames"])
        assert {f["status"] for f in rep["frames"]} == {"free"}
        assert Path(rep["skeleton"]).resolve() == cmu_path("02.asf").resolve()
        assert rep["fps"] == 120.0


def test_written_pipeline_reruns_the_same_clip(plain_run, tmp_path):
    _, out = plain_run
    written = out / "02_03" / "pipeline.toml"
    job = prepare(written)
    assert [t.name for t in job.tasks] == ["02_03"]
    assert Path(job.tasks[0].amc).resolve() == cmu_path("02_03.amc").resolve()
    res = run(written, "--out", tmp_path / "again", "--workers", 1)
    assert res.exit_code == 0, res.output
    assert (tmp_path / "again" / "02_03" / "02_03.amc").read_bytes() == (out / "02_03" / "02_03.amc").read_bytes()


def test_two_workers_give_the_same_bytes(plain_run, clips):
    _, out1 = plain_run
    out2 = clips.parent / "out2"
    res = run(pipeline(clips.parent), "--out", out2, "--workers", 2)
    assert res.exit_code == 1, res.output
    assert outputs(out2) == outputs(out1)
    # Two workers are this process and one spawned process; both ran clips, and this
    # process drew every finished clip's plots.
    summary = json.loads((out2 / "summary.json").read_text())
    workers = {c["worker"] for c in summary["clips"]}
    assert len(workers) == 2 and f"{socket.gethostname()}:{os.getpid()}" in workers
    for c in summary["clips"]:
        if c["status"] == "ok":
            assert (out2 / c["clip"] / "plots" / "error.svg").stat().st_mtime >= \
                (out2 / c["clip"] / "report.json").stat().st_mtime
    assert json.loads((out1 / "summary.json").read_text())["clips"][0]["worker"].endswith(f":{os.getpid()}")


def test_a_clip_run_never_imports_matplotlib(clips, tmp_path):
    """Workers only compute and write; plots are the parent's (a worker starts faster)."""
    code = ("import sys\n"
            "from retarget.pipeline import prepare\n"
            "from retarget.pipeline.runner import run_clip\n"
            f"job = prepare({str(pipeline(clips.parent, name='mpl.toml'))!r}, {str(clips / '02_03.amc')!r})\n"
            f"s = run_clip(job.tasks[0], job.config, {str(tmp_path)!r})\n"
            "print(s.status, 'matplotlib' in sys.modules)\n")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert done.stdout.split() == ["ok", "False"], done.stderr


def test_resume_skips_complete_and_redoes_changed(tmp_path):
    clips = make_clips(tmp_path)
    job = pipeline(tmp_path)
    out = tmp_path / "out"
    assert run(job, "--out", out, "--workers", 1).exit_code == 1
    before = outputs(out)
    stamp = (out / "02_01" / "02_01.amc").stat().st_mtime_ns
    res = run(job, "--out", out, "--workers", 1)
    summary = json.loads((out / "summary.json").read_text())
    assert {c["clip"]: c["resumed"] for c in summary["clips"]} == {
        "02_01": True, "02_03": True, "02_04": True, "02_09": False}
    assert (out / "02_01" / "02_01.amc").stat().st_mtime_ns == stamp
    assert "(already done)" in res.output
    # A missing output file, a changed input and a changed configuration are all redone.
    (out / "02_04" / "report.json").unlink()
    (clips / "02_03.amc").unlink()
    shutil.copy(cmu_path("02_03.amc"), clips / "02_03.amc")
    comment = b"# a comment changes the bytes, not the motion\r\n"
    with open(clips / "02_03.amc", "ab") as f:
        f.write(comment)
    run(job, "--out", out, "--workers", 1)
    summary = json.loads((out / "summary.json").read_text())
    assert {c["clip"]: c["resumed"] for c in summary["clips"]} == {
        "02_01": True, "02_03": False, "02_04": False, "02_09": False}
    # the same motion; the written AMC keeps the input's text, the comment too
    assert outputs(out) == {**before, "02_03/amc": before["02_03/amc"] + comment}
    job.write_text(job.read_text() + "[input.extra]\n")  # invalid: nothing runs
    assert run(job, "--out", out).exit_code == 2
    pipeline(tmp_path, "[stability]\nmax_jump_deg = 20.0\n")
    run(job, "--out", out, "--workers", 1)
    summary = json.loads((out / "summary.json").read_text())
    assert not any(c["resumed"] for c in summary["clips"])
    # --no-resume redoes everything.
    run(job, "--out", out, "--workers", 1, "--no-resume")
    assert not any(c["resumed"] for c in json.loads((out / "summary.json").read_text())["clips"])


def test_usage_errors_exit_2_with_one_line(tmp_path, clips):
    job = pipeline(clips.parent, name="usage.toml")
    for args, words in [
        ((job, "--workers", 0), "--workers: must be >= 1"),
        ((tmp_path / "none.toml",), "no such pipeline file"),
        ((job, "--clips", tmp_path / "nothing"), "--clips: no such file or folder"),
    ]:
        res = run(*args)
        assert res.exit_code == 2, res.output
        assert words in res.output
        assert res.output.strip().count("\n") == 0
    bad = tmp_path / "bad.toml"
    bad.write_text('[input]\nclips = "x"\n[solver]\nmethod = "newton"\n')
    res = run(bad)
    assert res.exit_code == 2 and "input.clips: no such file or folder" in res.output


def test_outputs_stay_inside_out(tmp_path):
    d = tmp_path / "clips"
    d.mkdir()
    (d / "02.asf").symlink_to(cmu_path("02.asf"))
    (d / "..%2F..%2Fescape.amc").symlink_to(cmu_path("02_03.amc"))
    out = tmp_path / "deep" / "out"
    job = pipeline(tmp_path)
    before = {p for p in tmp_path.rglob("*")}
    res = run(job, "--out", out, "--workers", 1, "--clips", d)
    assert res.exit_code == 0, res.output
    new = {p for p in tmp_path.rglob("*")} - before
    assert new and all(out in p.parents or p == out or p in out.parents for p in new)
    # A clip folder planted as a symlink to somewhere else is refused before any clip runs
    # (exit 2, one line), not followed (tests/test_out_safety.py has the other paths).
    shutil.rmtree(out / "_2F.._2Fescape")
    victim = tmp_path / "victim"
    victim.mkdir()
    (out / "_2F.._2Fescape").symlink_to(victim)
    res = run(job, "--out", out, "--workers", 1, "--clips", d, "--no-resume")
    assert res.exit_code == 2, res.output
    assert list(victim.iterdir()) == []
    assert "outside the output folder" in res.output and res.output.strip().count("\n") == 0


def test_library_run_job(clips, tmp_path):
    job = prepare(pipeline(clips.parent, name="lib.toml"), clips / "02_03.amc")
    lines = []

    class Quiet:
        def __init__(self, total):
            self.total = total

        def __enter__(self):
            return self

        def __exit__(self, *a):
            return False

        def update(self, s):
            lines.append((s.clip, s.status))

    result = run_job(job, tmp_path / "o", workers=1, progress=Quiet)
    assert result.exit_code == 0 and lines == [("02_03", "ok")]
    assert read_asf(cmu_path("02.asf")).n_bones == 31


def test_progress_bar_and_plain_lines(capsys):
    from retarget.pipeline.progress import PlainProgress, RichProgress, make_progress
    from retarget.pipeline.summary import ClipSummary

    assert isinstance(make_progress(2, tty=True), RichProgress)
    assert isinstance(make_progress(2, tty=False), PlainProgress)
    rows = [ClipSummary("a", "a.amc", "s.asf", "h:1", "ok", frames=10, timings={"total": 0.5}),
            ClipSummary("b", "b.amc", "s.asf", "h:1", "failed", reason="b.amc:3: bad")]
    with make_progress(2, tty=True) as bar:
        for r in rows:
            bar.update(r)
    assert bar.bar.tasks[0].completed == 2 and bar.frames == 10
    with make_progress(2, tty=False) as bar:
        for r in rows:
            bar.update(r)
    err = capsys.readouterr().err
    assert "[1/2] a ok 10 frames 0.5 s" in err and "[2/2] b failed: b.amc:3: bad" in err


def test_a_clip_that_now_fails_leaves_no_stale_outputs(tmp_path):
    clips = tmp_path / "clips"
    clips.mkdir()
    for f in ("02.asf", "02_03.amc"):
        (clips / f).write_bytes(cmu_path(f).read_bytes())
    job = pipeline(tmp_path, '[[contacts]]\neffector = "lhand"\nstart = "lclavicle"\nframes = [10, 20]\npin = true\n')
    assert run(job, "--out", tmp_path / "out", "--workers", "1").exit_code == 0
    clip = tmp_path / "out" / "02_03"
    assert (clip / "plots" / "error.svg").is_file() and (clip / "02_03.amc").is_file()
    (clips / "02_03.amc").write_text(":FULLY-SPECIFIED\n:DEGREES\n1\nroot 0 0\n")
    r = run(job, "--out", tmp_path / "out", "--workers", "1")
    assert r.exit_code == 1
    assert sorted(p.name for p in clip.iterdir()) == []
