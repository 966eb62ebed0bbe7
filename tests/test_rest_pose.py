"""[retarget] between rest poses: a Mixamo-like T-pose rig against CMU's splayed-leg rest pose.

The rig's motion is made here, independently of ``retarget.transfer``: every rig joint
takes the world rotation of its CMU bone composed with the shortest rotation from the
rig's rest bone direction to the CMU one (scipy does the Euler decomposition), so the
bones point where CMU's point. Retargeting the AMC onto that rig must give the same.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from retarget.acclaim import read_amc, read_asf
from retarget.bvh import read_bvh, read_bvh_skeleton, write_bvh
from retarget.errors import ConfigError
from retarget.feet import FeetConfig, find, foot_skate
from retarget.ik import SolverConfig, solve
from retarget.kinematics import motion_fk
from retarget.transfer import RetargetConfig, retarget_clip, transfer, transfer_report
from tests.conftest import cmu_path

NS = "mixamorig:"
# name, parent, CMU ASF bone it plays, OFFSET [cm] in T-pose (arms along x, legs straight down)
RIG = [
    ("Hips", None, "root", (0.0, 100.0, 0.0)),
    ("Spine", "Hips", "lowerback", (0.0, 10.0, 0.0)),
    ("Spine1", "Spine", "upperback", (0.0, 11.0, 0.0)),
    ("Spine2", "Spine1", "thorax", (0.0, 12.0, 0.0)),
    ("Neck", "Spine2", "lowerneck", (0.0, 14.0, 0.0)),
    ("Head", "Neck", "head", (0.0, 9.0, 0.0)),
    ("LeftShoulder", "Spine2", "lclavicle", (6.0, 12.0, 0.0)),
    ("LeftArm", "LeftShoulder", "lhumerus", (11.0, 0.0, 0.0)),
    ("LeftForeArm", "LeftArm", "lradius", (27.0, 0.0, 0.0)),
    ("LeftHand", "LeftForeArm", "lwrist", (26.0, 0.0, 0.0)),
    ("RightShoulder", "Spine2", "rclavicle", (-6.0, 12.0, 0.0)),
    ("RightArm", "RightShoulder", "rhumerus", (-11.0, 0.0, 0.0)),
    ("RightForeArm", "RightArm", "rradius", (-27.0, 0.0, 0.0)),
    ("RightHand", "RightForeArm", "rwrist", (-26.0, 0.0, 0.0)),
    ("LeftUpLeg", "Hips", "lfemur", (9.0, -5.0, 0.0)),
    ("LeftLeg", "LeftUpLeg", "ltibia", (0.0, -44.0, 0.0)),
    ("LeftFoot", "LeftLeg", "lfoot", (0.0, -43.0, 0.0)),
    ("LeftToeBase", "LeftFoot", "ltoes", (0.0, -4.0, 12.0)),
    ("RightUpLeg", "Hips", "rfemur", (-9.0, -5.0, 0.0)),
    ("RightLeg", "RightUpLeg", "rtibia", (0.0, -44.0, 0.0)),
    ("RightFoot", "RightLeg", "rfoot", (0.0, -43.0, 0.0)),
    ("RightToeBase", "RightFoot", "rtoes", (0.0, -4.0, 12.0)),
]
END_SITES = {"Head": (0.0, 18.0, 0.0), "LeftHand": (18.0, 0.0, 0.0), "RightHand": (-18.0, 0.0, 0.0),
             "LeftToeBase": (0.0, 0.0, 7.0), "RightToeBase": (0.0, 0.0, 7.0)}
ORDER = "ZXY"  # every rig joint's rotation channels (CMU's BVH release writes Z X Y too, its ASF Z Y X)
A_POSE_DEG = 40.0  # the A-pose variant lowers the arms by this much


def _rig(pose: str):
    """The rig as {name: (parent, cmu bone, offset, rest vector)}; the rest vector is the
    joint's bone in the BVH reader's sense (its only child's OFFSET or its End Site; None
    where children sit at different OFFSETs, i.e. a bone of length 0)."""
    rig = {}
    for name, parent, cmu, off in RIG:
        off = np.array(off)
        if pose == "apose" and name in ("LeftForeArm", "LeftHand", "RightForeArm", "RightHand"):
            sign = 1.0 if name.startswith("Left") else -1.0
            a = np.radians(A_POSE_DEG)
            off = np.linalg.norm(off) * np.array([sign * np.cos(a), -np.sin(a), 0.0])
        rig[name] = [parent, cmu, off, None]
    for name in rig:
        kids = [k for k in rig if rig[k][0] == name]
        vecs = [rig[k][2] for k in kids] + ([np.array(END_SITES[name])] if name in END_SITES else [])
        if vecs and all(np.array_equal(v, vecs[0]) for v in vecs):
            rig[name][3] = vecs[0]
    if pose == "apose":
        for side, s in (("Left", 1.0), ("Right", -1.0)):
            a = np.radians(A_POSE_DEG)
            rig[side + "Hand"][3] = 18.0 * np.array([s * np.cos(a), -np.sin(a), 0.0])
    return rig


def _arc(a, b):
    """Test's own shortest rotation taking direction a to direction b (Rodrigues)."""
    a, b = a / np.linalg.norm(a), b / np.linalg.norm(b)
    v = np.cross(a, b)
    s, c = np.linalg.norm(v), a @ b
    if s < 1e-15:
        return np.eye(3)
    return Rotation.from_rotvec(v / s * np.arctan2(s, c)).as_matrix()


