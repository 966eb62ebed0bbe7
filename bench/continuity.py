"""Continuity of the written motion (design section 4) on real CMU clips.

Hand windows eased in and out over 5 frames, each a fixed target beside the clip's
own hand path; for each case and rollback policy the bench prints the largest step of
the checked motion beyond what its goals ask (``max_added_step_m``; the contract allows
1 cm), the transitions above 1 cm, the frames rolled back (fallback), and the CPU time
of solve + check. The solve without its warm-started passes (every frame from its input
pose) is the baseline, measured in the same run.

    python bench/continuity.py
    python bench/continuity.py --sweep SEED N

``--sweep`` runs N random cases instead (seeded: the same cases on every machine): a
hand window of 20-90 frames on a random CMU clip, its target up to 30 cm off the hand's
path (often out of reach), and in two cases of three a ball (radius 3 cm, threshold 3
cm, "bone" or "seed" repulsion) within 5 cm of the forearm on a frame of the window.
For each it prints the largest step beyond the goals, the kept and fallback frames,
and whether that step is where the contact starts or ends with the input's arm inside
the ball (the first active frame must have the arm out of the ball, the free frame
beside it is the input: the obstacle rule and the continuity bound cannot both hold).
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import importlib
import sys
import time
from pathlib import Path

import numpy as np

from retarget.acclaim import read_amc, read_asf
from retarget.contacts import blend_ramps
from retarget.ik import ContactTargets, SolverConfig, continuity, solve
from retarget.kinematics import forward_kinematics
from retarget.obstacles import Sphere
from retarget.obstacles.segments import bone_clearance
from retarget.stability import StabilityConfig, check

CMU = Path(os.environ.get("RETARGET_CMU", Path(__file__).resolve().parents[2] / "shared" / "data" / "cmu"))
BLEND = 5

#: (name, clip, effector, start, first, last, frame the target is taken from, offset [m])
CASES = [
    ("walk, lhand beside the path, partly out of reach", "02_01.amc", "lhand", "lclavicle", 100, 170, 135,
     (0.0, 0.15, 0.25)),
    ("punch, rhand window", "02_05.amc", "rhand", "rclavicle", 900, 960, 930, (0.1, 0.2, 0.1)),
    ("punch, rhand window, mostly out of reach", "02_05.amc", "rhand", "rclavicle", 300, 360, 330,
     (0.0, 0.3, 0.4)),
]


def window(sk, motion, effector, start, first, last, at, offset):
    """A fixed target on [first, last], eased in and out over BLEND frames outside."""
    p = forward_kinematics(sk, motion.root, motion.angles).end * sk.metres_per_unit
    target = p[at, sk.bone(effector)] + np.asarray(offset)
    frames, w, _ = blend_ramps(np.arange(first, last + 1), motion.n_frames, BLEND)
    return [ContactTargets(effector, start, frames, np.broadcast_to(target, (len(frames), 3)), w)]


def first_pass_only():
    """A context that turns the solver's warm-started passes off (the baseline)."""
    mod = importlib.import_module("retarget.ik.passes")

    class Off:
        def __enter__(self):
            self.saved = mod.FINISH_ROUNDS, mod.BRANCH_ROUNDS, mod.SMOOTH_ROUNDS, mod.POLISH_STEPS
            mod.FINISH_ROUNDS = mod.BRANCH_ROUNDS = mod.SMOOTH_ROUNDS = mod.POLISH_STEPS = 0

        def __exit__(self, *exc):
            mod.FINISH_ROUNDS, mod.BRANCH_ROUNDS, mod.SMOOTH_ROUNDS, mod.POLISH_STEPS = self.saved

    return Off()


def run(sk, motion, ct, rollback, passes=True):
    cfg = SolverConfig()
    t0 = time.process_time()
    if passes:
        sol = solve(sk, motion, ct, cfg)
    else:
        with first_pass_only():
            sol = solve(sk, motion, ct, cfg)
    out = check(sk, motion, sol, ct, cfg, StabilityConfig(rollback=rollback))
    secs = time.process_time() - t0
    ex = continuity.excess_steps(sk, motion, out.motion, ct)
    return out, ex, secs


SWEEP_CLIPS = (("01.asf", "01_01.amc"), ("02.asf", "02_01.amc"), ("02.asf", "02_03.amc"), ("02.asf", "02_04.amc"),
               ("02.asf", "02_05.amc"), ("02.asf", "02_06.amc"), ("03.asf", "03_01.amc"))


