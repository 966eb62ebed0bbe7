"""The batch runner: every clip of a job through the stages, in parallel, resumable.

Clips are independent. Each task receives only paths and the resolved configuration (a
picklable frozen record), writes its own outputs and returns a small summary dict, so
the same :func:`run_clip` runs in this process, in a ``spawn`` process pool, or on a Dask
distributed cluster. ``workers=N`` is this process plus ``N - 1`` spawned ones. Clips are
handed out as workers free up (one running per process locally, ``2 x`` the cluster's
threads on Dask) and results are taken as they complete, so memory does not grow with
the number of clips. This process draws each finished clip's report plots (SVG files)
while the workers go on, and writes ``summary.json`` and ``index.html`` at the end.
"""

from __future__ import annotations

import collections
import concurrent.futures as cf
import contextlib
import gc
import math
import multiprocessing
import os
import queue
import socket
import sys
import threading
import time
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Iterable

from .. import clips
from ..errors import ConfigError, ParseError, RetargetError
from . import outdir, stages, verdicts
from .. import report_html
from ..acclaim import temp_token_of
from .config import PipelineConfig, load_pipeline, validate_for_skeletons
from .outputs import (MARKER, input_digests, inside, read_marker, remove_marker, safe_name,
                      write_json, write_marker)
from .stages import ClipTask

# How long --scheduler waits [s] for a Dask scheduler to answer (connect and handshake),
# and then for its first worker; the environment variables override them.
SCHEDULER_TIMEOUT_ENV, SCHEDULER_TIMEOUT = "RETARGET_SCHEDULER_TIMEOUT", 10.0
WORKERS_TIMEOUT_ENV, WORKERS_TIMEOUT = "RETARGET_WORKERS_TIMEOUT", 60.0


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


# ------------------------------------------------------------------- discovery
def _skeleton_for(amc: Path, explicit: str | None) -> tuple[str, tuple]:
    """The clip's ASF and the warnings its pairing raises (a skeleton of another subject)."""
    if clips.is_bvh(amc):
        return os.path.abspath(amc), ()  # a BVH clip carries its own skeleton
    if explicit:
        return explicit, ()
    subject = amc.stem.split("_")[0]
    beside = amc.parent / f"{subject}.asf"
    if beside.is_file():
        return os.path.abspath(beside), ()
    asfs = sorted(p for p in amc.parent.iterdir() if p.suffix.lower() == ".asf" and p.is_file())
    if len(asfs) == 1:
        warn = ()
        if asfs[0].stem.lower() != subject.lower():
            # SS_TT.amc names subject SS: another subject's bone lengths may fit it badly
            warn = (f"skeleton {asfs[0].name} paired as the only .asf in the folder, but {amc.name} "
                    f"names subject {subject}",)
        return os.path.abspath(asfs[0]), warn
    found = ", ".join(p.name for p in asfs) or "none"
    raise ConfigError("input.skeleton", f"no skeleton for {amc.name}: expected {subject}.asf beside it, "
                                        f"the only .asf in its folder (found: {found}), or [input] skeleton")


def discover_clips(cfg: PipelineConfig) -> list[ClipTask]:
    """The clips of ``[input] clips`` (a folder's ``*.amc`` and ``*.bvh``, or one file), AMC
    clips paired with skeletons (a BVH clip is its own)."""
    if cfg.input.clips is None:
        raise ConfigError("input.clips", "no clips: set [input] clips in the pipeline or pass --clips",
                          path=cfg.path or None)
    src = Path(cfg.input.clips)
    if src.is_dir():
        amcs = sorted(p for p in src.iterdir() if clips.is_clip(p) and p.is_file())
        if not amcs:
            raise ConfigError("input.clips", f"no .amc or .bvh files in {src}", value=str(src), path=cfg.path or None)
    else:
        amcs = [src]
    tasks, used = [], set()
    for amc in amcs:
        name = safe_name(amc.stem)
        base, k = name, 2
        while name.lower() in used:  # names differing only after sanitizing (or in case) stay apart
            name, k = f"{base}_{k}", k + 1
        used.add(name.lower())
        asf, warnings = _skeleton_for(amc, cfg.input.skeleton)
        tasks.append(ClipTask(name=name, amc=os.path.abspath(amc), asf=asf, warnings=warnings))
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
    if isinstance(e, OSError) and e.filename and e.strerror:  # "/out/02_01/report.json: No space left on device"
        return " ".join(f"{e.filename}: {e.strerror}".split())
    text = " ".join(str(e).split())
    if isinstance(e, RetargetError):
        return text
    return f"{type(e).__name__}: {text}" if text else type(e).__name__