def rig_text(sk, motion, pose: str = "tpose") -> str:
    """A Mixamo-like BVH (centimetres, ``mixamorig:`` names, ZXY channels) playing ``motion``
    of the CMU skeleton ``sk`` so that every rig bone points where its CMU bone points."""
    rig = _rig(pose)
    pose_s = motion_fk(sk, motion)
    W = {}
    offset_of = {}
    for name, (parent, cmu, off, vec) in rig.items():  # parents come first in RIG
        if parent is None:
            q = np.eye(3)
        elif vec is None:
            q = offset_of[parent]  # a bone of length 0 turns with its parent's rest offset
        else:
            q = _arc(vec, sk.direction[sk.index[cmu]])
        offset_of[name] = q
        W[name] = pose_s.rotation[:, sk.index[cmu]] @ q
    cols = [(sk.position + motion.root) * sk.metres_per_unit * 100.0]  # cm
    lines = ["HIERARCHY"]

    def emit(name, depth):
        parent, _, off, _ = rig[name]
        pad = "  " * depth
        lines.append(f"{pad}{'ROOT' if parent is None else 'JOINT'} {NS}{name}")
        lines.append(pad + "{")
        lines.append(f"{pad}  OFFSET " + " ".join(repr(float(v)) for v in off))
        chans = " ".join(f"{a}rotation" for a in ORDER)
        lines.append(f"{pad}  CHANNELS {6 if parent is None else 3} "
                     + ("Xposition Yposition Zposition " if parent is None else "") + chans)
        local = W[name] if parent is None else np.swapaxes(W[parent], 1, 2) @ W[name]
        cols.append(Rotation.from_matrix(local).as_euler(ORDER, degrees=True))
        for k in [k for k in rig if rig[k][0] == name]:
            emit(k, depth + 1)
        if name in END_SITES:
            e = " ".join(repr(float(v)) for v in rig[name][3])
            lines.extend([f"{pad}  End Site", pad + "  {", f"{pad}    OFFSET {e}", pad + "  }"])
        lines.append(pad + "}")

    emit("Hips", 0)
    values = np.concatenate(cols, axis=1)
    lines += ["MOTION", f"Frames: {motion.n_frames}", f"Frame Time: {1.0 / motion.fps!r}"]
    lines += [" ".join(repr(float(v)) for v in row) for row in values]
    return "\n".join(lines) + "\n"


def bone_directions(sk, motion, bones):
    """(T, len(bones), 3) unit world directions of bones, from FK joint positions."""
    pose = motion_fk(sk, motion)
    d = pose.end[:, bones] - pose.start[:, bones]
    return d / np.linalg.norm(d, axis=-1, keepdims=True)


def angle_deg(a, b):
    return np.degrees(np.arctan2(np.linalg.norm(np.cross(a, b), axis=-1), np.sum(a * b, axis=-1)))


