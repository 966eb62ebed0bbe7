"""Batch-runner benchmark: the whole CMU folder through a reach pipeline, 1 vs 2 workers.

The pipeline (written to a temp folder): the left hand held where it is on frame 100
for frames 100-160 (``pin``, chain lclavicle -> lhand) plus foot-plant cleanup on
both feet; render off. Each run starts from an empty output folder (no resume), and
the time includes starting the worker processes. Prints clips/s and frames/s for 1
and 2 local workers and their ratio (goal: 2 workers >= 1.8x one), plus a check that
both runs wrote the same bytes. Each worker count is timed ``--runs`` times, the counts
taking turns, and the best and the median are printed (this machine is shared: the
best is the least disturbed run); the ratios compare best with best and median with
median.

    python bench/pipeline.py [--clips ../shared/data/cmu] [--workers 1,2] [--repeat 1,4] [--runs 5]

``--repeat N`` also times a folder holding every clip N times (symlinks under other
names): on a job of a few seconds the fixed cost of starting the spawned worker and
its imports (~0.2 s, before its first clip) weighs on the ratio, and a bigger job
shows the steady-state scaling. ``workers=2`` is this process plus one spawned one.
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # one core per worker: the workers are the parallelism
os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse
import compileall
import shutil
import statistics
import tempfile
import time
from pathlib import Path

from retarget.pipeline import prepare, run_job
from retarget.pipeline.runner import NoProgress

ROOT = Path(__file__).resolve().parents[1]
PIPELINE = """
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


def amc_bytes(out: Path) -> dict:
    return {p.name: p.read_bytes() for p in sorted(out.glob("*/*.amc"))}


def main() -> None:
    # Byte-compile the package as pip does when it installs a wheel. This machine sets
    # PYTHONDONTWRITEBYTECODE=1, so without this every spawned worker would compile
    # retarget's modules again at start (~50 ms each), a cost a normal install lacks.
    compileall.compile_dir(ROOT / "retarget", quiet=1)
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--clips", type=Path, default=ROOT.parent / "shared" / "data" / "cmu")
    ap.add_argument("--workers", default="1,2", help="worker counts to time, e.g. 1,2")
    ap.add_argument("--repeat", default="1,4", help="folder copies to time, e.g. 1,4 (1 = the folder as it is)")
    ap.add_argument("--runs", type=int, default=5, help="timed runs per worker count")
    args = ap.parse_args()
    counts = [int(w) for w in args.workers.split(",")]
    for n in [int(r) for r in args.repeat.split(",")]:
        with tempfile.TemporaryDirectory() as tmp:
            time_folder(Path(tmp), args.clips.resolve(), n, counts, max(1, args.runs))


def time_folder(tmp: Path, clips: Path, repeat: int, counts, runs: int) -> None:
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
    job_file = tmp / "reach.toml"
    job_file.write_text(PIPELINE.format(clips=clips))
    job = prepare(job_file)
    what = "the folder as it is" if repeat == 1 else f"every clip {repeat} times"
    print(f"{len(job.tasks)} clips ({what}) from {clips} (os.cpu_count() = {os.cpu_count()})")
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


if __name__ == "__main__":
    main()
