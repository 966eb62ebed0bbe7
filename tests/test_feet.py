"""Foot plants on real CMU clips: ankle and toe detected apart (heel strike, toe-off), pins
one foot pose apart, travelling stretches split or left alone, plants never left worse,
the skate metric against an independent computation, the +20% leg goal, config errors."""

from __future__ import annotations

import json
import tomllib
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from conftest import ROOT, cmu_path
from retarget.acclaim import read_amc, read_asf, write_asf
from retarget import feet
from retarget.errors import ConfigError
from retarget.feet import FeetConfig, detect, find, foot_contacts, keep_no_worse, restore_weights, skate, summary
from retarget.ik import SolverConfig, solve
from retarget.kinematics import fk_reference, forward_kinematics, motion_fk
from retarget.pipeline import stages
from retarget.pipeline.config import config_from_dict
from retarget.skeleton import Motion
from retarget.transfer import RetargetConfig, retarget_clip

FORMAT_KEYS = {"ground_m", "points", "skate_before_mps", "skate_after_mps", "travel_before_m", "travel_after_m",
               "worst_travel_after_m", "plants"}
PLANT_KEYS = {"name", "foot", "point", "bone", "first", "last", "frames", "status", "reason", "travel_before_m",
              "travel_after_m", "skate_before_mps", "skate_after_mps"}


_REFERENCE = {}


def _end(sk, motion, bone) -> np.ndarray:
    """(T, 3) [m] END of a bone by the plain per-frame reference FK (independent of motion_fk)."""
    key = (id(sk), id(motion))
    if key not in _REFERENCE:  # slow on purpose (a loop over frames): once per motion
        if len(_REFERENCE) > 4:
            _REFERENCE.clear()
        end = np.asarray(fk_reference(sk, motion.root, motion.angles).end) * sk.metres_per_unit
        _REFERENCE[key] = (sk, motion, end)
    return _REFERENCE[key][2][:, sk.index[bone]]


def _path_m(xyz: np.ndarray) -> float:
    return float(sum(np.hypot(b[0] - a[0], b[2] - a[2]) for a, b in zip(xyz[:-1], xyz[1:])))


def _longer_legs(sk, factor=1.2):
    length = np.array(sk.length)
    for b in ("lfemur", "ltibia", "rfemur", "rtibia"):
        length[sk.index[b]] *= factor
    return sk.with_changes(length=length)


def _feet_job(tmp_path: Path, clip: str, asf: str, retarget: Path | None = None):
    """The shipped feet-only job (pipelines/foot_skate.toml) on one CMU clip."""
    table = tomllib.loads((ROOT / "pipelines" / "foot_skate.toml").read_text())
    table["input"] = {"clips": str(cmu_path(clip)), "skeleton": str(cmu_path(asf))}
    if retarget is not None:
        table["retarget"] = {"skeleton": str(retarget)}
    cfg = config_from_dict(table, tmp_path)
    task = stages.ClipTask(Path(clip).stem, str(cmu_path(clip)), str(cmu_path(asf)))
    return cfg, task


def _run(cfg, task, out: Path):
    loaded = stages.load(task, cfg)
    result = stages.check(stages.solve(stages.targets(loaded, cfg), cfg), cfg)
    stages.write(result, cfg, out)
    return result, json.loads((out / "report.json").read_text())


