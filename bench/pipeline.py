"""Batch-runner benchmark: the whole CMU folder through a reach pipeline, 1 vs 2 workers.

Two pipelines, render off (``--pipelines``, default both):

- ``reach``: the shipped reach-and-avoid job, ``pipelines/reach_avoid.toml``, run on
  the CMU folder as ``retarget run pipelines/reach_avoid.toml --clips FOLDER`` does: the
  left hand sent to a point on frames 100-160 with the arm kept clear of a ball and a
  table (mesh obstacles: distance queries on every frame in the solve and the check).
- ``pin``: a light job written here: the left hand held where it is on frame 100 for
  frames 100-160 plus foot-plant cleanup, no obstacles. Each clip takes a few tenths of
  a second, so the spawned worker's start (~0.2 s before its first clip) and this
  process's plot drawing weigh on the ratio.

Each run starts from an empty output folder (no resume), and the time includes
starting the worker processes. Prints clips/s and frames/s for 1 and 2 local workers
and their ratio (goal: 2 workers >= 1.8x one), plus a check that both runs wrote the
same bytes. Each worker count is timed ``--runs`` times, the counts taking turns, and
the best and the median are printed (this machine is shared: the best is the least
disturbed run); the ratios compare best with best and median with median.

One core per worker: the native thread pools (BLAS, OpenMP, libigl's, which by default
runs a mesh query on every core) get one thread, here as the batch runner gives each of
its processes ``cores // workers``. A 1-worker ``retarget run`` leaves libigl all the
cores; ``IGL_NUM_THREADS=0 python bench/pipeline.py`` times that (0 = libigl's own
default; the 2-worker runs then also use two libigl threads per process).

    python bench/pipeline.py [--source ../shared/data/cmu] [--pipelines reach,pin] [--workers 1,2]
                             [--repeat 1] [--runs 5] [--ceiling]

``--ceiling`` also prints what the machine itself gives the job in parallel: two
processes, started and warmed up beforehand, each running the whole job on 1 worker,
timed alone and both at once. Their throughput ratio is the most two workers could
reach here (this shared machine gives about 1.9x, not 2x).

``--repeat N`` times a folder holding every clip N times (symlinks under other names)
instead: a longer job shows the steady-state scaling. ``workers=2`` is this process
plus one spawned one.

``--library`` times a library-scale job instead, whole processes as a user runs them:

    python bench/pipeline.py --library [--clips 105] [--workers 1,2] [--runs 1] [--dask]

A temp folder of ``--clips`` clips (default 105) is made by copying the source clips
(and their ASF files) under new subject numbers (``01_01.amc`` -> ``101_01.amc``,
``101.asf``, ...). ``python -m retarget.cli.main run pipelines/foot_skate.toml --clips
FOLDER --workers W --no-resume`` runs on it as a subprocess (the feet-only job, render
off), timed by wall clock from process start to exit. It prints frames/s per worker
count, where the time goes (the clips' stage timings from ``summary.json``: solve +
check against the wall time times the workers) and the extrapolated time for 4 million
frames at the 2-worker rate. ``--dask`` then starts a real ``dask scheduler`` and
``dask worker`` (``--nworkers 2 --nthreads 1``, separate processes on 127.0.0.1, free
ports, no dashboard), runs the same folder with ``--scheduler``, checks its outputs
against the local 2-worker run (see :func:`outputs_of`), prints its throughput against
local 2 workers and the clips' stage times summed (as for local runs: a clip slower on a
worker shows there, time between clips does not) and shuts the cluster down. It does so
twice: with Dask's defaults, and with the workers' sampling profiler off
(``DASK_DISTRIBUTED__WORKER__PROFILE__ENABLED=False``; it samples every thread's stack
every 10 ms). ``--clips 10`` is a smoke run of a few tens of seconds.
"""

from __future__ import annotations

import os

THREAD_VARS = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "IGL_NUM_THREADS")  # set before numpy loads
for _var in THREAD_VARS:
    os.environ.setdefault(_var, "1")  # one core per worker: the workers are the parallelism

import argparse
import compileall
import json
import multiprocessing
import shutil
import signal
import socket
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from retarget.pipeline import prepare, run_job
from retarget.pipeline.progress import NoProgress

