"""Disk full anywhere fails the affected clip with a one-line reason, never the job.

ENOSPC is injected where the atomic writers meet the disk (``os.fsync`` of the temp file,
``os.replace`` onto the output), for the one output under test; the video's ffmpeg is run
under a file-size limit so that its own writes fail (EFBIG) as they would on a full disk.
Where this machine lets a mount namespace mount a tmpfs, a real ``retarget run`` also
fills a small one.
"""

from __future__ import annotations

import errno
import json
import os
import shutil
import stat
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from retarget.atomic import new_file_mode
from retarget.report_html import ERROR_PLOT
from retarget.cli.app import app
from retarget.pipeline import prepare, run_job
from retarget.pipeline.outputs import MARKER
from retarget.pipeline.progress import NoProgress
from tests.conftest import cmu_path

os.environ.setdefault("PYOPENGL_PLATFORM", "egl")

ENOSPC_TEXT = os.strerror(errno.ENOSPC)  # "No space left on device"
PIN = '[[contacts]]\neffector = "lhand"\nstart = "lclavicle"\nframes = [10, 14]\npin = true\n'  # solved frames: plots
RENDER = '[render]\nenabled = true\nevery = 60\nsize = [64, 48]\nvideo = {video}\n'


def make_job(root: Path, body: str = "") -> Path:
    """Two real clips (02_01, 02_03) with their ASF, and a pipeline over them."""
    clips = root / "clips"
    clips.mkdir()
    for f in ("02.asf", "02_01.amc", "02_03.amc"):
        (clips / f).symlink_to(cmu_path(f))
    job = root / "job.toml"
    job.write_text('[input]\nclips = "clips"\n' + body)
    return job


class _FullFile:
    """A file object whose writes fail as they do on a full disk."""

    def __init__(self, f, path: str, hits: list):
        self._f, self._path, self._hits = f, path, hits

    def write(self, data):
        self._hits.append(self._path)
        raise OSError(errno.ENOSPC, ENOSPC_TEXT)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self._f.close()
        return False

    def __getattr__(self, name):
        return getattr(self._f, name)


def inject_enospc(monkeypatch, name: str, clip: str | None, where: str) -> list:
    """Make writing the output ``name`` (of ``clip``'s folder; None: of --out itself) fail
    with ENOSPC at ``where``: "write" (the temp file's data), "fsync" (its flush to disk)
    or "replace" (its rename onto ``name``). Returns the list of paths the fault hit."""
    hits = []

    def ours(path: str, temp: bool) -> bool:
        base = os.path.basename(path)
        named = base.startswith(f".{name}.") and base.endswith(".tmp") if temp else base == name
        return named and (clip is None or clip in Path(path).parts)

    if where == "write":
        real_fdopen = os.fdopen

        def fdopen(fd, *a, **k):
            f = real_fdopen(fd, *a, **k)
            path = os.readlink(f"/proc/self/fd/{fd}")
            return _FullFile(f, path, hits) if ours(path, temp=True) else f

        monkeypatch.setattr(os, "fdopen", fdopen)
    elif where == "fsync":
        real_fsync = os.fsync

        def fsync(fd):
            path = os.readlink(f"/proc/self/fd/{fd}")
            if ours(path, temp=True):
                hits.append(path)
                raise OSError(errno.ENOSPC, ENOSPC_TEXT)
            return real_fsync(fd)

        monkeypatch.setattr(os, "fsync", fsync)
    else:
        real_replace = os.replace

        def replace(src, dst, *a, **k):
            if ours(os.fspath(dst), temp=False):
                hits.append(os.fspath(dst))
                raise OSError(errno.ENOSPC, ENOSPC_TEXT, os.fspath(src), None, os.fspath(dst))
            return real_replace(src, dst, *a, **k)

        monkeypatch.setattr(os, "replace", replace)
    return hits


def temp_files(out: Path) -> list[Path]:
    return [p for p in out.rglob(".*") if p.name.endswith(".tmp") or p.name.startswith(".preview.")]


def by_clip(out: Path) -> dict:
    return {c["clip"]: c for c in json.loads((out / "summary.json").read_text())["clips"]}


