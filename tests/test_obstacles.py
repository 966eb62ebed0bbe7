"""Obstacles: analytic shapes vs brute force / trimesh, mesh distance vs trimesh, transforms."""

from __future__ import annotations

import pickle

import numpy as np
import pytest
import trimesh

from retarget.obstacles import Box, Capsule, Mesh, Plane, Sphere, from_trimesh, load_mesh
from retarget.obstacles.base import box_distance
from retarget.obstacles.config import rotation_from_degrees
from retarget.rotations import euler_matrix


def _fd_gradient(ob, P, h=1e-6):
    g = np.empty_like(P)
    for k in range(3):
        e = np.zeros(3)
        e[k] = h
        g[:, k] = (ob.clearance(P + e)[0] - ob.clearance(P - e)[0]) / (2 * h)
    return g


def _shell_points(rng, n, lo, hi, centre=(0.0, 0.0, 0.0)):
    d = rng.normal(size=(n, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    return np.asarray(centre) + d * rng.uniform(lo, hi, size=(n, 1))


SHAPES = {
    "sphere": lambda: Sphere((0.1, 1.0, -0.2), 0.3),
    "box": lambda: Box((0.2, 0.8, 0.1), (0.4, 0.2, 0.6), euler_matrix(np.radians([20, -35, 50]), "XYZ")),
    "capsule": lambda: Capsule((0.0, 0.5, 0.0), (0.3, 1.1, 0.2), 0.12),
}


@pytest.mark.parametrize("kind", sorted(SHAPES))
def test_analytic_matches_trimesh_signed_distance(kind, rng):
    ob = SHAPES[kind]()
    m = ob.to_trimesh() if kind != "capsule" else trimesh.creation.capsule(height=1.0, radius=0.12, count=[64, 64])
    if kind == "capsule":  # a fine tessellation of the same capsule (trimesh's is coarse by default)
        ab = ob.b - ob.a
        T = trimesh.geometry.align_vectors([0, 0, 1], ab / np.linalg.norm(ab))
        T[:3, 3] = 0.5 * (ob.a + ob.b)
        m = trimesh.creation.capsule(height=float(np.linalg.norm(ab)), radius=0.12, count=[96, 96])
        m.apply_transform(T)
    c = ob.bounds().mean(axis=0)
    P = c + rng.uniform(-0.6, 0.6, size=(400, 3))
    d, _ = ob.clearance(P)
    ref = -trimesh.proximity.signed_distance(m, P)  # trimesh: positive inside
    assert np.all(np.sign(d[np.abs(ref) > 0.01]) == np.sign(ref[np.abs(ref) > 0.01]))
    tol = 1e-9 if kind == "box" else 2e-3  # the sphere/capsule meshes are tessellated
    assert np.max(np.abs(d - ref)) < tol


def test_sphere_and_plane_closed_forms(rng):
    s = Sphere((1.0, 2.0, 3.0), 0.5)
    P = rng.normal(size=(100, 3)) + [1, 2, 3]
    d, n = s.clearance(P)
    np.testing.assert_allclose(d, np.linalg.norm(P - [1, 2, 3], axis=1) - 0.5, atol=1e-15)
    assert s.clearance([[1.0, 2.0, 3.0]])[0][0] == pytest.approx(-0.5)
    floor = Plane((0.0, 0.1, 0.0), (0.0, 2.0, 0.0))
    d, n = floor.clearance([[0.3, -0.2, 5.0], [0.0, 1.1, 0.0]])
    np.testing.assert_allclose(d, [-0.3, 1.0])
    np.testing.assert_allclose(n, [[0, 1, 0], [0, 1, 0]])
    np.testing.assert_allclose(floor.bounds(), [[-np.inf, -np.inf, -np.inf], [np.inf, 0.1, np.inf]])


def test_capsule_brute_force(rng):
    cap = SHAPES["capsule"]()
    P = rng.uniform(-0.5, 1.5, size=(300, 3))
    u = np.linspace(0, 1, 20001)
    axis = cap.a + u[:, None] * (cap.b - cap.a)
    brute = np.min(np.linalg.norm(P[:, None] - axis[None], axis=2), axis=1) - cap.radius
    np.testing.assert_allclose(cap.clearance(P)[0], brute, atol=1e-7)


def test_box_brute_force_inside_and_outside(rng):
    box = SHAPES["box"]()
    P = box.center + rng.uniform(-0.5, 0.5, size=(500, 3))
    d, _ = box.clearance(P)
    local = (P - box.center) @ box.rotation
    h = box.size / 2
    inside = np.all(np.abs(local) < h, axis=1)
    assert inside.any() and (~inside).any()
    assert np.all(d[inside] < 0) and np.all(d[~inside] > 0)
    # inside: depth = distance to the nearest face plane
    np.testing.assert_allclose(-d[inside], np.min(h - np.abs(local[inside]), axis=1), atol=1e-12)
    # outside: distance to the clamped point
    q = np.clip(local[~inside], -h, h)
    np.testing.assert_allclose(d[~inside], np.linalg.norm(local[~inside] - q, axis=1), atol=1e-12)


@pytest.mark.parametrize("kind", sorted(SHAPES) + ["plane", "mesh"])
def test_normal_is_finite_difference_gradient(kind, rng):
    if kind == "plane":
        ob = Plane((0.0, 0.2, 0.0), (0.3, 1.0, -0.2))
        P = rng.uniform(-1, 1, size=(50, 3))
    elif kind == "mesh":
        ob = from_trimesh(trimesh.creation.icosphere(subdivisions=2, radius=0.5))
        P = _shell_points(rng, 60, 0.3, 0.9)
    else:
        ob = SHAPES[kind]()
        P = ob.bounds().mean(axis=0) + rng.uniform(-0.6, 0.6, size=(200, 3))
    d, n = ob.clearance(P)
    g = _fd_gradient(ob, P)
    # Away from creases of the distance field (medial planes, where the gradient jumps)
    smooth = np.abs(np.linalg.norm(g, axis=1) - 1) < 1e-4
    assert smooth.mean() > 0.8
    np.testing.assert_allclose(n[smooth], g[smooth], atol=1e-4)
    np.testing.assert_allclose(np.linalg.norm(n, axis=1), 1.0, atol=1e-12)


@pytest.mark.parametrize("engine", ["auto", "numpy"])
def test_mesh_matches_trimesh_within_1e6(engine, rng):
    m = trimesh.creation.icosphere(subdivisions=3, radius=1.0)
    ob = Mesh(m.vertices, m.faces, engine=engine)
    P = np.concatenate([_shell_points(rng, 1500, 0.6, 1.6), rng.uniform(-2, 2, size=(300, 3))])
    d, n = ob.clearance(P)
    ref = -trimesh.proximity.signed_distance(m, P)
    assert np.max(np.abs(d - ref)) < 1e-6
    assert ob.watertight


def test_mesh_on_non_convex_table_matches_trimesh(rng):
    from tests.conftest import ROOT

    # The sample table (data/make_sample.py): a 4 cm top at y = 0.74 on four 4 cm legs.
    table = trimesh.load(ROOT / "data" / "obstacles" / "table.obj", force="mesh")
    ob = from_trimesh(table, name="table")
    P = rng.uniform([-0.5, -0.1, 0.1], [0.9, 1.0, 1.2], size=(2000, 3))
    P = np.concatenate([P, [[0.2, 0.74, 0.65], [-0.2, 0.3, 0.4]]])  # two inside points
    d, _ = ob.clearance(P)
    ref = -trimesh.proximity.signed_distance(table, P)
    assert np.max(np.abs(d - ref)) < 1e-6
    assert d[-2] == pytest.approx(-0.02) and d[-1] == pytest.approx(-0.02)


def test_cutoff_prunes_far_points_with_a_lower_bound(rng):
    m = trimesh.creation.icosphere(subdivisions=3, radius=1.0)
    ob = from_trimesh(m)
    P = np.concatenate([_shell_points(rng, 200, 0.9, 1.1), _shell_points(rng, 200, 3.0, 4.0)])
    exact = ob.query(P)
    fast = ob.query(P, cutoff=0.2)
    assert exact.exact.all()
    assert not fast.exact[200:].any() and fast.exact[:200].all()
    np.testing.assert_array_equal(fast.dist[:200], exact.dist[:200])
    assert np.all(fast.dist[200:] <= exact.dist[200:] + 1e-12)  # a lower bound
    assert np.all(fast.dist[200:] > 0.2)


def test_open_mesh_sign_follows_face_winding():
    quad = Mesh([[-1, 0, -1], [1, 0, -1], [1, 0, 1], [-1, 0, 1]], [[0, 2, 1], [0, 3, 2]])
    assert not quad.watertight
    d, n = quad.clearance([[0.2, 0.5, 0.1], [0.2, -0.3, 0.1]])
    np.testing.assert_allclose(d, [0.5, -0.3])
    np.testing.assert_allclose(n, [[0, 1, 0], [0, 1, 0]], atol=1e-12)


def test_load_mesh_transforms_and_formats(tmp_path, rng):
    m = trimesh.creation.box(extents=(0.2, 0.4, 0.6))
    R = rotation_from_degrees("rotate", [10, 20, 30])
    np.testing.assert_allclose(R, euler_matrix(np.radians([10, 20, 30]), "XYZ"))
    t, s = np.array([0.5, 1.0, -0.3]), np.array([2.0, 1.0, 0.5])
    box = Box(t, np.array([0.2, 0.4, 0.6]) * s, R)
    P = t + rng.uniform(-0.6, 0.6, size=(300, 3))
    for ext in ("obj", "stl", "ply", "glb"):
        path = tmp_path / f"box.{ext}"
        m.export(path)
        ob = load_mesh(path, translate=t, rotation=R, scale=s)
        assert ob.name == "box"
        np.testing.assert_allclose(ob.clearance(P)[0], box.clearance(P)[0], atol=1e-6, err_msg=ext)
    np.testing.assert_allclose(ob.bounds(), box.bounds(), atol=1e-6)


def test_mesh_pickles_and_rebuilds_its_index(rng):
    ob = from_trimesh(trimesh.creation.icosphere(subdivisions=1), name="ico", threshold=0.2)
    P = rng.normal(size=(20, 3))
    d = ob.clearance(P)[0]
    back = pickle.loads(pickle.dumps(ob))
    assert back.name == "ico" and back.threshold == 0.2
    np.testing.assert_array_equal(back.clearance(P)[0], d)


def test_box_distance_half_infinite():
    d, n = box_distance(np.array([[0.0, 2.0, 0.0], [5.0, -3.0, 1.0]]),
                        np.array([-np.inf, -np.inf, -np.inf]), np.array([np.inf, 1.0, np.inf]))
    np.testing.assert_allclose(d, [1.0, -4.0])
    np.testing.assert_allclose(n, [[0, 1, 0], [0, 1, 0]])


def test_bad_arguments_raise():
    with pytest.raises(ValueError, match="points must be"):
        Sphere((0, 0, 0), 1.0).clearance(np.zeros((4, 2)))
    with pytest.raises(ValueError, match="radius"):
        Sphere((0, 0, 0), -1.0)
    with pytest.raises(ValueError, match="repulsion"):
        Sphere((0, 0, 0), 1.0, repulsion="push")
    with pytest.raises(ValueError, match="engine"):
        Mesh(np.eye(3), [[0, 1, 2]], engine="fast")
    with pytest.raises(ValueError, match="no faces"):
        Mesh(np.zeros((3, 3)), [[0, 1, 2]])


def test_to_trimesh_for_rendering():
    for ob in [*(f() for f in SHAPES.values()), Plane((0, 0, 0), (0, 1, 0))]:
        m = ob.to_trimesh()
        assert isinstance(m, trimesh.Trimesh) and len(m.faces)
        if not isinstance(ob, Plane):
            b = ob.bounds()
            assert np.all(m.bounds[0] >= b[0] - 1e-6) and np.all(m.bounds[1] <= b[1] + 1e-6)


def test_auto_engine_without_libigl_runs_the_exact_numpy_engine(monkeypatch, rng):
    import sys

    monkeypatch.setitem(sys.modules, "igl", None)  # as if the [fast] extra were not installed
    m = trimesh.creation.icosphere(subdivisions=2, radius=0.5)
    ob = Mesh(m.vertices, m.faces, engine="auto")
    assert ob.engine_used == "numpy"
    P = _shell_points(rng, 500, 0.6, 1.6) * 0.5
    d, _ = ob.clearance(P)
    assert np.max(np.abs(d + trimesh.proximity.signed_distance(m, P))) < 1e-6
    with pytest.raises(ImportError, match="libigl"):
        Mesh(m.vertices, m.faces, engine="igl").clearance(P[:3])