# ----------------------------------------------------------------------- detection
def test_walk_plants_ankle_and_toe_with_heel_strike_and_toe_off(sk02, walk):
    plants = detect(sk02, walk, FeetConfig(enabled=True))
    toe_heights = np.concatenate([_end(sk02, walk, b)[:, 1] for b in ("ltoes", "rtoes")])
    assert plants.ground_m == pytest.approx(toe_heights.min(), abs=1e-9)  # default: the lowest toe
    assert plants.points == ("ankle", "toe")
    by_name = {p.name: p for p in plants.plants}
    pairs = [(p, by_name[p.partner]) for p in plants.plants if p.partner and p.pin is not None
             and by_name[p.partner].pin is not None]
    assert len(pairs) >= 5  # 343 frames at 120 fps: about three steps per foot
    for foot, ankle, toe in (("ltoes", "ltibia", "ltoes"), ("rtoes", "rtibia", "rtoes")):
        mine = [p for p in plants.plants if p.foot == foot]
        assert [p.name for p in mine if p.point == "toe"] == [f"foot:{toe}#{n}" for n in range(3)]
        assert {p.contact.effector for p in mine if p.point == "ankle" and p.contact} == {ankle}
        assert all(p.start == foot.replace("toes", "femur") for p in mine)
    heel_first = 0
    for a, b in pairs:  # partner of a pinned plant: the two points of one foot, overlapping
        ankle, toe = (a, b) if a.point == "ankle" else (b, a)
        assert ankle.first <= toe.first + 2  # heel strike: the ankle is down first (or together)
        assert toe.last - ankle.last >= 5  # toe-off: the heel lifts while the toe still holds
        heel_first += ankle.first < toe.first
        # both pins come from one real foot pose: they are that pose's ankle-toe distance apart
        A, T = _end(sk02, walk, ankle.bone)[a.ref], _end(sk02, walk, toe.bone)[a.ref]
        assert np.linalg.norm(ankle.pin - toe.pin) == pytest.approx(np.linalg.norm(A - T), abs=1e-9)
    assert heel_first >= 1
    for p in plants.plants:  # each pin is where its point is: within a few cm over the plant
        if p.status == "pinned":
            xyz = _end(sk02, walk, p.bone)[p.first:p.last + 1]
            assert np.max(np.hypot(*(xyz[:, [0, 2]] - p.pin[[0, 2]]).T)) < 0.06, p.name
            assert p.pin[1] >= plants.ground_m
    assert foot_contacts(sk02, walk, FeetConfig()) == []  # disabled by default


def test_blended_goals_keep_the_foot_in_one_piece(sk02, walk):
    """Where ankle and toe are held at once (one easing in or out), their goals stay a foot apart."""
    plants = detect(sk02, walk, FeetConfig(enabled=True))
    pose = motion_fk(sk02, walk)
    mpu = sk02.metres_per_unit
    for foot, ankle, toe in (("ltoes", "ltibia", "ltoes"), ("rtoes", "rtibia", "rtoes")):
        goals = {}
        for bone in (ankle, toe):
            g = np.full((walk.n_frames, 3), np.nan)
            for c in plants.contacts:
                if c.effector == bone:
                    p_in = pose.end[c.frames, sk02.index[bone]] * mpu
                    g[c.frames] = p_in + c.weights()[:, None] * (c.target - p_in)  # the solver's goal
            goals[bone] = g
        both = ~np.isnan(goals[ankle][:, 0]) & ~np.isnan(goals[toe][:, 0])
        assert both.sum() > 60
        d = np.linalg.norm(goals[ankle][both] - goals[toe][both], axis=1)
        d_in = np.linalg.norm(pose.end[:, sk02.index[ankle]] - pose.end[:, sk02.index[toe]], axis=1) * mpu
        assert d_in.min() - 1e-4 <= d.min() and d.max() <= d_in.max() + 1e-4