ROOT = Path(__file__).resolve().parents[1]
PIN = """
[input]
clips = "{clips}"
[solver]
method = "dls"
[[contacts]]
name = "lhand"
effector = "lhand"
start = "lclavicle"
frames = [100, 160]
pin = true
[feet]
enabled = true
[render]
enabled = false
"""
REACH = ROOT / "pipelines" / "reach_avoid.toml"  # no [render] table: render off
FEET = ROOT / "pipelines" / "foot_skate.toml"  # feet only, no [render] table: render off
LIBRARY_FRAMES = 4_000_000  # a mocap library (the CMU database: ~2,500 clips, several million frames)


def amc_bytes(out: Path) -> dict:
    return {p.name: p.read_bytes() for p in sorted(out.glob("*/*.amc"))}


def main() -> None:
    # Byte-compile the package as pip does when it installs a wheel. This machine sets
    # PYTHONDONTWRITEBYTECODE=1, so without this every spawned worker would compile
    # retarget's modules again at start (~50 ms each), a cost a normal install lacks.
    compileall.compile_dir(ROOT / "retarget", quiet=1)
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--source", type=Path, default=ROOT.parent / "shared" / "data" / "cmu",
                    help="the clips (a folder of .amc with their .asf)")
    ap.add_argument("--library", action="store_true",
                    help="time the library-scale case: --clips copies of the source clips, feet-only job, "
                         "whole `retarget run` processes")
    ap.add_argument("--clips", type=int, default=105, help="--library: clips in the library folder (>= 100 at scale)")
    ap.add_argument("--dask", action="store_true",
                    help="--library: also run on a real dask scheduler + dask worker on 127.0.0.1")
    ap.add_argument("--pipelines", default="reach,pin", help="which to time: reach, pin or both")
    ap.add_argument("--workers", default="1,2", help="worker counts to time, e.g. 1,2")
    ap.add_argument("--repeat", default="1", help="folder copies to time, e.g. 1,4 (1 = the folder as it is)")
    ap.add_argument("--runs", type=int, default=None,
                    help="timed runs per worker count (default 5; --library: 1)")
    ap.add_argument("--ceiling", action="store_true",
                    help="also time two independent 1-worker jobs at once (the machine's own ceiling)")
    args = ap.parse_args()
    counts = [int(w) for w in args.workers.split(",")]
    print(f"os.cpu_count() = {os.cpu_count()}; native threads per process: "
          + ", ".join(f"{k}={os.environ[k]}" for k in THREAD_VARS))
    if args.library:
        if args.clips < 1:
            ap.error("--clips: needs at least 1 clip")
        library(args.source.resolve(), args.clips, counts, max(1, args.runs or 1), args.dask)
        return
    if args.dask:
        ap.error("--dask: only with --library")
    args.runs = 5 if args.runs is None else args.runs
    for name in args.pipelines.split(","):
        if name not in ("reach", "pin"):
            ap.error(f"--pipelines: unknown {name!r}; choices: reach, pin")
        for n in [int(r) for r in args.repeat.split(",")]:
            with tempfile.TemporaryDirectory() as tmp:
                time_folder(Path(tmp), name, args.source.resolve(), n, counts, max(1, args.runs), args.ceiling)


