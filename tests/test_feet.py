"""Foot plants: detection on a real CMU walk, pinning with blends, the skate metric, config errors."""

from __future__ import annotations

import numpy as np
import pytest

from retarget.errors import ConfigError
from retarget.feet import FeetConfig, detect_plants, foot_contacts, foot_skate
from retarget.ik import ContactTargets
from retarget.kinematics import motion_fk
from retarget.skeleton import Motion


def test_real_walk_has_plausible_plants(sk02, walk):
    cfg = FeetConfig(enabled=True)
    plants, ground, _ = detect_plants(sk02, walk, cfg)
    assert -0.01 < ground < 0.05  # CMU floor is y = 0
    for runs in plants:
        assert len(runs) >= 3  # 343 frames at 120 fps: about three steps per foot
        lengths = [b - a + 1 for a, b in runs]
        assert min(lengths) >= cfg.min_frames and np.median(lengths) >= 40  # dozens of frames each
    # left and right plants alternate: the middle ones do not overlap much
    (l1, r1) = plants[0][1], plants[1][1]
    assert r1[0] < l1[0] and r1[1] < l1[1]
    contacts = foot_contacts(sk02, walk, cfg)
    assert len(contacts) == sum(len(r) for r in plants)
    assert contacts[0].name == "foot:ltoes#0" and contacts[0].start == "lfemur"
    assert {c.start for c in contacts if c.effector == "rtoes"} == {"rfemur"}
    for c in contacts:
        assert isinstance(c, ContactTargets)
        assert np.all(c.target == c.target[0]) and c.target[0, 1] >= ground
    # the pin is where the foot is: within a few cm of the input over the plant
    pose = motion_fk(sk02, walk)
    c = contacts[1]
    core = c.frames[c.weights() == 1]
    feet = pose.end[core, sk02.bone(c.effector)] * sk02.metres_per_unit
    assert np.max(np.linalg.norm(feet[:, [0, 2]] - c.target[0, [0, 2]], axis=1)) < 0.06


def test_plant_blends_do_not_overlap_and_ease(sk02, walk):
    cfg = FeetConfig(enabled=True, blend_frames=6)
    contacts = foot_contacts(sk02, walk, cfg)
    for foot in cfg.feet:
        mine = [c for c in contacts if c.effector == foot]
        for a, b in zip(mine, mine[1:]):
            assert a.frames[-1] < b.frames[0]
        for c in mine:
            w = c.weights()
            assert w.max() == 1.0 and np.all(np.diff(w[: np.argmax(w == 1)]) > 0)
    assert foot_contacts(sk02, walk, FeetConfig()) == []  # disabled by default


def _sliding_clip(sk02, walk, slide_per_frame_m, T=60, plant=(10, 40)):
    """One pose repeated; the whole body slides along x only during ``plant`` frames."""
    root = np.repeat(walk.root[[100]], T, axis=0).copy()
    step = np.zeros(T)
    step[plant[0] + 1: plant[1] + 1] = slide_per_frame_m / sk02.metres_per_unit
    root[:, 0] += np.cumsum(step)
    return Motion(root, np.repeat(walk.angles[[100]], T, axis=0), fps=120.0)


def test_foot_skate_known_answer(sk02, walk):
    clip = _sliding_clip(sk02, walk, 0.002)
    plant = ContactTargets("ltoes", "lfemur", np.arange(10, 41), np.zeros((31, 3)), name="p")
    ramped = ContactTargets("ltoes", "lfemur", np.arange(5, 46), np.zeros((41, 3)),
                            np.concatenate([np.full(5, 0.5), np.ones(31), np.full(5, 0.5)]), name="q")
    out = foot_skate(sk02, clip, [plant, ramped])
    # 30 steps of 2 mm inside the plant; the ramps (weight < 1) are not counted
    assert out["plants"][0]["travel_m"] == pytest.approx(0.060, abs=1e-9)
    assert out["plants"][1]["travel_m"] == pytest.approx(0.060, abs=1e-9)
    assert out["total_m"] == pytest.approx(0.120, abs=1e-9) and out["max_m"] == pytest.approx(0.060, abs=1e-9)
    assert out["plants"][0]["first"] == 10 and out["plants"][0]["last"] == 40
    still = foot_skate(sk02, _sliding_clip(sk02, walk, 0.0), [plant])
    assert still["total_m"] == 0.0 and foot_skate(sk02, clip, [])["total_m"] == 0.0


def test_detection_speed_threshold_on_synthetic_slide(sk02, walk):
    # 1 mm/frame = 0.12 m/s: a plant at the default 0.30 m/s, not at 0.10 m/s
    clip = _sliding_clip(sk02, walk, 0.001, T=60, plant=(0, 59))
    ground = float(motion_fk(sk02, clip).end[0, sk02.bone("ltoes"), 1] * sk02.metres_per_unit)
    cfg = FeetConfig(enabled=True, feet=("ltoes",), start=("lfemur",), ground_m=ground)
    assert detect_plants(sk02, clip, cfg)[0] == [[(0, 59)]]
    slow = FeetConfig(enabled=True, feet=("ltoes",), start=("lfemur",), ground_m=ground, speed_mps=0.10)
    assert detect_plants(sk02, clip, slow)[0] == [[]]
    high = FeetConfig(enabled=True, feet=("ltoes",), start=("lfemur",), ground_m=ground - 0.2)
    assert detect_plants(sk02, clip, high)[0] == [[]]  # 20 cm above the ground: not planted
    (c,) = foot_contacts(sk02, clip, FeetConfig(enabled=True, feet=("ltoes",), start=("lfemur",),
                                                ground_m=ground + 0.01, pin="first"))
    pos = motion_fk(sk02, clip).end[0, sk02.bone("ltoes")] * sk02.metres_per_unit
    np.testing.assert_allclose(c.target[0], [pos[0], ground + 0.01, pos[2]])  # clamped up to the ground


@pytest.mark.parametrize("table,key,text", [
    ({"enabled": 1}, "feet.enabled", "true or false"),
    ({"speed": 1.0}, "feet.speed", "unknown key 'speed'; valid keys: enabled, feet, start, height_m, speed_mps"),
    ({"height_m": -0.1}, "feet.height_m", "must be > 0"),
    ({"min_frames": 0}, "feet.min_frames", ">= 1"),
    ({"blend_frames": 2.5}, "feet.blend_frames", "whole number"),
    ({"feet": "ltoes"}, "feet.feet", "list of bone names"),
    ({"start": ["lfemur"]}, "feet.start", "one start per foot (2: ltoes, rtoes)"),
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
    assert FeetConfig.from_table({"enabled": True, "feet": ["lfoot"], "start": ["root"]}).feet == ("lfoot",)
