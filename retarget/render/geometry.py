"""Pure-numpy geometry for previews: bone transforms, the fixed camera, the floor.

Nothing here touches OpenGL, so it is importable and testable without a GL context.
The world is the ASF/AMC world drawn in metres, up along ``retarget.skeleton.UP_AXIS``
(Y, as for CMU); the floor functions work in its x-z plane, at a height along Y.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from ..skeleton import UP_AXIS

UP = np.eye(3)[UP_AXIS]  # the world's up (retarget.skeleton.UP_AXIS): the floor and the camera's tilt


def segment_transforms(starts, ends, rest_length) -> np.ndarray:
    """Node poses that carry a z-aligned primitive centred at the origin onto segments.

    starts, ends : (..., B, 3) float [m] segment end points
    rest_length : (B,) float [m] the primitive's own length along z (> 0)
    Returns (..., B, 4, 4) float: rotation taking +z onto ``ends - starts`` (the minimal
    rotation; capsules are round, so the twist about the axis does not matter), a
    scale along z of ``|ends - starts| / rest_length`` (1 unless a bone stretches) and
    a translation to the segment's midpoint.
    """
    starts = np.asarray(starts, dtype=np.float64)
    ends = np.asarray(ends, dtype=np.float64)
    d = ends - starts
    n = np.linalg.norm(d, axis=-1)
    u = d / np.where(n > 0, n, 1.0)[..., None]
    u[n == 0] = (0.0, 0.0, 1.0)
    # Rodrigues for the rotation z -> u: R = I + [v]x + [v]x^2 / (1 + c), v = z x u.
    c = u[..., 2]
    vx, vy = -u[..., 1], u[..., 0]
    k = 1.0 / np.maximum(1.0 + c, 1e-12)
    R = np.zeros(d.shape[:-1] + (3, 3))
    R[..., 0, 0] = 1.0 - k * vy * vy
    R[..., 0, 1] = k * vx * vy
    R[..., 0, 2] = vy
    R[..., 1, 0] = k * vx * vy
    R[..., 1, 1] = 1.0 - k * vx * vx
    R[..., 1, 2] = -vx
    R[..., 2, 0] = -vy
    R[..., 2, 1] = vx
    R[..., 2, 2] = 1.0 - k * (vx * vx + vy * vy)
    flip = c < -1.0 + 1e-9  # u = -z: half turn about x
    R[flip] = np.diag([1.0, -1.0, -1.0])
    M = np.zeros(d.shape[:-1] + (4, 4))
    M[..., :3, :3] = R
    M[..., :3, 2] *= (n / np.asarray(rest_length, dtype=np.float64))[..., None]
    M[..., :3, 3] = 0.5 * (starts + ends)
    M[..., 3, 3] = 1.0
    return M


def translations(points) -> np.ndarray:
    """(..., N, 3) [m] -> (..., N, 4, 4) pure translations."""
    points = np.asarray(points, dtype=np.float64)
    M = np.zeros(points.shape[:-1] + (4, 4))
    M[..., [0, 1, 2, 3], [0, 1, 2, 3]] = 1.0
    M[..., :3, 3] = points
    return M


class Camera(NamedTuple):
    """A fixed perspective camera.

    pose : (4, 4) float, camera-to-world (looks along its -z, +y up: OpenGL / pyrender)
    yfov : vertical field of view [rad]
    znear, zfar : clip distances [m]
    """

    pose: np.ndarray
    yfov: float
    znear: float
    zfar: float


def look_at(eye, target, up=UP) -> np.ndarray:
    """Camera-to-world (4, 4) for a camera at ``eye`` looking at ``target``."""
    eye, target = np.asarray(eye, float), np.asarray(target, float)
    back = eye - target
    back /= np.linalg.norm(back)
    right = np.cross(up, back)
    if np.linalg.norm(right) < 1e-9:  # looking straight down/up
        right = np.array([1.0, 0.0, 0.0])
    right /= np.linalg.norm(right)
    true_up = np.cross(back, right)
    M = np.eye(4)
    M[:3, 0], M[:3, 1], M[:3, 2], M[:3, 3] = right, true_up, back, eye
    return M


def view_direction(root_xz, elevation_deg=20.0, default_azimuth_deg=30.0) -> np.ndarray:
    """Unit vector from the scene centre towards the camera.

    root_xz : (T, 2) float [m] horizontal root path. When the path spans more than
    0.5 m the camera looks across its main direction (a walk is seen from the side);
    otherwise from ``default_azimuth_deg`` about +y, measured from +z (a 3/4 view).
    The camera is raised by ``elevation_deg``.
    """
    root_xz = np.asarray(root_xz, float)
    centred = root_xz - root_xz.mean(axis=0)
    azimuth = np.radians(default_azimuth_deg)
    horizontal = np.array([np.sin(azimuth), np.cos(azimuth)])  # (x, z)
    if len(root_xz) > 1 and np.ptp(root_xz, axis=0).max() > 0.5:
        _, _, vt = np.linalg.svd(centred, full_matrices=False)
        travel = vt[0]
        side = np.array([-travel[1], travel[0]])
        # Of the two sides, take the one nearer the default view, so the choice is stable.
        horizontal = side if side @ horizontal >= 0 else -side
    e = np.radians(elevation_deg)
    v = np.array([horizontal[0] * np.cos(e), np.sin(e), horizontal[1] * np.cos(e)])
    return v / np.linalg.norm(v)


def fit_camera(points, aspect: float, direction, yfov=np.radians(40.0), margin=1.08) -> Camera:
    """The nearest camera along ``direction`` that sees every point.

    points : (N, 3) float [m] everything that must stay in view (all joints on all
        frames, obstacles' bounds, targets)
    aspect : width / height
    direction : (3,) unit vector from the centre of the points' bounds towards the camera
    For each point (camera-frame offsets x right, y up, z towards the camera from the
    centre) the distance d must satisfy ``|x| <= (d - z) tan(hfov/2)`` and the same for
    y with the vertical fov; d is the largest such bound times ``margin``.
    """
    points = np.asarray(points, float).reshape(-1, 3)
    points = points[np.isfinite(points).all(axis=1)]
    if len(points) == 0:
        points = np.zeros((1, 3))
    lo, hi = points.min(axis=0), points.max(axis=0)
    centre = 0.5 * (lo + hi)
    pose = look_at(centre + direction, centre)
    q = points - centre
    x, y, z = q @ pose[:3, 0], q @ pose[:3, 1], q @ pose[:3, 2]
    ty = np.tan(yfov / 2.0)
    tx = ty * aspect
    need = np.maximum(z + np.abs(x) / tx, z + np.abs(y) / ty)
    d = max(float(need.max()) * margin, 0.5)
    pose = look_at(centre + d * np.asarray(direction, float), centre)
    radius = float(np.linalg.norm(hi - lo)) / 2.0
    return Camera(pose=pose, yfov=float(yfov), znear=max(0.01, 0.02 * d), zfar=d + 4.0 * radius + 20.0)


def project(camera: Camera, size, points) -> tuple[np.ndarray, np.ndarray]:
    """World points onto the image of ``camera``, the way pyrender draws them.

    size : (width, height) [px]; points : (N, 3) float [m]
    Returns pixel coordinates (N, 2) float (column, row; pixel (0, 0)'s centre is at
    0, 0, so they index the image directly after rounding) and the depth (N,) float [m]
    along the view direction (> 0 in front of the camera).
    """
    w, h = float(size[0]), float(size[1])
    inv = np.linalg.inv(camera.pose)
    q = np.asarray(points, float).reshape(-1, 3) @ inv[:3, :3].T + inv[:3, 3]
    depth = -q[:, 2]
    ty = np.tan(camera.yfov / 2.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        x = q[:, 0] / depth / (ty * w / h)
        y = q[:, 1] / depth / ty
    px = np.stack([(x + 1.0) / 2.0 * w - 0.5, (1.0 - y) / 2.0 * h - 0.5], axis=-1)
    return px, depth


def metres_per_pixel(camera: Camera, height_px: int, depth_m: float) -> float:
    """Size [m] of one pixel at ``depth_m`` in front of ``camera`` (an image ``height_px`` tall)."""
    return 2.0 * float(depth_m) * np.tan(camera.yfov / 2.0) / float(height_px)


def floor_homography(camera: Camera, size, height: float, origin_xz, px_per_m: float,
                     supersample: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """The map from image pixels to a floor texture, for Pillow's perspective transform.

    A point (x, y) of a ``size`` image of ``camera`` (continuous, Pillow's convention:
    pixel (0, 0) spans [0, 1) x [0, 1); with ``supersample`` s, of an image s times
    larger) sees, along its ray, the plane y = ``height`` at world (X, Z); a texture on
    that plane with its corner at ``origin_xz`` [m], ``px_per_m`` pixels a metre, holds
    it at u = (X - X0) * px_per_m, v = (Z - Z0) * px_per_m (continuous, likewise). Both
    are ratios of linear functions of (x, y).
    Returns coeffs (8,) float, (a, b, c, d, e, f, g, h) with u = (a x + b y + c) /
    (g x + h y + 1) and v likewise with (d, e, f), and below (3,) float: the ray meets
    the floor where ``below @ (x, y, 1) < 0`` (under the horizon).
    """
    w, h = float(size[0]), float(size[1])
    ty = np.tan(camera.yfov / 2.0)
    tx = ty * w / h
    s = float(supersample)
    # the ray through image point (x, y) in camera coordinates, as M @ (x, y, 1)
    M = np.array([[2.0 * tx / (w * s), 0.0, -tx],
                  [0.0, -2.0 * ty / (h * s), ty],
                  [0.0, 0.0, -1.0]])
    N = camera.pose[:3, :3] @ M  # world ray direction
    eye = camera.pose[:3, 3]
    lift = float(height) - eye[1]
    den = N[1]
    u = px_per_m * (eye[0] * den + lift * N[0] - origin_xz[0] * den)
    v = px_per_m * (eye[2] * den + lift * N[2] - origin_xz[1] * den)
    norm = den[2] if abs(den[2]) > 1e-12 else 1e-12
    return np.concatenate([u / norm, v / norm, den[:2] / norm]), den


def checker_parity(xz, tile: float) -> np.ndarray:
    """(...) int 0/1: which of the two colours :func:`checker_floor` gives the tile under ``xz`` (..., 2) [m]."""
    i = np.floor(np.asarray(xz, float) / tile).astype(np.int64)
    return (i[..., 0] + i[..., 1]) % 2


def follow_poses(centres, direction, width_m: float, aspect: float, yfov=np.radians(40.0)) -> np.ndarray:
    """Camera-to-world poses (T, 4, 4) of a camera that follows ``centres``.

    centres : (T, 3) float [m] the point to look at on each frame
    direction : (3,) unit vector from the point towards the camera (kept on every frame)
    width_m : [m] width of the world seen at the point's depth, i.e. the camera's
        distance is ``width_m / 2 / tan(hfov / 2)``
    """
    centres = np.asarray(centres, float).reshape(-1, 3)
    direction = np.asarray(direction, float)
    d = 0.5 * float(width_m) / (np.tan(yfov / 2.0) * float(aspect))
    return np.stack([look_at(c + d * direction, c) for c in centres]) if len(centres) else np.zeros((0, 4, 4))


def checker_floor(lo_xz, hi_xz, height: float, tile: float = 0.5, colours=((0.82, 0.82, 0.80), (0.70, 0.70, 0.68))):
    """A checkerboard floor (the grid) as triangle arrays, square tiles of ``tile`` [m].

    lo_xz, hi_xz : (2,) float [m] area to cover (rounded outwards to whole tiles)
    height : [m] y of the floor
    Returns vertices (4N, 3) float, faces (2N, 3) int, face_colours (2N, 3) float in [0, 1].
    """
    i0 = np.floor(np.asarray(lo_xz, float) / tile).astype(int)
    i1 = np.ceil(np.asarray(hi_xz, float) / tile).astype(int)
    ix, iz = np.meshgrid(np.arange(i0[0], i1[0]), np.arange(i0[1], i1[1]), indexing="ij")
    ix, iz = ix.ravel(), iz.ravel()
    x0, z0 = ix * tile, iz * tile
    corners = np.stack(
        [np.stack([x0, z0], -1), np.stack([x0, z0 + tile], -1),
         np.stack([x0 + tile, z0 + tile], -1), np.stack([x0 + tile, z0], -1)], axis=1
    )  # (N, 4, 2), counter-clockwise seen from +y
    verts = np.empty((len(ix), 4, 3))
    verts[..., 0], verts[..., 1], verts[..., 2] = corners[..., 0], height, corners[..., 1]
    base = 4 * np.arange(len(ix))[:, None]
    faces = np.concatenate([base + [0, 1, 2], base + [0, 2, 3]])
    parity = (ix + iz) % 2
    colour = np.asarray(colours, float)[np.concatenate([parity, parity])]
    return verts.reshape(-1, 3), faces, colour
