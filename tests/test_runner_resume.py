"""Resume after SIGKILL: a real `retarget run` subprocess is killed mid-run, then resumed;
the result equals an uninterrupted run."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from retarget.pipeline.outputs import MARKER
from tests.conftest import CMU
from tests.test_runner import outputs

pytestmark = pytest.mark.slow


def start(job: Path, out: Path, *extra) -> subprocess.Popen:
    # Its own session, so the kill takes the whole job (the CLI and any pool worker).
    return subprocess.Popen([sys.executable, "-m", "retarget.cli.main", "run", str(job), "--out", str(out), *extra],
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, start_new_session=True)


def kill_when(proc: subprocess.Popen, out: Path, done_at_least: int, timeout: float = 60.0) -> int:
    """SIGKILL the job as soon as ``done_at_least`` clips have their marker; returns how many had."""
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        n = len(list(out.glob(f"*/{MARKER}")))
        if n >= done_at_least or proc.poll() is not None:
            break
        time.sleep(0.002)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    return len(list(out.glob(f"*/{MARKER}")))


def test_sigkill_then_resume_equals_an_uninterrupted_run(tmp_path):
    clips = tmp_path / "clips"
    clips.mkdir()
    for p in sorted(CMU.glob("*.as[fm]")) + sorted(CMU.glob("*.amc")):
        if not (clips / p.name).exists():
            (clips / p.name).symlink_to(p)
    total = len(list(clips.glob("*.amc")))
    job = tmp_path / "job.toml"
    job.write_text('[input]\nclips = "clips"\n[solver]\nmethod = "dls"\n[feet]\nenabled = true\n')

    ref = tmp_path / "ref"
    full = start(job, ref, "--workers", "1")
    assert full.wait(timeout=300) == 0, full.stderr.read().decode()

    out = tmp_path / "out"
    first = kill_when(start(job, out, "--workers", "2"), out, 1)
    assert first < total, "the job finished before it could be killed"
    second = kill_when(start(job, out, "--workers", "1"), out, first + 1)
    assert second < total
    last = start(job, out, "--workers", "2")
    assert last.wait(timeout=300) == 0, last.stderr.read().decode()
    summary = json.loads((out / "summary.json").read_text())
    resumed = sum(c["resumed"] for c in summary["clips"])
    assert second <= resumed < total
    assert outputs(out) == outputs(ref)
    assert list(out.rglob("*.tmp")) == []  # temp files of interrupted writes are cleaned up
