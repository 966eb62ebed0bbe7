"""The batch runner: every clip of a job through the stages, in parallel, resumable.

Clips are independent. Each task receives only paths and the resolved configuration (a
picklable frozen record), writes its own outputs and returns its
:class:`~retarget.pipeline.summary.ClipSummary`, so the same :func:`run_clip` runs in
this process, in a ``spawn`` process pool, or on a Dask distributed cluster
(:mod:`retarget.pipeline.executors`; ``workers=N`` is this process plus ``N - 1``
spawned ones). This process checks each finished clip's report plots (SVG files) while
the workers go on, and writes ``summary.json`` and ``index.html`` at the end.

Which clips run is :mod:`retarget.pipeline.discovery`'s; what the run shows while it
goes, :mod:`retarget.pipeline.progress`'s.
"""

from __future__ import annotations

import functools
import os
import socket
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Iterable

from .. import clips
from ..errors import ConfigError, ParseError
from . import executors, outdir, stages, verdicts
from .. import report_html
from ..atomic import temp_token_of
from .config import PipelineConfig, load_pipeline, validate_for_skeletons
from .discovery import discover_clips
from .outputs import input_digests, inside, read_marker, remove_marker, write_json, write_marker
from .progress import make_progress
from .stages import ClipTask
from .summary import ClipSummary, one_line, run_summary


@dataclass(frozen=True)
class Job:
    """A validated job: its configuration and the clips it will run, in name order."""

    config: PipelineConfig
    tasks: tuple


@dataclass(frozen=True)
class JobResult:
    """What a run did: its output folder, every clip's summary, its time [s] and the
    job-level outputs it could not write; the counts and exit code follow from them."""

    out: str
    clips: tuple  # ClipSummary records, in clip-name order
    seconds: float
    errors: tuple = ()  # one line each: a job-level output (summary.json, index.html) not written

    @property
    def counts(self) -> dict:
        """``{"ok", "review", "failed"}`` clip counts."""
        return verdicts.counts(self.clips)

    @property
    def failed(self) -> int:
        return self.counts[verdicts.FAILED]

    @property
    def review(self) -> int:
        return self.counts[verdicts.REVIEW]

    @property
    def exit_code(self) -> int:
        """0 when no clip failed (clips that need review included), 1 when some did."""
        return self.exit_code_for(strict=False)

    def exit_code_for(self, strict: bool) -> int:
        """:attr:`exit_code`; ``strict`` makes a clip that needs review count as a failure.
        A job-level output that could not be written (:attr:`errors`) is 1 too."""
        return 1 if self.failed or self.errors or (strict and self.review) else 0

    def closing_line(self) -> str:
        """``7 clips: 5 ok, 2 review, 0 failed`` (the run's last line)."""
        return verdicts.closing_line(self.clips)


def prepare(pipeline, clips=None) -> Job:
    """Load and validate a pipeline and its clips; everything that can fail before a clip
    starts fails here (ConfigError, CLI exit 2). An ASF that does not parse is not a
    pipeline error: its clips fail one by one with the parse error."""
    cfg = load_pipeline(pipeline, clips)
    tasks = discover_clips(cfg)
    if cfg.retarget is not None:
        skeletons = [stages.read_skeleton(cfg.retarget.skeleton, cfg, override=False)]
    else:
        skeletons = []
        for asf in sorted({t.asf for t in tasks}):
            try:
                skeletons.append(stages.read_skeleton(asf, cfg))
            except ParseError:
                continue
    validate_for_skeletons(cfg, skeletons)
    return Job(cfg, tuple(tasks))


# ------------------------------------------------------------------- one clip
def _worker_id() -> str:
    """``host:pid`` of the process running a clip (summary.json names it per clip)."""
    return f"{socket.gethostname()}:{os.getpid()}"