def test_an_eased_goal_fades_the_plants_edge_correction(sk02, walk):
    """On an ease the goal is the input moved by the plant's edge correction times the
    ramp's weight: the correction shrinks smoothly while the foot moves as the input's does
    (a blend toward the fixed pin stepped faster and faster as the input foot left it)."""
    from retarget.contacts import smoothstep_ramp

    config = FeetConfig(enabled=True, ankles=(), floor=False)  # toe tips alone: each its own anchor
    plants = detect(sk02, walk, config)
    end = motion_fk(sk02, walk).end * sk02.metres_per_unit
    ramp = smoothstep_ramp(config.blend_frames)
    eased = 0
    for p in plants.plants:
        if p.status != "pinned":
            continue
        c = p.contact
        p_in = end[c.frames, sk02.index[p.bone]]
        offset = c.weights()[:, None] * (c.target - p_in)  # the solver's goal minus the input
        edge = np.clip(c.frames, p.first, p.last)
        distance = np.abs(c.frames - edge)
        weight = np.where(distance > 0, ramp[config.blend_frames - np.maximum(distance, 1)], 1.0)
        want = weight[:, None] * (p.pin - end[edge, sk02.index[p.bone]])
        np.testing.assert_allclose(offset, want, atol=1e-12, err_msg=p.name)
        eased += int(np.sum(distance > 0))
    assert eased >= 40


def test_turned_vectors():
    """``feet._turned``: the fraction w of the turn from u onto v, the length eased as well."""
    u, v = np.array([1.0, 0.0, 0.0]), np.array([0.0, 2.0, 0.0])
    np.testing.assert_allclose(feet._turned(u, u, v, np.array(1.0)), v, atol=1e-15)
    np.testing.assert_allclose(feet._turned(u, u, v, np.array(0.0)), u, atol=1e-15)
    half = feet._turned(u, u, v, np.array(0.5))  # 45 deg in the plane of u and v, length 1.5
    np.testing.assert_allclose(half, 1.5 * np.array([np.sqrt(0.5), np.sqrt(0.5), 0.0]), atol=1e-15)
    x = np.array([0.0, 0.0, 3.0])  # along the turn's axis: only the length changes
    np.testing.assert_allclose(feet._turned(x, u, v, np.array(0.5)), [0.0, 0.0, 3.5], atol=1e-15)
    np.testing.assert_allclose(feet._turned(u, u, u, np.array(0.7)), u, atol=1e-15)  # no turn


def _still_clip(sk02, walk, slide_m, T, frames):
    """One walk pose repeated; the whole body slides along x by ``slide_m`` per frame on ``frames``."""
    root = np.repeat(walk.root[[30]], T, axis=0).copy()
    step = np.zeros(T)
    step[frames] = slide_m / sk02.metres_per_unit
    root[:, 0] += np.cumsum(step)
    return Motion(root, np.repeat(walk.angles[[30]], T, axis=0), fps=120.0)


def test_travelling_stretch_is_split_and_a_short_one_left_alone(sk02, walk):
    # 2 mm/frame for 120 frames (0.24 m/s: slow enough to count as planted), 24 cm in all
    clip = _still_clip(sk02, walk, 0.002, 160, np.arange(21, 141))
    toe = _end(sk02, clip, "ltoes")
    one = dict(enabled=True, feet=("ltoes",), start=("lfemur",), ankles=("ltibia",), ground_m=float(toe[0, 1]))
    plants = find(sk02, clip, FeetConfig(**one))
    toes = [p for p in plants.plants if p.point == "toe"]
    assert len(toes) >= 3 and all(p.status == "pinned" and p.reason == "" for p in toes)
    assert [p.name for p in toes] == [f"foot:ltoes#{n}" for n in range(len(toes))]
    for a, b in zip(toes, toes[1:]):
        assert b.first - a.last - 1 == 10  # cut where it moves: 2 x blend_frames dropped for the blends
    for p in toes:  # every piece stays within max_spread_m of its median (measured here)
        xz = toe[p.first:p.last + 1][:, [0, 2]]
        assert np.max(np.linalg.norm(xz - np.median(xz, axis=0), axis=1)) <= 0.05
    # too short to cut into pieces that hold still: left alone, and reported so
    short = find(sk02, clip, FeetConfig(**one, max_spread_m=0.01, min_frames=80))
    alone = [p for p in short.plants if p.point == "toe"]
    assert [p.status for p in alone] == ["left_alone"] and "max_spread_m 0.01 (a pivot or a shuffle)" in alone[0].reason
    rec = summary(sk02, clip, clip, detect(sk02, clip, FeetConfig(**one, max_spread_m=0.01, min_frames=80)))
    assert [(r["status"], r["reason"][:6]) for r in rec["plants"] if r["point"] == "toe"] == [("left_alone", "strays")]
    assert rec["travel_before_m"] == rec["travel_after_m"]  # nothing held