def _worker_id() -> str:
    """``host:pid`` of the process running a clip (summary.json names it per clip)."""
    return f"{socket.gethostname()}:{os.getpid()}"


def _failed(task: ClipTask, reason: str, timings: dict, worker: str) -> dict:
    """The summary of a clip that failed (it wrote nothing that counts)."""
    return {"clip": task.name, "amc": task.amc, "skeleton": task.asf, "worker": worker, "status": verdicts.FAILED,
            "warnings": list(task.warnings), "reason": reason, "frames": 0, "resumed": False,
            "timings": {k: round(v, 6) for k, v in timings.items()}}


@outdir.with_run_token  # its temp files carry the token of the run holding out's lock
def run_clip(task: ClipTask, cfg: PipelineConfig, out: str, resume: bool = True) -> dict:
    """Run one clip through every stage and write its outputs; never raises for a bad clip.

    Returns the clip's summary: clip, status ("ok" | "review" | "failed", design section
    4b), warnings, reason ("" for ok), frames, counts, timings [s], worker (``host:pid``)
    and ``resumed`` (True when the outputs were already complete; the rest is then the
    summary of the run that made them).
    """
    t0 = time.perf_counter()
    out_dir = Path(out)
    worker = _worker_id()
    try:
        clip_dir = inside(out_dir, out_dir / task.name)
        # the discovery warnings are inputs of the verdict: a clip paired differently is redone
        digests = {**input_digests(cfg, task.amc, task.asf, task.name), "warnings": list(task.warnings)}
    except (OSError, ConfigError) as e:
        return _failed(task, _one_line(e), {"total": time.perf_counter() - t0}, worker)
    if resume:
        done = read_marker(clip_dir, digests)
        if done is not None:
            return {**done, "resumed": True}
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
        rep = report["summary"]
        summary = {"clip": task.name, "amc": task.amc, "skeleton": loaded.skeleton_path, "worker": worker,
                   "status": rep["status"], "warnings": rep["warnings"], "reason": rep["reason"],
                   "frames": rep["frames"], "stable": rep["stable"], "rolled_back": rep["rolled_back"],
                   "max_error_m": rep["max_error_m"], "min_clearance_m": rep["min_clearance_m"],
                   "penetrating_frames": rep["penetrating_frames"], "limit_violations": rep["limit_violations"],
                   "timings": {k: round(v, 6) for k, v in timings.items()}}
        write_marker(clip_dir, digests, files, summary)  # last: its presence means complete
        return {**summary, "resumed": False}
    except Exception as e:  # a bad clip is a result, recorded with its reason; the job goes on
        timings["total"] = time.perf_counter() - t0
        _remove_outputs(out_dir, clip_dir, task)
        return _failed(task, _one_line(e), timings, worker)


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


