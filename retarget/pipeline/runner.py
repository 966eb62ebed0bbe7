"""The batch runner: every clip of a job through the stages, in parallel, resumable.

Clips are independent. Each task receives only paths and the resolved configuration (a
picklable frozen record), writes its own outputs and returns a small summary dict, so
the same :func:`run_clip` runs in-process (``workers=1``), in a ``spawn`` process pool,
or on a Dask distributed cluster. Results are streamed: at most ``2 * workers`` tasks are
in flight, so memory does not grow with the number of clips.
"""

from __future__ import annotations

import concurrent.futures as cf
import multiprocessing
import os
import shutil
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Iterable, Iterator

from ..errors import ConfigError, ParseError, RetargetError
from . import stages
from .. import report_html
from .config import PipelineConfig, load_pipeline, validate_for_skeletons
from .outputs import (MARKER, input_digests, inside, read_marker, remove_marker, safe_name,
                      write_json, write_marker)
from .stages import ClipTask

SCHEDULER_TIMEOUT = "10s"  # how long to wait for a Dask scheduler to answer


@dataclass(frozen=True)
class Job:
    """A validated job: its configuration and the clips it will run, in name order."""

    config: PipelineConfig
    tasks: tuple


@dataclass(frozen=True)
class JobResult:
    out: str
    clips: tuple  # summary dicts, in clip-name order
    seconds: float

    @property
    def failed(self) -> int:
        return sum(1 for c in self.clips if c["status"] != "ok")

    @property
    def exit_code(self) -> int:
        return 1 if self.failed else 0


# ------------------------------------------------------------------- discovery
def _skeleton_for(amc: Path, explicit: str | None) -> str:
    if explicit:
        return explicit
    subject = amc.stem.split("_")[0]
    beside = amc.parent / f"{subject}.asf"
    if beside.is_file():
        return os.path.abspath(beside)
    asfs = sorted(p for p in amc.parent.iterdir() if p.suffix.lower() == ".asf" and p.is_file())
    if len(asfs) == 1:
        return os.path.abspath(asfs[0])
    found = ", ".join(p.name for p in asfs) or "none"
    raise ConfigError("input.skeleton", f"no skeleton for {amc.name}: expected {subject}.asf beside it, "
                                        f"the only .asf in its folder (found: {found}), or [input] skeleton")


def discover_clips(cfg: PipelineConfig) -> list[ClipTask]:
    """The clips of ``[input] clips`` (a folder's ``*.amc`` or one file), paired with skeletons."""
    if cfg.input.clips is None:
        raise ConfigError("input.clips", "no clips: set [input] clips in the pipeline or pass --clips",
                          path=cfg.path or None)
    src = Path(cfg.input.clips)
    if src.is_dir():
        amcs = sorted(p for p in src.iterdir() if p.suffix.lower() == ".amc" and p.is_file())
        if not amcs:
            raise ConfigError("input.clips", f"no .amc files in {src}", value=str(src), path=cfg.path or None)
    else:
        amcs = [src]
    tasks, used = [], set()
    for amc in amcs:
        name = safe_name(amc.stem)
        base, k = name, 2
        while name.lower() in used:  # names differing only after sanitizing (or in case) stay apart
            name, k = f"{base}_{k}", k + 1
        used.add(name.lower())
        tasks.append(ClipTask(name=name, amc=os.path.abspath(amc), asf=_skeleton_for(amc, cfg.input.skeleton)))
    return tasks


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
def _one_line(e: BaseException) -> str:
    text = " ".join(str(e).split())
    if isinstance(e, RetargetError):
        return text
    return f"{type(e).__name__}: {text}" if text else type(e).__name__


