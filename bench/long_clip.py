"""Long-clip bench: memory and time of a feet-only job against clip length.

    python bench/long_clip.py [--cmu ../shared/data/cmu] [--clip 02_01] [--frames 15000,60000]
                              [--max-rss-gb 4]

A real CMU walk (default 02_01, 343 frames) is repeated until the clip has the asked
number of frames: each copy's root translation is moved on by the walk's own
displacement (first to last frame, horizontal axes), so the long clip walks on instead
of jumping back; the copy's seam is one ordinary pose change of the captured walk. The
clip is written as an AMC in a temporary folder beside the clip's ASF, with a feet-only
pipeline (``pipelines/foot_skate.toml``'s ``[solver]`` and ``[feet]`` tables, render
off). Each length runs as its own ``retarget run`` child process on one worker, and
the bench prints the child's peak resident memory (``os.wait4``'s rusage) and the
clip's own seconds from its report (load to write, per frame), then the per-frame time
of the longest clip over the shortest's.

``--max-rss-gb`` stops a child whose resident memory passes that bound (polled every
0.2 s; it is then reported as stopped, not timed).

Goals (issue 20): 500,000 frames complete with a peak RSS <= 3 GB; 60,000 frames cost
<= 1.3x the per-frame time of 15,000 frames.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_CMU = ROOT.parent / "shared" / "data" / "cmu"

JOB = """\
# feet only, render off (the [solver] and [feet] of pipelines/foot_skate.toml)
[input]
clips = "{clip}"
fps = 120

[solver]
method = "dls"
epsilon = 0.0003

[feet]
enabled = true
feet = ["ltoes", "rtoes"]
start = ["lfemur", "rfemur"]
height_m = 0.05
speed_mps = 0.30
blend_frames = 5

[render]
enabled = false
"""


def split_amc(text: str) -> tuple[list[str], list[list[str]]]:
    """(header lines, frames) of an AMC text; a frame is its bone lines (without the number line)."""
    header, frames = [], []
    for line in text.splitlines():
        word = line.strip()
        if word.isdigit():
            frames.append([])
        elif frames:
            frames[-1].append(line)
        else:
            header.append(line)
    return header, frames


def long_amc(src: Path, n_frames: int, out: Path) -> None:
    """Write ``out``: ``src``'s frames repeated to ``n_frames``, each copy's root moved on
    horizontally (TX, TZ: the CMU walks' floor plane, Y up) by the walk's displacement."""
    header, frames = split_amc(src.read_text())
    roots = [next(line for line in f if line.split()[0] == "root") for f in frames]
    first, last = (list(map(float, roots[i].split()[1:4])) for i in (0, -1))
    shift = (last[0] - first[0], last[2] - first[2])
    with open(out, "w", newline="\n") as fh:
        fh.write("\n".join(header) + "\n")
        for t in range(n_frames):
            k, i = divmod(t, len(frames))
            fh.write(f"{t + 1}\n")
            for line in frames[i]:
                word = line.split()
                if k and word[0] == "root":
                    v = list(map(float, word[1:]))
                    v[0] += k * shift[0]
                    v[2] += k * shift[1]
                    line = "root " + " ".join(f"{x:.6g}" for x in v)
                fh.write(line.rstrip("\r") + "\n")


def run_child(job: Path, out: Path, max_rss_gb: float) -> dict:
    """Run the job in a child ``retarget run``; its peak RSS [GB] and wall time [s]."""
    code = "import sys; from retarget.cli.main import main; sys.argv[0] = 'retarget'; sys.exit(main())"
    cmd = [sys.executable, "-c", code, "run", str(job), "--out", str(out), "--workers", "1", "--no-resume"]
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    t0 = time.perf_counter()
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    stopped = False
    while True:
        pid, status, usage = os.wait4(proc.pid, os.WNOHANG)
        if pid:
            break
        if _rss_gb(proc.pid) > max_rss_gb:
            os.kill(proc.pid, signal.SIGKILL)  # our own child, by its id
            stopped = True
        time.sleep(0.2)
    wall = time.perf_counter() - t0
    rc = os.waitstatus_to_exitcode(status)
    err = proc.stderr.read().decode(errors="replace").strip().splitlines()
    proc.stderr.close()
    return {"rss_gb": usage.ru_maxrss / 2**20, "wall_s": wall, "rc": rc, "stopped": stopped,
            "stderr": err[-1] if err else ""}


def _rss_gb(pid: int) -> float:
    """Current resident memory of a process [GB] (0 when it is gone)."""
    try:
        with open(f"/proc/{pid}/status") as fh:
            for line in fh:
                if line.startswith("VmRSS:"):
                    return int(line.split()[1]) / 2**20
    except OSError:
        pass
    return 0.0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cmu", type=Path, default=Path(os.environ.get("RETARGET_CMU", DEFAULT_CMU)))
    ap.add_argument("--clip", default="02_01")
    ap.add_argument("--frames", default="15000,60000", help="comma-separated clip lengths [frames]")
    ap.add_argument("--max-rss-gb", type=float, default=4.0)
    args = ap.parse_args(argv)
    sizes = sorted(int(s) for s in args.frames.split(","))
    src = args.cmu / f"{args.clip}.amc"
    asf = args.cmu / f"{args.clip.split('_')[0]}.asf"
    rows = []
    with tempfile.TemporaryDirectory(prefix="long_clip_") as tmp:
        tmp = Path(tmp)
        (tmp / asf.name).write_bytes(asf.read_bytes())
        for n in sizes:
            name = f"{args.clip.split('_')[0]}_{n}"
            amc = tmp / f"{name}.amc"
            long_amc(src, n, amc)
            job = tmp / f"job_{n}.toml"
            job.write_text(JOB.format(clip=amc.name))
            res = run_child(job, tmp / f"out_{n}", args.max_rss_gb)
            report = tmp / f"out_{n}" / name / "report.json"
            seconds = None
            if res["rc"] == 0 and report.exists():
                summary = json.loads(report.read_text())["summary"]
                seconds = summary["seconds"]
                res["status"] = summary["status"]
            res.update(frames=n, seconds=seconds)
            rows.append(res)
            amc.unlink()
            per = f"{seconds / n * 1e6:8.1f} us/frame" if seconds else "        -"
            what = "stopped (RSS bound)" if res["stopped"] else (res.get("status") or f"rc {res['rc']}: {res['stderr']}")
            print(f"{n:>9,} frames  peak RSS {res['rss_gb']:6.2f} GB  clip {seconds or 0:8.1f} s  {per}  "
                  f"wall {res['wall_s']:7.1f} s  {what}", flush=True)
    timed = [r for r in rows if r["seconds"]]
    if len(timed) >= 2:
        a, b = timed[0], timed[-1]
        ratio = (b["seconds"] / b["frames"]) / (a["seconds"] / a["frames"])
        print(f"per-frame time {b['frames']:,} / {a['frames']:,} frames: {ratio:.2f}x")
    return 0 if all(r["rc"] == 0 for r in rows) else 1


if __name__ == "__main__":
    sys.exit(main())