# ------------------------------------------------------------------- executors
class _Sink:
    """Where finished clips go: the job's results and progress display (``record``,
    from any thread), and a check of their report plots (``draw_plots``: the worker drew
    them with the clip; drawn again here only when missing or cut short, a few ms of SVG
    text per clip, :mod:`retarget.svgplot`). Calling it does both."""

    def __init__(self, out: Path, bar):
        self.out, self.bar = out, bar
        self.results: list[dict] = []
        self._lock = threading.Lock()

    def record(self, s: dict) -> None:
        with self._lock:
            self.results.append(s)
            self.bar.update(s)

    def draw_plots(self, s: dict) -> None:
        """Draw a processed clip's plots. When they cannot be written (a full disk, a
        link out of ``out``) the clip fails: ``s`` becomes its failed summary in place
        (the job's results hold it), its outputs are removed so that ``--resume`` redoes
        it, and a pool clip, whose progress line is out already, gets a line saying so."""
        if s["status"] in verdicts.PROCESSED and not s.get("resumed"):
            clip_dir = inside(self.out, self.out / s["clip"])
            try:
                report_html.clip_plots(clip_dir)
            except (OSError, ConfigError) as e:  # ConfigError: a plots/ link leading out of --out
                task = ClipTask(name=s["clip"], amc=s.get("amc", ""), asf=s.get("skeleton", ""),
                                warnings=tuple(s.get("warnings", ())))
                _remove_outputs(self.out, clip_dir, task)
                failed = _failed(task, f"report plots: {_one_line(e)}", s.get("timings", {}), s.get("worker", ""))
                shown = any(r is s for r in self.results)
                s.clear()
                s.update(failed)
                note = getattr(self.bar, "note", None)
                if shown and note is not None:
                    with self._lock:
                        note(f"{s['clip']} failed: {s['reason']}")

    def __call__(self, s: dict) -> None:
        self.draw_plots(s)
        self.record(s)


class _TaskList:
    """The clips still to start (largest first), shared by the threads that hand them out.

    ``take()`` gives the largest clip left, ``take(smallest=True)`` the smallest: this
    process, which also checks every finished clip's plots, takes the small ones, so it
    is never long away from that queue and the spawned workers get the long clips.
    """

    def __init__(self, tasks):
        self._left = collections.deque(tasks)
        self._lock = threading.Lock()

    def take(self, smallest: bool = False):
        with self._lock:
            if not self._left:
                return None
            return self._left.pop() if smallest else self._left.popleft()

    def close(self) -> None:
        with self._lock:
            self._left.clear()


