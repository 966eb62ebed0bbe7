"""Continuity of the written motion (design section 4) on real CMU clips.

Hand windows eased in and out over 5 frames, each a fixed target beside the clip's
own hand path; for each case and rollback policy the bench prints the largest step of
the checked motion beyond what its goals ask (``max_added_step_m``; the contract allows
1 cm), the transitions above 1 cm, the frames rolled back (fallback), and the CPU time
of solve + check. The solve without its warm-started passes (every frame from its input
pose) is the baseline, measured in the same run.

    python bench/continuity.py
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


def main() -> int:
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
