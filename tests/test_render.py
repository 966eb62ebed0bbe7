"""Offscreen previews, checked on pixels (needs EGL/OSMesa: marked render)."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from retarget.ik import ContactTargets
from retarget.kinematics import motion_fk
from retarget.render import configure_backend, render_preview
from retarget.render.preview import FRAME_NAME, SHEET_NAME, VIDEO_NAME

pytestmark = pytest.mark.render

SIZE = (160, 120)


@pytest.fixture(scope="module", autouse=True)
def backend():
    configure_backend()


@pytest.fixture(scope="module")
def short(walk):
    return walk.take(np.arange(0, 12))


@pytest.fixture(scope="module")
def scene(sk02, short):
    from retarget.render.scene import PreviewScene

    return PreviewScene(sk02, short, size=SIZE)


def project(scene, points):
    """World points [m] (N, 3) -> pixel (col, row) of the scene's camera."""
    inv = np.linalg.inv(scene.camera.pose)
    q = np.asarray(points) @ inv[:3, :3].T + inv[:3, 3]
    ty = np.tan(scene.camera.yfov / 2)
    w, h = scene.size
    x, y = q[:, 0] / -q[:, 2] / (ty * w / h), q[:, 1] / -q[:, 2] / ty
    return np.round((x + 1) / 2 * w - 0.5).astype(int), np.round((1 - y) / 2 * h - 0.5).astype(int)


def bone_pixel(scene, sk, motion, bone, t=0):
    pose = motion_fk(sk, motion)
    b = sk.bone(bone)
    mid = 0.5 * (pose.start[t, b] + pose.end[t, b]) * sk.metres_per_unit
    c, r = project(scene, mid[None])
    return int(r[0]), int(c[0])


def test_a_bone_changes_the_pixels_where_it_projects(scene, sk02, short):
    empty = scene.background()
    image = scene.draw(0)
    assert image.shape == (SIZE[1], SIZE[0], 3) and image.dtype == np.uint8
    for bone in ("lfemur", "rtibia", "thorax"):
        r, c = bone_pixel(scene, sk02, short, bone)
        diff = np.abs(image[r - 1:r + 2, c - 1:c + 2].astype(int) - empty[r - 1:r + 2, c - 1:c + 2]).sum(-1)
        assert diff.max() > 60, bone
        px = image[r, c].astype(int)
        assert px[2] > px[0] + 40, f"{bone} is not blue: {px}"
    # far from the skeleton nothing changes
    assert (image[:, :5] == empty[:, :5]).all()


def test_empty_scene_differs_from_one_with_a_skeleton(scene):
    empty, image = scene.background(), scene.draw(0)
    changed = (np.abs(image.astype(int) - empty).sum(-1) > 30).mean()
    assert 0.005 < changed < 0.5


def test_rolled_back_frame_is_marked_red(scene, sk02, short):
    from retarget.render.output import mark_frame

    r, c = bone_pixel(scene, sk02, short, "lfemur")
    normal = scene.draw(0, rolled_back=False)
    rolled = scene.draw(0, rolled_back=True)
    assert rolled[r, c, 0] > rolled[r, c, 2] + 60 and normal[r, c, 2] > normal[r, c, 0] + 40
    marked = mark_frame(rolled.copy(), 0, "rolled_back", True)
    border = np.concatenate([marked[0], marked[-1], marked[:, 0], marked[:, -1]]).astype(int)
    assert (border[:, 0] > 200).all() and (border[:, 1] < 60).all()
    plain = mark_frame(normal.copy(), 0, "ok", False)
    assert (plain[-1, :, 0] == normal[-1, :, 0]).all()  # no border when stable


def test_contact_markers_green_when_reached_red_when_not(sk02, short):
    from retarget.render.scene import PreviewScene

    pose = motion_fk(sk02, short)
    hand = pose.end[:, sk02.bone("lhand")] * sk02.metres_per_unit
    target = hand[[2, 3]].copy()
    target[1] += [0.0, 0.25, 0.0]  # frame 3: 25 cm away, not reached
    c = ContactTargets("lhand", "lclavicle", np.array([2, 3]), target)
    sc = PreviewScene(sk02, short, size=SIZE, contacts=[c])
    col, row = project(sc, target)
    reached, missed, free = sc.draw(2), sc.draw(3), sc.draw(4)
    g = reached[row[0], col[0]].astype(int)
    assert g[1] > g[0] + 50 and g[1] > g[2] + 25, g
    red = missed[row[1], col[1]].astype(int)
    assert red[0] > red[1] + 80 and red[0] > red[2] + 80, red
    assert (np.abs(free[row[1], col[1]].astype(int) - sc.background()[row[1], col[1]]) < 10).all()