def test_long_stands_of_the_jump_clip_are_pinned_not_split():
    """01_01's 200-frame stands have 20+ cm of path (capture jitter) but stay within 4 cm."""
    sk = read_asf(cmu_path("01.asf"))
    motion = read_amc(cmu_path("01_01.amc"), sk)
    plants = find(sk, motion, FeetConfig(enabled=True))
    (stand,) = [p for p in plants.plants if p.bone == "ltoes" and p.first <= 900 <= p.last]
    xyz = _end(sk, motion.take(np.arange(stand.first, stand.last + 1)), "ltoes")
    assert stand.frames > 200 and _path_m(xyz) > 0.2 and stand.status == "pinned"
    assert all(p.status == "pinned" for p in plants.plants if p.point == "toe")


# ------------------------------------------------------------ the pipeline's feet job
def test_feet_job_report_and_an_independent_skate_metric(tmp_path):
    cfg, task = _feet_job(tmp_path, "02_01.amc", "02.asf")
    result, rep = _run(cfg, task, tmp_path)
    feet = rep["summary"]["feet"]
    assert set(feet) == FORMAT_KEYS and feet["points"] == ["ankle", "toe"]
    assert all(set(p) == PLANT_KEYS for p in feet["plants"])
    order = [(p["foot"], ["ankle", "toe"].index(p["point"]), p["first"]) for p in feet["plants"]]
    assert order == sorted(order)
    sk = read_asf(cmu_path("02.asf"))
    before = read_amc(cmu_path("02_01.amc"), sk)
    after = read_amc(tmp_path / "02_01.amc", sk)
    steps = travel_b = travel_a = 0.0
    for p in feet["plants"]:
        # the literature's foot skate: mean horizontal speed of the point on its planted frames
        for motion, key in ((before, "before"), (after, "after")):
            xyz = _end(sk, motion, p["bone"])[p["first"]:p["last"] + 1]
            speeds = [np.hypot(b[0] - a[0], b[2] - a[2]) * 120.0 for a, b in zip(xyz[:-1], xyz[1:])]
            assert p[f"skate_{key}_mps"] == pytest.approx(np.mean(speeds), rel=1e-9, abs=1e-12)
            assert p[f"travel_{key}_m"] == pytest.approx(_path_m(xyz), rel=1e-9, abs=1e-12)
        if p["status"] != "left_alone":
            steps += p["last"] - p["first"]
            travel_b += p["travel_before_m"]
            travel_a += p["travel_after_m"]
            assert p["travel_after_m"] <= p["travel_before_m"]  # never worse
    assert feet["skate_before_mps"] == pytest.approx(travel_b * 120.0 / steps, rel=1e-12)
    assert feet["skate_after_mps"] == pytest.approx(travel_a * 120.0 / steps, rel=1e-12)
    assert feet["travel_after_m"] == pytest.approx(travel_a, rel=1e-12)
    assert feet["skate_after_mps"] < 0.1 * feet["skate_before_mps"]
    assert rep["summary"]["rolled_back"] == 0


