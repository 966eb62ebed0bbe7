"""[[contacts]]: validation without a clip, resolution against a clip, CSV errors, blend ramps."""

from __future__ import annotations

import numpy as np
import pytest

from retarget.contacts import (
    DEFAULT_BLEND_FRAMES, blend_ramps, contacts_from_config, read_target_file, smoothstep_ramp, validate_contacts,
)
from retarget.errors import ConfigError
from retarget.ik import ContactTargets
from retarget.kinematics import motion_fk


def _err(tables, sk=None, base=".", motion=None, clip=""):
    with pytest.raises(ConfigError) as err:
        if motion is None:
            validate_contacts(tables, sk, base)
        else:
            contacts_from_config(tables, sk, motion, base, clip=clip)
    return err.value


def test_fixed_target_window_and_blend(sk02, walk):
    (c,) = contacts_from_config([{"effector": "lhand", "start": "lclavicle", "frames": [100, 200],
                                  "target": [0.3, 1.2, 0.5]}], sk02, walk, ".")
    assert isinstance(c, ContactTargets) and c.name == "lhand" and c.start == "lclavicle"
    B = DEFAULT_BLEND_FRAMES
    np.testing.assert_array_equal(c.frames, np.arange(100 - B, 201 + B))
    np.testing.assert_allclose(c.target, np.tile([0.3, 1.2, 0.5], (len(c.frames), 1)))
    w = c.weights()
    np.testing.assert_array_equal(w[B:-B], 1.0)
    np.testing.assert_allclose(w[:B], smoothstep_ramp(B))
    np.testing.assert_allclose(w[-B:], smoothstep_ramp(B)[::-1])
    assert np.all(np.diff(w[:B + 1]) > 0) and 0 < w[0] < 0.2


def test_all_frames_hard_switch(sk02, walk):
    (c,) = contacts_from_config([{"effector": "rfoot", "start": "root", "target": [0, 0, 0],
                                  "blend_frames": 0, "name": "anchor"}], sk02, walk, ".")
    np.testing.assert_array_equal(c.frames, np.arange(walk.n_frames))
    assert c.weight is None and c.name == "anchor"


def test_pin_holds_input_effector_position(sk02, walk):
    (c,) = contacts_from_config([{"effector": "rhand", "start": "rhumerus", "frames": [40, 90], "pin": True}],
                                sk02, walk, ".")
    pose = motion_fk(sk02, walk)
    at40 = pose.end[40, sk02.bone("rhand")] * sk02.metres_per_unit
    np.testing.assert_allclose(c.target, np.tile(at40, (len(c.frames), 1)), atol=1e-12)
    assert c.frames[0] == 40 - DEFAULT_BLEND_FRAMES


def test_target_file_frames_intersect_window(tmp_path, sk02, walk):
    (tmp_path / "t").mkdir()
    rows = "\n".join(f"{f},{0.01 * f},1.0,{-0.02 * f}" for f in range(10, 60))
    (tmp_path / "t" / "hand.csv").write_text("frame,x,y,z\n# comment\n\n" + rows + "\n")
    (c,) = contacts_from_config([{"effector": "lhand", "start": "lhumerus", "target_file": "t/hand.csv",
                                  "frames": [30, 100], "blend_frames": 2}], sk02, walk, tmp_path)
    np.testing.assert_array_equal(c.frames, np.arange(28, 62))
    core = c.weights() == 1
    np.testing.assert_array_equal(c.frames[core], np.arange(30, 60))
    np.testing.assert_allclose(c.target[core], np.stack([0.01 * c.frames[core], np.ones(30),
                                                        -0.02 * c.frames[core]], axis=1))
    np.testing.assert_allclose(c.target[0], [0.30, 1.0, -0.60])  # ramp holds the run's first target


def test_blend_ramps_between_runs_and_at_clip_edges():
    f, w, src = blend_ramps(np.array([0, 1, 2, 9, 10]), 12, 3)
    np.testing.assert_array_equal(f, np.arange(0, 12))
    np.testing.assert_array_equal(w[[0, 1, 2, 9, 10]], 1.0)
    assert w[5] == w[6] and w[4] > w[5] and w[11] < 1
    np.testing.assert_array_equal(src[[3, 4, 5]], 2)  # right ramp of the first run
    np.testing.assert_array_equal(src[[6, 7, 8]], 3)  # left ramp of the second


