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

    python bench/pipeline.py [--clips ../shared/data/cmu] [--pipelines reach,pin] [--workers 1,2]
                             [--repeat 1] [--runs 5] [--ceiling]

``--ceiling`` also prints what the machine itself gives the job in parallel: two
processes, started and warmed up beforehand, each running the whole job on 1 worker,
timed alone and both at once. Their throughput ratio is the most two workers could
reach here (this shared machine gives about 1.9x, not 2x).

``--repeat N`` times a folder holding every clip N times (symlinks under other names)
instead: a longer job shows the steady-state scaling. ``workers=2`` is this process
plus one spawned one.
"""

from __future__ import annotations

import os

THREAD_VARS = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "IGL_NUM_THREADS")  # set before numpy loads
for _var in THREAD_VARS:
    os.environ.setdefault(_var, "1")  # one core per worker: the workers are the parallelism

import argparse
import compileall
import multiprocessing
import shutil
import statistics
import tempfile
import time
from pathlib import Path

from retarget.pipeline import prepare, run_job
from retarget.pipeline.runner import NoProgress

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


def amc_bytes(out: Path) -> dict:
    return {p.name: p.read_bytes() for p in sorted(out.glob("*/*.amc"))}


def main() -> None:
    # Byte-compile the package as pip does when it installs a wheel. This machine sets
    # PYTHONDONTWRITEBYTECODE=1, so without this every spawned worker would compile
    # retarget's modules again at start (~50 ms each), a cost a normal install lacks.
    compileall.compile_dir(ROOT / "retarget", quiet=1)
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--clips", type=Path, default=ROOT.parent / "shared" / "data" / "cmu")
    ap.add_argument("--pipelines", default="reach,pin", help="which to time: reach, pin or both")
    ap.add_argument("--workers", default="1,2", help="worker counts to time, e.g. 1,2")
    ap.add_argument("--repeat", default="1", help="folder copies to time, e.g. 1,4 (1 = the folder as it is)")
    ap.add_argument("--runs", type=int, default=5, help="timed runs per worker count")
    ap.add_argument("--ceiling", action="store_true",
                    help="also time two independent 1-worker jobs at once (the machine's own ceiling)")
    args = ap.parse_args()
    counts = [int(w) for w in args.workers.split(",")]
    print(f"os.cpu_count() = {os.cpu_count()}; native threads per process: "
          + ", ".join(f"{k}={os.environ[k]}" for k in THREAD_VARS))
    for name in args.pipelines.split(","):
        if name not in ("reach", "pin"):
            ap.error(f"--pipelines: unknown {name!r}; choices: reach, pin")
        for n in [int(r) for r in args.repeat.split(",")]:
            with tempfile.TemporaryDirectory() as tmp:
                time_folder(Path(tmp), name, args.clips.resolve(), n, counts, max(1, args.runs), args.ceiling)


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
    frames = sum(c["frames"] for c in res[counts[0]].clips)
    for w in counts:
        ok = sum(c["status"] == "ok" for c in res[w].clips)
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


if __name__ == "__main__":
    main()