def time_folder(tmp: Path, name: str, clips: Path, repeat: int, counts, runs: int, ceiling: bool) -> None:
    if repeat > 1:
        folder = tmp / "clips"
        folder.mkdir()
        for asf in clips.glob("*.asf"):
            for k in range(repeat):
                (folder / f"{int(asf.stem) + 100 * k:02d}.asf").symlink_to(asf)
        for amc in clips.glob("*.amc"):
            subject, trial = amc.stem.split("_")
            for k in range(repeat):
                (folder / f"{int(subject) + 100 * k:02d}_{trial}.amc").symlink_to(amc)
        clips = folder
    job_args = (REACH, clips) if name == "reach" else (tmp / "pin.toml", None)
    if name == "pin":
        job_args[0].write_text(PIN.format(clips=clips))
    job = prepare(*job_args)
    assert not job.config.render.enabled
    what = "the folder as it is" if repeat == 1 else f"every clip {repeat} times"
    print(f"\n{name}: {len(job.tasks)} clips ({what}) from {clips}")
    times = {w: [] for w in counts}
    outs, res = {}, {}
    for run in range(runs):
        for w in counts:
            out = tmp / f"out{w}_{run}"
            t0 = time.perf_counter()
            res[w] = run_job(job, out, workers=w, resume=False, progress=NoProgress)
            times[w].append(time.perf_counter() - t0)
            outs[w] = amc_bytes(out)
            shutil.rmtree(out)
    frames = sum(c.frames for c in res[counts[0]].clips)
    for w in counts:
        ok = sum(c.status == "ok" for c in res[w].clips)
        best, median = min(times[w]), statistics.median(times[w])
        print(f"workers={w}: best {best:5.2f} s  {len(res[w].clips) / best:5.2f} clips/s  {frames / best:7.0f} frames/s"
              f"   median {median:5.2f} s  {frames / median:7.0f} frames/s  ({ok}/{len(res[w].clips)} ok, "
              f"{frames} frames, {runs} runs)")
    base = counts[0]
    for w in counts[1:]:
        print(f"speed-up {w} workers / {base}: best {min(times[base]) / min(times[w]):.2f}x, "
              f"median {statistics.median(times[base]) / statistics.median(times[w]):.2f}x (goal for 2: >= 1.8x)")
        print(f"same AMC bytes as {base} worker(s): {outs[w] == outs[base]}")
    if ceiling:
        alone, both = machine_ceiling(job_args, tmp, runs)
        print(f"machine ceiling: one 1-worker job alone best {min(alone):5.2f} s, two independent ones at once "
              f"best {min(both):5.2f} s: x{2 * min(alone) / min(both):.2f} best, "
              f"x{2 * statistics.median(alone) / statistics.median(both):.2f} median")


def _ceiling_process(job_args, tmp: Path, orders, done) -> None:
    job = prepare(*job_args)
    while (i := orders.get()) is not None:
        out = tmp / f"ceiling{os.getpid()}_{i}"
        t0 = time.perf_counter()
        run_job(job, out, workers=1, resume=False, progress=NoProgress)
        done.put(time.perf_counter() - t0)
        shutil.rmtree(out)


def machine_ceiling(job_args, tmp: Path, runs: int):
    """What the machine gives this job with perfect parallelism: two processes, started
    and warmed up beforehand, each running the whole job on 1 worker, timed alone and
    both at once (no start cost, nothing shared). Returns the (alone, both) times."""
    ctx = multiprocessing.get_context("spawn")
    orders, done = [ctx.Queue(), ctx.Queue()], ctx.Queue()
    procs = [ctx.Process(target=_ceiling_process, args=(job_args, tmp, q, done)) for q in orders]
    for p in procs:
        p.start()
    for q in orders:  # warm-up, one at a time
        q.put(0)
        done.get()
    alone, both = [], []
    for i in range(1, runs + 1):
        t0 = time.perf_counter()
        orders[0].put(i)
        done.get()
        alone.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        for q in orders:
            q.put(runs + i)
        done.get(), done.get()
        both.append(time.perf_counter() - t0)
    for q in orders:
        q.put(None)
    for p in procs:
        p.join()
    return alone, both


# ------------------------------------------------------------------- library scale
def make_library(source: Path, folder: Path, n: int) -> int:
    """Copy the source clips into ``folder`` until it holds ``n`` (clip ``i`` is source
    clip ``i % len`` in copy ``i // len``; copy ``k`` adds ``100 k`` to the subject
    number, its ASF copied along). Returns the frames the library holds."""
    amcs = sorted(source.glob("*.amc"))
    if not amcs:
        raise SystemExit(f"error: --source: no .amc files in {source}")
    folder.mkdir()
    frames = 0
    for i in range(n):
        amc, k = amcs[i % len(amcs)], i // len(amcs)
        subject, trial = amc.stem.split("_", 1)
        new = f"{int(subject) + 100 * (k + 1):02d}"  # 101_01: never a source name
        shutil.copyfile(amc, folder / f"{new}_{trial}.amc")
        if not (folder / f"{new}.asf").exists():
            shutil.copyfile(source / f"{subject}.asf", folder / f"{new}.asf")
        frames += _frames_in(amc)
    return frames


_frame_counts: dict = {}