@pytest.fixture(scope="module")
def walk():
    sk = read_asf(cmu_path("02.asf"))
    return sk, read_amc(cmu_path("02_01.amc"), sk)


@pytest.fixture(scope="module", params=["tpose", "apose"])
def rig(request, walk, tmp_path_factory):
    sk, motion = walk
    path = tmp_path_factory.mktemp("rig") / f"mixamo_{request.param}.bvh"
    path.write_text(rig_text(sk, motion, request.param))
    return request.param, path


def _pairs(src, dst, source_of):
    """(target bones, source bones) of the mapped bones with a direction on both sides."""
    t = [i for i in range(1, dst.n_bones) if source_of[i] >= 0 and dst.length[i] > 0
         and src.length[source_of[i]] > 0 and dst.dofs[i]]
    return t, [int(source_of[i]) for i in t]


def test_the_rig_made_here_points_its_bones_like_the_source(walk, rig):
    sk, motion = walk
    dst, played = read_bvh(rig[1])
    assert dst.metres_per_unit == 0.01  # read as centimetres
    out = transfer(sk, motion, dst)
    t, s = _pairs(sk, dst, out.source_of)
    assert {dst.names[i] for i in t} >= {NS + "LeftUpLeg", NS + "LeftLeg", NS + "LeftForeArm", NS + "RightFoot"}
    err = angle_deg(bone_directions(dst, played, t), bone_directions(sk, motion, s))
    assert err.max() < 1e-6, err.max()


def test_retarget_onto_a_t_pose_rig_points_bones_like_the_source(walk, rig):
    sk, motion = walk
    dst, played = read_bvh(rig[1])
    out = transfer(sk, motion, dst)
    assert out.rest_pose == "align"
    t, s = _pairs(sk, dst, out.source_of)
    err = angle_deg(bone_directions(dst, out.motion, t), bone_directions(sk, motion, s))
    assert err.max() < 1.0, (dst.names[t[int(np.argmax(err.max(0)))]], err.max())
    assert err.max() < 1e-6  # every rig joint has 3 dofs: the directions are exact
    # and the twist is the one the rig was made with: same world rotations on every bone
    R_out, R_rig = motion_fk(dst, out.motion).rotation, motion_fk(dst, played).rotation
    assert np.abs(R_out - R_rig).max() < 1e-9
    rep = transfer_report(sk, dst, out)
    assert rep["rest_pose"] == "align" and 15 < rep["rest_alignment_deg"][NS + "LeftUpLeg"] < 25
    # the straight legs are measured splayed as CMU's stand: shorter than the rig's own 0.96 m
    assert rep["leg_length_target_m"] == pytest.approx(0.96)
    assert rep["leg_length_target_aligned_m"] < 0.93 and out.scale == pytest.approx(
        rep["leg_length_target_aligned_m"] / rep["leg_length_source_m"])
    # keeping the local rotations (the transfer for skeletons sharing a rest pose) is wrong here
    kept = transfer(sk, motion, dst, rest_pose="keep")
    legs = [t.index(dst.index[NS + b]) for b in ("LeftUpLeg", "RightLeg")]
    bad = angle_deg(bone_directions(dst, kept.motion, t), bone_directions(sk, motion, s))[:, legs]
    assert bad.min() > 15.0