def test_validation_without_skeleton_or_clip(tmp_path):
    (tmp_path / "a.csv").write_text("0,1,2,3\n")
    specs = validate_contacts([{"effector": "lhand", "start": "x", "target_file": "a.csv"}], None, tmp_path)
    assert specs[0].kind == "target_file" and specs[0].file_frames.tolist() == [0]
    assert validate_contacts(None) == []


KEY_ERRORS = [
    ({"effector": "lhand", "start": "lclavicle", "target": [0, 0, 0], "weight": 1}, "contacts[0].weight",
     "unknown key 'weight'; valid keys: effector, start, frames, target, target_file, pin, blend_frames, name"),
    ({"start": "lclavicle", "target": [0, 0, 0]}, "contacts[0].effector", "missing"),
    ({"effector": "lhand", "start": "lclavicle"}, "contacts[0]", "exactly one of target, target_file, pin"),
    ({"effector": "lhand", "start": "lclavicle", "target": [0, 0, 0], "pin": True}, "contacts[0]",
     "got target, pin"),
    ({"effector": "lhand", "start": "lclavicle", "target": [0, 0]}, "contacts[0].target", "[x, y, z]"),
    ({"effector": "lhand", "start": "lclavicle", "target": [0, "a", 0]}, "contacts[0].target", "[x, y, z]"),
    ({"effector": "lhand", "start": "lclavicle", "target": [0, float("nan"), 0]}, "contacts[0].target", "finite"),
    ({"effector": "lhand", "start": "lclavicle", "pin": "yes"}, "contacts[0].pin", "true or false"),
    ({"effector": "lhand", "start": "lclavicle", "pin": True, "frames": [5]}, "contacts[0].frames", "[first, last]"),
    ({"effector": "lhand", "start": "lclavicle", "pin": True, "frames": [9, 5]}, "contacts[0].frames",
     "0 <= first <= last"),
    ({"effector": "lhand", "start": "lclavicle", "pin": True, "frames": [0.5, 5]}, "contacts[0].frames",
     "whole frame numbers"),
    ({"effector": "lhand", "start": "lclavicle", "pin": True, "blend_frames": -1}, "contacts[0].blend_frames",
     ">= 0"),
    ({"effector": "lhand", "start": "lclavicle", "target_file": "missing.csv"}, "contacts[0].target_file",
     "no such file"),
    ({"effector": 3, "start": "lclavicle", "pin": True}, "contacts[0].effector", "must be a bone name"),
]


@pytest.mark.parametrize("table,key,text", KEY_ERRORS)
def test_key_and_type_errors(table, key, text, tmp_path):
    err = _err([table], None, tmp_path)
    assert err.key == key and text in str(err)


def test_bone_errors_list_choices(sk02):
    err = _err([{"effector": "lhnd", "start": "lclavicle", "pin": True}], sk02)
    assert err.key == "contacts[0].effector" and "unknown bone 'lhnd'; bones: root, lhipjoint" in str(err)
    err = _err([{"effector": "lhand", "start": "rfemur", "pin": True}], sk02)
    assert err.key == "contacts[0].start"
    assert "valid starts: lhand, lwrist, lradius, lhumerus, lclavicle, thorax" in str(err)
    assert "lclavicle" in err.choices and "rfemur" not in err.choices
    err = _err([{"effector": "lhand", "start": "lclav", "pin": True}], sk02)
    assert err.key == "contacts[0].start" and "unknown bone 'lclav'; valid starts for 'lhand': lhand" in str(err)
    err = _err([{"effector": "lhand", "start": "lclavicle", "pin": True},
                {"effector": "rhand", "start": "lclavicle", "pin": True}], sk02)
    assert err.key == "contacts[1].start"