def _frames_in(amc: Path) -> int:
    """Frames of an AMC clip: lines that are a bare integer (the frame numbers)."""
    if amc not in _frame_counts:
        with amc.open("rb") as f:
            _frame_counts[amc] = sum(1 for line in f if line.strip().isdigit())
    return _frame_counts[amc]


def run_process(folder: Path, out: Path, *where: str) -> float:
    """One ``retarget run`` of the feet job on ``folder`` as a subprocess; its wall time [s]."""
    cmd = [sys.executable, "-m", "retarget.cli.main", "run", str(FEET), "--clips", str(folder),
           "--out", str(out), "--no-resume", *where]
    t0 = time.perf_counter()
    done = subprocess.run(cmd, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if done.returncode not in (0, 1):  # 1: some clip failed, still a finished job
        raise SystemExit(f"error: {' '.join(cmd)} exited {done.returncode}:\n{done.stderr[-2000:]}")
    return wall


def solve_check(stages: dict) -> float:
    """[s] the summed solve + check of :func:`stage_seconds`."""
    return stages.get("solve", 0.0) + stages.get("check", 0.0)


def stage_seconds(out: Path) -> dict:
    """The clips' stage timings summed over the job [s] (``summary.json`` ``clips[].timings``:
    load, targets, solve, check, render, total; write = total - the others)."""
    clips = json.loads((out / "summary.json").read_text())["clips"]
    sums: dict = {}
    for c in clips:
        t = c.get("timings", {})
        for k, v in t.items():
            sums[k] = sums.get(k, 0.0) + v
        sums["write"] = sums.get("write", 0.0) + t.get("total", 0.0) - sum(
            v for k, v in t.items() if k != "total")
    return sums


# Fields that legitimately differ between two runs of the same job: how long things
# took and which process did them (and, in summary.json, how the job was run).
VOLATILE = {"seconds", "timings", "worker", "worker_deaths", "workers", "scheduler"}


def _without(o, keys):
    if isinstance(o, dict):
        return {k: _without(v, keys) for k, v in o.items() if k not in keys}
    if isinstance(o, list):
        return [_without(v, keys) for v in o]
    return o


def outputs_of(out: Path) -> dict:
    """What a run wrote, to compare two runs: every ``<clip>/<clip>.amc``, ``pipeline.toml``
    and plot as bytes; ``report.json`` and ``summary.json`` parsed, without
    :data:`VOLATILE` (report ``summary.seconds``; summary ``seconds``, ``workers``,
    ``scheduler`` and each clip's ``timings`` and ``worker``). ``index.html`` and the
    ``.done.json`` markers are left out: they show the same timings."""
    got = {}
    for p in sorted(out.glob("*/*")) + sorted(out.glob("*/plots/*")):
        rel = str(p.relative_to(out))
        if p.name == "report.json":
            got[rel] = _without(json.loads(p.read_text()), VOLATILE)
        elif p.is_file() and p.name != ".done.json":
            got[rel] = p.read_bytes()
    got["summary.json"] = _without(json.loads((out / "summary.json").read_text()), VOLATILE)
    return got


def library(source: Path, n: int, counts, runs: int, dask: bool) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        folder = tmp / "library"
        frames = make_library(source, folder, n)
        print(f"\nlibrary: {n} clips, {frames} frames (copies of {source}), {FEET.name} (feet only, render off), "
              f"whole `retarget run` processes, {runs} run(s) per count")
        walls: dict = {w: [] for w in counts}
        stages: dict = {}
        for _ in range(runs):
            for w in counts:
                out = tmp / f"out{w}"
                shutil.rmtree(out, ignore_errors=True)
                walls[w].append(run_process(folder, out, "--workers", str(w)))
                stages[w] = stage_seconds(out)
        outs = {w: outputs_of(tmp / f"out{w}") for w in counts}
        for w in counts:
            wall, st = min(walls[w]), stages[w]
            work = solve_check(st)
            parts = ", ".join(f"{k} {st.get(k, 0.0):.1f}" for k in ("load", "targets", "solve", "check", "write"))
            print(f"workers={w}: {wall:6.1f} s  {frames / wall:6.0f} frames/s   solve + check {work:.1f} s "
                  f"summed over the clips = {work / (wall * w):.0%} of {w} x wall; wall x {w} / (solve + check) "
                  f"= {wall * w / work:.1f}  (goal <= 2)\n           clip stages summed [s]: {parts}")
        base = counts[0]
        for w in counts[1:]:
            print(f"speed-up {w} workers / {base}: {min(walls[base]) / min(walls[w]):.2f}x (goal for 2: >= 1.9x); "
                  f"same outputs: {outs[w] == outs[base]}")
        rate = frames / min(walls[counts[-1]])
        print(f"{LIBRARY_FRAMES:,} frames at {counts[-1]} workers' rate: {LIBRARY_FRAMES / rate / 60:.1f} min "
              f"(goal <= 10 min on 2 cores)")
        if dask:
            local = counts[-1]
            for label, env in (("defaults", {}), ("profiler off", {"DASK_DISTRIBUTED__WORKER__PROFILE__ENABLED": "False"})):
                shutil.rmtree(tmp / "outdask", ignore_errors=True)
                wall = run_on_dask(folder, tmp / "outdask", nworkers=local, env=env)
                same = outputs_of(tmp / "outdask") == outs[local]
                st = stage_seconds(tmp / "outdask")
                print(f"dask, {label} (scheduler + {local} worker processes x 1 thread): {wall:6.1f} s  "
                      f"{frames / wall:6.0f} frames/s = {min(walls[local]) / wall:.2f}x local {local} workers "
                      f"(goal >= 0.9x); clips' solve + check summed {solve_check(st):.1f} s "
                      f"(local {solve_check(stages[local]):.1f} s); "
                      f"same outputs as local: {same}")


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _start(cmd: list, log: Path, env: dict) -> subprocess.Popen:
    # a session of its own: its children (the nanny's worker processes) end with it
    return subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=log.open("wb"), env=env, start_new_session=True)