def test_foot_plants_are_kept_on_the_rig(walk, rig):
    sk, motion = walk
    dst = read_bvh_skeleton(rig[1])
    transferred, report, plants = retarget_clip(sk, motion, dst, RetargetConfig(rig[1]), FeetConfig(enabled=True))
    assert report["rest_pose"] == "align"
    found = find(sk, motion, FeetConfig(enabled=True)).plants
    assert len(found) >= 8 and all(p.status == "pinned" for p in found)
    # solved on the rig as the pipeline's solve stage does
    moved = solve(dst, transferred, list(plants.contacts), SolverConfig()).motion
    # every plant of the source is held on the rig (none out of the straight legs' reach)
    assert len(plants.pins) == len(found)
    end = motion_fk(dst, moved).end * dst.metres_per_unit
    for c in plants.contacts:
        full = np.asarray(c.weights()) >= 1.0 - 1e-12
        err = np.linalg.norm(end[np.asarray(c.frames)[full], dst.index[c.effector]] - np.asarray(c.target)[full], axis=1)
        assert err.max() < 2e-3, c.name
    before, after = foot_skate(dst, transferred, plants)["total_m"], foot_skate(dst, moved, plants)["total_m"]
    assert after < 0.25 * before or before < 0.01
    # planted feet stay on the floor
    held = [p for p in plants.plants if p.status == "pinned"]
    assert min(end[p.first:p.last + 1, dst.index[p.bone], 1].min() for p in held) - plants.ground_m > -0.005
    # the solved feet still point like the source's away from the plants (IK moves them little)
    out = transfer(sk, motion, dst)
    feet = [dst.index[NS + "LeftFoot"], dst.index[NS + "RightFoot"]]
    src_feet = [int(out.source_of[b]) for b in feet]
    err = angle_deg(bone_directions(dst, moved, feet), bone_directions(sk, motion, src_feet))
    assert np.median(err) < 5.0


def test_asf_to_t_pose_bvh_and_back_is_the_identity(walk, rig, tmp_path):
    sk, motion = walk
    dst = read_bvh_skeleton(rig[1])
    there = transfer(sk, motion, dst)
    path = tmp_path / "there.bvh"
    write_bvh(dst, there.motion, path)
    dst2, m2 = read_bvh(path)
    back = transfer(dst2, m2, sk, scale=1.0 / there.scale)
    assert back.rest_pose == "align"
    # the bones the rig carries come back: every one the rig drives (upperneck, lhand and the
    # fingers have no rig joint and come back at rest), and the joints hanging from those only
    carried = [b for b in range(sk.n_bones) if back.source_of[b] >= 0]
    whole = [b for b in range(sk.n_bones) if all(a in carried or not sk.dofs[a] for a in sk.ancestors(b))]
    assert {sk.names[b] for b in whole} >= {"ltoes", "rtoes", "lwrist", "rwrist", "thorax", "lowerneck"}
    a, b = motion_fk(sk, motion), motion_fk(sk, back.motion)
    assert np.abs(a.rotation[:, carried] - b.rotation[:, carried]).max() < 1e-9
    assert np.abs(a.end[:, whole] - b.end[:, whole]).max() * sk.metres_per_unit < 1e-9
    # and their dof angles (the head's own differ: it turned for the upperneck too)
    same = [b for b in whole if b in carried]
    assert np.abs(back.motion.angles[:, same] - motion.angles[:, same]).max() < 1e-9
    # each derived scale measures the target's legs in the source's rest pose, so the two are
    # not exactly reciprocal; close, as both legs are much alike
    assert transfer(dst2, m2, sk).scale * there.scale == pytest.approx(1.0, abs=0.01)


def test_cmu_skeletons_keep_their_local_rotations_bit_for_bit(walk):
    sk, motion = walk
    for target in ("01.asf", "03.asf"):
        dst = read_asf(cmu_path(target))
        auto, keep = transfer(sk, motion, dst), transfer(sk, motion, dst, rest_pose="keep")
        assert auto.rest_pose == "keep" and transfer_report(sk, dst, auto)["rest_alignment_deg"] == {}
        assert np.array_equal(auto.motion.angles, keep.motion.angles)
        assert np.array_equal(auto.motion.root, keep.motion.root)
        # forcing "align" makes the bones point as the source's (02 and 03 differ by up to 13 deg)
        aligned = transfer(sk, motion, dst, rest_pose="align")
        t, s = _pairs(sk, dst, aligned.source_of)
        t3 = [i for i, j in zip(t, s) if len(dst.dofs[i]) == 3 and len(sk.dofs[j]) == 3]
        s3 = [int(aligned.source_of[i]) for i in t3]
        err = angle_deg(bone_directions(dst, aligned.motion, t3), bone_directions(sk, motion, s3))
        assert err.max() < 1e-6