def test_compare_motion_drawn_in_orange(sk02, short):
    from retarget.render.scene import PreviewScene

    shifted = short.with_changes(root=short.root + [0.0, 0.0, 12.0])
    sc = PreviewScene(sk02, short, size=SIZE, compare=shifted)
    img = sc.draw(0).astype(int)
    orange = (img[..., 0] > 180) & (img[..., 1] > 80) & (img[..., 2] < 90)
    blue = (img[..., 2] > img[..., 0] + 40)
    assert orange.sum() > 20 and blue.sum() > 20


def test_obstacle_drawn_from_to_trimesh(sk02, short):
    import trimesh

    from retarget.render.scene import PreviewScene

    class Ball:
        def to_trimesh(self):
            return trimesh.creation.icosphere(radius=0.3).apply_translation([1.0, 0.5, 0.0])

    sc = PreviewScene(sk02, short, size=SIZE, obstacles=[Ball()])
    plain = PreviewScene(sk02, short, size=SIZE)
    col, row = project(sc, np.array([[1.0, 0.5, 0.0]]))
    a, b = sc.background()[row[0], col[0]].astype(int), plain.background()
    assert a.shape == (3,) and (sc.background() != b).any()


def test_render_preview_writes_frames_video_and_sheet(sk02, short, tmp_path):
    import imageio.v3 as iio

    out = tmp_path / "preview"
    out.mkdir()
    (out / "frame_00007.png").write_bytes(b"stale")
    status = np.array(["ok"] * 12, dtype=object)
    status[6] = "rolled_back"
    paths = render_preview(sk02, short, out, every=3, size=SIZE, status=status)
    names = [p.name for p in paths]
    assert names == [FRAME_NAME.format(i) for i in (0, 3, 6, 9)] + [VIDEO_NAME, SHEET_NAME]
    assert sorted(p.name for p in out.iterdir()) == sorted(names)  # stale frame removed, no temporaries
    n = _count_video_frames(out / VIDEO_NAME)
    assert n == 4
    six = iio.imread(out / FRAME_NAME.format(6))
    three = iio.imread(out / FRAME_NAME.format(3))
    assert six.shape == (SIZE[1], SIZE[0], 3)
    assert (six[0, :, 0] > 200).all() and (six[0, :, 1] < 60).all()  # red border on the rolled-back frame
    assert not ((three[0, :, 0] > 200) & (three[0, :, 1] < 60)).any()
    sheet = iio.imread(out / SHEET_NAME)
    assert sheet.shape[1] > SIZE[0] * 2 and sheet.std() > 5


def _count_video_frames(path) -> int:
    """Frames decoded from an mp4 with imageio-ffmpeg (the reader the project ships)."""
    import imageio.v2 as imageio

    reader = imageio.get_reader(path, format="FFMPEG")
    try:
        n = sum(1 for _ in reader)
    finally:
        reader.close()
    return n


def test_no_video_removes_an_old_one(sk02, short, tmp_path):
    (tmp_path / VIDEO_NAME).write_bytes(b"old")
    paths = render_preview(sk02, short.take(np.arange(4)), tmp_path, every=2, size=SIZE, video=False)
    assert [p.name for p in paths] == [FRAME_NAME.format(0), FRAME_NAME.format(2), SHEET_NAME]
    assert not (tmp_path / VIDEO_NAME).exists()


def test_one_renderer_per_process():
    from retarget.render.backend import offscreen_renderer

    a = offscreen_renderer(64, 48)
    b = offscreen_renderer(80, 60)
    assert a is b and (b.viewport_width, b.viewport_height) == (80, 60)


def test_gl_failure_is_a_clear_error(tmp_path):
    code = ("from retarget.render import configure_backend, RenderUnavailable\n"
            "configure_backend('egl')\n"
            "from retarget.render.backend import offscreen_renderer\n"
            "try:\n    offscreen_renderer(32, 32)\n"
            "except RenderUnavailable as e:\n    print(e)\n")
    env = {"PATH": "/usr/bin:/bin", "EGL_DEVICE_ID": "97", "HOME": str(tmp_path)}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=60)
    assert "apt-get install -y libegl1 libegl-mesa0 libgl1-mesa-dri libgl1 libxrender1" in out.stdout, out
