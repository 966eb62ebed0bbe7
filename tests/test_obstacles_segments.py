"""bone_clearance: whole segments against obstacles, vs dense brute-force sampling."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from retarget.obstacles import (
    BONE_RADIUS_M, Box, Plane, Sphere, bone_clearance, frame_clearance, from_trimesh, motion_bone_clearance,
    penetrating_frames,
)


def _brute(starts, ends, obstacles, radius, n=4001):
    u = np.linspace(0, 1, n)
    P = starts[..., None, :] + u[:, None] * (ends - starts)[..., None, :]
    d = np.min([ob.clearance(P.reshape(-1, 3))[0].reshape(P.shape[:-1]) for ob in obstacles], axis=0)
    return d.min(axis=-1) - radius


def test_matches_dense_sampling_on_curved_and_flat_obstacles(rng):
    obs = [Sphere((0, 1, 0), 0.2), Plane((0, 0, 0), (0, 1, 0)),
           Box((0.6, 0.8, 0.0), (0.3, 0.3, 0.3), np.eye(3))]
    T, J = 6, 9
    starts = rng.normal(size=(T, J, 3)) * 0.5 + [0, 0.9, 0]
    ends = starts + rng.normal(size=(T, J, 3)) * 0.3
    r = bone_clearance(starts, ends, obs)
    ref = _brute(starts, ends, obs, BONE_RADIUS_M)
    assert np.max(np.abs(r.clearance - ref)) < 5e-4  # refined: far below the 8-sample error (~9 mm)
    coarse = bone_clearance(starts, ends, obs, refine_steps=0)
    assert np.all(coarse.clearance >= r.clearance - 1e-15)  # refinement only ever lowers it
    # the reported point and fraction are consistent and achieve the clearance
    np.testing.assert_allclose(r.point, starts + r.fraction[..., None] * (ends - starts), atol=1e-12)
    at = np.min([ob.clearance(r.point.reshape(-1, 3))[0] for ob in obs], axis=0).reshape(T, J)
    np.testing.assert_allclose(at - BONE_RADIUS_M, r.clearance, atol=1e-12)
    assert set(np.unique(r.obstacle)) <= {0, 1, 2}
    np.testing.assert_allclose(np.linalg.norm(r.normal, axis=-1), 1.0, atol=1e-12)


def test_sphere_and_plane_segments_are_exact(rng):
    """Sphere and Plane give a segment's clearance in closed form: never above the dense
    sampling's minimum, and at most its sampling error below it (the 8-sample-and-refine
    search serves the others)."""
    obs = [Sphere((0, 1, 0), 0.2), Plane((0, 0.3, 0), (0.2, 1, 0.1))]
    T, J = 5, 40
    starts = rng.normal(size=(T, J, 3)) * 0.5 + [0, 0.9, 0]
    ends = starts + rng.normal(size=(T, J, 3)) * 0.3
    ends[0, 0] = starts[0, 0]  # a bone of length 0
    r = bone_clearance(starts, ends, obs)
    ref = _brute(starts, ends, obs, BONE_RADIUS_M, n=20001)
    assert np.all(r.clearance <= ref + 1e-12)
    assert np.max(ref - r.clearance) < 1e-6
    for k, ob in enumerate(obs):  # each on its own, with the point where it is reached
        one = bone_clearance(starts, ends, [ob])
        assert np.all(one.obstacle == 0)
        at = ob.clearance(one.point.reshape(-1, 3))[0].reshape(T, J)
        np.testing.assert_allclose(at - BONE_RADIUS_M, one.clearance, atol=1e-12)
    assert set(np.unique(r.obstacle)) == {0, 1}


def test_penetration_negative_and_frame_helpers():
    ball = Sphere((0, 1, 0), 0.1)
    starts = np.array([[[-0.5, 1.0, 0.0]], [[-0.5, 1.5, 0.0]]])  # a bone through the ball, then above it
    ends = starts + [1.0, 0.0, 0.0]
    r = bone_clearance(starts, ends, [ball], radius=0.0)
    assert r.clearance[0, 0] == pytest.approx(-0.1)
    assert r.fraction[0, 0] == pytest.approx(0.5)
    assert r.clearance[1, 0] == pytest.approx(0.4)
    np.testing.assert_allclose(r.normal[1, 0], [0, 1, 0], atol=1e-12)
    mins = frame_clearance(r)
    np.testing.assert_array_equal(penetrating_frames(mins), [0])


def test_bones_subset_and_no_obstacles(rng):
    starts = rng.normal(size=(3, 4, 3))
    ends = starts + 0.1
    r = bone_clearance(starts, ends, [], radius=0.03)
    assert np.all(np.isinf(r.clearance)) and np.all(r.obstacle == -1)
    r = bone_clearance(starts, ends, [Plane((0, -5, 0), (0, 1, 0))], bones=[1, 3])
    assert np.all(np.isinf(r.clearance[:, [0, 2]])) and np.all(np.isfinite(r.clearance[:, [1, 3]]))
    with pytest.raises(ValueError, match=r"\(T, J, 3\)"):
        bone_clearance(starts[0], ends[0], [])


def test_mesh_obstacle_on_real_walk(sk02, walk):
    # The floor of the walk as a mesh slab: toes touch it on planted frames
    slab = trimesh.creation.box(extents=(6, 0.2, 6))
    slab.apply_translation((0.5, -0.1, 0))
    mesh = from_trimesh(slab, name="floor")
    clip = walk.take(np.arange(0, 343, 7))
    r = motion_bone_clearance(sk02, clip, [mesh, Plane((0, 0, 0), (0, 1, 0))])
    assert r.clearance.shape == (len(clip.root), sk02.n_bones)
    # the slab's top is the plane y = 0: the same clearance wherever the slab is nearest
    plane_only = motion_bone_clearance(sk02, clip, [Plane((0, 0, 0), (0, 1, 0))])
    np.testing.assert_allclose(r.clearance, plane_only.clearance, atol=1e-9)
    assert -0.01 < np.min(r.clearance) + BONE_RADIUS_M < 0.02  # toes touch the floor (CMU: y >= -3 mm)
