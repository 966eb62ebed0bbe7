"""Obstacle terms of the IK: clearance of points along bone segments, and two ways to react.

Clearance is positive outside an obstacle, negative inside (the Obstacle protocol's
sign). Points are sampled along every chain bone segment, ends included, so a long
bone passing through a small obstacle is seen, not only bone centres.

``seed`` mode (the seed report): ``repulse = normal * (threshold - dist)`` is added to
each contact's goal, from the most violating point of that contact's chain.
``bone`` mode: each chain bone's most violating point becomes a secondary task row
``normal^T J_point dq = threshold - dist``, solved in the exact null space of the
contacts (the target margin fades once a frame is clear; see retarget.ik.solve).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from ..kinematics import forward_kinematics
from ..obstacles.base import BONE_RADIUS_M
from ..skeleton import Skeleton
from .chains import Problem

#: samples per bone segment, both ends included
SAMPLES_PER_BONE = 9
# Bones are capsules of radius BONE_RADIUS_M, the one radius the obstacle reports use too.


class Closest(NamedTuple):
    """Most violating sample of each bone against a set of obstacles (frames last).

    violation : (K, F) float [m], ``threshold - dist`` of the chosen sample (> 0: too close)
    dist : (K, F) float [m], clearance of the chosen sample
    normal : (K, 3, F) float, unit outward normal there
    point : (K, 3, F) float [file units]
    fraction : (K, F) float in [0, 1], where along the bone
    """

    violation: np.ndarray
    dist: np.ndarray
    normal: np.ndarray
    point: np.ndarray
    fraction: np.ndarray


def segment_points(start: np.ndarray, end: np.ndarray, samples: int = SAMPLES_PER_BONE) -> np.ndarray:
    """Points along segments: start, end (K, 3, F) -> (K, S, 3, F)."""
    s = np.linspace(0.0, 1.0, samples)[None, :, None, None]
    return start[:, None] + s * (end - start)[:, None]


def clearances(obstacles, points_m: np.ndarray):
    """Clearance of points against each obstacle.

    points_m : (N, 3) float [m]
    returns : dist (O, N) [m] (minus BONE_RADIUS_M), normal (O, N, 3)
    """
    O, N = len(obstacles), len(points_m)
    dist = np.empty((O, N))
    normal = np.empty((O, N, 3))
    for i, ob in enumerate(obstacles):
        d, nrm = ob.clearance(points_m)
        dist[i] = np.asarray(d, dtype=np.float64).reshape(N) - BONE_RADIUS_M
        normal[i] = np.asarray(nrm, dtype=np.float64).reshape(N, 3)
    return dist, normal


def closest_per_bone(obstacles, start: np.ndarray, end: np.ndarray, mpu: float) -> Closest:
    """The most violating sample of each bone segment (frames-last inputs [file units])."""
    K, _, F = start.shape
    pts = segment_points(start, end)  # (K, S, 3, F)
    S = pts.shape[1]
    flat = pts.transpose(0, 1, 3, 2).reshape(-1, 3) * mpu
    dist, normal = clearances(obstacles, flat)  # (O, K*S*F)
    thr = np.array([ob.threshold for ob in obstacles], dtype=np.float64)[:, None]
    viol = thr - dist
    o = np.argmax(viol, axis=0)
    cols = np.arange(flat.shape[0])
    v = viol[o, cols].reshape(K, S, F)
    d = dist[o, cols].reshape(K, S, F)
    n = normal[o, cols].reshape(K, S, F, 3)
    s = np.argmax(v, axis=1)  # (K, F)
    kk, ff = np.meshgrid(np.arange(K), np.arange(F), indexing="ij")
    return Closest(
        violation=v[kk, s, ff], dist=d[kk, s, ff], normal=n[kk, s, ff].transpose(0, 2, 1),
        point=pts[kk, s, :, ff].transpose(0, 2, 1), fraction=s / (S - 1),
    )


def min_clearance(obstacles, start: np.ndarray, end: np.ndarray, mpu: float) -> np.ndarray:
    """Smallest clearance over segments and obstacles, (F,) [m] (inf without obstacles)."""
    F = start.shape[-1]
    if not obstacles or start.shape[0] == 0:
        return np.full(F, np.inf)
    pts = segment_points(start, end)
    flat = pts.transpose(0, 1, 3, 2).reshape(-1, 3) * mpu
    dist, _ = clearances(obstacles, flat)
    return dist.reshape(len(obstacles), -1, F).min(axis=(0, 1))


def chain_bones_with_length(sk: Skeleton, pr: Problem, slots) -> np.ndarray:
    slots = np.asarray(slots, dtype=np.int64)
    return slots[sk.length[pr.bones[slots]] > 0]


def bone_clearances(sk: Skeleton, motion, bones, obstacles, chunk: int = 4096) -> np.ndarray:
    """Per-frame min clearance of each bone's segment, (T, K) [m] (inf without obstacles).

    bones : (K,) bone indices (bones of zero length get inf)
    """
    T, bones = motion.n_frames, np.asarray(bones, dtype=np.int64)
    out = np.full((T, len(bones)), np.inf)
    keep = np.flatnonzero(sk.length[bones] > 0)
    if not obstacles or len(keep) == 0:
        return out
    mpu = sk.metres_per_unit
    S = SAMPLES_PER_BONE
    for a in range(0, T, chunk):
        sl = slice(a, min(T, a + chunk))
        pose = forward_kinematics(sk, motion.root[sl], motion.angles[sl])
        st = pose.start[:, bones[keep]].transpose(1, 2, 0)
        en = pose.end[:, bones[keep]].transpose(1, 2, 0)
        pts = segment_points(st, en)  # (K, S, 3, F)
        flat = pts.transpose(0, 1, 3, 2).reshape(-1, 3) * mpu
        dist, _ = clearances(obstacles, flat)
        out[sl, keep] = dist.reshape(len(obstacles), len(keep), S, -1).min(axis=(0, 2)).T
    return out
