"""retarget.render without GL: geometry, backend choice, import hygiene."""

from __future__ import annotations

import os
import subprocess
import sys

import numpy as np
import pytest

from retarget.render import RenderUnavailable, configure_backend
from retarget.render import geometry
from retarget.render.preview import preview_frames, sheet_picks


def _clean_env(**extra):
    env = {k: v for k, v in os.environ.items() if k != "PYOPENGL_PLATFORM"}
    env.update(extra)
    return env


def test_import_sets_nothing_and_loads_no_gl():
    code = ("import os, sys, retarget.render, retarget.report_html, retarget.cli.app;"
            "bad = [m for m in ('pyrender', 'OpenGL') if m in sys.modules];"
            "assert not bad, bad; assert 'PYOPENGL_PLATFORM' not in os.environ")
    subprocess.run([sys.executable, "-c", code], check=True, env=_clean_env())


def test_configure_backend_honours_the_users_choice():
    code = "from retarget.render import configure_backend; print(configure_backend())"
    out = subprocess.run([sys.executable, "-c", code], check=True, capture_output=True, text=True,
                         env=_clean_env(PYOPENGL_PLATFORM="osmesa")).stdout
    assert out.strip() == "osmesa"
    out = subprocess.run([sys.executable, "-c", code], check=True, capture_output=True, text=True,
                         env=_clean_env()).stdout
    assert out.strip() == "egl"


def test_configure_backend_rejects_unknown(monkeypatch):
    monkeypatch.setenv("PYOPENGL_PLATFORM", "glx")
    with pytest.raises(RenderUnavailable, match="choices: egl, osmesa"):
        configure_backend()


def test_segment_transforms_carry_z_onto_segments(rng):
    a = rng.normal(size=(5, 7, 3))
    b = a + rng.normal(size=(5, 7, 3))
    b[0, 0] = a[0, 0] - [0, 0, 2.0]  # antiparallel to z
    b[0, 1] = a[0, 1] + [0, 0, 0.5]  # parallel to z
    rest = rng.uniform(0.5, 2.0, size=7)
    M = geometry.segment_transforms(a, b, rest)
    # +z * rest/2 from the centre lands on the end point
    ends = M[..., :3, 3] + (M[..., :3, 2] * rest[:, None]) * 0.5
    np.testing.assert_allclose(ends, b, atol=1e-12)
    np.testing.assert_allclose(M[..., :3, 3], 0.5 * (a + b), atol=1e-12)
    R = M[..., :3, :3] / np.linalg.norm(M[..., :3, :3], axis=-2, keepdims=True)
    np.testing.assert_allclose(np.einsum("...ji,...jk->...ik", R, R), np.broadcast_to(np.eye(3), R.shape), atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=1e-12)


def test_fit_camera_sees_every_point(rng):
    pts = rng.normal(size=(500, 3)) * [3.0, 1.0, 0.5] + [2.0, 1.0, -4.0]
    d = geometry.view_direction(pts[:, [0, 2]])
    cam = geometry.fit_camera(pts, 4 / 3, d)
    inv = np.linalg.inv(cam.pose)
    q = pts @ inv[:3, :3].T + inv[:3, 3]
    assert (q[:, 2] < -cam.znear).all()
    ty = np.tan(cam.yfov / 2)
    x, y = q[:, 0] / -q[:, 2], q[:, 1] / -q[:, 2]
    assert (np.abs(y) <= ty).all() and (np.abs(x) <= ty * 4 / 3).all()
    # tight: some point is near an edge of the view
    assert max(np.abs(y).max() / ty, np.abs(x).max() / (ty * 4 / 3)) > 0.8


def test_view_direction_looks_across_a_walk():
    path = np.stack([np.linspace(-3, 3, 50), np.zeros(50)], axis=1)  # walking along x
    d = geometry.view_direction(path)
    assert abs(d[0]) < 1e-9 and d[2] > 0.9 and d[1] > 0  # from the side (+z), raised


def test_checker_floor_faces_up_and_alternates():
    v, f, c = geometry.checker_floor([0, 0], [1.0, 1.0], 0.25, tile=0.5)
    n = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
    assert (n[:, 1] > 0).all() and np.allclose(v[:, 1], 0.25)
    assert len(f) == 8 and len(np.unique(c, axis=0)) == 2


def test_frame_selection():
    assert preview_frames(25, 10).tolist() == [0, 10, 20]
    with pytest.raises(ValueError, match="every"):
        preview_frames(25, 0)
    assert sheet_picks(5, 20).tolist() == list(range(5))
    p = sheet_picks(100, 20)
    assert len(p) == 20 and p[0] == 0 and p[-1] == 99
