"""BVH export, read back by independent readers: ``bvh`` (PyPI, parse only; FK done here
from its parsed offsets and channels in float64) and ``bvhio`` (PyPI, does its own FK,
in float32)."""

from __future__ import annotations

import numpy as np
import pytest
from typer.testing import CliRunner

from retarget.bvh import bvh_channels, format_bvh, joint_order, write_bvh
from retarget.cli.app import app
from retarget.kinematics import motion_fk
from retarget.rotations import axis_rotation
from retarget.skeleton import Motion
from tests.conftest import cmu_path

import bvh  # noqa: E402  (test extra: an independent BVH parser)
runner = CliRunner()


def fk_from_bvh_reader(path, overwrite=False):
    """World joint and End Site positions from the ``bvh`` package's parse (our FK, its data).

    BVH semantics: a joint's local rotation is the product of its rotation channels in
    the order listed; position = parent position + parent world rotation @ OFFSET; the
    ROOT's position channels give its position. ``overwrite``: position channels of any
    joint replace its OFFSET on their axes (as Blender and bvhio read them).
    """
    b = bvh.Bvh(open(path).read())
    names = b.get_joints_names()
    frames = np.array(b.frames, dtype=float)
    assert frames.shape[0] == b.nframes
    R, P, ends = {}, {}, {}
    for n in names:
        chans = b.joint_channels(n)
        i0 = b.get_joint_channels_index(n)
        offset = np.array(b.joint_offset(n))
        local = np.broadcast_to(np.eye(3), (len(frames), 3, 3))
        pos = None
        for k, c in enumerate(chans):
            v = frames[:, i0 + k]
            if c.endswith("rotation"):
                local = local @ axis_rotation("XYZ".index(c[0]), np.deg2rad(v))
        if overwrite:
            offset = np.tile(offset, (len(frames), 1))
            for k, c in enumerate(chans):
                if c.endswith("position"):
                    offset[:, "XYZ".index(c[0])] = frames[:, i0 + k]
        if b.joint_parent_index(n) < 0:
            assert chans[:3] == ["Xposition", "Yposition", "Zposition"]
            pos = offset if overwrite else frames[:, i0:i0 + 3] + offset
            R[n] = local
        else:
            parent = names[b.joint_parent_index(n)]
            pos = P[parent] + np.einsum("tij,tj->ti", R[parent], np.broadcast_to(offset, (len(frames), 3)))
            R[n] = R[parent] @ local
        P[n] = pos
        site = [c for c in b.get_joint(n).children if c.value[:2] == ["End", "Site"]]
        if site:
            o = np.array([float(v) for v in site[0]["OFFSET"]])
            ends[n] = pos + np.einsum("tij,j->ti", R[n], o)
    return b, names, P, ends


@pytest.fixture(scope="module")
def walk_part(walk):
    return walk.take(np.arange(0, walk.n_frames, 5))


def test_cmu_walk_reads_back_to_the_asf_fk(tmp_path, sk02, walk_part):
    path = tmp_path / "walk.bvh"
    write_bvh(sk02, walk_part, path)
    b, names, P, ends = fk_from_bvh_reader(path)
    assert names == [sk02.names[j] for j in joint_order(sk02)]
    assert sorted(names) == sorted(sk02.names)
    pose = motion_fk(sk02, walk_part)
    err = max(np.abs(P[n] - pose.start[:, sk02.index[n]]).max() for n in names)
    assert err < 1e-6, err  # file units; in practice ~1e-14
    leaves = [sk02.names[j] for j in range(sk02.n_bones) if not sk02.children(j)]
    assert sorted(ends) == sorted(leaves) == sorted(["head", "lfingers", "lthumb", "ltoes", "rfingers", "rthumb", "rtoes"])
    err_end = max(np.abs(ends[n] - pose.end[:, sk02.index[n]]).max() for n in leaves)
    assert err_end < 1e-6, err_end
    assert b.nframes == walk_part.n_frames
    assert b.frame_time == pytest.approx(1 / 120, rel=1e-15)