def assert_failed_alone(out: Path, res, failed: str, other: str, must_name: str) -> dict:
    """``failed`` failed with a one-line disk-full reason naming ``must_name``; ``other``
    is complete; summary.json and index.html are written; no temp file is left."""
    assert res.exit_code == 1
    clips = by_clip(out)
    reason = clips[failed]["reason"]
    assert clips[failed]["status"] == "failed" and "\n" not in reason
    assert ENOSPC_TEXT in reason and must_name in reason, reason
    assert clips[other]["status"] in ("ok", "review") and (out / other / MARKER).is_file()
    assert not (out / failed / MARKER).exists()
    assert not (out / failed / f"{failed}.amc").exists() and not (out / failed / "report.json").exists()
    assert (out / "index.html").is_file() and failed in (out / "index.html").read_text()
    assert temp_files(out) == []
    return clips


CLIP_OUTPUTS = [("02_03.amc", "write"), ("report.json", "fsync"), ("pipeline.toml", "replace"),
                (MARKER, "write"), (MARKER, "replace")]


@pytest.mark.parametrize("name,where", CLIP_OUTPUTS)
def test_disk_full_on_a_clip_output_fails_that_clip_and_resume_redoes_it(tmp_path, monkeypatch, name, where):
    job = prepare(make_job(tmp_path))
    out = tmp_path / "out"
    with monkeypatch.context() as m:
        hits = inject_enospc(m, name, "02_03", where)
        res = run_job(job, out, workers=1, progress=NoProgress)
    assert hits, "the fault was never hit"
    assert_failed_alone(out, res, "02_03", "02_01", name)
    again = run_job(job, out, workers=1, progress=NoProgress)  # space again: only the failed clip is redone
    assert again.exit_code == 0
    assert {c.clip: c.resumed for c in again.clips} == {"02_01": True, "02_03": False}
    assert (out / "02_03" / "02_03.amc").read_bytes() == cmu_path("02_03.amc").read_bytes()


@pytest.mark.parametrize("name", ["frame_00060.png", "contact_sheet.png"])
def test_disk_full_on_a_preview_image_fails_that_clip(tmp_path, monkeypatch, name):
    job = prepare(make_job(tmp_path, RENDER.format(video="false")))
    out = tmp_path / "out"
    with monkeypatch.context() as m:
        hits = inject_enospc(m, name, "02_03", "write")
        res = run_job(job, out, workers=1, progress=NoProgress)
    assert hits
    assert_failed_alone(out, res, "02_03", "02_01", name)
    assert not (out / "02_03" / "preview").exists()  # no half preview beside the failure
    assert (out / "02_01" / "preview" / name).is_file()


def test_disk_full_on_a_plot_fails_that_clip_not_the_job(tmp_path, monkeypatch):
    """The plots are drawn with the clip, from its arrays, and are outputs like the others."""
    job = prepare(make_job(tmp_path, PIN))
    out = tmp_path / "out"
    with monkeypatch.context() as m:
        hits = inject_enospc(m, ERROR_PLOT, "02_03", "write")
        res = run_job(job, out, workers=1, progress=NoProgress)
    assert hits
    assert_failed_alone(out, res, "02_03", "02_01", f"plots/{ERROR_PLOT}")
    assert res.counts == {"ok": 1, "review": 0, "failed": 1}
    assert (out / "02_01" / "plots" / ERROR_PLOT).is_file()
    again = run_job(job, out, workers=1, progress=NoProgress)
    assert again.exit_code == 0 and (out / "02_03" / "plots" / ERROR_PLOT).is_file()


def test_a_missing_plot_is_redone_on_resume(tmp_path):
    """A plot is in the clip's marker: deleted, the clip is redone on --resume."""
    job = prepare(make_job(tmp_path, PIN))
    out = tmp_path / "out"
    assert run_job(job, out, workers=1, progress=NoProgress).exit_code == 0
    (out / "02_03" / "plots" / ERROR_PLOT).unlink()
    again = run_job(job, out, workers=1, progress=NoProgress)
    assert {c.clip: c.resumed for c in again.clips} == {"02_01": True, "02_03": False}
    assert (out / "02_03" / "plots" / ERROR_PLOT).is_file()