def run_clip(task: ClipTask, cfg: PipelineConfig, out: str, resume: bool = True) -> dict:
    """Run one clip through every stage and write its outputs; never raises for a bad clip.

    Returns the clip's summary: clip, status ("ok" | "failed"), reason, frames, counts,
    timings [s] and ``resumed`` (True when the outputs were already complete).
    """
    t0 = time.perf_counter()
    out_dir = Path(out)
    base = {"clip": task.name, "amc": task.amc, "skeleton": task.asf}
    try:
        clip_dir = inside(out_dir, out_dir / task.name)
        digests = input_digests(cfg, task.amc, task.asf)
    except (OSError, ConfigError) as e:
        return {**base, "status": "failed", "reason": _one_line(e), "frames": 0, "resumed": False,
                "timings": {"total": round(time.perf_counter() - t0, 6)}}
    if resume:
        done = read_marker(clip_dir, digests)
        if done is not None:
            return {**done, "resumed": True}
    timings = {}
    try:
        if clip_dir.exists():
            remove_marker(clip_dir)  # from here until the new marker, the clip counts as incomplete
            _remove_temporaries(clip_dir)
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
        files += [str(p.resolve().relative_to(clip_dir)) for p in previews]
        timings["total"] = time.perf_counter() - t0
        rep = report["summary"]
        summary = {**base, "skeleton": loaded.skeleton_path, "status": "ok", "reason": "",
                   "frames": rep["frames"], "stable": rep["stable"], "rolled_back": rep["rolled_back"],
                   "max_error_m": rep["max_error_m"], "min_clearance_m": rep["min_clearance_m"],
                   "penetrating_frames": rep["penetrating_frames"], "limit_violations": rep["limit_violations"],
                   "timings": {k: round(v, 6) for k, v in timings.items()}}
        write_marker(clip_dir, digests, files, summary)  # last: its presence means complete
        return {**summary, "resumed": False}
    except Exception as e:  # a bad clip is a result, recorded with its reason; the job goes on
        timings["total"] = time.perf_counter() - t0
        _remove_outputs(out_dir, clip_dir, task)
        return {**base, "status": "failed", "reason": _one_line(e), "frames": 0, "resumed": False,
                "timings": {k: round(v, 6) for k, v in timings.items()}}


def _remove_temporaries(folder: Path) -> None:
    """Temp files of atomic writes that a killed run left behind (``.NAME.XXXX.tmp``)."""
    for p in folder.glob(".*.tmp"):
        if p.is_file() and not p.is_symlink():
            p.unlink(missing_ok=True)


def _remove_outputs(out_dir: Path, clip_dir: Path, task: ClipTask) -> None:
    """Delete what an earlier run wrote for a clip that now fails, so no stale result
    sits beside a failure. Only the names this module writes, only inside ``out_dir``."""
    if not clip_dir.is_dir() or clip_dir.is_symlink():
        return
    clip_dir = inside(out_dir, clip_dir)
    remove_marker(clip_dir)
    for name in (f"{task.name}.amc", "report.json", "pipeline.toml"):
        (clip_dir / name).unlink(missing_ok=True)
    for sub in ("preview", "plots"):
        folder = clip_dir / sub
        if folder.is_dir() and not folder.is_symlink():
            shutil.rmtree(inside(out_dir, folder))


# ------------------------------------------------------------------- executors
def _stream_local(tasks, cfg, out, resume, workers) -> Iterator[dict]:
    if workers <= 1:
        for t in tasks:
            yield run_clip(t, cfg, out, resume)
        return
    ctx = multiprocessing.get_context("spawn")
    with cf.ProcessPoolExecutor(max_workers=workers, mp_context=ctx) as pool:
        pending = set()
        it = iter(tasks)
        for t in it:
            pending.add(pool.submit(run_clip, t, cfg, out, resume))
            if len(pending) >= 2 * workers:
                break
        while pending:
            done, pending = cf.wait(pending, return_when=cf.FIRST_COMPLETED)
            for f in done:
                yield f.result()
                nxt = next(it, None)
                if nxt is not None:
                    pending.add(pool.submit(run_clip, nxt, cfg, out, resume))


def _stream_dask(tasks, cfg, out, resume, address) -> Iterator[dict]:
    try:
        import distributed
    except ImportError:
        raise ConfigError("--scheduler", "needs dask distributed: pip install 'dask[distributed]'") from None
    try:
        client = distributed.Client(address, timeout=SCHEDULER_TIMEOUT)
    except (OSError, TimeoutError, ValueError) as e:
        raise ConfigError("--scheduler", f"cannot reach the Dask scheduler at {address}: {_one_line(e)}",
                          value=address) from None
    try:
        n = max(1, sum(client.nthreads().values()))
        it = iter(tasks)
        first = [client.submit(run_clip, t, cfg, out, resume, pure=False) for _, t in zip(range(2 * n), it)]
        ac = distributed.as_completed(first)
        for fut in ac:
            res = fut.result()
            fut.release()
            yield res
            nxt = next(it, None)
            if nxt is not None:
                ac.add(client.submit(run_clip, nxt, cfg, out, resume, pure=False))
    finally:
        client.close()


