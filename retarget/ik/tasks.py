"""Obstacle terms of the IK: clearance of points along bone segments, and two ways to react.

Clearance is positive outside an obstacle, negative inside (the Obstacle protocol's
sign). Points are sampled along every chain bone segment, ends included, so a long
bone passing through a small obstacle is seen, not only bone centres.

``seed`` mode (the seed report): ``repulse = normal * (threshold - dist)`` is added to
each contact's goal, from the most violating point of that contact's chain.
``bone`` mode: each chain bone's closest point becomes a secondary task row
``normal^T J_point dq = threshold - dist``, solved in the exact null space of the
contacts (the target margin fades once a frame is clear; see retarget.ik.loop).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from ..kinematics import motion_fk
from ..skeleton import Skeleton
from .chains import Problem

# Every clearance here -- the solver's, the check's and the report's -- comes from
# retarget.obstacles.segments.bone_clearance: bones are capsules of radius BONE_RADIUS_M,
# each sampled along its whole segment and refined around its closest sample.


class Closest(NamedTuple):
    """Closest approach of each bone to the nearest obstacle (frames last).

    violation : (K, F) float [m], ``threshold - dist`` of that obstacle (> 0: too close)
    dist : (K, F) float [m], the bone's clearance (inf: no obstacle measured)
    normal : (K, 3, F) float, unit outward normal there
    point : (K, 3, F) float [file units], where on the bone axis
    fraction : (K, F) float in [0, 1], where along the bone
    """

    violation: np.ndarray
    dist: np.ndarray
    normal: np.ndarray
    point: np.ndarray
    fraction: np.ndarray


def closest_per_bone(obstacles, start: np.ndarray, end: np.ndarray, mpu: float, cutoff: float | None = None) -> Closest:
    """:func:`bone_clearance` of bone segments given frames last [file units].

    start, end : (K, 3, F) [file units]; cutoff : [m], see ``Obstacle.query`` (points
        farther than that from an obstacle's bounds get a lower bound: enough to know
        they neither penetrate nor come within a threshold below the cutoff)
    """
    K, _, F = start.shape
    if not obstacles or K == 0:
        inf = np.full((K, F), np.inf)
        return Closest(-inf, inf, np.zeros((K, 3, F)), np.array(start), np.zeros((K, F)))
    from ..obstacles.segments import bone_clearance  # here: a job without obstacles never loads them

    r = bone_clearance(start.transpose(2, 0, 1) * mpu, end.transpose(2, 0, 1) * mpu, obstacles, cutoff=cutoff)
    thr = np.array([ob.threshold for ob in obstacles] + [0.0], dtype=np.float64)[r.obstacle]  # -1: none
    return Closest(
        violation=(thr - r.clearance).T, dist=r.clearance.T, normal=r.normal.transpose(1, 2, 0),
        point=(r.point / mpu).transpose(1, 2, 0), fraction=r.fraction.T,
    )


def search_cutoff(obstacles) -> float:
    """[m] the cutoff for the solver's queries: beyond every obstacle's threshold."""
    return 2.0 * max((ob.threshold for ob in obstacles), default=0.0) + 0.05


def chain_bones_with_length(sk: Skeleton, pr: Problem, slots) -> np.ndarray:
    slots = np.asarray(slots, dtype=np.int64)
    return slots[sk.length[pr.bones[slots]] > 0]


def bone_clearances(sk: Skeleton, motion, bones, obstacles, chunk: int = 4096) -> np.ndarray:
    """Per-frame clearance of each bone's segment, (T, K) [m] (inf without obstacles).

    bones : (K,) bone indices (bones of zero length get inf)
    """
    T, bones = motion.n_frames, np.asarray(bones, dtype=np.int64)
    out = np.full((T, len(bones)), np.inf)
    keep = np.flatnonzero(sk.length[bones] > 0)
    if not obstacles or len(keep) == 0:
        return out
    from ..obstacles.segments import bone_clearance

    mpu = sk.metres_per_unit
    for a in range(0, T, chunk):
        sl = slice(a, min(T, a + chunk))
        pose = motion_fk(sk, motion, frames=sl)
        r = bone_clearance(pose.start[:, bones[keep]] * mpu, pose.end[:, bones[keep]] * mpu, obstacles)
        out[sl, keep] = r.clearance
    return out