def test_window_outside_clip_names_clip(sk02, walk):
    err = _err([{"effector": "lhand", "start": "lclavicle", "pin": True, "frames": [100, 400]}], sk02,
               motion=walk, clip="02_01")
    assert err.key == "contacts[0].frames"
    assert "window [100, 400] is outside clip 02_01 (343 frames: 0..342)" in str(err)


@pytest.mark.parametrize("text,line,msg", [
    ("frame,x,y,z\n0,1,2,3\n1,1,2\n", 3, "expected 4 values frame,x,y,z, got 3"),
    ("0,1,2,3\n1,1,zz,3\n", 2, "'zz' is not a number"),
    ("frame,x,y,z\n\n2.5,1,2,3\n", 3, "frame '2.5' must be a whole number"),
    ("0,1,2,3\n-1,1,2,3\n", 2, "frame -1 must be >= 0"),
    ("0,1,2,3\n1,nan,2,3\n", 2, "target ['nan', '2', '3'] must be finite"),
    ("0,1,2,3\n# c\n0,1,2,3\n", 3, "frame 0 already given on line 1"),
    ("x,y\nheader,again\n", 2, "expected 4 values"),
])
def test_csv_errors_name_file_and_line(text, line, msg, tmp_path):
    p = tmp_path / "lhand.csv"
    p.write_text(text)
    with pytest.raises(ConfigError) as err:
        read_target_file(p, "contacts[2].target_file")
    assert err.value.key == "contacts[2].target_file"
    assert f"lhand.csv:{line}: {msg}" in str(err.value)


def test_csv_empty_and_frames_beyond_clip(tmp_path, sk02, walk):
    (tmp_path / "e.csv").write_text("frame,x,y,z\n")
    err = _err([{"effector": "lhand", "start": "lclavicle", "target_file": "e.csv"}], sk02, tmp_path)
    assert "no rows" in str(err)
    (tmp_path / "l.csv").write_text("frame,x,y,z\n10,0,0,0\n500,0,0,0\n")
    err = _err([{"effector": "lhand", "start": "lclavicle", "target_file": "l.csv"}], sk02, tmp_path,
               motion=walk, clip="02_01")
    assert "l.csv:3: frame 500 is outside clip 02_01" in str(err)
    err = _err([{"effector": "lhand", "start": "lclavicle", "target_file": "l.csv", "frames": [20, 30]}],
               sk02, tmp_path, motion=walk)
    assert "lists no frame inside the window [20, 30]" in str(err)


def test_sample_target_file_loads(sk02):
    from conftest import ROOT

    path = ROOT / "data" / "targets" / "lhand.csv"  # committed sample data
    frames, targets, _ = read_target_file(path, "contacts[0].target_file")
    assert len(frames) > 10 and np.all(np.diff(frames) == 1) and np.all(np.isfinite(targets))


def test_clips_key_limits_a_contact_to_matching_clips(sk02, walk):
    tables = [{"effector": "lhand", "start": "lclavicle", "target": [0.3, 1.2, 0.5], "clips": ["02_0*"]},
              {"effector": "rhand", "start": "rclavicle", "target": [0.3, 1.2, 0.5], "clips": ["90_02"]},
              {"effector": "lfoot", "start": "lfemur", "target": [0.0, 0.0, 0.0]}]
    got = contacts_from_config(tables, sk02, walk, ".", clip="02_01")
    assert [c.effector for c in got] == ["lhand", "lfoot"]
    got = contacts_from_config(tables, sk02, walk, ".", clip="90_02")
    assert [c.effector for c in got] == ["rhand", "lfoot"]
    # Windows of contacts meant for other clips are not checked against this clip.
    long = [{"effector": "lhand", "start": "lclavicle", "target": [0, 1, 0], "frames": [0, 5000], "clips": ["x"]}]
    assert contacts_from_config(long, sk02, walk, ".", clip="02_01") == []


@pytest.mark.parametrize("clips", [[], "02_01", [""], [1]])
def test_clips_key_must_be_a_list_of_names(clips):
    e = _err([{"effector": "lhand", "start": "lclavicle", "target": [0, 0, 0], "clips": clips}])
    assert e.key == "contacts[0].clips" and "list of clip names or patterns" in str(e)
