"""Parse and FK speed on 01_01.amc (2751 frames).

Goals (issue 2): parse under 0.15 s; FK of all frames under 10 ms and at least 100x a
straightforward per-frame Python loop, measured here in the same run.

Usage: python bench/parse_fk.py [CMU_DIR]
"""

from __future__ import annotations

import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from retarget.acclaim import read_amc, read_asf  # noqa: E402
from retarget.kinematics import fk_reference, motion_fk  # noqa: E402


def best_of(fn, repeat):
    times = []
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return min(times), statistics.median(times)


def main() -> None:
    cmu = Path(sys.argv[1]) if len(sys.argv) > 1 else Path(__file__).resolve().parents[2] / "shared" / "data" / "cmu"
    sk = read_asf(cmu / "01.asf")
    amc = cmu / "01_01.amc"
    clip = read_amc(amc, sk)
    T = clip.n_frames
    p_best, p_med = best_of(lambda: read_amc(amc, sk), 7)
    f_best, f_med = best_of(lambda: motion_fk(sk, clip), 30)
    n_loop = 200
    l_best, _ = best_of(lambda: fk_reference(sk, clip.root[:n_loop], clip.angles[:n_loop]), 3)
    loop_all = l_best / n_loop * T
    print(f"clip 01_01.amc: {T} frames, {sk.n_bones} bones")
    print(f"parse AMC      : best {p_best * 1e3:7.1f} ms  median {p_med * 1e3:7.1f} ms   (goal < 150 ms)")
    print(f"FK all frames  : best {f_best * 1e3:7.2f} ms  median {f_med * 1e3:7.2f} ms   (goal < 10 ms)")
    print(f"FK per-frame loop baseline: {loop_all * 1e3:8.1f} ms for all frames ({l_best / n_loop * 1e6:.0f} us/frame, "
          f"measured on {n_loop} frames)")
    print(f"FK speed-up vs loop: {loop_all / f_best:6.0f}x   (goal >= 100x)")
    print(f"FK throughput: {T / f_best:,.0f} frames/s")


if __name__ == "__main__":
    main()