def _stop(proc: subprocess.Popen, name: str, log: Path) -> None:
    """SIGTERM (a clean close: the nanny stops its workers), SIGKILL after 30 s."""
    if proc.poll() is None:
        os.killpg(proc.pid, signal.SIGTERM)
        try:
            proc.wait(30)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
            print(f"warning: {name} did not stop within 30 s of SIGTERM: killed (log {log})")
    for _ in range(100):  # the nanny's worker processes may take a moment more to exit
        try:
            os.killpg(proc.pid, 0)
        except ProcessLookupError:
            return
        time.sleep(0.1)
    os.killpg(proc.pid, signal.SIGKILL)  # a child left behind
    print(f"warning: {name} left a process behind 10 s after it exited: killed")


def run_on_dask(folder: Path, out: Path, nworkers: int, env: dict | None = None) -> float:
    """Start ``dask scheduler`` and ``dask worker --nworkers N --nthreads 1`` on 127.0.0.1
    (free ports, no dashboard), wait for the N workers, time ``retarget run --scheduler``
    on ``folder`` and shut both down. Returns the run's wall time [s].

    env : variables added to the cluster processes' environment (Dask configuration)"""
    import distributed

    port = _free_port()
    address = f"tcp://127.0.0.1:{port}"
    env = {**os.environ, "IGL_NUM_THREADS": "1", **(env or {})}  # one clip per thread (docs/pipeline.md)
    # the `dask` command of this interpreter's installation (the one users start clusters with)
    beside = Path(sys.executable).with_name("dask")
    dask = str(beside) if beside.is_file() else shutil.which("dask")
    if dask is None:
        raise SystemExit("error: --dask: no `dask` command (pip install 'dask[distributed]')")
    logs = out.parent / "dask-scheduler.log", out.parent / "dask-worker.log"
    scheduler = _start([dask, "scheduler", "--host", "127.0.0.1", "--port", str(port), "--no-dashboard"],
                       logs[0], env)
    worker = None
    try:
        worker = _start([dask, "worker", address, "--host", "127.0.0.1",
                         "--nworkers", str(nworkers), "--nthreads", "1", "--no-dashboard"], logs[1], env)
        with distributed.Client(address, timeout="30s") as client:
            client.wait_for_workers(nworkers, timeout=60)
        return run_process(folder, out, "--scheduler", address)
    finally:
        if worker is not None:
            _stop(worker, "dask worker", logs[1])
        _stop(scheduler, "dask scheduler", logs[0])


if __name__ == "__main__":
    main()
