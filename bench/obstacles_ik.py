"""IK with an obstacle: the bench/ik.py reach task with a ball across the arm's path.

The ball sits where the obstacle-free solution puts the left elbow most often (the
median elbow position), so many frames must bend around it. Prints, for the "seed"
(goal offset) and "bone" (null-space push of the bone) modes: stable fraction,
penetrating frames of the raw solution and of the checked output, frames/s.

    python bench/obstacles_ik.py [--radius 0.03] [--threshold 0.05]

The ball radius adds to the bones' own capsule radius (retarget.obstacles.BONE_RADIUS_M,
0.03 m): the default 0.03 m ball keeps 6 cm between its centre and a bone axis.
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from ik import CMU, EFFECTOR, START, reach_task  # noqa: E402

from retarget.acclaim import read_amc, read_asf  # noqa: E402
from retarget.ik import ContactTargets, SolverConfig, active_clearance, solve  # noqa: E402
from retarget.kinematics import forward_kinematics  # noqa: E402
from retarget.obstacles import Sphere  # noqa: E402
from retarget.stability import StabilityConfig, check  # noqa: E402


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--radius", type=float, default=0.03)
    ap.add_argument("--threshold", type=float, default=0.05)
    args = ap.parse_args()
    sk = read_asf(CMU / "02.asf")
    motion = read_amc(CMU / "02_06.amc", sk)
    T, mpu = motion.n_frames, sk.metres_per_unit
    ct = [ContactTargets(EFFECTOR, START, np.arange(T), reach_task(sk, motion))]
    cfg = SolverConfig()
    free = solve(sk, motion, ct, cfg)
    q = forward_kinematics(sk, free.motion.root, free.motion.angles)
    center = np.median(q.end[:, sk.bone("lhumerus")] * mpu, axis=0)
    probe = Sphere(center=center, radius=args.radius, threshold=args.threshold)
    c_in = active_clearance(sk, motion, ct, [probe])
    c_free = active_clearance(sk, free.motion, ct, [probe])
    print(f"ball r={args.radius} m at the median solved elbow {np.round(center, 3)}, threshold {args.threshold} m; "
          f"input penetrates on {(c_in < 0).sum()} frames, the obstacle-free solution on {(c_free < 0).sum()}")
    clear = c_in >= 0
    stab = StabilityConfig(max_jump_deg=360.0)  # independent per-frame targets (see bench/ik.py)
    for mode in ("seed", "bone"):
        ball = Sphere(center=center, radius=args.radius, threshold=args.threshold, repulsion=mode)
        t0 = time.perf_counter()
        sol = solve(sk, motion, ct, cfg, [ball])
        secs = time.perf_counter() - t0
        out = check(sk, motion, sol, ct, cfg, stab, [ball])
        print(f"{mode:>4}: {T / secs:,.0f} frames/s, converged {sol.converged.mean():.1%}, stable {(out.status == 'ok').mean():.1%}, "
              f"penetrating frames: solution {(sol.min_clearance_m < 0).sum()}, output {(out.min_clearance_m < 0).sum()} "
              f"(min clearance {out.min_clearance_m.min():+.3f} m); on the {int(clear.sum())} frames whose input is clear: "
              f"solution {(sol.min_clearance_m[clear] < 0).sum()}, output {(out.min_clearance_m[clear] < 0).sum()}, "
              f"stable {(out.status[clear] == 'ok').mean():.1%}")


if __name__ == "__main__":
    main()
