"""Obstacle clearance speed: 10,000 bone points vs a 1,280-face icosphere (and analytic shapes).

    python bench/obstacles.py [--points 10000] [--repeat 7]

Prints milliseconds per query (median of the repeats) for each mesh engine and for
trimesh.proximity.signed_distance (the reference, sign flipped), the ratio against
trimesh, the max abs difference against it, and the analytic sphere's time. Points are
spread in a shell from 0.7 to 1.5 radii around the unit sphere (bones near and
slightly inside it), so no point is pruned by the bounds.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import trimesh  # noqa: E402

from retarget.obstacles import Mesh, Sphere, bone_clearance  # noqa: E402


def timed(fn, repeat):
    out, times = None, []
    for _ in range(repeat):
        t = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t)
    return out, 1e3 * float(np.median(times)), 1e3 * float(np.min(times))


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--points", type=int, default=10_000)
    ap.add_argument("--repeat", type=int, default=7)
    args = ap.parse_args()
    rng = np.random.default_rng(0)
    ico = trimesh.creation.icosphere(subdivisions=3)
    d = rng.normal(size=(args.points, 3))
    P = d / np.linalg.norm(d, axis=1, keepdims=True) * rng.uniform(0.7, 1.5, size=(args.points, 1))
    print(f"{args.points} points vs icosphere(subdivisions=3): {len(ico.faces)} faces, median of {args.repeat}")
    ref, t_ref, _ = timed(lambda: -trimesh.proximity.signed_distance(ico, P), max(2, args.repeat // 3))
    print(f"  trimesh signed_distance (reference)  {t_ref:8.1f} ms")
    for engine in ("auto", "numpy"):
        ob = Mesh(ico.vertices, ico.faces, engine=engine)
        ob.clearance(P[:10])  # build the per-obstacle index once (cached)
        (dist, _), t, tmin = timed(lambda: ob.clearance(P), args.repeat)
        print(f"  Mesh engine={engine:5s} ({ob.engine_used:5s})      {t:8.1f} ms (min {tmin:.1f})  "
              f"x{t_ref / t:5.1f} vs trimesh  max|diff| {np.max(np.abs(dist - ref)):.1e} m")
    ob = Mesh(ico.vertices, ico.faces)
    far = P * 3.0
    _, t_cut, _ = timed(lambda: ob.clearance(far, cutoff=0.2), args.repeat)
    _, t_far, _ = timed(lambda: ob.clearance(far), args.repeat)
    print(f"  far points (x3), cutoff=0.2 m pruning {t_cut:8.1f} ms   exact {t_far:.1f} ms")
    sphere = Sphere((0.0, 0.0, 0.0), 1.0)
    (sd, _), t_s, _ = timed(lambda: sphere.clearance(P), args.repeat)
    print(f"  analytic Sphere                      {t_s:8.2f} ms   x{t_ref / t_s:7.0f} vs trimesh mesh  "
          f"(|analytic - mesh| <= {np.max(np.abs(sd - ref)):.3f} m: tessellation)")
    T, J = 40, 31  # bone segments: 8 samples + refinement per bone
    d = rng.normal(size=(T, J, 3))
    starts = d / np.linalg.norm(d, axis=-1, keepdims=True) * rng.uniform(0.8, 1.4, size=(T, J, 1))
    ends = starts + rng.normal(size=(T, J, 3)) * 0.1  # bones of ~17 cm near the surface
    _, t_b, _ = timed(lambda: bone_clearance(starts, ends, [ob]), max(2, args.repeat // 2))
    n_q = T * J * (8 + 1 + 10)
    print(f"  bone_clearance {T} frames x {J} bones vs mesh {t_b:8.1f} ms ({n_q} point queries: 8 samples,"
          f" 1 parabola, 10 golden steps per bone)")


if __name__ == "__main__":
    main()
