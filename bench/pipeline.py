"""Batch-runner benchmark: the whole CMU folder through a reach pipeline, 1 vs 2 workers.

The pipeline (written to a temp folder): the left hand held where it is on frame 100
for frames 100-160 (``pin``, chain lclavicle -> lhand) plus foot-plant cleanup on
both feet; render off. Each run starts from an empty output folder (no resume), and
the time includes starting the worker processes. Prints clips/s and frames/s for 1
and 2 local workers and their ratio (goal: 2 workers >= 1.8x one), plus a check that
both runs wrote the same bytes.

    python bench/pipeline.py [--clips ../shared/data/cmu] [--workers 1,2]
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # one core per worker: the workers are the parallelism
os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse
import tempfile
import time
from pathlib import Path

from retarget.pipeline import prepare, run_job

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


class Quiet:
    def __init__(self, total):
        pass

    def __enter__(self):
        return self

    def __exit__(self, *a):
        return False

    def update(self, s):
        pass


def amc_bytes(out: Path) -> dict:
    return {p.name: p.read_bytes() for p in sorted(out.glob("*/*.amc"))}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--clips", type=Path, default=ROOT.parent / "shared" / "data" / "cmu")
    ap.add_argument("--workers", default="1,2", help="worker counts to time, e.g. 1,2")
    args = ap.parse_args()
    counts = [int(w) for w in args.workers.split(",")]
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        job_file = tmp / "reach.toml"
        job_file.write_text(PIPELINE.format(clips=args.clips.resolve()))
        job = prepare(job_file)
        print(f"{len(job.tasks)} clips from {args.clips} (os.cpu_count() = {os.cpu_count()})")
        rates, outs = {}, {}
        for w in counts:
            out = tmp / f"out{w}"
            t0 = time.perf_counter()
            res = run_job(job, out, workers=w, resume=False, progress=Quiet)
            dt = time.perf_counter() - t0
            frames = sum(c["frames"] for c in res.clips)
            ok = sum(c["status"] == "ok" for c in res.clips)
            rates[w] = frames / dt
            outs[w] = amc_bytes(out)
            print(f"workers={w}: {dt:6.2f} s  {len(res.clips) / dt:5.2f} clips/s  {frames / dt:8.0f} frames/s  "
                  f"({ok}/{len(res.clips)} ok, {frames} frames)")
        base = counts[0]
        for w in counts[1:]:
            print(f"speed-up {w} workers / {base}: {rates[w] / rates[base]:.2f}x (goal for 2: >= 1.8x)")
            print(f"same AMC bytes as {base} worker(s): {outs[w] == outs[base]}")


if __name__ == "__main__":
    main()
