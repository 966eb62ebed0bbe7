"""The local worker pool when a spawned worker process dies mid-job (OOM killer, crash)."""

from __future__ import annotations

import os
import signal
import threading
import time
from pathlib import Path

from retarget.pipeline import prepare, run_job
from retarget.pipeline.outputs import MARKER
from retarget.pipeline.runner import WORKER_DIED, NoProgress
from tests.test_runner import make_clips, outputs, pipeline


def pool_workers() -> list[int]:
    """Pids of this process's spawned pool workers (not its resource tracker)."""
    pids = []
    for children in Path(f"/proc/{os.getpid()}/task").glob("*/children"):
        for pid in children.read_text().split():
            try:
                cmd = Path(f"/proc/{pid}/cmdline").read_bytes()
            except OSError:
                continue
            if b"spawn_main" in cmd:
                pids.append(int(pid))
    return pids


class Killer(threading.Thread):
    """SIGKILLs pool workers as they appear, ``limit`` times at most."""

    def __init__(self, limit: int):
        super().__init__(daemon=True)
        self.limit, self.killed, self.stop = limit, [], threading.Event()

    def run(self):
        while not self.stop.is_set() and len(self.killed) < self.limit:
            for pid in pool_workers():
                if pid not in self.killed and len(self.killed) < self.limit:
                    try:
                        os.kill(pid, signal.SIGKILL)
                    except ProcessLookupError:
                        continue
                    self.killed.append(pid)
            time.sleep(0.005)


def run_with_killer(tmp_path: Path, limit: int, name: str):
    clips = make_clips(tmp_path)
    job = prepare(pipeline(tmp_path, name=f"{name}.toml"))
    killer = Killer(limit)
    killer.start()
    try:
        res = run_job(job, tmp_path / name, workers=2, resume=False, progress=NoProgress)
    finally:
        killer.stop.set()
        killer.join()
    return clips, res, killer


def test_a_killed_worker_s_clip_is_run_again(tmp_path):
    _, res, killer = run_with_killer(tmp_path, 1, "once")
    assert len(killer.killed) == 1
    by = {c["clip"]: c for c in res.clips}
    assert set(by) == {"02_01", "02_03", "02_04", "02_09"}
    assert by["02_09"]["status"] == "failed" and "expected a number" in by["02_09"]["reason"]
    assert all(by[c]["status"] == "ok" for c in ("02_01", "02_03", "02_04"))
    assert [c["worker_deaths"] for c in res.clips if "worker_deaths" in c] == [1]
    reference = run_job(prepare(pipeline(tmp_path, name="ref.toml")), tmp_path / "ref", workers=1,
                        progress=NoProgress)
    assert reference.failed == 1
    assert outputs(tmp_path / "once") == outputs(tmp_path / "ref")


def test_a_clip_whose_worker_dies_twice_fails_and_the_job_completes(tmp_path):
    _, res, killer = run_with_killer(tmp_path, 10**6, "always")  # every pool worker dies at once
    assert killer.killed
    by = {c["clip"]: c for c in res.clips}
    assert set(by) == {"02_01", "02_03", "02_04", "02_09"}
    died = [c for c in res.clips if c["reason"] == WORKER_DIED]
    assert died and res.exit_code == 1
    this = f":{os.getpid()}"
    for c in res.clips:
        if c["status"] == "ok":
            assert c["worker"].endswith(this)  # only this process could finish a clip
            assert (tmp_path / "always" / c["clip"] / MARKER).is_file()
        else:
            assert not (tmp_path / "always" / c["clip"] / MARKER).exists()
    assert (tmp_path / "always" / "summary.json").is_file() and (tmp_path / "always" / "index.html").is_file()
