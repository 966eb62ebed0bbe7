"""Foot-plant bench: ankle and toe travel over every plant of real walks, by an independent FK.

    python bench/feet.py [--cmu ../shared/data/cmu] [--clips 02_01,03_01] [--cases same,legs]

For each CMU clip (default the walks 02_01 and 03_01; ``--clips 02_01,03_01,01_01`` adds
the jumps) and each case,

- ``same``: the clip on its own skeleton,
- ``legs``: the clip moved onto its skeleton with femur and tibia 20% longer (an ASF
  written here from the clip's own; the job's ``[retarget]`` path, i.e.
  ``transfer.retarget_clip``),

the shipped feet-only job (``pipelines/foot_skate.toml``: its ``[solver]``,
``[stability]`` and ``[feet]`` tables) runs through ``retarget.pipeline`` on one
worker. The written AMC is read back and put through ``retarget.kinematics.
forward_kinematics`` here, and over every plant the report lists (pinned or restored;
left-alone stretches are counted apart) the horizontal path of the ankle (end of
``ltibia``/``rtibia``) and of the toe tip (end of ``ltoes``/``rtoes``) is measured:
median and worst, in mm. The lowest foot point (ankle, ball = end of ``lfoot``/``rfoot``,
and toe of both feet) over every frame is compared with the report's ground (a point
counts as below it when lower by more than 0.1 mm: a pin on the ground is met to within
the solver's epsilon).

The naive-copy baseline gets the same figures over the same plants: the input motion
unchanged (``same``) or the plain transfer without cleanup (``legs``).

Goal: <= 5 mm median and <= 15 mm worst travel, nothing below the ground.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
import tomllib
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from retarget.acclaim import read_amc, read_asf, write_asf  # noqa: E402
from retarget.kinematics import forward_kinematics  # noqa: E402
from retarget.pipeline import prepare, run_job  # noqa: E402
from retarget.pipeline.outputs import dumps_toml  # noqa: E402
from retarget.pipeline.progress import NoProgress  # noqa: E402
from retarget.transfer import retarget_clip  # noqa: E402

LEG_BONES = ("lfemur", "rfemur", "ltibia", "rtibia")
FOOT_BONES = ("ltibia", "lfoot", "ltoes", "rtibia", "rfoot", "rtoes")
GOAL_MEDIAN_MM, GOAL_WORST_MM = 5.0, 15.0
BELOW_TOLERANCE_M = 1e-4


def longer_legs(sk, factor=1.2):
    """The skeleton with femur and tibia lengths scaled by ``factor``."""
    length = np.array(sk.length)
    for b in LEG_BONES:
        length[sk.index[b]] *= factor
    return sk.with_changes(length=length)


def job_toml(clip: Path, asf: Path, target: Path | None) -> str:
    """The shipped feet-only job with this clip (and a [retarget] target) as its input."""
    table = tomllib.loads((ROOT / "pipelines" / "foot_skate.toml").read_text())
    table["input"] = {"clips": str(clip), "skeleton": str(asf)}
    if target is not None:
        table["retarget"] = {"skeleton": str(target)}
    return dumps_toml(table)


def foot_paths(sk, motion) -> dict:
    """bone -> (T, 3) [m] world END of every foot bone, by forward_kinematics."""
    pose = forward_kinematics(sk, motion.root, motion.angles, motion.translation, motion.stretch)
    return {b: pose.end[:, sk.index[b]] * sk.metres_per_unit for b in FOOT_BONES}


def travel_m(path: np.ndarray, first: int, last: int) -> float:
    """[m] horizontal (x, z) path length of a (T, 3) path over frames first..last."""
    xz = path[first:last + 1][:, [0, 2]]
    return float(np.linalg.norm(np.diff(xz, axis=0), axis=1).sum())


def figures(paths: dict, plants: list, ground: float) -> dict:
    """Travel per point over the plants [mm] and the lowest foot point above the ground."""
    out = {}
    for point in ("ankle", "toe"):
        t = [1e3 * travel_m(paths[p["bone"]], p["first"], p["last"]) for p in plants if p["point"] == point]
        out[point] = t
    out["all"] = out["ankle"] + out["toe"]
    low = np.min(np.stack([paths[b][:, 1] for b in FOOT_BONES]), axis=0) - ground  # (T,)
    out["lowest_mm"] = 1e3 * float(low.min())
    out["below"] = int(np.count_nonzero(low < -BELOW_TOLERANCE_M))
    return out


def _stat(values):
    return (float(np.median(values)), float(np.max(values))) if values else (float("nan"), float("nan"))


def run_case(cmu: Path, clip: str, case: str, work: Path) -> dict:
    """Run the feet-only job on one clip and case; the written file's figures and the baseline's."""
    import json

    asf = cmu / f"{clip.split('_')[0]}.asf"
    amc = cmu / f"{clip}.amc"
    src = read_asf(asf)
    target_path, target = None, src
    folder = work / f"{clip}-{case}"
    folder.mkdir(parents=True)
    if case == "legs":
        target = longer_legs(src)
        target_path = folder / "legs.asf"
        write_asf(target, target_path)
    (folder / "job.toml").write_text(job_toml(amc, asf, target_path))
    job = prepare(folder / "job.toml")
    t0 = time.perf_counter()
    result = run_job(job, folder / "out", workers=1, progress=NoProgress)
    seconds = time.perf_counter() - t0
    clip_summary = result.clips[0]
    if clip_summary.status == "failed":
        raise SystemExit(f"{clip} {case}: the job failed: {clip_summary.reason}")
    report = json.loads((folder / "out" / clip / "report.json").read_text())
    feet = report["summary"]["feet"]
    written = read_amc(folder / "out" / clip / f"{clip}.amc", target)
    source = read_amc(amc, src)
    if case == "legs":  # the plain transfer, as the job's [retarget] path moves the clip
        naive = retarget_clip(src, source, target, job.config.retarget, job.config.feet).motion
    else:
        naive = source
    held = [p for p in feet["plants"] if p["status"] != "left_alone"]
    alone = [p for p in feet["plants"] if p["status"] == "left_alone"]
    ground = feet["ground_m"]
    paths, naive_paths = foot_paths(target, written), foot_paths(target, naive)
    return {"clip": clip, "case": case, "seconds": seconds, "plants": held, "left_alone": alone,
            "restored": sum(p["status"] == "restored" for p in held),
            "rolled_back": report["summary"]["rolled_back"], "frames": report["summary"]["frames"],
            "after": figures(paths, held, ground), "naive": figures(naive_paths, held, ground),
            "alone": [(1e3 * travel_m(naive_paths[p["bone"]], p["first"], p["last"]),
                       1e3 * travel_m(paths[p["bone"]], p["first"], p["last"])) for p in alone]}


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cmu", type=Path,
                    default=Path(os.environ.get("RETARGET_CMU", ROOT.parent / "shared" / "data" / "cmu")))
    ap.add_argument("--clips", default="02_01,03_01")
    ap.add_argument("--cases", default="same,legs")
    args = ap.parse_args()
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for clip in args.clips.split(","):
            for case in args.cases.split(","):
                rows.append(run_case(args.cmu, clip.strip(), case.strip(), Path(tmp)))
    print("travel over every plant, horizontal path [mm] (median / worst); lowest foot point above the ground [mm]")
    print(f"{'clip':6} {'case':5} {'plants':>6} | {'ankle':>13} {'toe':>13} {'all':>13} {'lowest':>7} {'below':>5} | "
          f"{'naive all':>15} {'lowest':>7} {'below':>5} | {'restored':>8} {'alone':>5} {'rolled':>6} {'s':>5}  goal")
    ok_all = True
    for r in rows:
        a, n = r["after"], r["naive"]
        med, worst = _stat(a["all"])
        ok = med <= GOAL_MEDIAN_MM and worst <= GOAL_WORST_MM and a["below"] == 0
        ok_all &= ok
        cell = lambda v: "{:5.2f} / {:5.2f}".format(*_stat(v))  # noqa: E731
        print(f"{r['clip']:6} {r['case']:5} {len(r['plants']):6d} | {cell(a['ankle']):>13} {cell(a['toe']):>13} "
              f"{cell(a['all']):>13} {a['lowest_mm']:7.2f} {a['below']:5d} | "
              f"{'{:6.1f} / {:6.1f}'.format(*_stat(n['all'])):>15} {n['lowest_mm']:7.2f} {n['below']:5d} | "
              f"{r['restored']:8d} {len(r['left_alone']):5d} {r['rolled_back']:6d} {r['seconds']:5.1f}  "
              f"{'met' if ok else 'MISSED'}")
        for p, (before, after) in zip(r["left_alone"], r["alone"]):
            print(f"    left alone {p['name']} {p['first']}-{p['last']}: {before:.1f} -> {after:.1f} mm "
                  f"({p['reason']})")
    print(f"goal (<= {GOAL_MEDIAN_MM:g} mm median, <= {GOAL_WORST_MM:g} mm worst, nothing below the ground): "
          f"{'met on every row' if ok_all else 'MISSED on some row'}")


if __name__ == "__main__":
    main()
