"""One run per --out at a time: the lock file, a second run's exit 2, stale locks taken
over (same host) or not (another host), and temp-file cleanup of only what is ours."""

from __future__ import annotations

import errno
import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
from typer.testing import CliRunner

from retarget.atomic import TEMP_RE, atomic_write_bytes, temp_token, temp_token_of
from retarget.cli.app import app
from retarget.errors import ConfigError
from retarget.pipeline import outdir
from retarget.pipeline.outdir import LOCK_NAME, Holder, OutLocked, RunLock
from conftest import make_clip_job

HERE = socket.gethostname()


def make_job(root: Path, clips=("02_03.amc",), body: str = "") -> Path:
    return make_clip_job(root, clips, body)


def run(*args):
    return CliRunner().invoke(app, ["run", *map(str, args)])


def dead_pid() -> int:
    """The pid of a process that has ended (and been reaped)."""
    p = subprocess.Popen(["true"])
    p.wait()
    return p.pid


def plant_lock(out: Path, pid: int, host: str = HERE, token: str = "0123456789ab", proc_start=None) -> Holder:
    out.mkdir(parents=True, exist_ok=True)
    h = Holder(pid, host, "2026-12-01T08:00:00Z", token, proc_start)
    (out / LOCK_NAME).write_bytes(h.to_json())
    return h


# ------------------------------------------------------------------- the lock itself
def test_lock_file_names_pid_host_start_and_is_removed_on_release(tmp_path):
    with RunLock(tmp_path) as lock:
        data = json.loads((tmp_path / LOCK_NAME).read_text())
        assert data["pid"] == os.getpid() and data["host"] == HERE and data["token"] == lock.token
        assert time.strptime(data["started"], "%Y-%m-%dT%H:%M:%SZ")
        with pytest.raises(OutLocked) as e:  # a second lock on the same folder, even from this process
            RunLock(tmp_path).acquire()
        assert e.value.holder.pid == os.getpid() and "in use by another run" in str(e.value)
    assert not (tmp_path / LOCK_NAME).exists()
    assert [p.name for p in tmp_path.iterdir()] == []  # no temp file of the lock stays behind


def test_release_leaves_a_lock_that_is_no_longer_ours(tmp_path):
    lock = RunLock(tmp_path).acquire()
    other = plant_lock(tmp_path, os.getpid(), token="ba9876543210")  # replaced by hand meanwhile
    lock.release()
    assert Holder.from_json((tmp_path / LOCK_NAME).read_bytes()) == other


def test_stale_lock_of_a_dead_process_is_taken_over(tmp_path):
    stale = plant_lock(tmp_path, dead_pid())
    with pytest.warns(outdir.StaleLockWarning, match=f"pid {stale.pid}"):
        lock = RunLock(tmp_path).acquire()
    assert lock.dead_tokens == {stale.token}
    assert Holder.from_json((tmp_path / LOCK_NAME).read_bytes()).token == lock.token
    lock.release()


def test_a_reused_pid_does_not_keep_a_stale_lock(tmp_path):
    # this process is alive, but it is not the one that took the lock: its start time differs
    assert outdir._proc_start(os.getpid()) is not None
    plant_lock(tmp_path, os.getpid(), proc_start="1")
    with pytest.warns(outdir.StaleLockWarning):
        RunLock(tmp_path).acquire().release()
    plant_lock(tmp_path, os.getpid(), proc_start=outdir._proc_start(os.getpid()))
    with pytest.raises(OutLocked):
        RunLock(tmp_path).acquire()


def test_taking_over_gives_back_a_lock_that_another_run_took_meanwhile(tmp_path):
    # we judged lock S stale, but before we moved it a live run replaced it with its own
    stale = Holder(dead_pid(), HERE, "2026-12-01T08:00:00Z", "5555aaaa5555")
    live = plant_lock(tmp_path, os.getpid(), token="6666bbbb6666")
    lock = RunLock(tmp_path)
    lock._take_over(stale)
    assert Holder.from_json((tmp_path / LOCK_NAME).read_bytes()) == live
    assert lock.dead_tokens == set() and sorted(p.name for p in tmp_path.iterdir()) == [LOCK_NAME]