def test_a_plant_made_worse_is_restored_without_a_snap(tmp_path, sk02, walk):
    cfg, task = _feet_job(tmp_path, "02_01.amc", "02.asf")
    tg = stages.targets(stages.load(task, cfg), cfg)
    solved = stages.solve(tg, cfg)
    victim = next(p for p in tg.feet.plants if p.name == "foot:ltoes#1")
    # the solution with the left thigh wobbling over one plant (the toe wanders up to 3 cm),
    # and a tolerance loose enough to let that through the stability check
    angles = np.array(solved.solution.motion.angles)
    t = np.arange(victim.first, victim.last + 1)
    angles[t, sk02.index["lfemur"], 1] += 0.04 * np.sin(t / 3.0)
    bad = replace(solved, solution=replace(solved.solution, motion=solved.solution.motion.with_changes(angles=angles)))
    loose = replace(cfg, solver=replace(cfg.solver, epsilon=0.05))
    result = stages.check(bad, loose)
    rec = {p["name"]: p for p in stages.report(result)["summary"]["feet"]["plants"]}
    assert rec["foot:ltoes#1"]["status"] == "restored" and "written skate" in rec["foot:ltoes#1"]["reason"]
    assert rec["foot:ltoes#1"]["travel_after_m"] == pytest.approx(rec["foot:ltoes#1"]["travel_before_m"], abs=1e-12)
    for name, p in rec.items():  # every plant ends no worse than the input; the far ones stay pinned
        assert p["status"] == "left_alone" or p["travel_after_m"] <= p["travel_before_m"] + 1e-9, name
    assert rec["foot:rtoes#1"]["status"] == rec["foot:ltoes#2"]["status"] == "pinned"
    leg = sk02.chain("lfemur", "ltoes")
    out = result.motion.angles
    np.testing.assert_array_equal(out[t][:, leg], walk.angles[t][:, leg])  # the plant's frames: the input
    # the report's contact errors describe the restored file: the toe is where the input has it
    c = [ct.name for ct in tg.all_contacts].index("foot:ltoes#1")
    pin = victim.pin  # the goal on the plant's own frames
    toe_in = motion_fk(sk02, walk).end[t, sk02.index["ltoes"]] * sk02.metres_per_unit
    rows = np.searchsorted(tg.all_contacts[c].frames, t)  # errors are stored per contact, on its frames
    np.testing.assert_allclose(result.contact_error_m[c][rows], np.linalg.norm(toe_in - pin, axis=1), atol=1e-9)
    # eased back over blend_frames: the leg never steps more than the input or the wobbled
    # motion does between two frames (no snap)
    B = cfg.feet.blend_frames
    ramp = np.arange(victim.first - B - 1, victim.last + B + 2)
    step = np.abs(np.diff(out[ramp][:, leg], axis=0)).max()
    assert step <= max(np.abs(np.diff(angles[ramp][:, leg], axis=0)).max(),
                       np.abs(np.diff(walk.angles[ramp][:, leg], axis=0)).max()) + 1e-9
    w = restore_weights(victim.first, victim.last, B, walk.n_frames)
    assert np.all(w[t] == 1) and 0 < w[victim.first - 1] < 1 and w[victim.first - B - 1] == 0


def test_keep_no_worse_leaves_a_good_solution_alone(sk02, walk):
    plants = detect(sk02, walk, FeetConfig(enabled=True))
    sol = solve(sk02, walk, list(plants.contacts), SolverConfig(epsilon=0.0003))
    kept, out = keep_no_worse(sk02, walk, sol.motion, plants, 5)
    assert kept is sol.motion and [p.status for p in out.plants] == [p.status for p in plants.plants]
    before, after = skate(sk02, walk, plants), skate(sk02, kept, plants)
    held = [i for i, p in enumerate(plants.plants) if p.status == "pinned"]
    assert max(after[i]["travel_m"] for i in held) < 0.005 < min(before[i]["travel_m"] for i in held)


def test_feet_below_the_ground_are_lifted(sk02, walk):
    toe = _end(sk02, walk, "rtoes")[:, 1]
    ground = float(np.percentile(toe, 8))  # above the lowest toe: some frames are below it
    plants = detect(sk02, walk, FeetConfig(enabled=True, ground_m=ground))
    assert plants.floor and all(c.name.startswith("floor:") for c in plants.floor)
    sol = solve(sk02, walk, list(plants.contacts), SolverConfig(epsilon=0.0003))
    for b in ("ltibia", "ltoes", "rtibia", "rtoes"):
        assert _end(sk02, sol.motion, b)[:, 1].min() >= ground - 0.0003 - 1e-9, b
    assert toe.min() < ground - 0.01  # the input went 1 cm and more below it