@outdir.with_run_token  # its temp files carry the token of the run holding out's lock
def run_clip(task: ClipTask, cfg: PipelineConfig, out: str, resume: bool = True) -> ClipSummary:
    """Run one clip through every stage and write its outputs; never raises for a bad clip.

    Returns the clip's summary (status "ok" | "review" | "failed", design section 4b);
    with ``resume``, a clip whose outputs are complete already is not run again: its
    summary is then the one of the run that made them, ``resumed=True``.
    """
    t0 = time.perf_counter()
    out_dir = Path(out)
    worker = _worker_id()
    try:
        clip_dir = inside(out_dir, out_dir / task.name)
        # the discovery warnings are inputs of the verdict: a clip paired differently is redone
        digests = {**input_digests(cfg, task.amc, task.asf, task.name), "warnings": list(task.warnings)}
    except (OSError, ConfigError) as e:
        return ClipSummary.failed(task, one_line(e), {"total": time.perf_counter() - t0}, worker)
    if resume:
        done = read_marker(clip_dir, digests)
        if done is not None:
            return done.again(resumed=True)
    timings = {}
    try:
        if clip_dir.exists():
            remove_marker(clip_dir)  # from here until the new marker, the clip counts as incomplete
        loaded = stages.load(task, cfg)
        tg = stages.targets(loaded, cfg)
        solved = stages.solve(tg, cfg)
        result = stages.check(solved, cfg)
        timings.update(load=loaded.seconds, targets=tg.seconds, solve=solved.seconds, check=result.seconds)
        clip_dir.mkdir(parents=True, exist_ok=True)
        inside(out_dir, clip_dir)  # again, now that it exists (a symlink planted there must not lead out)
        t = time.perf_counter()
        previews = stages.render(result, cfg, clip_dir)
        timings["render"] = time.perf_counter() - t
        seconds = time.perf_counter() - t0
        report = stages.report(result, round(seconds, 6))
        files = stages.write(result, cfg, clip_dir, rep=report)
        # the plots are drawn here, from the check's arrays (no JSON round trip), and are
        # outputs like the others: in the marker, checked on --resume
        plots = report_html.write_plots(clip_dir, report, stages.plot_series(result))
        files += [str(p.resolve().relative_to(clip_dir)) for p in previews]
        files += [str(p.relative_to(clip_dir)) for p in plots]  # (plots/ may be a link inside out)
        timings["total"] = time.perf_counter() - t0
        summary = ClipSummary.processed(task, loaded.skeleton_path, worker, report["summary"], timings)
        write_marker(clip_dir, digests, files, summary)  # last: its presence means complete
        return summary
    except Exception as e:  # a bad clip is a result, recorded with its reason; the job goes on
        timings["total"] = time.perf_counter() - t0
        _remove_outputs(out_dir, clip_dir, task)
        return ClipSummary.failed(task, one_line(e), timings, worker)


def _remove_outputs(out_dir: Path, clip_dir: Path, task: ClipTask) -> None:
    """Delete what an earlier run wrote for a clip that now fails, so no stale result
    sits beside a failure. Only the names we write, only inside ``out_dir``: a file of the
    user's in the clip's folder, its preview/ or plots/ stays."""
    if not clip_dir.is_dir() or clip_dir.is_symlink():
        return
    clip_dir = inside(out_dir, clip_dir)
    remove_marker(clip_dir)
    for name in clips.output_names(task.name) + ("report.json", "pipeline.toml"):
        (clip_dir / name).unlink(missing_ok=True)
    outdir.remove_preview(clip_dir / outdir.PREVIEW_DIR, rmdir=True)
    outdir.remove_plots(clip_dir / outdir.PLOTS_DIR, rmdir=True)


class _Sink:
    """Where finished clips go (the executors' sink, :mod:`retarget.pipeline.executors`):
    the job's results and progress display (``record``, from any thread), and a check of
    their report plots (``draw_plots``: the worker drew them with the clip; drawn again
    here only when missing or cut short, a few ms of SVG text per clip,
    :mod:`retarget.svgplot`). Calling it does both."""

    def __init__(self, out: Path, bar):
        self.out, self.bar = out, bar
        self.results: list[ClipSummary] = []
        self._lock = threading.Lock()

    def record(self, s: ClipSummary) -> None:
        with self._lock:
            self.results.append(s)
            self.bar.update(s)

    def draw_plots(self, s: ClipSummary) -> ClipSummary:
        """Draw a processed clip's plots; returns its summary. When they cannot be
        written (a full disk, a link out of ``out``) the clip fails: its failed summary
        takes ``s``'s place in the job's results and is returned, its outputs are removed
        so that ``--resume`` redoes it, and a pool clip, whose progress line is out
        already, gets a line saying so."""
        if not s.was_processed or s.resumed:
            return s
        clip_dir = inside(self.out, self.out / s.clip)
        try:
            report_html.clip_plots(clip_dir)
        except (OSError, ConfigError) as e:  # ConfigError: a plots/ link leading out of --out
            task = ClipTask(name=s.clip, amc=s.amc, asf=s.skeleton, warnings=s.warnings)
            _remove_outputs(self.out, clip_dir, task)
            failed = ClipSummary.failed(task, f"report plots: {one_line(e)}", s.timings, s.worker)
            with self._lock:
                shown = [i for i, r in enumerate(self.results) if r is s]
                for i in shown:
                    self.results[i] = failed
                note = getattr(self.bar, "note", None)
                if shown and note is not None:
                    note(f"{failed.clip} failed: {failed.reason}")
            return failed
        return s

    def lost(self, task: ClipTask, reason: str) -> ClipSummary:
        """The summary of a clip whose worker process died (``reason`` says so): what an
        earlier run wrote for it is removed."""
        _remove_outputs(self.out, self.out / task.name, task)
        return ClipSummary.failed(task, reason, {}, worker="")

    def __call__(self, s: ClipSummary) -> None:
        self.record(self.draw_plots(s))


