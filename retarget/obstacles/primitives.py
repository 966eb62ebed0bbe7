"""Analytic obstacles with exact signed distance: sphere, box, capsule, plane.

Each is a frozen dataclass; arrays are [m] in the world. ``_distance`` is exact and
vectorized over points; the normal is the gradient of the signed distance (unit,
outward). Where the gradient is undefined (a sphere's centre, a capsule's axis, a
box's medial planes) a valid one-sided direction is returned.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .base import DEFAULT_THRESHOLD_M, EXTENT_M, LENGTH_M, NONZERO, Obstacle, box_distance, unit

PLANE_RENDER_SIZE_M = 4.0


def _vec(value, what: str, shape=(3,)) -> np.ndarray:
    a = np.array(value, dtype=np.float64)
    if a.shape != shape or not np.all(np.isfinite(a)):
        raise ValueError(f"{what} must be {shape} finite floats [m], got {value!r}")
    a.flags.writeable = False
    return a


def _positive(value, what: str) -> float:
    v = float(value)
    if not LENGTH_M.passes(v):
        raise ValueError(f"{what} {LENGTH_M.message(value)}")
    return v


def _transform(rotation: np.ndarray, translation: np.ndarray) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = rotation, translation
    return T


@dataclass(frozen=True, eq=False)
class Sphere(Obstacle):
    """A solid ball: ``dist = |p - center| - radius``."""

    prune = False  # exact and analytic: cheaper than the bounds test

    center: np.ndarray
    radius: float
    name: str = "sphere"
    threshold: float = DEFAULT_THRESHOLD_M
    repulsion: str = "bone"

    def __post_init__(self):
        object.__setattr__(self, "center", _vec(self.center, "sphere center"))
        object.__setattr__(self, "radius", _positive(self.radius, "sphere radius"))
        self._check_common()

    def _distance(self, points):
        d = points - self.center
        r = np.linalg.norm(d, axis=1)
        return r - self.radius, unit(d)

    def segment_distance(self, a, b):
        """Exact clearance of segments a-b ((N, 3) each [m]): the closest point of each
        segment to the centre (the projection, clipped to the segment).

        returns : dist (N,) [m], normal (N, 3), fraction (N,) in [0, 1] along a -> b
        """
        ab = b - a
        L2 = np.einsum("ij,ij->i", ab, ab)
        with np.errstate(divide="ignore", invalid="ignore"):
            t = np.where(L2 > 0, np.einsum("ij,ij->i", self.center - a, ab) / L2, 0.0)
        t = np.clip(t, 0.0, 1.0)
        d, n = self._distance(a + t[:, None] * ab)
        return d, n, t

    def bounds(self):
        return np.stack([self.center - self.radius, self.center + self.radius])

    def to_trimesh(self):
        import trimesh

        m = trimesh.creation.icosphere(subdivisions=3, radius=self.radius)
        m.apply_translation(self.center)
        return m


@dataclass(frozen=True, eq=False)
class Box(Obstacle):
    """A solid oriented box: ``size`` full extents along its own axes.

    rotation : (3, 3) box-to-world rotation (config ``rotate`` = degrees, XYZ order)
    """

    prune = False  # exact and analytic: cheaper than the bounds test

    center: np.ndarray
    size: np.ndarray
    rotation: np.ndarray = field(default_factory=lambda: np.eye(3))
    name: str = "box"
    threshold: float = DEFAULT_THRESHOLD_M
    repulsion: str = "bone"

    def __post_init__(self):
        object.__setattr__(self, "center", _vec(self.center, "box center"))
        size = _vec(self.size, "box size")
        if not EXTENT_M.passes(size):
            raise ValueError(f"box size {EXTENT_M.message(self.size)}")
        object.__setattr__(self, "size", size)
        R = _vec(self.rotation, "box rotation", (3, 3))
        if not np.allclose(R @ R.T, np.eye(3), atol=1e-9) or np.linalg.det(R) < 0:
            raise ValueError("box rotation must be a proper rotation matrix")
        object.__setattr__(self, "rotation", R)
        self._check_common()

    def _distance(self, points):
        local = (points - self.center) @ self.rotation  # R^T (p - c), row vectors
        half = 0.5 * self.size
        d, n = box_distance(local, -half, half)
        return d, n @ self.rotation.T

    def bounds(self):
        ext = np.abs(self.rotation) @ (0.5 * self.size)
        return np.stack([self.center - ext, self.center + ext])

    def to_trimesh(self):
        import trimesh

        return trimesh.creation.box(extents=self.size, transform=_transform(self.rotation, self.center))


@dataclass(frozen=True, eq=False)
class Capsule(Obstacle):
    """A solid capsule: points within ``radius`` of the segment a-b."""

    prune = False  # exact and analytic: cheaper than the bounds test

    a: np.ndarray
    b: np.ndarray
    radius: float
    name: str = "capsule"
    threshold: float = DEFAULT_THRESHOLD_M
    repulsion: str = "bone"

    def __post_init__(self):
        object.__setattr__(self, "a", _vec(self.a, "capsule a"))
        object.__setattr__(self, "b", _vec(self.b, "capsule b"))
        object.__setattr__(self, "radius", _positive(self.radius, "capsule radius"))
        self._check_common()

    def _distance(self, points):
        ab = self.b - self.a
        L2 = float(ab @ ab)
        t = np.zeros(len(points)) if L2 == 0 else np.clip((points - self.a) @ ab / L2, 0.0, 1.0)
        d = points - (self.a + t[:, None] * ab)
        # On the axis itself any direction perpendicular to it is a valid gradient.
        side = np.cross(ab, [1.0, 0.0, 0.0]) if np.abs(ab[1:]).sum() > 0 else np.array([0.0, 1.0, 0.0])
        return np.linalg.norm(d, axis=1) - self.radius, unit(d, fallback=side / np.linalg.norm(side))

    def bounds(self):
        lo, hi = np.minimum(self.a, self.b), np.maximum(self.a, self.b)
        return np.stack([lo - self.radius, hi + self.radius])

    def to_trimesh(self):
        import trimesh

        ab = self.b - self.a
        L = float(np.linalg.norm(ab))
        m = trimesh.creation.capsule(height=L, radius=self.radius)  # along z, centred
        z = ab / L if L > 0 else np.array([0.0, 0.0, 1.0])
        R = trimesh.geometry.align_vectors([0.0, 0.0, 1.0], z)
        R[:3, 3] = 0.5 * (self.a + self.b)
        m.apply_transform(R)
        return m


@dataclass(frozen=True, eq=False)
class Plane(Obstacle):
    """A solid half-space: everything behind the plane through ``point`` facing ``normal``.

    ``dist = (p - point) . n`` with ``n`` the unit normal; a floor is
    ``Plane(point=(0, 0, 0), normal=(0, 1, 0))`` (Y up).
    """

    prune = False  # exact and analytic: cheaper than the bounds test

    point: np.ndarray
    normal: np.ndarray
    name: str = "plane"
    threshold: float = DEFAULT_THRESHOLD_M
    repulsion: str = "bone"

    def __post_init__(self):
        object.__setattr__(self, "point", _vec(self.point, "plane point"))
        n = _vec(self.normal, "plane normal")
        norm = float(np.linalg.norm(n))
        if norm == 0:  # also for a normal too small to square: it has no direction
            raise ValueError(f"plane normal {NONZERO.message(n)}")
        n = n / norm
        n.flags.writeable = False
        object.__setattr__(self, "normal", n)
        self._check_common()

    def _distance(self, points):
        d = (points - self.point) @ self.normal
        return d, np.broadcast_to(self.normal, points.shape).copy()

    def segment_distance(self, a, b):
        """Exact clearance of segments a-b ((N, 3) each [m]): the distance is linear along
        a segment, so its smaller end.

        returns : dist (N,) [m], normal (N, 3), fraction (N,) in {0, 1} along a -> b
        """
        da, _ = self._distance(a)
        db, n = self._distance(b)
        t = (db < da).astype(np.float64)
        return np.minimum(da, db), n, t

    def bounds(self):
        # A half-space is bounded only along an axis-aligned normal.
        lo, hi = np.full(3, -np.inf), np.full(3, np.inf)
        k = int(np.argmax(np.abs(self.normal)))
        if np.count_nonzero(self.normal) == 1:
            if self.normal[k] > 0:
                hi[k] = self.point[k]
            else:
                lo[k] = self.point[k]
        return np.stack([lo, hi])

    def to_trimesh(self):
        """A square of PLANE_RENDER_SIZE_M around ``point`` (the half-space itself is infinite)."""
        import trimesh

        s = 0.5 * PLANE_RENDER_SIZE_M
        v = np.array([[-s, -s, 0], [s, -s, 0], [s, s, 0], [-s, s, 0]], float)
        m = trimesh.Trimesh(v, [[0, 1, 2], [0, 2, 3]], process=False)
        R = trimesh.geometry.align_vectors([0.0, 0.0, 1.0], self.normal)
        R[:3, 3] = self.point
        m.apply_transform(R)
        return m