def sweep(seed: int, n: int) -> int:
    """Random hard cases (see the module docstring); prints one line each and a summary."""
    rng = np.random.default_rng(seed)
    loaded, over, inside = {}, 0, 0
    print(f"{'#':>2s} {'clip':9s} {'hand':5s} {'window':9s} {'obstacle':8s} {'max added':>10s} {'kept':>7s} "
          f"{'fallback':>8s} {'cpu s':>6s}")
    for i in range(n):
        asf, amc = SWEEP_CLIPS[rng.integers(len(SWEEP_CLIPS))]
        if amc not in loaded:
            sk = read_asf(CMU / asf)
            loaded[amc] = (sk, read_amc(CMU / amc, sk))
        sk, motion = loaded[amc]
        side = "lr"[rng.integers(2)]
        eff, start = side + "hand", side + "clavicle"
        first = int(rng.integers(20, motion.n_frames - 120))
        last = first + int(rng.integers(20, 90))
        ct = window(sk, motion, eff, start, first, last, (first + last) // 2, rng.uniform(-0.3, 0.3, 3))
        kind = int(rng.integers(3))
        obstacles = []
        pose = forward_kinematics(sk, motion.root, motion.angles)
        if kind:
            at = int(rng.integers(first - 5, last + 6))
            centre = pose.end[at, sk.bone(side + "radius")] * sk.metres_per_unit + rng.uniform(-0.05, 0.05, 3)
            obstacles = [Sphere(center=centre, radius=0.03, threshold=0.03, repulsion=("bone", "seed")[kind - 1])]
        cfg = SolverConfig()
        t0 = time.process_time()
        sol = solve(sk, motion, ct, cfg, obstacles)
        out = check(sk, motion, sol, ct, cfg, StabilityConfig(), obstacles)
        secs = time.process_time() - t0
        note = ""
        excess = continuity.excess_steps(sk, motion, out.motion, ct)
        if excess.max() > continuity.TOLERANCE_M:
            over += 1
            f = int(np.argmax(excess))
            arm = [b for b in sk.chain(start, eff) if sk.length[b] > 0]
            mpu = sk.metres_per_unit
            if obstacles:
                clear = bone_clearance(pose.start[f:f + 2, arm] * mpu, pose.end[f:f + 2, arm] * mpu,
                                       obstacles).clearance.min(axis=1)
                free = out.status[f:f + 2] == "free"
                if free.any() and not free.all() and (clear[~free] < 0).all():
                    inside += 1
                    note = f"  {'starts' if free[0] else 'ends'} with the input arm inside the ball"
        kept = int((out.status[ct[0].frames] == "ok").sum())
        print(f"{i:2d} {amc[:5]:9s} {eff:5s} {first:4d}-{last:<4d} {['none', 'bone', 'seed'][kind]:8s} "
              f"{max(excess.max(), 0.0) * 1000:8.2f}mm {kept:3d}/{len(ct[0].frames):<3d} {int(out.fallback.sum()):8d} "
              f"{secs:6.2f}{note}")
    print(f"{n - over} of {n} cases within 1 cm of their goals' change; {over} beyond it, {inside} of them "
          "where the contact starts or ends with the input's arm inside the ball")
    return 0


def main() -> int:
    if sys.argv[1:2] == ["--sweep"]:
        return sweep(int(sys.argv[2]), int(sys.argv[3]))
    skeletons = {}
    print(f"{'case':52s} {'variant':28s} {'max added':>10s} {'>1 cm':>6s} {'fallback':>8s} {'cpu s':>7s}")
    for name, clip, eff, start, first, last, at, offset in CASES:
        asf = CMU / (clip.split("_")[0] + ".asf")
        sk = skeletons.setdefault(asf, read_asf(asf))
        motion = read_amc(CMU / clip, sk)
        ct = window(sk, motion, eff, start, first, last, at, offset)
        for label, rollback, passes in (("seed's snap, first pass only", "original", False),
                                        ("continuous, first pass only", "continuous", False),
                                        ("continuous (default)", "continuous", True)):
            out, ex, secs = run(sk, motion, ct, rollback, passes)
            n_fb = int(out.fallback.sum()) if out.fallback is not None else 0
            print(f"{name:52s} {label:28s} {out.max_added_step_m * 1000:8.1f}mm {int((ex > 0.01).sum()):6d} "
                  f"{n_fb:8d} {secs:7.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