def test_lock_on_a_file_system_without_hard_links(tmp_path, monkeypatch):
    def no_links(src, dst):
        raise OSError(errno.EPERM, "Operation not permitted")

    monkeypatch.setattr(os, "link", no_links)
    with RunLock(tmp_path) as lock:
        assert Holder.from_json((tmp_path / LOCK_NAME).read_bytes()).token == lock.token
        with pytest.raises(OutLocked):
            RunLock(tmp_path).acquire()
    assert sorted(tmp_path.iterdir()) == []


def test_a_lock_that_cannot_be_written_is_one_line(tmp_path, monkeypatch):
    real = os.fsync

    def full(fd):
        if os.path.basename(os.readlink(f"/proc/self/fd/{fd}")).startswith(f".{LOCK_NAME}."):
            raise OSError(errno.ENOSPC, "No space left on device")
        return real(fd)

    monkeypatch.setattr(os, "fsync", full)
    with pytest.raises(ConfigError) as e:
        RunLock(tmp_path).acquire()
    assert e.value.message == outdir.MSG_CANNOT_LOCK.format(lock=tmp_path / LOCK_NAME, why="No space left on device")
    assert sorted(tmp_path.iterdir()) == []  # its temp file went too


def test_lock_of_another_host_is_not_taken_over(tmp_path):
    h = plant_lock(tmp_path, dead_pid(), host="render-node-7")
    with pytest.raises(OutLocked) as e:
        RunLock(tmp_path).acquire()
    assert e.value.message == outdir.MSG_HELD_ELSEWHERE.format(
        out=tmp_path, pid=h.pid, host="render-node-7", started=h.started, lock=tmp_path / LOCK_NAME)
    assert Holder.from_json((tmp_path / LOCK_NAME).read_bytes()) == h  # left as it was


def test_a_file_that_is_not_our_lock_is_not_taken_over(tmp_path):
    (tmp_path / LOCK_NAME).write_text("mine, not yours\n")
    with pytest.raises(OutLocked) as e:
        RunLock(tmp_path).acquire()
    assert e.value.message == outdir.MSG_NOT_A_LOCK.format(lock=tmp_path / LOCK_NAME, out=tmp_path)
    assert (tmp_path / LOCK_NAME).read_text() == "mine, not yours\n"


# ------------------------------------------------------------------- through the CLI
def test_second_run_exits_2_with_one_line_naming_the_holder(tmp_path):
    job = make_job(tmp_path)
    out = tmp_path / "out"
    with RunLock(out):
        lock_bytes = (out / LOCK_NAME).read_bytes()
        res = run(job, "--out", out, "--workers", 1)
    assert res.exit_code == 2, res.output
    holder = Holder.from_json(lock_bytes)
    assert res.output == "error: --out: " + outdir.MSG_HELD.format(
        out=out.resolve(), pid=os.getpid(), started=holder.started, lock=out.resolve() / LOCK_NAME) + "\n"
    assert sorted(p.name for p in out.iterdir()) == []  # nothing written, nothing deleted
    res = run(job, "--out", out, "--workers", 1)  # the lock went with its holder
    assert res.exit_code == 0, res.output
    assert not (out / LOCK_NAME).exists()


def test_lock_is_released_when_the_job_stops_with_an_error(tmp_path):
    job = make_job(tmp_path)
    out = tmp_path / "out"
    out.mkdir()
    (out / "summary.json").symlink_to(tmp_path / "elsewhere.json")
    res = run(job, "--out", out, "--workers", 1)
    assert res.exit_code == 2 and "refusing to write" in res.output
    assert not (out / LOCK_NAME).exists()


def test_stale_lock_taken_over_and_only_its_temp_files_removed(tmp_path):
    job = make_job(tmp_path)
    out = tmp_path / "out"
    stale = plant_lock(out, dead_pid(), token="deadbeef0001")
    (out / "02_03" / "plots").mkdir(parents=True)
    dead = [out / f".summary.json.{stale.token}-k2j4_x9a.tmp",
            out / "02_03" / f".report.json.{stale.token}-abcdefgh.tmp",
            out / "02_03" / "plots" / f".error.svg.{stale.token}-zzzzzzzz.tmp"]
    kept = [out / ".backup.tmp", out / "02_03" / ".draft.tmp", out / "02_03" / ".report.json.abcdefgh.tmp",
            out / "02_03" / ".report.json.feedfacecafe-abcdefgh.tmp"]  # the last: another run's token
    for p in dead + kept:
        p.write_text("x")
    res = run(job, "--out", out, "--workers", 1)
    assert res.exit_code == 0, res.output
    assert f"took over the lock of a run that is no longer running (pid {stale.pid}" in res.output
    assert [p for p in dead if p.exists()] == []
    assert [p for p in kept if not p.exists()] == []
    assert not (out / LOCK_NAME).exists()


