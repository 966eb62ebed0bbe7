"""The local worker pool when a spawned worker process dies mid-job (OOM killer, crash)."""

from __future__ import annotations

import multiprocessing
import os
import signal
import subprocess
import sys
from pathlib import Path

from retarget.pipeline import executors, prepare, run_job, runner
from retarget.pipeline.executors import WORKER_DIED
from retarget.pipeline.outputs import MARKER
from retarget.pipeline.progress import NoProgress
from tests.test_runner import make_clips, outputs, pipeline

_run_clip = runner.run_clip


def _die_if_pool_worker(out: str, once: bool) -> None:
    """SIGKILL this process when it is a spawned pool worker (``once``: only the first
    time in the job, as a flag file beside ``out`` records)."""
    if multiprocessing.parent_process() is None:
        return  # the job's own process: it runs its clips as ever
    if once:
        try:
            open(Path(out).parent / f"{Path(out).name}.killed", "x").close()
        except FileExistsError:
            return
    os.kill(os.getpid(), signal.SIGKILL)


# The job's clip function in these tests (runner.run_clip replaced for the job, and
# pickled by name to the pool's processes, where it is this module's): a pool worker
# dies as it starts a clip, so every death hits a running clip.
def clip_killing_the_first_pool_worker(task, cfg, out, resume=True):
    _die_if_pool_worker(out, once=True)
    return _run_clip(task, cfg, out, resume)


def clip_killing_every_pool_worker(task, cfg, out, resume=True):
    _die_if_pool_worker(out, once=False)
    return _run_clip(task, cfg, out, resume)


def run_with_deaths(tmp_path: Path, monkeypatch, clip_function, name: str):
    clips = make_clips(tmp_path)
    job = prepare(pipeline(tmp_path, name=f"{name}.toml"))
    monkeypatch.setattr(runner, "run_clip", clip_function)
    res = run_job(job, tmp_path / name, workers=2, resume=False, progress=NoProgress)
    monkeypatch.setattr(runner, "run_clip", _run_clip)
    return clips, res


def test_a_killed_worker_s_clip_is_run_again(tmp_path, monkeypatch):
    _, res = run_with_deaths(tmp_path, monkeypatch, clip_killing_the_first_pool_worker, "once")
    assert (tmp_path / "once.killed").is_file()  # a pool worker died
    by = {c.clip: c for c in res.clips}
    assert set(by) == {"02_01", "02_03", "02_04", "02_09"}
    assert by["02_09"].status == "failed" and "expected a number" in by["02_09"].reason
    assert all(by[c].status == "ok" for c in ("02_01", "02_03", "02_04"))
    assert [c.worker_deaths for c in res.clips if c.worker_deaths] == [1]
    reference = run_job(prepare(pipeline(tmp_path, name="ref.toml")), tmp_path / "ref", workers=1,
                        progress=NoProgress)
    assert reference.failed == 1
    assert outputs(tmp_path / "once") == outputs(tmp_path / "ref")


def test_a_clip_whose_worker_dies_twice_fails_and_the_job_completes(tmp_path, monkeypatch):
    _, res = run_with_deaths(tmp_path, monkeypatch, clip_killing_every_pool_worker, "always")
    by = {c.clip: c for c in res.clips}
    assert set(by) == {"02_01", "02_03", "02_04", "02_09"}
    died = [c for c in res.clips if c.reason == WORKER_DIED]
    assert died and res.exit_code == 1
    assert all(c.worker == "" and c.worker_deaths == 0 for c in died)
    this = f":{os.getpid()}"
    for c in res.clips:
        if c.status == "ok":
            assert c.worker.endswith(this)  # only this process could finish a clip
            assert (tmp_path / "always" / c.clip / MARKER).is_file()
        else:
            assert not (tmp_path / "always" / c.clip / MARKER).exists()
    assert (tmp_path / "always" / "summary.json").is_file() and (tmp_path / "always" / "index.html").is_file()


REACH = Path(__file__).resolve().parents[1] / "pipelines" / "reach_avoid.toml"