def test_disk_full_on_summary_is_one_line_and_exit_1(tmp_path, monkeypatch):
    job_file = make_job(tmp_path)
    out = tmp_path / "out"
    assert CliRunner().invoke(app, ["run", str(job_file), "--out", str(out), "--workers", "1"]).exit_code == 0
    assert (out / "summary.json").is_file()
    with monkeypatch.context() as m:
        hits = inject_enospc(m, "summary.json", None, "write")
        res = CliRunner().invoke(app, ["run", str(job_file), "--out", str(out), "--workers", "1", "--no-resume"])
    assert hits and res.exit_code == 1
    errors = [ln for ln in res.output.splitlines() if ln.startswith("error:")]
    assert errors == [f"error: summary.json not written: {out.resolve() / 'summary.json'}: {ENOSPC_TEXT}"]
    assert "Traceback" not in res.output
    # no stale summary or page of the earlier run is left to be mistaken for this one's
    assert not (out / "summary.json").exists() and not (out / "index.html").exists()
    assert all((out / c / MARKER).is_file() for c in ("02_01", "02_03"))  # the clips themselves are done


def test_disk_full_on_index_keeps_the_summary(tmp_path, monkeypatch):
    job = prepare(make_job(tmp_path))
    out = tmp_path / "out"
    with monkeypatch.context() as m:
        hits = inject_enospc(m, "index.html", None, "replace")
        res = run_job(job, out, workers=1, progress=NoProgress)
    assert hits
    assert res.exit_code == 1 and res.failed == 0
    assert len(res.errors) == 1 and res.errors[0].startswith("index.html not written: ")
    assert ENOSPC_TEXT in res.errors[0]
    assert set(by_clip(out)) == {"02_01", "02_03"} and not (out / "index.html").exists()


# ------------------------------------------------------------------- the video
def small_ffmpeg(tmp_path: Path, kib: int = 16) -> Path:
    """imageio-ffmpeg's ffmpeg under a file-size limit: past ``kib`` KiB its writes fail
    (EFBIG, SIGXFSZ ignored), the way they fail on a full disk."""
    import imageio_ffmpeg

    exe = tmp_path / "ffmpeg_small.sh"
    exe.write_text(f'#!/bin/sh\ntrap "" XFSZ\nulimit -f {kib}\nexec "{imageio_ffmpeg.get_ffmpeg_exe()}" "$@"\n')
    exe.chmod(0o755)
    return exe


def noise_frames(n: int, seed: int = 0):
    rng = np.random.default_rng(seed)
    return [rng.integers(0, 255, (48, 64, 3), dtype=np.uint8) for _ in range(n)]


def test_video_writer_raises_when_ffmpeg_fails_and_leaves_nothing(tmp_path, monkeypatch):
    from retarget.render.output import VideoWriter, video_frames

    path = tmp_path / "v" / "preview.mp4"
    with VideoWriter(path, 12) as w:
        for f in noise_frames(20):
            w.append(f)
    assert video_frames(path) == 20  # read back
    assert stat.S_IMODE(path.stat().st_mode) == new_file_mode()  # the umask, as every other output
    first = path.read_bytes()

    monkeypatch.setenv("IMAGEIO_FFMPEG_EXE", str(small_ffmpeg(tmp_path)))
    with pytest.raises(OSError) as e:
        with VideoWriter(path, 12) as w:
            for f in noise_frames(20, seed=1):  # ~60 KB of noise: over the 16 KiB limit
                w.append(f)
    assert e.value.filename == str(path) and "does not read back" in str(e.value)
    assert path.read_bytes() == first  # the old video stays whole; nothing else is left
    assert sorted(p.name for p in path.parent.iterdir()) == ["preview.mp4"]


def test_video_frame_count_must_match(tmp_path, monkeypatch):
    from retarget.render import output

    path = tmp_path / "preview.mp4"
    monkeypatch.setattr(output, "video_frames", lambda p: 7)  # as if ffmpeg dropped frames
    with pytest.raises(OSError, match="ffmpeg wrote 7 of 9 frames"):
        with output.VideoWriter(path, 12) as w:
            for f in noise_frames(9):
                w.append(f)
    assert list(tmp_path.iterdir()) == []


def test_video_that_ffmpeg_cannot_finish_fails_the_clip(tmp_path, monkeypatch):
    job = prepare(make_job(tmp_path, RENDER.format(video="true").replace("every = 60", "every = 20")))
    out = tmp_path / "out"
    with monkeypatch.context() as m:
        m.setenv("IMAGEIO_FFMPEG_EXE", str(small_ffmpeg(tmp_path, kib=1)))
        res = run_job(job, out, workers=1, progress=NoProgress)
    clips = by_clip(out)
    assert res.exit_code == 1
    for c in ("02_01", "02_03"):
        assert clips[c]["status"] == "failed" and "preview.mp4" in clips[c]["reason"], clips[c]["reason"]
        assert not (out / c / MARKER).exists() and not (out / c / "preview").exists()
    assert (out / "index.html").is_file() and temp_files(out) == []
    again = run_job(job, out, workers=1, progress=NoProgress)
    assert again.exit_code == 0
    video = out / "02_03" / "preview" / "preview.mp4"
    from retarget.render.output import video_frames
    assert video_frames(video) == len(range(0, 173, 20))
    assert stat.S_IMODE(video.stat().st_mode) == stat.S_IMODE((out / "02_03" / "report.json").stat().st_mode)