# ------------------------------------------------------------- retarget: +20% legs
def test_retargeted_pins_follow_the_target_feet(sk02, walk):
    dst = read_asf(cmu_path("01.asf"))  # other foot lengths than 02's
    plants = retarget_clip(sk02, walk, dst, RetargetConfig("01.asf"), FeetConfig(enabled=True)).plants
    moved = retarget_clip(sk02, walk, dst, RetargetConfig("01.asf")).motion
    by_name = {p.name: p for p in plants.plants}
    pairs = [(p, by_name[p.partner]) for p in plants.plants if p.partner and p.pin is not None]
    assert pairs
    for p, q in pairs:
        a, b = _end(dst, moved, p.bone)[p.ref], _end(dst, moved, q.bone)[p.ref]
        assert np.linalg.norm(p.pin - q.pin) == pytest.approx(np.linalg.norm(a - b), abs=1e-9)


def test_longer_legs_meet_the_foot_goal(tmp_path):
    """The issue's goal, by an independent FK of the written file: ankle and toe travel over
    every plant <= 5 mm median and <= 15 mm worst, no foot point below the ground."""
    sk = read_asf(cmu_path("02.asf"))
    legs = _longer_legs(sk)
    write_asf(legs, tmp_path / "legs.asf")
    cfg, task = _feet_job(tmp_path, "02_01.amc", "02.asf", retarget=tmp_path / "legs.asf")
    _, rep = _run(cfg, task, tmp_path)
    feet = rep["summary"]["feet"]
    written = read_amc(tmp_path / "02_01.amc", legs)
    naive = retarget_clip(sk, read_amc(cmu_path("02_01.amc"), sk), legs, cfg.retarget, cfg.feet).motion
    pose = forward_kinematics(legs, written.root, written.angles)
    naive_pose = forward_kinematics(legs, naive.root, naive.angles)
    mpu = legs.metres_per_unit
    held = [p for p in feet["plants"] if p["status"] != "left_alone"]
    assert len(held) >= 10 and {p["point"] for p in held} == {"ankle", "toe"}

    def travel(pose, p):
        return _path_m(pose.end[p["first"]:p["last"] + 1, legs.index[p["bone"]]] * mpu)

    after = np.array([travel(pose, p) for p in held])
    assert np.median(after) <= 0.005 and after.max() <= 0.015, after
    assert np.median([travel(naive_pose, p) for p in held]) > 0.02  # the naive copy skates
    feet_bones = [legs.index[b] for b in ("ltibia", "lfoot", "ltoes", "rtibia", "rfoot", "rtoes")]
    assert (pose.end[:, feet_bones, 1] * mpu).min() >= feet["ground_m"] - 1e-4