def test_pool_workers_get_the_loaded_obstacles_and_one_thread_each(tmp_path):
    """A spawned worker is handed the meshes this process loaded (it never imports
    trimesh) and runs its native thread pools on its share of the cores."""
    clips = make_clips(tmp_path)
    job = prepare(REACH, clips / "02_03.amc")  # the shipped job: a ball and a table
    task = job.tasks[0]
    obstacles = executors._loaded_obstacles(job.config)
    assert [o.name for o in obstacles] == ["ball", "table"]
    expected_threads = os.environ.get("IGL_NUM_THREADS", "1")
    probe = "sorted(m for m in ('trimesh', 'typer', 'matplotlib') if m in __import__('sys').modules)"
    with executors.native_threads(1), executors._pool(1, job.config, obstacles) as pool:
        s = pool.submit(runner.run_clip, task, job.config, str(tmp_path / "pool"), False).result()
        threads = pool.submit(os.getenv, "IGL_NUM_THREADS").result()
        imported = pool.submit(eval, probe).result()
    # processed; the job's hand target is meant for 90_02, so on this jog it needs review
    assert s.status in ("ok", "review") and s.figures.min_clearance_m is not None
    here = runner.run_clip(task, job.config, str(tmp_path / "here"), False)
    assert s.figures.min_clearance_m == here.figures.min_clearance_m
    assert imported == []
    assert threads == expected_threads


def test_native_threads_sets_only_what_the_user_left_unset(monkeypatch):
    monkeypatch.delenv("IGL_NUM_THREADS", raising=False)
    monkeypatch.setenv("OMP_NUM_THREADS", "3")
    with executors.native_threads(1):
        assert os.environ["IGL_NUM_THREADS"] == "1" and os.environ["OMP_NUM_THREADS"] == "3"
    assert "IGL_NUM_THREADS" not in os.environ and os.environ["OMP_NUM_THREADS"] == "3"


def test_the_console_script_module_imports_no_cli_framework():
    # multiprocessing's spawn imports the parent's main module in each worker; for
    # `retarget run` that is the console script, which imports retarget.cli.main.
    code = ("import sys, retarget.cli.main; "
            "print(sorted(m for m in ('typer', 'click', 'rich') if m in sys.modules))")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert done.stdout.strip() == "[]", done.stderr


class Lines:
    """A progress display that keeps what it is given."""

    def __init__(self):
        self.updates, self.notes = [], []

    def update(self, s):
        self.updates.append(s)

    def note(self, line):
        self.notes.append(line)


def test_a_pool_clip_whose_plots_cannot_be_written_fails_in_the_results(tmp_path):
    """The pool path: a clip recorded (its progress line out), then its plots checked
    here; when they cannot be written, its failed summary takes its place, a note says
    so and its outputs are removed, so that --resume redoes it."""
    make_clips(tmp_path)
    job = prepare(pipeline(tmp_path), tmp_path / "clips" / "02_03.amc")
    out = (tmp_path / "out").resolve()
    s = runner.run_clip(job.tasks[0], job.config, str(out), False)
    assert s.status == "ok" and (out / "02_03" / MARKER).is_file()
    victim = tmp_path / "victim"
    victim.mkdir()
    for p in (out / "02_03" / "plots").iterdir():
        p.unlink()
    (out / "02_03" / "plots").rmdir()
    (out / "02_03" / "plots").symlink_to(victim)  # a link out of --out: the plots are refused
    bar = Lines()
    sink = runner._Sink(out, bar)
    sink.record(s)
    failed = sink.draw_plots(s)
    assert sink.results == [failed] and bar.updates == [s]
    assert failed.status == "failed" and failed.reason.startswith("report plots: --out: refusing to write plots into")
    assert (failed.clip, failed.amc, failed.worker, failed.timings) == (s.clip, s.amc, s.worker, s.timings)
    assert bar.notes == [f"02_03 failed: {failed.reason}"]
    assert not (out / "02_03" / MARKER).exists() and not (out / "02_03" / "report.json").exists()
    assert list(victim.iterdir()) == []
    # a clip that came from this process's own run is checked before it is recorded: no note
    again = runner._Sink(out, Lines())
    again(failed)
    assert again.results == [failed] and again.bar.notes == []
