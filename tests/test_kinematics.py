"""Forward kinematics: golden reference, rest pose, constant bone lengths, hand examples."""

from __future__ import annotations

import numpy as np
import pytest

from retarget.acclaim import parse_amc, parse_asf, read_amc, read_asf
from retarget.kinematics import dof_table, fk_reference, forward_kinematics, motion_fk
from retarget.skeleton import zero_motion
from tests.conftest import REFERENCE, TINY_ASF, cmu_path


def Rx(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def Ry(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def Rz(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def test_golden_reference_02_01(sk02, walk):
    ref = np.load(REFERENCE / "02_01_fk.npz")
    assert list(ref["bone_names"]) == list(sk02.names)
    np.testing.assert_array_equal(ref["parent_index"], sk02.parents)
    pose = motion_fk(sk02, walk.take(ref["frame_index"]))
    np.testing.assert_allclose(pose.start, ref["start"], atol=1e-6, rtol=0)
    np.testing.assert_allclose(pose.end, ref["end"], atol=1e-6, rtol=0)
    np.testing.assert_allclose(pose.rotation, ref["rot"], atol=1e-6, rtol=0)
    # And much tighter than the contract asks.
    assert np.abs(pose.end - ref["end"]).max() < 1e-12


@pytest.mark.parametrize("name", ["01.asf", "02.asf", "03.asf"])
def test_zero_pose_is_rest_pose(name):
    sk = read_asf(cmu_path(name))
    pose = motion_fk(sk, zero_motion(sk))
    for j in range(1, sk.n_bones):
        p = sk.parents[j]
        np.testing.assert_allclose(pose.start[0, j], pose.end[0, p], atol=1e-12)
        np.testing.assert_allclose(pose.end[0, j] - pose.start[0, j], sk.length[j] * sk.direction[j], atol=1e-12)
        np.testing.assert_allclose(pose.rotation[0, j], np.eye(3), atol=1e-12)


@pytest.mark.parametrize("clip", ["01_01.amc", "02_01.amc", "02_03.amc", "02_04.amc", "02_05.amc", "02_06.amc", "03_01.amc"])
def test_bone_lengths_constant_on_every_frame(clip):
    sk = read_asf(cmu_path(clip[:2] + ".asf"))
    pose = motion_fk(sk, read_amc(cmu_path(clip), sk))
    lengths = np.linalg.norm(pose.end - pose.start, axis=-1)
    expected = sk.length * np.linalg.norm(sk.direction, axis=-1)
    np.testing.assert_allclose(lengths, np.broadcast_to(expected, lengths.shape), atol=1e-9)
    R = pose.rotation
    np.testing.assert_allclose(R @ np.swapaxes(R, -1, -2), np.broadcast_to(np.eye(3), R.shape), atol=1e-12)


def test_hand_computed_axis_and_dof_order():
    # One bone along +x of length 2 with axis rz=90: C = Rz(90). dof "rz rx", first listed first.
    text = (":units\n length 1\n angle deg\n:root\n order TX TY TZ RX RY RZ\n axis XYZ\n position 0 0 0\n"
            " orientation 0 0 0\n:bonedata\n begin\n name a\n direction 1 0 0\n length 2\n axis 0 0 90 XYZ\n"
            " dof rz rx\n end\n:hierarchy\n begin\n root a\n end\n")
    sk = parse_asf(text)
    m = parse_amc("1\nroot 0 0 0 0 0 0\na 90 0\n2\nroot 0 0 0 0 0 0\na 0 90\n3\nroot 0 0 0 0 0 0\na 90 90\n", sk)
    end = motion_fk(sk, m).end[:, 1]
    # Frame 1: M = Rz(90); W = C M C^T = Rz(90): (2,0,0) -> (0,2,0).
    np.testing.assert_allclose(end[0], [0, 2, 0], atol=1e-12)
    # Frame 2: M = Rx(90); W = Rz(90) Rx(90) Rz(-90) = rotation about +y by 90: (2,0,0) -> (0,0,-2).
    np.testing.assert_allclose(end[1], [0, 0, -2], atol=1e-12)
    # Frame 3: M = Rx(90) @ Rz(90) (rz applied first). By hand:
    C = Rz(np.pi / 2)
    W = C @ Rx(np.pi / 2) @ Rz(np.pi / 2) @ C.T
    np.testing.assert_allclose(end[2], W @ [2, 0, 0], atol=1e-12)
    # C^T (2,0,0) = (0,-2,0); Rz(90) -> (2,0,0); Rx(90) keeps it; C -> (0,2,0).
    np.testing.assert_allclose(end[2], [0, 2, 0], atol=1e-12)
    # The other order, Rz(90) @ Rx(90), would give (0,0,-2).
    np.testing.assert_allclose(C @ Rz(np.pi / 2) @ Rx(np.pi / 2) @ C.T @ [2, 0, 0], [0, 0, -2], atol=1e-12)


def test_root_order_and_axis_are_honoured(tiny):
    m = parse_amc("1\nroot 1 2 3 30 -20 45\nupper 0 0 0\nlower 0 0\nhand 0\n", tiny)
    pose = motion_fk(tiny, m)
    d = np.deg2rad
    # orientation (10, -20, 30) are the x, y, z angles; axis ZXY applies Z first.
    C = Ry(d(-20)) @ Rx(d(10)) @ Rz(d(30))
    # AMC root line "tx ty tz rz rx ry" = 1 2 3 30 -20 45; order RZ RX RY applies rz first.
    M = Ry(d(45)) @ Rx(d(-20)) @ Rz(d(30))
    np.testing.assert_allclose(pose.rotation[0, 0], C @ M, atol=1e-12)
    np.testing.assert_allclose(pose.end[0, 0], [1, 2, 3], atol=1e-12)


def test_matches_plain_per_frame_reference(tiny, sk02, walk, rng):
    fast = motion_fk(sk02, walk.take(range(0, 343, 17)))
    slow = fk_reference(sk02, walk.root[::17], walk.angles[::17])
    for a, b in zip(fast[:3], slow[:3]):
        np.testing.assert_allclose(a, b, atol=1e-10)
    m = zero_motion(tiny, 4).with_changes(angles=rng.normal(size=(4, 4, 3)) * tiny.dof_mask, root=rng.normal(size=(4, 3)))
    for a, b in zip(motion_fk(tiny, m)[:3], fk_reference(tiny, m.root, m.angles)[:3]):
        np.testing.assert_allclose(a, b, atol=1e-12)


def test_translation_and_stretch_dofs(tiny):
    text = TINY_ASF.replace("dof ry rx\n    limits (-10 150) (-60 60)", "dof tx ty tz l ry")
    sk = parse_asf(text)
    m = parse_amc("1\nroot 0 0 0 0 0 0\nupper 10 20 30\nlower 0.5 -0.25 1 0.75 30\nhand 5\n", sk)
    fast = motion_fk(sk, m)
    slow = fk_reference(sk, m.root, m.angles, m.translation, m.stretch)
    for a, b in zip(fast[:3], slow[:3]):
        np.testing.assert_allclose(a, b, atol=1e-12)
    lower = sk.bone("lower")
    assert np.linalg.norm(fast.end[0, lower] - fast.start[0, lower]) == pytest.approx(1.5 + 0.75)
    assert not np.allclose(fast.start[0, lower], fast.end[0, sk.bone("upper")])  # tx ty tz shifted it


def test_dof_axes_are_the_intermediate_euler_axes(tiny, rng):
    m = zero_motion(tiny, 3).with_changes(angles=rng.normal(size=(3, 4, 3)) * tiny.dof_mask)
    pose = forward_kinematics(tiny, m.root, m.angles, with_axes=True)
    # Numerical check: rotating dof d by h moves every descendant point by h * axis x (p - joint).
    h = 1e-6
    for col, (b, k) in enumerate(dof_table(tiny)):
        a = m.angles.copy()
        a[:, b, k] += h
        moved = forward_kinematics(tiny, m.root, a).end[:, 3]
        expect = np.cross(pose.axes[:, col], pose.end[:, 3] - pose.start[:, b])
        np.testing.assert_allclose((moved - pose.end[:, 3]) / h, expect, atol=1e-5)


def test_ik_problems_take_their_terms_from_the_one_fk_plan(sk02):
    """One FK plan: an IK problem's constant terms are the skeleton plan's rows, and its
    dof columns are the plan's, renumbered within the problem."""
    from retarget.ik.chains import build_problem
    from retarget.kinematics import fk_plan

    plan = fk_plan(sk02)
    pr = build_problem(sk02, [("lclavicle", "lhand"), ("rfemur", "rtoes")])
    assert np.array_equal(pr.D, plan.D[pr.bones]) and np.array_equal(pr.u, plan.u[pr.bones])
    full = dof_table(sk02)
    for b, steps in zip(pr.bones, pr.steps):
        assert [(k, tuple(pr.variables[c])) for k, c in steps] == [(k, full[c]) for k, c in plan.steps[b]]