# ------------------------------------------------------------------------ config
@pytest.mark.parametrize("table,key,text", [
    ({"enabled": 1}, "feet.enabled", "true or false"),
    ({"floor": "yes"}, "feet.floor", "true or false"),
    ({"speed": 1.0}, "feet.speed", "unknown key 'speed'; valid keys: enabled, feet, start, ankles, height_m"),
    ({"height_m": -0.1}, "feet.height_m", "must be > 0"),
    ({"ankle_height_m": 0}, "feet.ankle_height_m", "must be > 0"),
    ({"max_spread_m": "far"}, "feet.max_spread_m", "finite number"),
    ({"floor_window_s": -1}, "feet.floor_window_s", ">= 0"),
    ({"min_frames": 0}, "feet.min_frames", ">= 1"),
    ({"blend_frames": 2.5}, "feet.blend_frames", "whole number"),
    ({"feet": "ltoes"}, "feet.feet", "list of bone names"),
    ({"start": ["lfemur"]}, "feet.start", "one start per foot (2: ltoes, rtoes)"),
    ({"ankles": ["ltibia"]}, "feet.ankles", "one ankle bone per foot (2: ltoes, rtoes) or none"),
    ({"up_axis": "w"}, "feet.up_axis", "choices: x, y, z"),
    ({"pin": "mean"}, "feet.pin", "choices: median, first"),
    ({"ground_m": "low"}, "feet.ground_m", "finite number"),
    ({"ground_percentile": 120}, "feet.ground_percentile", "[0, 100]"),
])
def test_config_errors(table, key, text):
    with pytest.raises(ConfigError) as err:
        FeetConfig.from_table(table)
    assert err.value.key == key and text in str(err.value)


def test_skeleton_errors(sk02):
    with pytest.raises(ConfigError, match=r"feet\.feet: unknown bone 'ltoe'; bones: root"):
        FeetConfig(feet=("ltoe", "rtoes")).check_skeleton(sk02)
    with pytest.raises(ConfigError, match=r"feet\.start: 'rfemur' is not a valid start for 'ltoes'; valid starts: "
                                          r"ltoes, lfoot, ltibia, lfemur, lhipjoint, root"):
        FeetConfig(start=("rfemur", "rfemur")).check_skeleton(sk02)
    with pytest.raises(ConfigError, match=r"feet\.ankles: 'rtibia' is not on the chain lfemur \.\. ltoes above the "
                                          r"toe; valid ankle bones: lfemur, ltibia, lfoot"):
        FeetConfig(ankles=("rtibia", "rtibia")).check_skeleton(sk02)
    toe_only = FeetConfig.from_table({"enabled": True, "feet": ["lfoot"], "start": ["root"], "ankles": []})
    assert toe_only.feet == ("lfoot",) and toe_only.points == ("toe",)


def test_a_plant_already_still_is_kept_without_a_warning(sk02, walk):
    """A plant whose input point barely moves (<= STILL_TRAVEL_M) and that the written motion
    does not improve is restored as "kept": no warning, no review."""
    from retarget.pipeline.verdicts import plant_warnings

    cfg = feet.FeetConfig(enabled=True)
    plants = feet.detect(sk02, walk, cfg)
    pinned = [p for p in plants.plants if p.status == "pinned"]
    assert pinned
    # a "written" motion that wobbles the legs a little on every frame: worse than the input
    rng = np.random.default_rng(0)
    a = np.array(walk.angles)
    for b in ("lfemur", "rfemur"):
        a[:, sk02.bone(b)] += rng.normal(scale=np.radians(0.2), size=(walk.n_frames, 3)) * sk02.dof_mask[sk02.bone(b)]
    wobbly = walk.with_changes(angles=a)
    saved = feet.STILL_TRAVEL_M
    try:
        feet.STILL_TRAVEL_M = 10.0  # every input plant counts as still
        kept_motion, kept = feet.keep_no_worse(sk02, walk, wobbly, plants, cfg.blend_frames)
        statuses = {p.status for p in kept.plants if p.name in {q.name for q in pinned}}
        assert statuses == {"kept"}
        summary = feet.summary(sk02, walk, kept_motion, kept)
        assert plant_warnings(summary) == [w for w in plant_warnings(summary) if "left alone" in w]
        feet.STILL_TRAVEL_M = 0.0  # none is: the same plants are "restored", with warnings
        _, restored = feet.keep_no_worse(sk02, walk, wobbly, plants, cfg.blend_frames)
        assert {p.status for p in restored.plants if p.name in {q.name for q in pinned}} == {"restored"}
        assert any("restored" in w for w in plant_warnings(feet.summary(sk02, walk, kept_motion, restored)))
    finally:
        feet.STILL_TRAVEL_M = saved