# ------------------------------------------------------------------- temp names
def test_temp_files_carry_the_run_token(tmp_path, monkeypatch):
    seen = []
    real = os.replace

    def spy(src, dst):
        seen.append(Path(src).name)
        real(src, dst)

    monkeypatch.setattr(os, "replace", spy)
    with temp_token_of("abcdef012345"):
        atomic_write_bytes(tmp_path / "report.json", b"{}")
        assert temp_token() == "abcdef012345"
    atomic_write_bytes(tmp_path / "x.amc", b"")
    m0, m1 = (TEMP_RE.match(n) for n in seen)
    assert m0["name"] == "report.json" and m0["token"] == "abcdef012345"
    assert m1["name"] == "x.amc" and m1["token"] == temp_token() != "abcdef012345"  # this process's own


def test_a_clip_task_names_its_temp_files_with_the_lock_holders_token(tmp_path):
    task = outdir.with_run_token(lambda t, cfg, out: temp_token())
    with RunLock(tmp_path) as lock:
        assert task(None, None, str(tmp_path)) == lock.token
    assert task(None, None, str(tmp_path)) == temp_token()  # no lock: the process's token


# ------------------------------------------------------------------- real processes
def start(job: Path, out: Path, *extra) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "retarget.cli.main", "run", str(job), "--out", str(out), *extra],
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, start_new_session=True)


def wait_for(path: Path, proc: subprocess.Popen, timeout: float = 60.0) -> None:
    t0 = time.monotonic()
    while not path.exists():
        assert proc.poll() is None, proc.stderr.read().decode()
        assert time.monotonic() - t0 < timeout
        time.sleep(0.005)


@pytest.mark.slow
def test_two_real_runs_into_one_out(tmp_path):
    # long enough (~6,000 frames with feet) that the first run is still going when the second starts
    clips = ("02_01.amc", "02_03.amc", "02_04.amc", "02_05.amc", "02_06.amc")
    job = make_job(tmp_path, clips, "[feet]\nenabled = true\n")
    out = tmp_path / "out"
    first = start(job, out, "--workers", "1")
    wait_for(out / LOCK_NAME, first)
    holder = Holder.from_json((out / LOCK_NAME).read_bytes())
    assert holder.pid == first.pid
    second = subprocess.run([sys.executable, "-m", "retarget.cli.main", "run", str(job), "--out", str(out)],
                            capture_output=True, text=True, timeout=120)
    assert first.poll() is None, "the first run ended before the second started: make its job longer"
    assert second.returncode == 2
    assert second.stderr.strip() == second.stderr.strip().splitlines()[-1]  # one line
    assert f"pid {first.pid} on this host" in second.stderr
    assert first.wait(timeout=300) == 0, first.stderr.read().decode()
    summary = json.loads((out / "summary.json").read_text())
    assert [c["status"] for c in summary["clips"]] != [] and summary["counts"]["failed"] == 0
    assert not (out / LOCK_NAME).exists()
    assert list(out.rglob("*.tmp")) == []


@pytest.mark.slow
def test_a_killed_run_leaves_a_stale_lock_the_next_takes_over(tmp_path):
    job = make_job(tmp_path, ("02_01.amc", "02_03.amc"), "[feet]\nenabled = true\n")
    out = tmp_path / "out"
    first = start(job, out, "--workers", "1")
    wait_for(out / LOCK_NAME, first)
    os.killpg(first.pid, signal.SIGKILL)
    first.wait()
    assert Holder.from_json((out / LOCK_NAME).read_bytes()).pid == first.pid  # SIGKILL: no cleanup ran
    res = subprocess.run([sys.executable, "-m", "retarget.cli.main", "run", str(job), "--out", str(out),
                          "--workers", "1", "--clips", str(tmp_path / "clips" / "02_03.amc")],
                         capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr
    assert f"took over the lock of a run that is no longer running (pid {first.pid}" in res.stderr
    assert not (out / LOCK_NAME).exists()
