"""Clearance of whole bone segments (not only joints) against obstacles.

Each bone is a capsule of radius ``radius`` around its segment start-end. Its
clearance is ``min over the segment of dist(point) - radius``, found by sampling
``samples`` evenly spaced points (ends included) and then refining the best sample
with one parabola step through it and its two neighbours, evaluated exactly. For a
plane (and any obstacle whose distance is linear along the bone) the end samples
are exact; for smooth curved obstacles the refinement leaves an error of order
``(h/2)^4`` (h = bone length / (samples - 1)); only a feature narrower than ``h``
(a thin edge poking between two samples) can be missed by up to its protrusion.
"""

from __future__ import annotations

from typing import NamedTuple, Sequence

import numpy as np

from .base import BONE_RADIUS_M, SAMPLES_PER_BONE, Obstacle


class BoneClearance(NamedTuple):
    """Per frame and bone, the closest approach to any obstacle.

    clearance : (T, J) float [m], positive = free, negative = penetration depth
        (inf for bones not measured or without obstacles)
    point : (T, J, 3) float [m], where on the bone axis the minimum occurs
    normal : (T, J, 3) float, unit outward direction of the obstacle there (0 if none)
    fraction : (T, J) float in [0, 1], position of ``point`` along start -> end
    obstacle : (T, J) int, index of the nearest obstacle (-1 if none)
    """

    clearance: np.ndarray
    point: np.ndarray
    normal: np.ndarray
    fraction: np.ndarray
    obstacle: np.ndarray


def _nearest(obstacles, P, cutoff):
    """Min over obstacles of the clearance of points P (N, 3) -> dist (N,), normal (N, 3), which (N,)."""
    dist = np.full(len(P), np.inf)
    normal = np.zeros((len(P), 3))
    which = np.full(len(P), -1, np.int64)
    for k, ob in enumerate(obstacles):
        d, n = ob.clearance(P, cutoff=cutoff)
        better = d < dist
        dist[better], normal[better], which[better] = d[better], n[better], k
    return dist, normal, which


def bone_clearance(starts, ends, obstacles: Sequence[Obstacle], radius: float = BONE_RADIUS_M,
                   samples: int = SAMPLES_PER_BONE, bones=None, cutoff: float | None = None) -> BoneClearance:
    """Minimum clearance along every bone segment over all obstacles, batched over frames.

    starts, ends : (T, J, 3) float [m] bone start and end points (FK * metres_per_unit)
    obstacles : Obstacle objects
    radius : [m] bone radius subtracted from the axis distance
    samples : points per bone (>= 3), ends included
    bones : indices of the bones to measure (default all)
    cutoff : [m] passed to ``Obstacle.query``: obstacles farther than this from a
        point's bounds box report a lower bound (fast path for the IK loop)
    """
    starts = np.asanyarray(starts, dtype=np.float64)
    ends = np.asanyarray(ends, dtype=np.float64)
    if starts.ndim != 3 or starts.shape[2] != 3 or ends.shape != starts.shape:
        raise ValueError(f"starts and ends must both be (T, J, 3) [m], got {starts.shape} and {ends.shape}")
    if samples < 3:
        raise ValueError(f"samples must be >= 3, got {samples}")
    T, J, _ = starts.shape
    out = BoneClearance(np.full((T, J), np.inf), starts.copy(), np.zeros((T, J, 3)), np.zeros((T, J)),
                        np.full((T, J), -1, np.int64))
    idx = np.arange(J) if bones is None else np.asarray(bones, dtype=np.int64)
    if not len(obstacles) or not len(idx) or not T:
        return out
    a, b = starts[:, idx], ends[:, idx]  # (T, B, 3)
    B = len(idx)
    u = np.linspace(0.0, 1.0, samples)
    h = u[1]
    P = a[:, :, None] + u[None, None, :, None] * (b - a)[:, :, None]  # (T, B, S, 3)
    dist, normal, which = _nearest(obstacles, P.reshape(-1, 3), cutoff)
    dist = dist.reshape(T, B, samples)
    i = np.argmin(dist, axis=2)  # (T, B)
    c = np.clip(i, 1, samples - 2)
    take = lambda k: np.take_along_axis(dist, k[..., None], axis=2)[..., 0]  # noqa: E731
    dm, d0, dp = take(c - 1), take(c), take(c + 1)
    curv = dm - 2.0 * d0 + dp
    with np.errstate(divide="ignore", invalid="ignore"):
        vertex = u[c] + 0.5 * h * (dm - dp) / curv
    ui = u[i]
    ok = np.isfinite(vertex) & (curv > 0)
    ustar = np.clip(np.where(ok, vertex, ui), np.maximum(ui - h, 0.0), np.minimum(ui + h, 1.0))
    best_d = take(i)
    flat = (np.arange(T * B) * samples + i.reshape(-1))
    best_n = normal[flat].reshape(T, B, 3)
    best_w = which[flat].reshape(T, B)
    refine = ok & (ustar != ui)
    if np.any(refine):
        Q = a[refine] + ustar[refine, None] * (b - a)[refine]
        qd, qn, qw = _nearest(obstacles, Q, cutoff)
        gain = qd < best_d[refine]
        sel = np.flatnonzero(refine.reshape(-1))[gain]
        best_d.reshape(-1)[sel] = qd[gain]
        best_n.reshape(-1, 3)[sel] = qn[gain]
        best_w.reshape(-1)[sel] = qw[gain]
        ui = ui.copy()
        ui.reshape(-1)[sel] = ustar[refine][gain]
    out.clearance[:, idx] = best_d - radius
    out.point[:, idx] = a + ui[..., None] * (b - a)
    out.normal[:, idx] = best_n
    out.fraction[:, idx] = ui
    out.obstacle[:, idx] = best_w
    return out


def motion_bone_clearance(sk, motion, obstacles: Sequence[Obstacle], **kw) -> BoneClearance:
    """:func:`bone_clearance` of a Motion on its skeleton (runs FK, converts to metres)."""
    from ..kinematics import motion_fk

    pose = motion_fk(sk, motion)
    m = sk.metres_per_unit
    return bone_clearance(pose.start * m, pose.end * m, obstacles, **kw)


def frame_clearance(result: BoneClearance) -> np.ndarray:
    """(T,) float [m], the smallest bone clearance on each frame (inf: nothing measured)."""
    return result.clearance.min(axis=1) if result.clearance.shape[1] else np.full(len(result.clearance), np.inf)


def penetrating_frames(min_clearance_m, tolerance_m: float = 0.0) -> np.ndarray:
    """(P,) int, frames whose minimum clearance is below ``-tolerance_m`` (a bone inside an obstacle)."""
    return np.flatnonzero(np.asarray(min_clearance_m) < -tolerance_m)