def test_channel_layout_follows_dof_orders(sk02, walk_part):
    layout, values = bvh_channels(sk02, walk_part)
    chans = dict(layout)
    assert chans[0] == ["Xposition", "Yposition", "Zposition", "Zrotation", "Yrotation", "Xrotation"]
    assert chans[sk02.index["lfemur"]] == ["Zrotation", "Yrotation", "Xrotation"]  # rx ry rz
    assert chans[sk02.index["lfoot"]] == ["Yrotation", "Zrotation", "Xrotation"]  # rx rz (+ y)
    # no-dof bones: three channels that stay zero
    i = sum(len(c) for j, c in layout[: [j for j, _ in layout].index(sk02.index["lhipjoint"])])
    assert np.all(values[:, i:i + 3] == 0)
    assert values.shape == (walk_part.n_frames, sum(len(c) for _, c in layout))


def test_metres_scale_offsets_and_positions(tmp_path, sk02, walk_part):
    path = tmp_path / "m.bvh"
    write_bvh(sk02, walk_part, path, units="m")
    _, names, P, _ = fk_from_bvh_reader(path)
    pose = motion_fk(sk02, walk_part)
    err = max(np.abs(P[n] - pose.start[:, sk02.index[n]] * sk02.metres_per_unit).max() for n in names)
    assert err < 1e-6 * sk02.metres_per_unit


def test_unusual_axes_and_orders_read_back(tmp_path, tiny, rng):
    T = 40
    angles = rng.uniform(-np.pi, np.pi, (T, tiny.n_bones, 3)) * tiny.dof_mask
    angles[:5, :, 1] = np.pi / 2  # gimbal lock of the XYZ-type decomposition
    m = Motion(rng.normal(size=(T, 3)), angles)
    path = tmp_path / "tiny.bvh"
    write_bvh(tiny, m, path)
    _, names, P, ends = fk_from_bvh_reader(path)
    pose = motion_fk(tiny, m)
    for n in names:
        np.testing.assert_allclose(P[n], pose.start[:, tiny.index[n]], atol=1e-9)
    np.testing.assert_allclose(ends["hand"], pose.end[:, tiny.index["hand"]], atol=1e-9)


def test_numbers_keep_float64_digits(sk02, walk_part):
    text = format_bvh(sk02, walk_part.take([3]))
    row = text.strip().splitlines()[-1].split()
    _, values = bvh_channels(sk02, walk_part.take([3]))
    np.testing.assert_array_equal(np.array(row, float), values[0])


def test_layout_degrees_are_the_exact_preimages(rng):
    # the fresh-text writer's degrees, made a block of frames at a time with their own
    # guess: the same values as numtext.preimage of np.deg2rad gives from np.rad2deg, and
    # each reads back (deg2rad) as the radians where such a float64 exists
    from retarget import numtext
    from retarget.bvh import _layout_degrees

    angles = np.deg2rad(np.round(rng.normal(size=(700, 9, 3)) * 60, 4))
    angles[::3] = rng.normal(size=angles[::3].shape) * 3  # any radians: many guesses miss
    angles[5, 2] = [0.0, -0.0, 1e-300]
    source = rng.permutation(27)[:20]
    got = _layout_degrees(angles, source)
    rad = angles.reshape(700, -1)[:, source]
    want = numtext.preimage(np.deg2rad, rad, np.rad2deg(rad))
    np.testing.assert_array_equal(got.view(np.int64), want.view(np.int64))
    guess_missed = np.deg2rad(np.rad2deg(rad)) != rad
    missed = np.deg2rad(got) != rad
    assert guess_missed.sum() > 1000 and missed.sum() < 0.8 * guess_missed.sum()  # (the search found many)
    cmu = np.ones(700, bool)
    cmu[::3] = False
    assert not missed[cmu].any()  # a file's degrees always have one