# ------------------------------------------------------------------- a real full disk
def _can_mount_tmpfs(where: Path) -> bool:
    if not shutil.which("unshare") or sys.platform != "linux":
        return False
    where.mkdir(exist_ok=True)
    probe = subprocess.run(["unshare", "-m", "sh", "-c", f"mount -t tmpfs -o size=64k tmpfs '{where}'"],
                           capture_output=True)
    return probe.returncode == 0


CHECK = """
import json, os, subprocess, sys
out = sys.argv[1]
run = subprocess.run([sys.executable, "-m", "retarget.cli.main", "run", sys.argv[2], "--out", out, "--workers", "1"],
                     capture_output=True, text=True)
clips = json.load(open(os.path.join(out, "summary.json")))["clips"]
temps = [os.path.join(d, f) for d, _, fs in os.walk(out) for f in fs
         if f.endswith(".tmp") or f.startswith(".preview.")]
print(json.dumps({"rc": run.returncode, "stderr": run.stderr, "clips": clips, "temps": temps,
                  "index": os.path.isfile(os.path.join(out, "index.html")),
                  "markers": sorted(c for c in os.listdir(out) if os.path.isfile(os.path.join(out, c, ".done.json")))}))
"""


@pytest.mark.slow
def test_real_full_tmpfs(tmp_path):
    """A 600 KB tmpfs as --out with render and video on: some clips fail on the full disk,
    each with a one-line reason; summary.json and index.html are still written."""
    out = tmp_path / "small"
    if not _can_mount_tmpfs(out):
        pytest.skip("cannot mount a tmpfs in a private mount namespace here (needs root / user namespaces)")
    job = make_job(tmp_path, RENDER.format(video="true").replace("every = 60", "every = 10")
                   .replace("[64, 48]", "[160, 120]"))
    (tmp_path / "check.py").write_text(textwrap.dedent(CHECK))
    cmd = f"mount -t tmpfs -o size=600k tmpfs '{out}' && '{sys.executable}' '{tmp_path / 'check.py'}' '{out}' '{job}'"
    done = subprocess.run(["unshare", "-m", "sh", "-c", cmd], capture_output=True, text=True, timeout=600,
                          env={**os.environ, "PYOPENGL_PLATFORM": os.environ.get("PYOPENGL_PLATFORM", "egl")})
    assert done.returncode == 0, done.stderr
    got = json.loads(done.stdout)
    assert got["rc"] == 1 and "Traceback" not in got["stderr"], got["stderr"]
    failed = [c for c in got["clips"] if c["status"] == "failed"]
    assert failed, "the disk never filled: make the tmpfs smaller"
    for c in failed:
        assert ENOSPC_TEXT in c["reason"] and "\n" not in c["reason"], c["reason"]
    assert sorted(c["clip"] for c in got["clips"] if c["status"] != "failed") == got["markers"]
    assert got["index"] and got["temps"] == []


@pytest.mark.parametrize("command", ["fk", "export"])
def test_cli_commands_print_a_full_disk_as_one_line(tmp_path, monkeypatch, command):
    target = tmp_path / ("out.npz" if command == "fk" else "out.bvh")
    args = {"fk": ["fk", str(cmu_path("02.asf")), str(cmu_path("02_03.amc")), "-o", str(target)],
            "export": ["export", str(cmu_path("02_03.amc")), "--skeleton", str(cmu_path("02.asf")),
                       "--to", str(target)]}[command]
    inject_enospc(monkeypatch, target.name, None, "write")
    res = CliRunner().invoke(app, args)
    assert res.exit_code == 1, res.output
    assert res.output.strip().splitlines()[-1] == f"error: {target}: {ENOSPC_TEXT}"
    assert "Traceback" not in res.output and list(tmp_path.iterdir()) == []
