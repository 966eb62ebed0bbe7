"""Retargeting: rotation transfer through axis frames, root scaling, name maps, config."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from retarget.acclaim import format_amc, parse_amc, read_amc, read_asf, write_asf
from retarget.errors import ConfigError
from retarget.kinematics import motion_fk
from retarget.rotations import local_rotations, rotation_angle
from retarget.skeleton import zero_motion
from retarget.transfer import RetargetConfig, bone_map, derive_scale, leg_length_m, transfer, transfer_report
from tests.conftest import cmu_path

ORDERS = list(itertools.permutations(range(3)))


def _order(axes):
    return "".join("XYZ"[a] for a in axes)


@pytest.fixture(scope="module")
def walk_part(walk):
    return walk.take(np.arange(0, walk.n_frames, 3))


def longer_legs(sk, factor=1.2):
    """02.asf with femur and tibia lengths scaled (the issue's synthetic target)."""
    length = np.array(sk.length)
    for b in ("lfemur", "ltibia", "rfemur", "rtibia"):
        length[sk.index[b]] *= factor
    return sk.with_changes(length=length)


# ------------------------------------------------------------------- transfer
@pytest.mark.parametrize("target", ["01.asf", "03.asf"])
def test_cmu_skeletons_share_axes_so_transfer_is_exact(target, sk02, walk_part):
    dst = read_asf(cmu_path(target))
    out = transfer(sk02, walk_part, dst)
    # same world rotation of every bone (FK of the transferred local rotations)
    ps, pd = motion_fk(sk02, walk_part), motion_fk(dst, out.motion)
    np.testing.assert_allclose(pd.rotation, ps.rotation, atol=1e-12)
    np.testing.assert_allclose(out.motion.angles, walk_part.angles, atol=1e-12)
    assert out.residual.max() < 1e-12
    # root path scaled by the leg ratio about the floor
    s = leg_length_m(dst) / leg_length_m(sk02)
    assert out.scale == pytest.approx(s, rel=1e-15)
    np.testing.assert_allclose(pd.start[:, 0] * dst.metres_per_unit, s * ps.start[:, 0] * sk02.metres_per_unit,
                               atol=1e-12)
    rep = transfer_report(sk02, dst, out)
    assert rep["scale"] == out.scale and rep["unmapped_target_bones"] == [] and rep["max_residual_deg"] == {}
    assert 0.9 < rep["limb_length_ratio"]["left leg"] < 1.1


def test_different_axis_frames_keep_world_rotations(sk02, walk_part, rng):
    """Every bone gets random axis angles (wrist-like Y=90 ones too) and three dofs."""
    J = sk02.n_bones
    axis_values = rng.uniform(-180, 180, (J, 3))
    axis_values[sk02.index["lhand"]] = [0, 90, 90]
    orders = tuple(_order(ORDERS[j % 6]) for j in range(J))
    dofs = (sk02.dofs[0],) + tuple(("rz", "rx", "ry") if sk02.dofs[j] else () for j in range(1, J))
    limits = ((),) + tuple(((-180, 180),) * 3 if sk02.dofs[j] else () for j in range(1, J))
    dst = sk02.with_changes(axis_values=axis_values, axis_order=orders, dofs=dofs, dof_limits=limits)
    out = transfer(sk02, walk_part, dst)
    np.testing.assert_allclose(motion_fk(dst, out.motion).rotation, motion_fk(sk02, walk_part).rotation, atol=1e-12)
    np.testing.assert_allclose(motion_fk(dst, out.motion).end, motion_fk(sk02, walk_part).end, atol=1e-10)
    assert out.residual.max() < 1e-12


def test_missing_dofs_project_and_report(sk02, walk_part):
    j = sk02.index["lhumerus"]
    dofs = list(sk02.dofs)
    dofs[j] = ("rx", "rz")
    lim = list(sk02.dof_limits)
    lim[j] = lim[j][:1] + lim[j][2:]
    dst = sk02.with_changes(dofs=tuple(dofs), dof_limits=tuple(lim))
    out = transfer(sk02, walk_part, dst)
    Ls, Ld = local_rotations(sk02, walk_part.angles), local_rotations(dst, out.motion.angles)
    np.testing.assert_allclose(rotation_angle(Ld[:, j], Ls[:, j]), out.residual[:, j], atol=1e-12)
    assert out.residual[:, j].max() > np.deg2rad(1)  # the walk does twist the humerus
    others = np.delete(np.arange(sk02.n_bones), j)
    np.testing.assert_allclose(Ld[:, others], Ls[:, others], atol=1e-12)  # local rotations elsewhere exact
    assert np.all(out.motion.angles[:, j, 1] == 0)
    # no small change of the two remaining angles brings it closer
    for d in itertools.product((-1e-4, 0, 1e-4), repeat=2):
        a = out.motion.angles.copy()
        a[:, j, 0] += d[0]
        a[:, j, 2] += d[1]
        assert np.all(rotation_angle(local_rotations(dst, a)[:, j], Ls[:, j]) >= out.residual[:, j] - 1e-12)
    assert "lhumerus" in transfer_report(sk02, dst, out)["max_residual_deg"]


def _hip_height(sk, foot):
    """Rest-pose drop from the root to the lowest joint of the leg chain, from the ASF numbers."""
    y = np.cumsum([sk.length[b] * sk.direction[b][1] for b in sk.chain("root", foot)])
    return -min(y.min(), 0.0) * sk.metres_per_unit


def test_longer_legs_scale_root_height_and_stride(sk02, walk_part):
    dst = longer_legs(sk02)
    expect = np.mean([_hip_height(dst, f) for f in ("ltoes", "rtoes")]) / np.mean(
        [_hip_height(sk02, f) for f in ("ltoes", "rtoes")])
    s = derive_scale(sk02, dst)
    assert s == pytest.approx(expect, rel=1e-12) and 1.15 < s < 1.2
    out = transfer(sk02, walk_part, dst)
    ps, pd = motion_fk(sk02, walk_part), motion_fk(dst, out.motion)
    np.testing.assert_allclose(pd.start[:, 0], s * ps.start[:, 0], rtol=1e-14)
    stride_s = np.linalg.norm(ps.start[-1, 0, [0, 2]] - ps.start[0, 0, [0, 2]])
    stride_d = np.linalg.norm(pd.start[-1, 0, [0, 2]] - pd.start[0, 0, [0, 2]])
    assert stride_d == pytest.approx(s * stride_s, rel=1e-12)
    # an explicit scale wins; the floor height is the pivot
    out = transfer(sk02, walk_part, dst, scale=1.1, ground_m=0.05)
    h = motion_fk(dst, out.motion).start[:, 0, 1] * dst.metres_per_unit
    np.testing.assert_allclose(h - 0.05, 1.1 * (ps.start[:, 0, 1] * sk02.metres_per_unit - 0.05), atol=1e-12)


def test_standing_on_the_floor_stays_on_the_floor(sk02):
    """Rest pose with the lowest foot point on y = 0: after the transfer, still on y = 0."""
    def feet_low(sk, pose):  # mean over the legs of each leg's lowest point
        return np.mean([pose.end[:, sk.chain("root", f), 1].min(axis=1) for f in ("ltoes", "rtoes")], axis=0)

    rest = zero_motion(sk02, 2)
    low = feet_low(sk02, motion_fk(sk02, rest))[0]
    rest = rest.with_changes(root=np.array([[0.0, -low, 0.0], [10.0, -low, 5.0]]))
    for factor in (0.8, 1.2, 1.5):
        dst = longer_legs(sk02, factor)
        pose = motion_fk(dst, transfer(sk02, rest, dst).motion)
        np.testing.assert_allclose(feet_low(dst, pose), 0.0, atol=1e-12)


def test_other_file_units_keep_metres(sk02, walk_part):
    k = 0.45 / 1.0  # a skeleton written with ':units length 1' (inches): lengths in inches
    dst = sk02.with_changes(units_length=1.0, length=np.array(sk02.length) / k)
    out = transfer(sk02, walk_part, dst)
    assert out.scale == pytest.approx(1.0, rel=1e-14)
    np.testing.assert_allclose(motion_fk(dst, out.motion).end * dst.metres_per_unit,
                               motion_fk(sk02, walk_part).end * sk02.metres_per_unit, atol=1e-12)


def _renamed(sk, renames):
    names = tuple(renames.get(n, n) for n in sk.names)
    hierarchy = tuple((renames.get(p, p), tuple(renames.get(k, k) for k in kids)) for p, kids in sk.hierarchy)
    return sk.with_changes(names=names, hierarchy=hierarchy)


def test_name_map_pairs_renamed_bones(sk02, walk_part):
    ren = {"lfemur": "LeftUpLeg", "ltibia": "LeftLeg", "ltoes": "LeftToeBase", "lhumerus": "LeftArm"}
    dst = _renamed(sk02, ren)
    out = transfer(sk02, walk_part, dst, names=ren)
    np.testing.assert_allclose(out.motion.angles, walk_part.angles, atol=1e-12)
    assert out.scale == pytest.approx(1.0, rel=1e-15)  # leg bones found through the map
    # without the map those bones stay at rest, and the legs cannot be measured
    with pytest.raises(ConfigError) as e:
        transfer(sk02, walk_part, dst)
    assert e.value.key == "retarget.scale" and "ltoes" in str(e.value)
    out = transfer(sk02, walk_part, dst, scale=1.0)
    assert np.all(out.motion.angles[:, dst.index["LeftUpLeg"]] == 0)
    assert "LeftUpLeg" in transfer_report(sk02, dst, out)["unmapped_target_bones"]


def test_unmapped_bone_between_is_absorbed_by_its_child(sk02, walk_part):
    dst = _renamed(sk02, {"lowerneck": "extra"})  # no source bone named 'extra'
    out = transfer(sk02, walk_part, dst)
    assert np.all(out.motion.angles[:, dst.index["extra"]] == 0)
    rs, rd = motion_fk(sk02, walk_part).rotation, motion_fk(dst, out.motion).rotation
    for b in ("upperneck", "head", "thorax", "lhand"):
        np.testing.assert_allclose(rd[:, dst.index[b]], rs[:, sk02.index[b]], atol=1e-12)


def test_bad_maps_name_the_key(sk02):
    with pytest.raises(ConfigError) as e:
        bone_map(sk02, sk02, {"lfemr": "lfemur"})
    assert e.value.key == "retarget.map.lfemr" and "unknown source bone 'lfemr'" in str(e.value)
    with pytest.raises(ConfigError) as e:
        bone_map(sk02, sk02, {"lfemur": "lfemurx"})
    assert e.value.key == "retarget.map.lfemur" and "lfemur" in e.value.choices
    with pytest.raises(ConfigError) as e:  # crossing the legs over to the arms breaks the tree
        bone_map(sk02, sk02, {"ltibia": "lradius", "lradius": "ltibia"})
    assert "breaks the hierarchy" in str(e.value)


def test_written_amc_reads_back(sk02, walk_part):
    dst = longer_legs(sk02)
    out = transfer(sk02, walk_part, dst).motion
    back = parse_amc(format_amc(out, dst), dst)
    np.testing.assert_allclose(back.angles, out.angles, atol=1e-15)
    np.testing.assert_array_equal(back.root, out.root)
    assert [dst.names[b] for b in back.bone_order] == [sk02.names[b] for b in walk_part.bone_order]


# ------------------------------------------------------------------- config
def test_config_validation(tmp_path):
    asf = tmp_path / "t.asf"
    asf.write_text(cmu_path("01.asf").read_text())
    cfg = RetargetConfig.from_table({"skeleton": "t.asf", "map": {"lfemur": "lfemur"}, "scale": 1.1}, tmp_path)
    assert cfg.skeleton == asf and cfg.scale == 1.1 and cfg.map == {"lfemur": "lfemur"}
    assert cfg.to_table() == {"skeleton": str(asf), "map": {"lfemur": "lfemur"}, "scale": 1.1}
    cases = [
        ({"skeleton": "t.asf", "scale": 0}, "retarget.scale", "positive"),
        ({"skeleton": "t.asf", "scale": "big"}, "retarget.scale", "positive"),
        ({"skeleton": "t.asf", "scale": True}, "retarget.scale", "positive"),
        ({"skeleton": "t.asf", "map": ["a"]}, "retarget.map", "table"),
        ({"skeleton": "t.asf", "map": {"a": 3}}, "retarget.map.a", "target bone"),
        ({"skeleton": "t.asf", "map": {"a": "x", "b": "x"}}, "retarget.map.b", "already"),
        ({"skeleton": "t.asf", "map": {"root": "x"}}, "retarget.map.root", "roots"),
        ({"skeleton": "none.asf"}, "retarget.skeleton", "no such file"),
        ({"skeleton": 5}, "retarget.skeleton", "path"),
        ({}, "retarget.skeleton", "missing"),
        ({"skeleton": "t.asf", "scael": 1}, "retarget.scael", "unknown key"),
    ]
    for table, key, text in cases:
        with pytest.raises(ConfigError) as e:
            RetargetConfig.from_table(table, tmp_path)
        assert e.value.key == key and text in str(e.value), (table, str(e.value))


# ------------------------------------------------------------- the clip and its plants
from retarget import feet  # noqa: E402
from retarget.feet import FeetConfig  # noqa: E402
from retarget.ik import ContactTargets, SolverConfig, solve  # noqa: E402
from retarget.pipeline import stages  # noqa: E402
from retarget.pipeline.config import config_from_dict  # noqa: E402
from retarget.transfer import Retargeted, move_contacts, retarget_clip  # noqa: E402


def _targets(name):
    if name == "longer legs":
        return longer_legs(read_asf(cmu_path("02.asf")))
    return read_asf(cmu_path(name))


def _worst_full_weight_error_m(sk, motion, contacts) -> float:
    """[m] the largest distance of an effector's end from its target on the contact's
    full-weight frames, by an FK here."""
    end = motion_fk(sk, motion).end * sk.metres_per_unit
    worst = 0.0
    for c in contacts:
        full = np.asarray(c.weights()) >= 1.0 - 1e-12
        f = np.asarray(c.frames)[full]
        if len(f):
            d = np.linalg.norm(end[f, sk.index[c.effector]] - np.asarray(c.target)[full], axis=1)
            worst = max(worst, float(d.max()))
    return worst


@pytest.mark.parametrize("target", ["01.asf", "03.asf", "longer legs"])
def test_walk_retargeted_with_plants_and_a_hand_target(target, sk02, walk):
    """The plants retarget_clip moves onto the target, solved there with a hand target as
    the pipeline's solve stage does (the job's contacts first, then the plants)."""
    dst = _targets(target)
    plain = transfer(sk02, walk, dst).motion
    hand_m = motion_fk(dst, plain).end[:, dst.index["lhand"]] * dst.metres_per_unit
    frames = np.arange(100, 201)
    hand = ContactTargets("lhand", "lclavicle", frames, hand_m[frames] + [0.05, 0.08, 0.03], name="lhand")
    moved, report, plants = retarget_clip(sk02, walk, dst, RetargetConfig("target.asf"), FeetConfig(enabled=True))
    assert len(plants.pins) >= 4  # a 2.9 s walk: three steps per foot
    source = feet.detect(sk02, walk, FeetConfig(enabled=True))
    assert plants.ground_m == source.ground_m  # the floor is the source's, where the feet were planted
    assert report["foot_travel_source_m"] == feet.clip_skate(sk02, walk, source)["travel_m"]
    solver = SolverConfig()
    everything = [hand] + list(plants.contacts)
    out = solve(dst, moved, everything, solver).motion
    # planted feet: skate below 1 cm per plant, and much less than before the IK
    before, after = feet.foot_skate(dst, moved, plants), feet.foot_skate(dst, out, plants)
    assert all(p["travel_m"] < 0.01 for p in after["plants"]), after["plants"]
    assert after["total_m"] < 0.2 * before["total_m"]
    # every contact (plants and the hand) within epsilon on its full-weight frames, checked by FK here
    end = motion_fk(dst, out).end * dst.metres_per_unit
    np.testing.assert_array_less(np.linalg.norm(end[frames, dst.index["lhand"]] - hand.target, axis=1),
                                 solver.epsilon * (1 + 1e-9))
    assert _worst_full_weight_error_m(dst, out, everything) <= solver.epsilon * (1 + 1e-9)
    # planted feet do not go below the floor
    held = [p for p in plants.plants if p.status == "pinned"]
    lowest = min(end[p.first:p.last + 1, dst.index[p.bone], 1].min() for p in held) - plants.ground_m
    assert lowest >= -solver.epsilon
    # free (swing) frames are not constrained: the toes dip at most 1 cm deeper than the source's do
    src_end = motion_fk(sk02, walk).end * sk02.metres_per_unit
    for name in ("ltoes", "rtoes"):
        assert end[:, dst.index[name], 1].min() >= src_end[:, sk02.index[name], 1].min() - 0.01
    ratio = report["limb_length_ratio"]
    if target == "longer legs":
        assert ratio["left leg"] == pytest.approx(1.2) and ratio["left arm"] == pytest.approx(1.0)
        assert report["scale"] > 1.15


def test_without_feet_only_the_transfer_runs(sk02, walk_part):
    dst = longer_legs(sk02)
    res = retarget_clip(sk02, walk_part, dst, RetargetConfig("t.asf", scale=1.1))
    assert isinstance(res, Retargeted) and res.plants is None
    plain = transfer(sk02, walk_part, dst, scale=1.1)
    np.testing.assert_array_equal(res.motion.angles, plain.motion.angles)
    np.testing.assert_array_equal(res.motion.root, plain.motion.root)
    assert res.report == transfer_report(sk02, dst, plain) and res.report["scale"] == 1.1


def test_the_pipeline_retargets_through_retarget_clip(tmp_path, sk02):
    """The load stage's clip, plants and summary.retarget record are retarget_clip's."""
    dst = longer_legs(sk02)
    write_asf(dst, tmp_path / "legs.asf")
    table = {"input": {"clips": str(cmu_path("02_01.amc")), "skeleton": str(cmu_path("02.asf"))},
             "feet": {"enabled": True}, "retarget": {"skeleton": str(tmp_path / "legs.asf")}}
    cfg = config_from_dict(table, tmp_path)
    loaded = stages.load(stages.ClipTask("02_01", str(cmu_path("02_01.amc")), str(cmu_path("02.asf"))), cfg)
    target = read_asf(tmp_path / "legs.asf")
    motion, report, plants = retarget_clip(sk02, read_amc(cmu_path("02_01.amc"), sk02), target, cfg.retarget, cfg.feet)
    np.testing.assert_array_equal(loaded.motion.angles, motion.angles)
    np.testing.assert_array_equal(loaded.motion.root, motion.root)
    assert loaded.retarget == report and "foot_skate_source_mps" in report
    assert [(p.name, p.first, p.last, p.status) for p in loaded.plants.plants] == \
        [(p.name, p.first, p.last, p.status) for p in plants.plants]
    for a, b in zip(loaded.plants.contacts, plants.contacts):
        np.testing.assert_array_equal(a.target, b.target)


def test_move_contacts_scales_horizontally_and_keeps_floor(sk02):
    ren = {"ltoes": "LeftToe", "lfemur": "LeftUpLeg"}
    dst = _renamed(sk02, ren)
    src_of = bone_map(sk02, dst, ren)
    c = ContactTargets("ltoes", "lfemur", np.arange(3), np.array([[1.0, 0.03, 2.0], [1.0, 0.01, 2.0], [0, -0.5, 0]]),
                       np.array([0.5, 1.0, 1.0]), "foot:ltoes#0")
    (m,) = move_contacts([c], sk02, dst, src_of, 1.5, ground_m=0.02)
    assert (m.effector, m.start, m.name) == ("LeftToe", "LeftUpLeg", "foot:ltoes#0")
    np.testing.assert_array_equal(m.target, [[1.5, 0.03, 3.0], [1.5, 0.02, 3.0], [0, 0.02, 0]])
    np.testing.assert_array_equal(m.weight, c.weight)
    with pytest.raises(ConfigError) as e:
        move_contacts([c], sk02, _renamed(sk02, ren), bone_map(sk02, _renamed(sk02, ren)), 1.0)
    assert e.value.key == "retarget.map" and "'ltoes' has no bone on the target" in str(e.value)


def test_the_same_skeleton_moves_nothing(sk02):
    """An identical target at scale 1: the clip comes back as read (bits, header, file text)."""
    from retarget.acclaim import amc_bytes, read_amc

    walk = read_amc(cmu_path("02_01.amc"), sk02)
    same = read_asf(cmu_path("02.asf"))
    out = transfer(sk02, walk, same, ground_m=0.3)
    assert out.scale == 1.0 and out.motion is walk and not out.residual.any()
    assert amc_bytes(out.motion, same) == cmu_path("02_01.amc").read_bytes()
    assert transfer(sk02, walk, same, scale=1.2).motion is not walk  # a real scale is a real transfer