def test_bvhio_does_its_own_fk(tmp_path, sk02, walk_part):
    import bvhio  # test extra: an independent BVH reader with its own FK
    path = tmp_path / "walk_m.bvh"
    m = walk_part.take(np.arange(0, walk_part.n_frames, 4))
    write_bvh(sk02, m, path, units="m")
    root = bvhio.readAsHierarchy(str(path))
    joints = {j.Name: j for j, _, _ in root.layout()}
    assert sorted(joints) == sorted(sk02.names)
    pose = motion_fk(sk02, m)
    err = 0.0
    for f in range(m.n_frames):
        root.loadPose(f)
        for n, j in joints.items():
            err = max(err, np.abs(np.array(j.PositionWorld) - pose.start[f, sk02.index[n]] * sk02.metres_per_unit).max())
    # bvhio computes in float32 (PyGLM): its round-off, not ours, sets this bound
    assert err < 2e-6, err


def test_export_command(tmp_path):
    out = tmp_path / "clip.bvh"
    r = runner.invoke(app, ["export", str(cmu_path("02_01.amc")), "--skeleton", str(cmu_path("02.asf")),
                            "--to", str(out), "--units", "m"])
    assert r.exit_code == 0, r.output
    assert "343 frames" in r.output
    text = out.read_text()
    assert text.startswith("HIERARCHY\nROOT root\n") and "\nMOTION\nFrames: 343\nFrame Time: 0.008333333333333333\n" in text
    assert text.count("End Site") == 7


def test_export_errors_are_one_line(tmp_path):
    r = runner.invoke(app, ["export", str(cmu_path("02_01.amc")), "--skeleton", str(cmu_path("02.asf")),
                            "--to", str(tmp_path / "x.txt")])
    assert r.exit_code == 2 and "should end in .bvh" in r.output
    r = runner.invoke(app, ["export", str(tmp_path / "none.amc"), "--skeleton", str(cmu_path("02.asf")),
                            "--to", str(tmp_path / "x.bvh")])
    assert r.exit_code == 1 and "no such file" in r.output and "Traceback" not in r.output
    assert not (tmp_path / "x.bvh").exists()


def test_translation_dofs_become_position_channels(tmp_path, sk02, walk_part, rng):
    """A bone's ``tx ty tz`` dofs shift its start in the frame W_parent C_b: BVH holds them
    as the joint's position channels (OFFSET + C_b t), and a reader's FK still matches."""
    j = sk02.index["lhumerus"]
    dofs = list(sk02.dofs)
    dofs[j] = ("rx", "ry", "rz", "tx", "tz")
    lim = list(sk02.dof_limits)
    lim[j] = lim[j] + ((-1.0, 1.0), (-1.0, 1.0))
    sk = sk02.with_changes(dofs=tuple(dofs), dof_limits=tuple(lim))
    tr = np.zeros((walk_part.n_frames, sk.n_bones, 3))
    tr[:, j, [0, 2]] = rng.uniform(-0.5, 0.5, (walk_part.n_frames, 2))
    m = walk_part.with_changes(translation=tr)
    layout, _ = bvh_channels(sk, m)
    assert dict(layout)[j][:3] == ["Xposition", "Yposition", "Zposition"]
    path = tmp_path / "tx.bvh"
    write_bvh(sk, m, path)
    _, names, P, _ = fk_from_bvh_reader(path, overwrite=True)
    pose = motion_fk(sk, m)
    err = max(np.abs(P[n] - pose.start[:, sk.index[n]]).max() for n in names)
    assert err < 1e-9, err
    assert np.abs(pose.start[:, j] - motion_fk(sk02, walk_part).start[:, j]).max() > 0.1  # the shift is there


def test_length_dofs_are_refused(sk02, walk_part):
    j = sk02.index["lhumerus"]
    dofs = list(sk02.dofs)
    dofs[j] = ("rx", "ry", "rz", "l")
    lim = list(sk02.dof_limits)
    lim[j] = lim[j] + ((-1.0, 1.0),)
    sk = sk02.with_changes(dofs=tuple(dofs), dof_limits=tuple(lim))
    with pytest.raises(ValueError, match="bone 'lhumerus' has one"):
        format_bvh(sk, walk_part)
