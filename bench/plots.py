"""Report-plot bench: what the per-clip plots cost next to the clip's solve and check.

    python bench/plots.py [--clip ../shared/data/cmu/01_01.amc] [--frames 2000] [--runs 3] [--obstacle]

The first ``--frames`` frames of a CMU clip (default 01_01, the playground jumps, 2,000
frames) are written to a temporary folder beside its skeleton and run through a
feet-only job (``[feet]`` on, render off; ``--obstacle`` adds a sphere far from the
body, so that the clearance plot is drawn too) on one worker, ``--runs`` times. The
clip's ``solve`` and ``check`` seconds and its whole time come from ``summary.json``.

The plots are then timed apart as the runner draws them, ``report_html.clip_plots`` on
the clip's folder after its plots were removed (reading ``report.json`` and the atomic
writes included): first in a fresh interpreter that has imported what the process that
ran the clip has (``retarget.pipeline.runner``), so what a plot imports on first use
counts, then again in that process (warm). Prints the best of the runs and the
plots' share of solve + check and of the clip's time. Goal: <= 5% of the clip's time.
"""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
GOAL = 0.05
JOB = """
[input]
clips = "{clips}"
[feet]
enabled = true
[render]
enabled = false
"""
OBSTACLE = """
[[obstacles]]
sphere = { center = [0.0, 40.0, 0.0], radius = 0.5 }
threshold = 0.1
"""

# Runs in a fresh interpreter: the plots of one clip folder, cold then warm [s].
TIMER = r"""
import shutil, sys, time
from pathlib import Path
import retarget.pipeline.runner  # loaded in every process that runs clips
from retarget import report_html
clip = Path(sys.argv[1])
t = time.perf_counter()
shutil.rmtree(clip / report_html.PLOTS_DIR, ignore_errors=True)
files = report_html.clip_plots(clip)
cold = time.perf_counter() - t
shutil.rmtree(clip / report_html.PLOTS_DIR)
t = time.perf_counter()
report_html.clip_plots(clip)
warm = time.perf_counter() - t
print(cold, warm, ",".join(p.name for p in files), sum(p.stat().st_size for p in files))
"""


def first_frames(amc: Path, n: int, dest: Path) -> int:
    """Write the header and the first ``n`` frames of ``amc`` to ``dest`` (line endings
    kept); returns the frames written."""
    lines = amc.read_bytes().splitlines(keepends=True)
    out, frames = [], 0
    for line in lines:
        if line.strip().isdigit():
            frames += 1
            if frames > n:
                frames = n
                break
        out.append(line)
    dest.write_bytes(b"".join(out))
    return frames


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--clip", type=Path, default=ROOT.parent / "shared" / "data" / "cmu" / "01_01.amc")
    ap.add_argument("--frames", type=int, default=2000)
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--obstacle", action="store_true", help="add a far sphere: the clearance plot is drawn too")
    args = ap.parse_args()

    from retarget.pipeline import prepare, run_job
    from retarget.pipeline.progress import NoProgress

    subject = args.clip.stem.split("_")[0]
    with tempfile.TemporaryDirectory(prefix="retarget-plots-") as d:
        tmp = Path(d)
        clips = tmp / "clips"
        clips.mkdir()
        shutil.copy(args.clip.parent / f"{subject}.asf", clips / f"{subject}.asf")
        frames = first_frames(args.clip, args.frames, clips / args.clip.name)
        job = tmp / "job.toml"
        job.write_text(JOB.format(clips=clips.as_posix()) + (OBSTACLE if args.obstacle else ""))
        rows = []
        for k in range(args.runs):
            out = tmp / f"out{k}"
            result = run_job(prepare(job), out, workers=1, progress=NoProgress)
            (s,) = result.clips
            if s.status == "failed":
                raise SystemExit(f"the clip failed: {s.reason}")
            clip_dir = out / s.clip
            timer = subprocess.run([sys.executable, "-c", TIMER, str(clip_dir)], capture_output=True, text=True,
                                   check=True)
            cold, warm, names, size = timer.stdout.split()
            t = s.timings
            rows.append({"solve": t["solve"], "check": t["check"], "total": t["total"], "cold": float(cold),
                         "warm": float(warm), "names": names, "bytes": int(size)})
    best = {k: min(r[k] for r in rows) for k in ("solve", "check", "total", "cold", "warm")}
    work = best["solve"] + best["check"]
    print(f"{args.clip.name}: first {frames} frames, feet job{' + far sphere' if args.obstacle else ''}, "
          f"best of {args.runs} runs")
    print(f"  clip: solve {best['solve']:.3f} s, check {best['check']:.3f} s, whole clip {best['total']:.3f} s")
    print(f"  plots ({rows[0]['names']}, {rows[0]['bytes'] / 1024:.0f} KiB): "
          f"fresh process {best['cold'] * 1000:.1f} ms, again {best['warm'] * 1000:.1f} ms")
    for label, base in (("solve + check", work), ("the clip's time", best["total"])):
        share = best["cold"] / base
        print(f"  plots / {label}: {share:.1%} (goal <= {GOAL:.0%}: {'met' if share <= GOAL else 'NOT met'})")
    print(json.dumps({"frames": frames, **best}))


if __name__ == "__main__":
    main()