def _run_local(tasks, cfg, out, resume, workers, sink: "_Sink") -> None:
    """Run ``tasks`` on ``workers`` processes: this one and ``workers - 1`` spawned ones.

    This process is one of the workers. Its main thread (the one that owns its GL
    context when previews are rendered) runs clips and, between them, draws the report
    plots of the clips the pool finished; a feeder thread keeps each spawned process
    busy with one clip. Both hand out clips on demand from one size-sorted list: the
    pool takes the largest left, this process the smallest. A spawned process costs
    ~0.2 s to start and import; this one has paid that already. The spawned processes
    start with the obstacles this one loaded (no trimesh import, no mesh file read), and
    every process runs its native thread pools on ``cores // workers`` threads
    (:func:`native_threads`).
    """
    todo = _TaskList(tasks)
    if workers <= 1:
        while (t := todo.take()) is not None:
            sink(run_clip(t, cfg, out, resume))
        return
    to_draw: queue.SimpleQueue = queue.SimpleQueue()  # pool results whose plots are not drawn yet; None: no more

    def from_pool(s: dict) -> None:
        sink.record(s)
        to_draw.put(s)

    pool_done = False

    def draw_pool_plots(wait: bool) -> None:
        """Draw the plots of the pool's finished clips: those in so far, or (``wait``)
        every one until the pool's last clip is in."""
        nonlocal pool_done
        while not pool_done and (wait or not to_draw.empty()):
            s = to_draw.get()
            pool_done = s is None
            if s is not None:
                sink.draw_plots(s)

    errors: list[BaseException] = []
    feeder = threading.Thread(target=_feed_pool, name="retarget-pool-feeder", daemon=True,
                              args=(workers - 1, todo, cfg, out, resume, from_pool, to_draw, errors,
                                    _loaded_obstacles(cfg)))
    with native_threads(max(1, (os.cpu_count() or 1) // workers)):
        feeder.start()
        try:
            while True:
                draw_pool_plots(wait=False)
                if (t := todo.take(smallest=True)) is None:
                    break
                sink(run_clip(t, cfg, out, resume))
            draw_pool_plots(wait=True)
        finally:
            todo.close()  # after an error here the feeder starts nothing new and ends when its clips do
            feeder.join()
    if errors:
        raise errors[0]


# The thread pools of native code a clip may use: libigl's (mesh distance queries; all
# cores by default), Mesa llvmpipe's (previews), OpenMP's and the BLAS libraries'.
NATIVE_THREAD_VARS = ("IGL_NUM_THREADS", "LP_NUM_THREADS", "OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS",
                      "MKL_NUM_THREADS")


@contextlib.contextmanager
def native_threads(n: int):
    """Size the native thread pools to ``n`` threads per process while several worker
    processes share the machine, so that they do not oversubscribe its cores.

    Sets each of :data:`NATIVE_THREAD_VARS` that is not set already (a value the user
    set is kept) for the block, then removes it again. The spawned workers inherit the
    values from their start; in this process they hold for libraries not yet started
    (libigl reads its variable at its first parallel query, once per process).
    """
    added = [k for k in NATIVE_THREAD_VARS if k not in os.environ]
    for k in added:
        os.environ[k] = str(n)
    try:
        yield
    finally:
        for k in added:
            os.environ.pop(k, None)


WORKER_DIED = ("its worker process died while running it, twice (killed for lack of memory? "
               "a crash in native code?)")


def _loaded_obstacles(cfg: PipelineConfig):
    """The job's obstacles as loaded in this process (validation loaded them already), for
    the pool's workers; None when they no longer load (each clip then fails with why)."""
    try:
        return stages.obstacles(cfg)
    except (ConfigError, OSError):
        return None


def _pool(slots: int, cfg: PipelineConfig, obstacles) -> cf.ProcessPoolExecutor:
    """``slots`` spawned worker processes; each starts with this process's loaded
    obstacles (when given) instead of loading the mesh files with trimesh again."""
    init = dict(initializer=stages.preload_obstacles, initargs=(cfg, obstacles)) if obstacles else {}
    return cf.ProcessPoolExecutor(max_workers=slots, mp_context=multiprocessing.get_context("spawn"), **init)


def _feed_pool(slots, todo, cfg, out, resume, collect, to_draw, errors, obstacles) -> None:
    """Keep ``slots`` spawned processes busy, one clip each; ``collect`` each result.

    When a worker process dies (the OS killed it, native code crashed), the pool is
    broken: the clips it was running go back to the front of the list and a new pool
    takes over. A clip that was running in two broken pools is recorded as failed.
    """
    deaths: collections.Counter = collections.Counter()
    again: list = []  # clips to run again after their pool broke

    def outcome(f, task) -> None:
        if not isinstance(f.exception(), cf.process.BrokenProcessPool):
            res = f.result()
            collect({**res, "worker_deaths": deaths[task.name]} if deaths[task.name] else res)
            return
        deaths[task.name] += 1
        if deaths[task.name] < 2:
            again.append(task)
            return
        _remove_outputs(Path(out), Path(out) / task.name, task)
        collect(_failed(task, WORKER_DIED, {}, worker=""))

    try:
        while True:
            with _pool(slots, cfg, obstacles) as pool:
                running: dict = {}
                while True:
                    while len(running) < slots and (t := again.pop() if again else todo.take()) is not None:
                        running[pool.submit(run_clip, t, cfg, out, resume)] = t
                    if not running:
                        return
                    done, _ = cf.wait(running, return_when=cf.FIRST_COMPLETED)
                    broken = any(isinstance(f.exception(), cf.process.BrokenProcessPool) for f in done)
                    if broken:
                        done, _ = cf.wait(running)  # a broken pool ends every clip it holds
                    for f in done:
                        outcome(f, running.pop(f))
                    if broken:
                        break  # on to a new pool
    except BaseException as e:  # an error while collecting, an interrupt: the main thread re-raises it
        errors.append(e)
        todo.close()
    finally:
        to_draw.put(None)


def _seconds_from_env(name: str, default: float) -> float:
    """A timeout [s] from environment variable ``name`` (a number > 0), else ``default``."""
    text = os.environ.get(name, "").strip()
    if not text:
        return default
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not (math.isfinite(value) and value > 0):
        raise ConfigError(name, f"must be a number of seconds > 0, got {text!r}", value=text)
    return value


async def _identify(address: str, seconds: float) -> dict:
    """The ``identity`` reply of whatever listens at ``address`` (a Dask scheduler says
    ``{"type": "Scheduler", ...}``), all within ``seconds``. Connecting alone is not
    enough: a server that accepts and then says nothing (or HTTP) would hang the client."""
    import asyncio  # here, not at the top: it costs every `retarget run` ~40 ms of start-up

    from distributed import Security
    from distributed.comm import connect

    # the client's TLS settings from the Dask configuration, as Client itself would use (tls://)
    tls = Security().get_connection_args("client")

    async def ask():
        comm = await connect(address, timeout=seconds, **tls)
        try:
            await comm.write({"op": "identity"})
            return await comm.read()
        finally:
            comm.abort()

    return await asyncio.wait_for(ask(), seconds)


def _identify_quietly(address: str, seconds: float) -> dict:
    """:func:`_identify` on an event loop of its own. A connection cut off by the timeout
    in the middle of its handshake is left to the garbage collector by distributed; it is
    collected here, so no ResourceWarning about it turns up later in the job."""
    import asyncio  # only --scheduler needs it (see _identify)

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ResourceWarning)
        try:
            return asyncio.run(_identify(address, seconds))
        finally:
            gc.collect()


def _dask_client(distributed, address: str):
    """A Client of the Dask scheduler at ``address`` that has at least one worker.

    Anything else is a ConfigError (CLI exit 2) within the timeouts: nothing answering
    (a closed port, a silent or HTTP server) within ``RETARGET_SCHEDULER_TIMEOUT``
    seconds (default 10), a reply that is not a scheduler's (garbage bytes, a worker), or
    no worker within ``RETARGET_WORKERS_TIMEOUT`` seconds (default 60).
    """
    connect_s = _seconds_from_env(SCHEDULER_TIMEOUT_ENV, SCHEDULER_TIMEOUT)
    workers_s = _seconds_from_env(WORKERS_TIMEOUT_ENV, WORKERS_TIMEOUT)
    import asyncio  # only --scheduler needs it (see _identify)

    # In a thread of its own: asyncio.run needs a thread without a running event loop.
    with cf.ThreadPoolExecutor(1) as ex:
        fut = ex.submit(_identify_quietly, address, connect_s)
        try:
            reply = fut.result()
        except (TimeoutError, asyncio.TimeoutError, OSError) as e:
            timed_out = isinstance(e, TimeoutError) or "timed out" in str(e).lower()
            detail = "" if timed_out or not str(e) else f": {_one_line(e)}"  # e.g. an unknown host name
            raise ConfigError("--scheduler", f"no Dask scheduler answered at {address} within {connect_s:g} s "
                                             f"({SCHEDULER_TIMEOUT_ENV}){detail}", value=address) from None
        except Exception as e:  # bytes that do not decode as Dask messages, a malformed address
            raise ConfigError("--scheduler", f"{address} is not a Dask scheduler: {_one_line(e)}",
                              value=address) from None
    kind = reply.get("type") if isinstance(reply, dict) else None
    if kind != "Scheduler":
        what = f"a Dask {kind}" if isinstance(kind, str) else "something else"
        raise ConfigError("--scheduler", f"{address} is not a Dask scheduler: it answered as {what}",
                          value=address)
    try:
        client = distributed.Client(address, timeout=f"{connect_s}s")
    except Exception as e:
        raise ConfigError("--scheduler", f"cannot connect to the Dask scheduler at {address}: {_one_line(e)}",
                          value=address) from None
    try:
        client.wait_for_workers(1, timeout=workers_s)
    except TimeoutError:
        client.close()
        raise ConfigError("--scheduler", f"the Dask scheduler at {address} has no workers: none joined within "
                                         f"{workers_s:g} s ({WORKERS_TIMEOUT_ENV}); start one with "
                                         f"'dask worker {address}'", value=address) from None
    except BaseException:
        client.close()
        raise
    return client


def _run_dask(tasks, cfg, out, resume, address, sink: "_Sink") -> None:
    try:
        import distributed
    except ImportError:
        raise ConfigError("--scheduler", "needs dask distributed: pip install 'dask[distributed]'") from None
    client = _dask_client(distributed, address)
    try:
        n = max(1, sum(client.nthreads().values()))
        it = iter(tasks)
        first = [client.submit(run_clip, t, cfg, out, resume, pure=False) for _, t in zip(range(2 * n), it)]
        ac = distributed.as_completed(first)
        for fut in ac:
            res = fut.result()
            fut.release()
            nxt = next(it, None)
            if nxt is not None:
                ac.add(client.submit(run_clip, nxt, cfg, out, resume, pure=False))
            sink(res)
    finally:
        client.close()


# ------------------------------------------------------------------- progress
class PlainProgress:
    """One log line per clip: ``[3/10] 02_05 ok 1854 frames 2.1 s``, ``[4/10] 02_01
    review 343 frames 0.4 s: contact lhand met on ...``, ``[5/10] 02_09 failed: ...``."""

    def __init__(self, total: int, stream=None):
        self.total, self.n, self.stream = total, 0, stream or sys.stderr

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False

    def update(self, s: dict) -> None:
        self.n += 1
        secs = s.get("timings", {}).get("total", 0.0)
        if s["status"] in verdicts.PROCESSED:
            tail = f"{s['status']} {s['frames']} frames {secs:.1f} s" + (" (already done)" if s.get("resumed") else "")
            if s["status"] == verdicts.REVIEW:
                tail += f": {s.get('reason', '')}"
        else:
            tail = f"failed: {s['reason']}"
        print(f"[{self.n}/{self.total}] {s['clip']} {tail}", file=self.stream, flush=True)

    def note(self, line: str) -> None:
        """A line about a clip already counted (it failed later: its plots were not written)."""
        print(line, file=self.stream, flush=True)


class NoProgress(PlainProgress):
    """Reports nothing: for library use and benchmarks (``run_job(..., progress=NoProgress)``)."""

    def update(self, s: dict) -> None:
        self.n += 1

    def note(self, line: str) -> None:
        return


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
        if s["status"] != verdicts.OK:
            status = s["status"] if s["status"] in verdicts.STATUSES else verdicts.FAILED
            self.bar.console.print(f"{s['clip']} {status}: {s.get('reason', '')}", markup=False, highlight=False)
        self.bar.update(self.task, advance=1, description=s["clip"], fps=f"{rate:,.0f} frames/s")

    def note(self, line: str) -> None:
        self.bar.console.print(line, markup=False, highlight=False)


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
        if scheduler:
            _run_dask(tasks, job.config, str(out), resume, scheduler, sink)
        else:
            _run_local(tasks, job.config, str(out), resume, min(workers, max(1, len(tasks))), sink)
    results = sink.results
    results.sort(key=lambda s: s["clip"])
    seconds = time.perf_counter() - t0
    errors = []
    try:
        write_summary(out, job, results, seconds, workers=None if scheduler else workers, scheduler=scheduler)
    except OSError as e:  # a full disk: say so in one line (exit 1); no stale summary or page is left
        errors.append(f"summary.json not written: {_one_line(e)}")
        for name in ("summary.json", report_html.INDEX_NAME):
            (out / name).unlink(missing_ok=True)
    else:
        try:
            report_html.write_index(out)
        except OSError as e:
            errors.append(f"{report_html.INDEX_NAME} not written: {_one_line(e)}")
            (out / report_html.INDEX_NAME).unlink(missing_ok=True)
    return JobResult(str(out), tuple(results), seconds, tuple(errors))


def _size(path: str) -> int:
    try:
        return os.path.getsize(path)
    except OSError:
        return 0


def write_summary(out: Path, job: Job, results: Iterable[dict], seconds: float, workers=None, scheduler=None):
    results = list(results)
    n = verdicts.counts(results)
    write_json(inside(out, Path(out) / "summary.json"), {
        "pipeline": job.config.path,
        "clips": results,
        "counts": {"clips": len(results), "ok": n[verdicts.OK], "review": n[verdicts.REVIEW],
                   "failed": n[verdicts.FAILED],
                   "resumed": sum(1 for r in results if r.get("resumed")),
                   "frames": sum(r.get("frames", 0) for r in results)},
        "seconds": round(seconds, 6), "workers": workers, "scheduler": scheduler,
    })


__all__ = ["Job", "JobResult", "ClipTask", "MARKER", "discover_clips", "prepare", "run_clip", "run_job",
           "NoProgress", "PlainProgress", "RichProgress", "make_progress"]