def test_rest_pose_and_metres_per_unit_keys(tmp_path):
    asf = tmp_path / "t.asf"
    asf.write_text("x")
    cfg = RetargetConfig.from_table({"skeleton": "t.asf", "rest_pose": "align", "metres_per_unit": 0.01}, tmp_path)
    assert cfg.rest_pose == "align" and cfg.metres_per_unit == 0.01
    assert cfg.to_table()["rest_pose"] == "align" and cfg.to_table()["metres_per_unit"] == 0.01
    assert set(RetargetConfig.from_table({"skeleton": "t.asf"}, tmp_path).to_table()) == {"skeleton"}
    for key, bad in (("rest_pose", "tpose"), ("rest_pose", 1), ("metres_per_unit", 0),
                     ("metres_per_unit", -2.0), ("metres_per_unit", True), ("metres_per_unit", float("inf")),
                     ("metres_per_unit", "cm")):
        with pytest.raises(ConfigError) as e:
            RetargetConfig.from_table({"skeleton": "t.asf", key: bad}, tmp_path)
        assert e.value.key == f"retarget.{key}"
    with pytest.raises(ConfigError) as e:
        transfer(None, None, None, rest_pose="sideways")
    assert e.value.key == "retarget.rest_pose"


def test_a_run_onto_the_rig_aligns_and_takes_the_target_unit(walk, tmp_path):
    """``retarget run`` with ``[retarget] skeleton = rig.bvh``: aligned, written as BVH on the
    rig; ``[retarget] metres_per_unit`` replaces the unit guess of the target."""
    import json
    import os

    from typer.testing import CliRunner

    from retarget.cli.app import app

    sk, motion = walk
    (tmp_path / "clips").mkdir()
    os.symlink(cmu_path("02_01.amc"), tmp_path / "clips" / "02_01.amc")
    os.symlink(cmu_path("02.asf"), tmp_path / "clips" / "02.asf")
    (tmp_path / "rig.bvh").write_text(rig_text(sk, motion.take(range(2))))
    runs = {}
    for name, extra in (("guess", ""), ("given", "metres_per_unit = 0.02\n")):
        job = tmp_path / f"{name}.toml"
        job.write_text(f'[input]\nclips = "clips"\n[retarget]\nskeleton = "rig.bvh"\n{extra}')
        r = CliRunner().invoke(app, ["run", str(job), "--out", str(tmp_path / name), "--workers", "1"])
        assert r.exit_code == 0, r.output
        runs[name] = json.loads((tmp_path / name / "02_01" / "report.json").read_text())["summary"]
        moved = tmp_path / name / "02_01" / "02_01.bvh"
        dst, m = read_bvh(moved, runs[name]["bvh_units"]["target"]["metres_per_unit"])
        t, s = _pairs(sk, dst, transfer(sk, motion, dst).source_of)
        err = angle_deg(bone_directions(dst, m, t), bone_directions(sk, motion, s))
        assert err.max() < 1e-6  # the written rig clip points its bones like the source
    guess, given = runs["guess"], runs["given"]
    assert guess["retarget"]["rest_pose"] == "align"
    assert guess["bvh_units"]["target"]["guessed"] and guess["bvh_units"]["target"]["metres_per_unit"] == 0.01
    assert not given["bvh_units"]["target"]["guessed"] and given["bvh_units"]["target"]["metres_per_unit"] == 0.02
    # a rig twice as large (in metres) gets its root path scaled twice as much
    assert given["retarget"]["scale"] == pytest.approx(2 * guess["retarget"]["scale"], rel=1e-12)
    import tomllib  # the clip's pipeline.toml keeps the key, so `retarget render OUT` reads the rig alike

    written = tomllib.loads((tmp_path / "given" / "02_01" / "pipeline.toml").read_text())
    assert written["retarget"]["metres_per_unit"] == 0.02
    bad = tmp_path / "bad.toml"
    bad.write_text('[input]\nclips = "clips"\n[retarget]\nskeleton = "rig.bvh"\nmetres_per_unit = -1\n')
    r = CliRunner().invoke(app, ["run", str(bad), "--out", str(tmp_path / "bad"), "--workers", "1"])
    assert r.exit_code != 0 and "retarget.metres_per_unit" in r.output and "bad.toml" in r.output
