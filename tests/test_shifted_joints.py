"""IK on a skeleton whose joints above the chain carry position channels (a BVH with
6-channel non-root joints): the solver, the check and the report place the bones as
the full FK does (translation dofs included), checked with the independent FK."""

import numpy as np
import pytest

from retarget.clips import read_clip
from retarget.ik import ContactTargets, SolverConfig, continuity, solve
from retarget.ik.jacobian import base_from_pose, base_slots, input_base, shifts_bones
from retarget.ik.chains import build_problem
from retarget.kinematics import fk_reference, motion_fk
from retarget.obstacles import Sphere
from retarget.obstacles.segments import bone_clearance
from retarget.stability import StabilityConfig, check

from conftest import CMU

#: [file units] how far the file moves the Spine joint up from its OFFSET on every frame
LIFT = 1.5


def shifted_spine_bvh(tmp_path):
    """The CMU BVH release's 01_01 with ``Xposition Yposition Zposition`` channels added
    to the (non-root) Spine joint: OFFSET + (0, LIFT, 0) on every frame."""
    lines = (CMU.parent / "bvh" / "01_01.bvh").read_text().splitlines()
    out, joint, column, count, offset = [], None, None, 0, None
    for i, line in enumerate(lines):
        words = line.split()
        if words[:1] in (["ROOT"], ["JOINT"]):
            joint = words[1]
        elif words[:1] == ["OFFSET"] and joint == "Spine":
            offset = [float(v) for v in words[1:4]]
        elif words[:1] == ["CHANNELS"]:
            if joint == "Spine":
                column = count
                line = line.replace("CHANNELS 3", "CHANNELS 6 Xposition Yposition Zposition")
            count += int(words[1])
        out.append(line)
        if words[:2] == ["Frame", "Time:"]:
            body = lines[i + 1:]
            break
    pos = [f"{offset[0]:.5f}", f"{offset[1] + LIFT:.5f}", f"{offset[2]:.5f}"]
    out += [" ".join(v[:column] + pos + v[column:]) for v in (b.split() for b in body) if v]
    path = tmp_path / "01_01.bvh"
    path.write_text("\n".join(out) + "\n")
    return path


@pytest.fixture(scope="module")
def shifted(tmp_path_factory):
    sk, motion = read_clip(shifted_spine_bvh(tmp_path_factory.mktemp("bvh")))
    assert "ty" in [d.lower() for d in sk.dofs[sk.bone("Spine")]]
    assert np.abs(motion.translation).max() == pytest.approx(LIFT, abs=1e-9)
    return sk, motion


def independent_pose(sk, motion, frames):
    """The independent FK (``kinematics.fk_reference``) of ``frames``: bone starts and ends [m]."""
    pick = lambda a: None if a is None else a[frames]  # noqa: E731
    pose = fk_reference(sk, motion.root[frames], motion.angles[frames], pick(motion.translation), pick(motion.stretch))
    return pose.start * sk.metres_per_unit, pose.end * sk.metres_per_unit


def independent_ends(sk, motion, frames):
    return independent_pose(sk, motion, frames)[1]


def test_a_hand_window_meets_its_target_where_the_file_puts_the_arm(shifted):
    """The chain LeftShoulder..LeftHand hangs below the shifted Spine: the solver's base
    (the input pose above the chain) and the report's errors include the shift."""
    sk, motion = shifted
    e = sk.bone("LeftHand")
    frames = np.arange(100, 130)
    p = independent_ends(sk, motion, frames)
    ct = [ContactTargets("LeftHand", "LeftShoulder", frames, p[:, e] + [0.0, 0.05, 0.05])]
    cfg = SolverConfig()
    out = check(sk, motion, solve(sk, motion, ct, cfg), ct, cfg, StabilityConfig())
    assert (out.status[frames] == "ok").all()
    err = np.linalg.norm(independent_ends(sk, out.motion, frames)[:, e] - ct[0].target, axis=1)
    assert err.max() <= cfg.epsilon  # the shift is ~8 cm: ignoring it misses by that much
    assert np.allclose(out.error_m[frames], err, atol=1e-9)  # the report says what the file does


def test_clearance_includes_the_shift(shifted):
    """The check's clearance of the arm against a ball equals the engine run on the
    independent FK's bone segments."""
    sk, motion = shifted
    frames = np.arange(100, 110)
    p = independent_ends(sk, motion, frames)
    h = sk.bone("LeftArm")
    ball = Sphere(center=p[5, h] + [0.0, 0.0, 0.12], radius=0.03, threshold=0.0)
    ct = [ContactTargets("LeftHand", "LeftShoulder", frames, p[:, sk.bone("LeftHand")])]
    cfg = SolverConfig()
    out = check(sk, motion, solve(sk, motion, ct, cfg, [ball]), ct, cfg, StabilityConfig(), [ball])
    chain = sk.chain("LeftShoulder", "LeftHand")
    start, end = independent_pose(sk, out.motion, frames)
    want = bone_clearance(start[:, chain], end[:, chain], [ball]).clearance
    assert np.allclose(out.min_clearance_m[frames], want.min(axis=1), atol=1e-9)


def test_base_from_the_full_fk_equals_the_chain_fk_base_without_shifts(sk02, walk):
    """Where nothing is shifted the two ways of taking the base agree to rounding."""
    pr = build_problem(sk02, [("lclavicle", "lhand")])
    pre = build_problem(sk02, [("root", "lhand")])
    frames = np.arange(0, 50)
    q_pre = np.ascontiguousarray(walk.angles[frames][:, pre.variables[:, 0], pre.variables[:, 1]].T)
    base, _ = input_base(sk02, pr, pre, walk.root[frames], q_pre)
    assert not shifts_bones(sk02, pre, walk)
    pose = motion_fk(sk02, walk, frames=frames)
    S = len(base_slots(pr))
    H, start = np.array(base.H), np.array(base.start)
    base_from_pose(sk02, pr, pose.rotation, pose.end, H, start)
    assert H.shape[0] == S
    assert np.allclose(H, base.H, atol=1e-12) and np.allclose(start, base.start, atol=1e-9)


def test_the_continuity_metric_uses_the_same_bone_ends(shifted):
    sk, motion = shifted
    frames = np.arange(0, motion.n_frames, 97)
    assert np.allclose(continuity.bone_ends_m(sk, motion)[frames], independent_ends(sk, motion, frames), atol=1e-9)
