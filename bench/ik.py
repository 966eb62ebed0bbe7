"""IK benchmark: the reach task on CMU 02_06.amc, batched solver vs the seed's per-frame loop.

Every frame's target is that frame's ``lhand`` end moved 10 cm in a seeded random
direction; chain ``lclavicle -> lhand``, epsilon 1 mm, ASF limits with the hold policy.
Prints: reachable fraction (bounded global search on a sample), stable fraction,
median/max error, frames/s of both solvers and their ratio, jitter, and peak memory
of a 100,000-frame clip.

    python bench/ik.py [--sample 100] [--seed-frames 150] [--long 100000]
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # one core
os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse
import resource
import time
import tracemalloc
from pathlib import Path

import numpy as np
from scipy.optimize import least_squares

from retarget.acclaim import read_amc, read_asf
from retarget.ik import ContactTargets, SolverConfig, allowed_range, build_problem, solve
from retarget.ik.jacobian import chain_fk, input_base
from retarget.ik.limits import column_limits
from retarget.ik.reference import solve_frame_seed
from retarget.kinematics import forward_kinematics
from retarget.stability import StabilityConfig, check

CMU = Path(os.environ.get("RETARGET_CMU", Path(__file__).resolve().parents[2] / "shared" / "data" / "cmu"))
START, EFFECTOR = "lclavicle", "lhand"


def reach_task(sk, motion, seed=0, offset_m=0.1):
    rng = np.random.default_rng(seed)
    d = rng.normal(size=(motion.n_frames, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    p = forward_kinematics(sk, motion.root, motion.angles).end[:, sk.bone(EFFECTOR)] * sk.metres_per_unit
    return p + offset_m * d


def frame_problem(sk, motion, pr, t):
    """One frame's chain problem for a per-frame reference: base, input dofs, hold range.

    returns : base (jacobian.Base of the frame), q_in (n,) [rad], lo, hi (n,) [rad]
    """
    pre = build_problem(sk, [("root", EFFECTOR)])  # the root path of the chain: its base's input pose
    q_pre = motion.angles[t, pre.variables[:, 0], pre.variables[:, 1]][:, None]
    base, _ = input_base(sk, pr, pre, motion.root[t : t + 1], q_pre)
    v = pr.variables
    q_in = motion.angles[t, v[:, 0], v[:, 1]]
    lo, hi = allowed_range(column_limits(sk, v), q_in, "hold")
    return base, q_in, lo, hi


def reachable(sk, motion, frames, targets, epsilon, starts=6, seed=1):
    """Bounded global search per sampled frame: is the target reachable within the hold range?"""
    pr = build_problem(sk, [(START, EFFECTOR)])
    mpu = sk.metres_per_unit
    rng = np.random.default_rng(seed)
    out = np.zeros(len(frames), bool)
    for i, t in enumerate(frames):
        base, q0, lo, hi = frame_problem(sk, motion, pr, t)

        def residual(q):
            return chain_fk(pr, base, q[:, None]).end[pr.effector_slot[0], :, 0] * mpu - targets[t]

        best = np.inf
        for k in range(starts):
            x0 = q0 if k == 0 else rng.uniform(np.maximum(lo, -np.pi), np.minimum(hi, np.pi))
            span = np.maximum(hi - lo, 1e-9)
            x0 = np.clip(x0, lo + 1e-6 * span, hi - 1e-6 * span)
            r = least_squares(residual, x0, bounds=(lo, hi + 1e-12), xtol=1e-12, ftol=1e-12, gtol=1e-12)
            best = min(best, float(np.linalg.norm(r.fun)))
            if best <= epsilon:
                break
        out[i] = best <= epsilon
    return out


def timed(fn, repeats=5):
    best, out = np.inf, None
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t0)
    return best, out


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--sample", type=int, default=100, help="frames for the reachability search")
    ap.add_argument("--seed-frames", type=int, default=150, help="frames timed with the per-frame seed loop")
    ap.add_argument("--long", type=int, default=100_000, help="frames of the memory test clip")
    args = ap.parse_args()

    sk = read_asf(CMU / "02.asf")
    motion = read_amc(CMU / "02_06.amc", sk)
    T = motion.n_frames
    frames = np.arange(T)
    targets = reach_task(sk, motion)
    ct = [ContactTargets(EFFECTOR, START, frames, targets, name="lhand")]
    cfg = SolverConfig()  # dls, hold, epsilon 1 mm
    print(f"reach task: {T} frames of 02_06.amc, {START} -> {EFFECTOR}, target +10 cm random direction, "
          f"epsilon {cfg.epsilon * 1000:g} mm, limits {cfg.joint_limits}")

    secs, sol = timed(lambda: solve(sk, motion, ct, cfg))
    strict = check(sk, motion, sol, ct, cfg, StabilityConfig())
    nojump = check(sk, motion, sol, ct, cfg, StabilityConfig(max_jump_deg=360.0))
    stable = nojump.status == "ok"
    print(f"batched {cfg.method}: {T / secs:,.0f} frames/s ({secs * 1000:.1f} ms), converged {sol.converged.mean():.1%}, "
          f"median error {np.median(sol.error_m) * 1000:.3f} mm, max {sol.error_m.max() * 1000:.1f} mm, "
          f"median iterations {np.median(sol.iterations):.0f}, max {sol.iterations.max()}")
    print(f"  stable (every rule but the jump rule; targets are independent per frame): {stable.mean():.1%}")
    print(f"  stable with max_jump_deg 30 as well: {(strict.status == 'ok').mean():.1%}")
    print(f"  jitter [deg/frame^2] rms input {sol.jitter['input_rms_acc_deg']:.2f} output {sol.jitter['output_rms_acc_deg']:.2f}"
          " (random per-frame targets: output jitter is the task's)")
    for method in ("pinv",):
        c2 = SolverConfig(method=method)
        s2, sol2 = timed(lambda: solve(sk, motion, ct, c2))
        print(f"batched {method}: {T / s2:,.0f} frames/s, converged {sol2.converged.mean():.1%}")

    rng = np.random.default_rng(2)
    sample = np.sort(rng.choice(T, size=min(args.sample, T), replace=False))
    t0 = time.perf_counter()
    reach = reachable(sk, motion, sample, targets, cfg.epsilon)
    print(f"reachable (bounded least_squares, several starts) on {len(sample)} sampled frames: {reach.mean():.1%} "
          f"({time.perf_counter() - t0:.1f} s)")
    print(f"  solver stable on the reachable sampled targets: {stable[sample][reach].mean():.1%} "
          f"({int(stable[sample][reach].sum())}/{int(reach.sum())}); "
          f"stable on unreachable ones: {int(stable[sample][~reach].sum())}/{int((~reach).sum())}")

    seed_frames = np.sort(rng.choice(T, size=min(args.seed_frames, T), replace=False))
    t0 = time.perf_counter()
    ok = []
    for t in seed_frames:
        a, err, it, conv = solve_frame_seed(sk, motion.root[t], motion.angles[t], START, EFFECTOR, targets[t],
                                            step=0.5, epsilon=cfg.epsilon, clamp=True)
        ok.append(conv)  # not converged -> rolled back to the input
    seed_secs = time.perf_counter() - t0
    seed_fps = len(seed_frames) / seed_secs
    print(f"per-frame seed loop (pinv, step 0.5, plain clamp, rollback) on {len(seed_frames)} frames: "
          f"{seed_fps:,.1f} frames/s, stable {np.mean(ok):.1%} (batched on the same frames: {stable[seed_frames].mean():.1%})")
    print(f"speed ratio batched / seed loop: {T / secs / seed_fps:,.0f}x")

    # Memory on a long clip: 02_06 tiled to args.long frames, the default chunk size.
    reps = -(-args.long // T)
    idx = np.tile(np.arange(T), reps)[: args.long]
    long_motion = motion.take(idx)
    long_ct = [ContactTargets(EFFECTOR, START, np.arange(args.long), targets[idx])]
    tracemalloc.start()
    base_mem = tracemalloc.get_traced_memory()[0]
    t0 = time.perf_counter()
    sol_long = solve(sk, long_motion, long_ct, cfg)
    secs_long = time.perf_counter() - t0
    peak = tracemalloc.get_traced_memory()[1] - base_mem
    tracemalloc.stop()
    clip_mb = long_motion.angles.nbytes / 1e6
    print(f"{args.long:,}-frame clip: {args.long / secs_long:,.0f} frames/s (under tracemalloc), peak traced memory of solve "
          f"{peak / 1e6:.0f} MB (the clip's angles are {clip_mb:.0f} MB; output + per-frame results are O(T), "
          f"the working set is bounded by chunk_frames={cfg.chunk_frames}); process max RSS "
          f"{resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024:.0f} MB")
    assert np.array_equal(sol_long.converged[:T], sol.converged)


if __name__ == "__main__":
    main()