# ------------------------------------------------------------------- the job
def run_job(job: Job, out, workers: int | None = None, scheduler: str | None = None,
            resume: bool = True, progress: Callable[[int], object] | None = None) -> JobResult:
    """Run every clip of ``job`` into ``out``; write ``summary.json`` (and index.html).

    workers : local processes (default os.cpu_count(); 1 runs in this process)
    scheduler : a Dask scheduler address (``tcp://host:port``); overrides ``workers``
    resume : skip clips whose outputs are complete and match their inputs

    One run per ``out`` at a time (``out/.retarget.lock``; outdir.OutLocked, a
    ConfigError, names the run holding it). Before the first clip, a path the job would
    write through a symlink out of ``out`` is a ConfigError (outdir.refuse_links).
    """
    t0 = time.perf_counter()
    out = Path(out).resolve()  # a symlinked --out itself is followed: the user named it
    out.mkdir(parents=True, exist_ok=True)
    with outdir.RunLock(out) as lock, temp_token_of(lock.token):
        outdir.refuse_links(out, job.tasks)
        outdir.sweep_temporaries(out, lock.dead_tokens)  # what runs killed before us left
        try:
            return _run_locked(job, out, t0, workers, scheduler, resume, progress)
        finally:
            outdir.sweep_temporaries(out, {lock.token})  # ours, of a write a dying worker left


def _run_locked(job: Job, out: Path, t0: float, workers, scheduler, resume, progress) -> JobResult:
    """:func:`run_job` once it holds the lock on ``out``."""
    workers = workers or os.cpu_count() or 1
    # Largest clips first (file size ~ frames): the last task to finish is then a small
    # one, so workers idle less at the end. Outputs do not depend on the order.
    tasks = sorted(job.tasks, key=lambda t: (-_size(t.amc), t.name))
    with (progress or make_progress)(len(tasks)) as bar:
        sink = _Sink(out, bar)
        # run_clip as this module holds it when the job starts (a wrapper set there counts)
        run = functools.partial(run_clip, cfg=job.config, out=str(out), resume=resume)
        if scheduler:
            executors.run_dask(tasks, run, scheduler, sink)
        else:
            executors.run_local(tasks, run, job.config, min(workers, max(1, len(tasks))), sink)
    results = sink.results
    results.sort(key=lambda s: s.clip)
    seconds = time.perf_counter() - t0
    errors = []
    try:
        write_summary(out, job, results, seconds, workers=None if scheduler else workers, scheduler=scheduler)
    except OSError as e:  # a full disk: say so in one line (exit 1); no stale summary or page is left
        errors.append(f"summary.json not written: {one_line(e)}")
        for name in ("summary.json", report_html.INDEX_NAME):
            (out / name).unlink(missing_ok=True)
    else:
        try:
            report_html.write_index(out)
        except OSError as e:
            errors.append(f"{report_html.INDEX_NAME} not written: {one_line(e)}")
            (out / report_html.INDEX_NAME).unlink(missing_ok=True)
    return JobResult(str(out), tuple(results), seconds, tuple(errors))


def _size(path: str) -> int:
    try:
        return os.path.getsize(path)
    except OSError:
        return 0


def write_summary(out: Path, job: Job, results: Iterable[ClipSummary], seconds: float, workers=None,
                  scheduler=None) -> None:
    """``out/summary.json`` (:func:`retarget.pipeline.summary.run_summary`)."""
    write_json(inside(out, Path(out) / "summary.json"),
               run_summary(job.config.path, results, seconds, workers=workers, scheduler=scheduler))


__all__ = ["Job", "JobResult", "prepare", "run_clip", "run_job", "write_summary"]
