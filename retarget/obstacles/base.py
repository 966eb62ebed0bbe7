"""The obstacle interface: signed clearance of world points, positive outside.

Sign convention (one place for the whole package): ``dist > 0`` outside the solid,
``dist < 0`` inside (penetration depth), ``0`` on the surface; ``normal`` is the unit
outward direction, the gradient of ``dist`` (it points away from the solid on both
sides). Everything is in metres, in the ASF/AMC world (Y up for CMU).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from ..settings import Rule, rule

REPULSIONS = ("bone", "seed")
DEFAULT_THRESHOLD_M = 0.10
#: The rules of an obstacle's values, written once: an object built from Python raises
#: ValueError("sphere radius must be > 0 [m], got 0"), an ``[[obstacles]]`` entry a
#: ConfigError naming its key (``obstacles/config.py``).
LENGTH_M = rule(lambda v: math.isfinite(v) and v > 0, "must be > 0 [m]")
THRESHOLD_M = rule(lambda v: math.isfinite(v) and v >= 0, "must be >= 0 [m]")
EXTENT_M = rule(lambda v: all(x > 0 for x in v), "must be > 0 on every axis [m]")
NONZERO = Rule(lambda v: any(x != 0 for x in v), "must be non-zero")
BONE_RADIUS_M = 0.03
SAMPLES_PER_BONE = 8


class Clearance(NamedTuple):
    """Result of :meth:`Obstacle.query`.

    dist : (N,) float [m], signed clearance (positive outside); where ``exact`` is
        False it is a lower bound (the distance to the obstacle's bounds)
    normal : (N, 3) float, unit outward direction (gradient of ``dist``)
    exact : (N,) bool, False for points pruned by the bounds test ("far")
    """

    dist: np.ndarray
    normal: np.ndarray
    exact: np.ndarray


def as_points(points) -> np.ndarray:
    """``points`` as a (N, 3) float64 array, or a ValueError naming the shape."""
    p = np.asanyarray(points, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 3:
        raise ValueError(f"points must be (N, 3) [m], got shape {p.shape}")
    return p


def unit(v: np.ndarray, fallback=(0.0, 1.0, 0.0)) -> np.ndarray:
    """Rows of ``v`` (N, 3) scaled to unit length; zero rows become ``fallback``."""
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    out = np.divide(v, n, out=np.zeros_like(v), where=n > 0)
    zero = n[..., 0] == 0
    if np.any(zero):
        out[zero] = fallback
    return out


def box_distance(points: np.ndarray, lo: np.ndarray, hi: np.ndarray):
    """Exact signed distance and outward normal of an axis-aligned box [lo, hi].

    points : (N, 3) float [m]; lo, hi : (3,) float [m] (infinite sides allowed)
    returns : dist (N,), normal (N, 3)
    """
    below, above = lo - points, points - hi  # (N, 3); infinite sides never win
    excess = np.maximum(below, above)  # > 0 on the axes where the point is outside
    sgn = np.where(above >= below, 1.0, -1.0)
    outside = np.maximum(excess, 0.0)
    d_out = np.linalg.norm(outside, axis=1)
    d_in = np.max(excess, axis=1)
    dist = np.where(d_out > 0, d_out, d_in)
    normal = sgn * outside
    inside = d_out <= 0
    if np.any(inside):
        k = np.argmax(excess[inside], axis=1)
        n_in = np.zeros((int(inside.sum()), 3))
        n_in[np.arange(len(k)), k] = sgn[inside, k]
        normal[inside] = n_in
    return dist, unit(normal)


class Obstacle:
    """Base of every obstacle (analytic Sphere/Box/Capsule/Plane and Mesh).

    Subclasses are frozen dataclasses with fields ``name``, ``threshold`` [m] and
    ``repulsion`` ("bone" | "seed") and implement ``_distance(points)`` (exact).
    """

    name: str
    threshold: float
    repulsion: str

    def _check_common(self):
        if not THRESHOLD_M.passes(self.threshold):
            raise ValueError(f"obstacle {self.name!r}: threshold {THRESHOLD_M.message(self.threshold)}")
        if self.repulsion not in REPULSIONS:
            raise ValueError(
                f"obstacle {self.name!r}: unknown repulsion {self.repulsion!r}; choices: {', '.join(REPULSIONS)}"
            )

    #: whether :meth:`query` prunes by the bounds under a cutoff (not worth it where the
    #: exact distance costs no more than the bounds test: the analytic primitives)
    prune = True

    def _distance(self, points: np.ndarray):  # pragma: no cover - abstract
        raise NotImplementedError

    def query(self, points, cutoff: float | None = None) -> Clearance:
        """Signed clearance of points, optionally pruned by the bounds.

        points : (N, 3) float [m]
        cutoff : [m] or None; points whose distance to :meth:`bounds` exceeds it get
            that distance (a lower bound) and ``exact = False``. None = exact everywhere.
        """
        p = as_points(points)
        dist = np.empty(len(p))
        normal = np.empty((len(p), 3))
        exact = np.ones(len(p), bool)
        if cutoff is not None and self.prune and len(p):
            b = self.bounds()
            bd, bn = box_distance(p, b[0], b[1])
            exact = bd <= cutoff
            dist[~exact], normal[~exact] = bd[~exact], bn[~exact]
        if np.any(exact):
            d, n = self._distance(p[exact])
            dist[exact], normal[exact] = d, n
        return Clearance(dist, normal, exact)

    def clearance(self, points, cutoff: float | None = None):
        """Signed distance (N,) [m] (positive outside) and outward normal (N, 3) of points (N, 3) [m]."""
        r = self.query(points, cutoff)
        return r.dist, r.normal

    def bounds(self) -> np.ndarray:  # pragma: no cover - abstract
        """(2, 3) float [m] axis-aligned bounds (infinite for unbounded shapes)."""
        raise NotImplementedError

    def to_trimesh(self):  # pragma: no cover - abstract
        """A trimesh.Trimesh of the surface, for rendering."""
        raise NotImplementedError
