"""Clearance of whole bone segments (not only joints) against obstacles.

Each bone is a capsule of radius ``radius`` around its segment start-end. Its
clearance is ``min over the segment of dist(point) - radius``. Obstacles with an exact
segment distance (``segment_distance``: Sphere, Plane) give it in closed form; for the
others (Box, Capsule, Mesh) it is found by sampling
``samples`` evenly spaced points (ends included, default 8), then refining around the
best sample: one parabola step through it and its two neighbours, then
``refine_steps`` golden-section evaluations (default 10) of the bracket
``[u_best - h, u_best + h]`` (h = 1 / (samples - 1) of the bone), all evaluated
exactly. For a plane the end samples are already exact; for a distance that is
unimodal in the bracket (any convex obstacle, inside or out) the search narrows the
minimum's position to ``2h * 0.618^(refine_steps - 1)`` of the bone. What sampling can
miss is a feature narrower than ``h`` (a thin edge poking between two samples).
"""

from __future__ import annotations

from typing import NamedTuple, Sequence

import numpy as np

from .base import BONE_RADIUS_M, SAMPLES_PER_BONE, Obstacle

REFINE_STEPS = 10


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
                   samples: int = SAMPLES_PER_BONE, bones=None, cutoff: float | None = None,
                   refine_steps: int = REFINE_STEPS) -> BoneClearance:
    """Minimum clearance along every bone segment over all obstacles, batched over frames.

    starts, ends : (T, J, 3) float [m] bone start and end points (FK * metres_per_unit)
    obstacles : Obstacle objects
    radius : [m] bone radius subtracted from the axis distance
    samples : points per bone (>= 3), ends included
    bones : indices of the bones to measure (default all)
    cutoff : [m] passed to ``Obstacle.query``: obstacles farther than this from a
        point's bounds box report a lower bound, and only bones whose samples come
        within the cutoff are refined (fast path for the IK loop: the others are known
        to be clear by more than the cutoff, and their clearance is a lower bound)
    refine_steps : golden-section evaluations around the best sample (0 = samples and
        one parabola step only; each step costs one query of T x B points)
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
    exact = [k for k, ob in enumerate(obstacles) if hasattr(ob, "segment_distance")]
    sampled = [k for k in range(len(obstacles)) if k not in exact]
    best_d = np.full((T, B), np.inf)
    best_n = np.zeros((T, B, 3))
    best_w = np.full((T, B), -1, np.int64)
    ui = np.zeros((T, B))
    if sampled:
        best_d, best_n, best_w, ui = _sampled(a, b, [obstacles[k] for k in sampled], samples, cutoff, refine_steps)
        best_w = np.where(best_w >= 0, np.asarray(sampled)[np.maximum(best_w, 0)], -1)
    for k in exact:
        d, n, t = obstacles[k].segment_distance(a.reshape(-1, 3), b.reshape(-1, 3))
        gain = d.reshape(T, B) < best_d
        best_d[gain] = d.reshape(T, B)[gain]
        best_n[gain] = n.reshape(T, B, 3)[gain]
        best_w[gain] = k
        ui[gain] = t.reshape(T, B)[gain]
    out.clearance[:, idx] = best_d - radius
    out.point[:, idx] = a + ui[..., None] * (b - a)
    out.normal[:, idx] = best_n
    out.fraction[:, idx] = ui
    out.obstacle[:, idx] = best_w
    return out


def _sampled(a, b, obstacles, samples, cutoff, refine_steps):
    """Sampled and refined minimum over ``obstacles`` along segments a-b ((T, B, 3) [m]).

    returns : dist (T, B) [m] (axis distance, the bone radius not subtracted),
        normal (T, B, 3), which (T, B) index into ``obstacles``, fraction (T, B)
    """
    T, B, _ = a.shape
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
    ui = np.array(u[i])
    best_d = np.ascontiguousarray(take(i))
    flat = (np.arange(T * B) * samples + i.reshape(-1))
    best_n = normal[flat].reshape(T, B, 3)
    best_w = which[flat].reshape(T, B)
    ab = b - a

    # Under a cutoff only the bones whose samples came within it are refined: the others
    # are clear by more than the cutoff, which is all a caller with a cutoff asks.
    near = np.flatnonzero(best_d.reshape(-1) <= cutoff) if cutoff is not None else None

    def consider(uq):
        """Evaluate the bones at fractions uq (T, B); keep what beats the best so far."""
        nonlocal ui
        if near is None:
            qd, qn, qw = _nearest(obstacles, (a + uq[..., None] * ab).reshape(-1, 3), cutoff)
            qd = qd.reshape(T, B)
            gain = qd < best_d
            best_d[gain] = qd[gain]
            best_n[gain] = qn.reshape(T, B, 3)[gain]
            best_w[gain] = qw.reshape(T, B)[gain]
            ui = np.where(gain, uq, ui)
            return qd
        qd = np.full(T * B, np.inf)
        if len(near):
            pts = (a + uq[..., None] * ab).reshape(-1, 3)[near]
            d, n, w = _nearest(obstacles, pts, cutoff)
            qd[near] = d
            g = d < best_d.reshape(-1)[near]
            k = near[g]
            best_d.reshape(-1)[k] = d[g]
            best_n.reshape(-1, 3)[k] = n[g]
            best_w.reshape(-1)[k] = w[g]
            ui.reshape(-1)[k] = uq.reshape(-1)[k]
        return qd.reshape(T, B)

    lo, hi = np.maximum(ui - h, 0.0), np.minimum(ui + h, 1.0)
    ok = np.isfinite(vertex) & (curv > 0)
    if np.any(ok):
        consider(np.clip(np.where(ok, vertex, ui), lo, hi))
    if refine_steps > 0:
        # Golden-section search of the bracket around the best sample: exact in the
        # limit for a distance that is unimodal there (any convex obstacle, inside
        # or out), and it also finds kinks (box edges, where two obstacles meet)
        # that a parabola misses.
        g = (np.sqrt(5.0) - 1.0) / 2.0
        x1, x2 = hi - g * (hi - lo), lo + g * (hi - lo)
        f1, f2 = consider(x1), consider(x2)
        for _ in range(refine_steps - 1):
            left = f1 < f2
            hi = np.where(left, x2, hi)
            lo = np.where(left, lo, x1)
            xn = np.where(left, hi - g * (hi - lo), lo + g * (hi - lo))
            fn = consider(xn)
            x1, x2 = np.where(left, xn, x2), np.where(left, x1, xn)
            f1, f2 = np.where(left, fn, f2), np.where(left, f1, fn)
    return best_d, best_n, best_w, ui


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