# ------------------------------------------------------------------- progress
class PlainProgress:
    """One log line per clip: ``[3/10] 02_05 ok 1854 frames 2.1 s``."""

    def __init__(self, total: int, stream=None):
        self.total, self.n, self.stream = total, 0, stream or sys.stderr

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False

    def update(self, s: dict) -> None:
        self.n += 1
        secs = s.get("timings", {}).get("total", 0.0)
        if s["status"] == "ok":
            tail = f"ok {s['frames']} frames {secs:.1f} s" + (" (already done)" if s.get("resumed") else "")
        else:
            tail = f"failed: {s['reason']}"
        print(f"[{self.n}/{self.total}] {s['clip']} {tail}", file=self.stream, flush=True)


class NoProgress(PlainProgress):
    """Reports nothing: for library use and benchmarks (``run_job(..., progress=NoProgress)``)."""

    def update(self, s: dict) -> None:
        self.n += 1


class RichProgress:
    """A rich progress bar on a terminal: clips done, frames/s, ETA."""

    def __init__(self, total: int):
        from rich.console import Console
        from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

        self.total = total
        self.frames = 0
        self.t0 = time.perf_counter()
        self.bar = Progress(TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(),
                            TextColumn("{task.fields[fps]}"), TimeRemainingColumn(),
                            console=Console(stderr=True), transient=False)
        self.task = None

    def __enter__(self):
        self.bar.__enter__()
        self.task = self.bar.add_task("clips", total=self.total, fps="")
        return self

    def __exit__(self, *exc):
        return self.bar.__exit__(*exc)

    def update(self, s: dict) -> None:
        if not s.get("resumed"):
            self.frames += s.get("frames", 0)
        rate = self.frames / max(time.perf_counter() - self.t0, 1e-9)
        if s["status"] != "ok":
            self.bar.console.print(f"{s['clip']} failed: {s['reason']}")
        self.bar.update(self.task, advance=1, description=s["clip"], fps=f"{rate:,.0f} frames/s")


def make_progress(total: int, tty: bool | None = None):
    tty = sys.stderr.isatty() if tty is None else tty
    return RichProgress(total) if tty else PlainProgress(total)


# ------------------------------------------------------------------- the job
def run_job(job: Job, out, workers: int | None = None, scheduler: str | None = None,
            resume: bool = True, progress: Callable[[int], object] | None = None) -> JobResult:
    """Run every clip of ``job`` into ``out``; write ``summary.json`` (and index.html).

    workers : local processes (default os.cpu_count(); 1 runs in this process)
    scheduler : a Dask scheduler address (``tcp://host:port``); overrides ``workers``
    resume : skip clips whose outputs are complete and match their inputs
    """
    t0 = time.perf_counter()
    out = Path(out).resolve()
    out.mkdir(parents=True, exist_ok=True)
    _remove_temporaries(out)
    workers = workers or os.cpu_count() or 1
    # Largest clips first (file size ~ frames): the last task to finish is then a small
    # one, so workers idle less at the end. Outputs do not depend on the order.
    tasks = sorted(job.tasks, key=lambda t: (-_size(t.amc), t.name))
    if scheduler:
        stream = _stream_dask(tasks, job.config, str(out), resume, scheduler)
    else:
        stream = _stream_local(tasks, job.config, str(out), resume, min(workers, max(1, len(tasks))))
    results = []
    with (progress or make_progress)(len(tasks)) as bar:
        for s in stream:
            results.append(s)
            bar.update(s)
    results.sort(key=lambda s: s["clip"])
    seconds = time.perf_counter() - t0
    write_summary(out, job, results, seconds, workers=None if scheduler else workers, scheduler=scheduler)
    report_html.write_index(out)
    return JobResult(str(out), tuple(results), seconds)


def _size(path: str) -> int:
    try:
        return os.path.getsize(path)
    except OSError:
        return 0


def write_summary(out: Path, job: Job, results: Iterable[dict], seconds: float, workers=None, scheduler=None):
    results = list(results)
    ok = sum(1 for r in results if r["status"] == "ok")
    write_json(inside(out, Path(out) / "summary.json"), {
        "pipeline": job.config.path,
        "clips": results,
        "counts": {"clips": len(results), "ok": ok, "failed": len(results) - ok,
                   "resumed": sum(1 for r in results if r.get("resumed")),
                   "frames": sum(r.get("frames", 0) for r in results)},
        "seconds": round(seconds, 6), "workers": workers, "scheduler": scheduler,
    })


__all__ = ["Job", "JobResult", "ClipTask", "MARKER", "discover_clips", "prepare", "run_clip", "run_job",
           "NoProgress", "PlainProgress", "RichProgress", "make_progress"]
