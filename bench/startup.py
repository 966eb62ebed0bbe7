"""Start-up bench: how long ``retarget run`` takes from process start to its first clip.

    python bench/startup.py [--runs 7] [--workers 1,2] [--clip data/clips/90_01.amc] [--modules] [--app]

Each measurement starts a fresh interpreter (this one's, ``sys.executable``, not a
pyenv shim) and times, from just before the process is started, with the system-wide
monotonic clock:

- ``python -c pass``: the interpreter alone (the floor);
- ``retarget --help`` (``python -m retarget.cli.main --help``), to its exit;
- ``retarget run JOB --workers N``, to the moment the runner calls ``run_clip`` for its
  first clip. The job is a feet-only pipeline on one clip (render off, no resume, into
  a temporary folder). A small import hook in the child wraps ``run_clip`` when
  ``retarget.pipeline.runner`` loads (it imports nothing itself), writes the clock at
  the first call to a file and the run goes on to its end.

``--app`` also times ``run`` started through the typer app (``retarget.cli.app``), the
way every ``retarget run`` started before ``retarget.cli.direct``: typer and pydantic
build the command first. Prints the best and the median of ``--runs`` runs per case
(wall, and the CPU time the process used, steadier on a busy machine) and the ratio of
the best to ``python -c pass``'s best; ``--modules`` also lists which heavy libraries were loaded
when the first clip started. Goal: the first clip within 0.3 s of process start.
"""

from __future__ import annotations

import argparse
import compileall
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
GOAL_S = 0.3
HEAVY = ("numpy", "scipy", "matplotlib", "trimesh", "pyrender", "OpenGL", "dask", "distributed", "rich",
         "typer", "click", "PIL", "imageio", "igl", "pydantic")

JOB = """
[input]
clips = "{clip}"
[feet]
enabled = true
[render]
enabled = false
"""

# Runs in the child before the CLI: wraps run_clip once the runner module has loaded and
# records the monotonic clock at its first call (CLOCK_MONOTONIC is system-wide on
# Linux, so the parent's clock reads the same time line).
PROBE = r"""
import sys, time
from importlib.machinery import PathFinder
stamp, modules_out = sys.argv[1], sys.argv[2]
heavy, entry = sys.argv[3].split(","), sys.argv[4]
del sys.argv[1:5]
class Hook:
    def find_spec(self, name, path=None, target=None):
        if name != "retarget.pipeline.runner":
            return None
        sys.meta_path.remove(self)
        spec = PathFinder.find_spec(name, path)
        run_module = spec.loader.exec_module
        def exec_module(module):
            run_module(module)
            inner, fired = module.run_clip, []
            def run_clip(*a, **k):
                if not fired:
                    fired.append(True)
                    t, cpu = time.monotonic(), time.process_time()
                    with open(stamp, "w") as f:
                        f.write(f"{t!r} {cpu!r}")
                    with open(modules_out, "w") as f:
                        f.write(",".join(m for m in heavy if m in sys.modules))
                return inner(*a, **k)
            module.run_clip = run_clip
        spec.loader.exec_module = exec_module
        return spec
sys.meta_path.insert(0, Hook())
sys.argv[0] = "retarget"
if entry == "app":  # the typer app, as every `retarget run` went before cli/direct.py
    from retarget.cli.app import app as main
else:
    from retarget.cli.main import main
main()
"""


def wall(cmd: list[str]) -> tuple[float, float]:
    """Seconds from just before ``cmd`` starts to its exit (its output discarded), wall
    and CPU (user + system of the process)."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t = time.monotonic()
    subprocess.run(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, check=True)
    t = time.monotonic() - t
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    return t, (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)


def to_first_clip(job: Path, workers: int, tmp: Path, entry: str = "main") -> tuple[float, float, str]:
    """Seconds from process start to the first ``run_clip`` call (wall, and the CPU
    time the process had used by then), and the heavy modules loaded by then."""
    stamp, modules = tmp / "stamp", tmp / "modules"
    stamp.unlink(missing_ok=True)
    cmd = [sys.executable, "-c", PROBE, str(stamp), str(modules), ",".join(HEAVY), entry,
           "run", str(job), "--out", str(tmp / "out"), "--no-resume", "--workers", str(workers)]
    t = time.monotonic()
    done = subprocess.run(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    if done.returncode != 0 or not stamp.is_file():
        raise SystemExit(f"retarget run failed (exit {done.returncode}):\n{done.stderr}")
    at, cpu = (float(v) for v in stamp.read_text().split())
    return at - t, cpu, modules.read_text()


def line(label: str, times: list[tuple[float, float]], floor: tuple[float, float]) -> str:
    walls, cpus = [w for w, _ in times], [c for _, c in times]
    return (f"{label:<40} wall best {min(walls) * 1000:5.0f} ms median {statistics.median(walls) * 1000:5.0f} ms "
            f"({min(walls) / floor[0]:4.1f}x pass) | CPU best {min(cpus) * 1000:5.0f} ms "
            f"({min(cpus) / floor[1]:4.1f}x pass)")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--runs", type=int, default=7)
    ap.add_argument("--workers", default="1,2", help="worker counts to time, e.g. 1,2")
    ap.add_argument("--clip", type=Path, default=ROOT / "data" / "clips" / "90_01.amc")
    ap.add_argument("--modules", action="store_true", help="list the heavy modules loaded at the first clip")
    ap.add_argument("--app", action="store_true",
                    help="also time `run` through the typer app (the path before cli/direct.py), workers 1")
    args = ap.parse_args()
    workers = [int(w) for w in args.workers.split(",") if w]
    # Byte-compile the package as pip does when it installs a wheel: this machine sets
    # PYTHONDONTWRITEBYTECODE=1, and compiling retarget's modules at every start would
    # cost more than the rest of the start-up (a cost a normal install does not have).
    compileall.compile_dir(ROOT / "retarget", quiet=1)
    with tempfile.TemporaryDirectory(prefix="retarget-startup-") as d:
        tmp = Path(d)
        job = tmp / "job.toml"
        job.write_text(JOB.format(clip=args.clip.resolve().as_posix()))
        env_cmds = {"python -c pass": [sys.executable, "-c", "pass"],
                    "retarget --help": [sys.executable, "-m", "retarget.cli.main", "--help"]}
        times: dict[str, list[tuple[float, float]]] = {k: [] for k in env_cmds}
        times.update({f"retarget run, first clip (workers {w})": [] for w in workers})
        if args.app:
            times["run via the typer app (workers 1)"] = []
        loaded = {}
        for _ in range(args.runs):  # the cases take turns, so a busy spell hits them alike
            for label, cmd in env_cmds.items():
                times[label].append(wall(cmd))
            for w in workers:
                t, cpu, loaded[w] = to_first_clip(job, w, tmp)
                times[f"retarget run, first clip (workers {w})"].append((t, cpu))
            if args.app:
                t, cpu, loaded["app"] = to_first_clip(job, 1, tmp, entry="app")
                times["run via the typer app (workers 1)"].append((t, cpu))
    floor = tuple(min(v) for v in zip(*times["python -c pass"]))
    print(f"{args.runs} runs each, {os.cpu_count()} cores, {sys.executable}")
    for label, ts in times.items():
        print(line(label, ts, floor))
    for w in workers:
        best = min(t for t, _ in times[f"retarget run, first clip (workers {w})"])
        print(f"workers {w}: first clip at {best:.3f} s (goal <= {GOAL_S} s: {'met' if best <= GOAL_S else 'NOT met'})")
        if args.modules:
            print(f"  loaded by then: {loaded[w] or 'none of ' + ', '.join(HEAVY)}")
    if args.app and args.modules:
        print(f"through the typer app, loaded by the first clip: {loaded['app']}")


if __name__ == "__main__":
    main()
