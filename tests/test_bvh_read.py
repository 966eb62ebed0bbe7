"""The BVH reader: FK against independent readers, exact round trips, units, errors, fuzz."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from retarget.bvh import bvh_bytes, format_bvh, parse_bvh, read_bvh, read_bvh_skeleton
from retarget.bvh_read import fps_from_frame_time, guess_units
from retarget.errors import ParseError, RetargetError
from retarget.kinematics import motion_fk
from tests.bvh_samples import MIXAMO_NS, bvh_path, head_lines, independent_fk, mixamo_like


@pytest.fixture(scope="module")
def cmu_bvh():
    return read_bvh(bvh_path())


def _by_joint(sk):
    lay = sk.layout
    return dict(zip(lay.names, lay.joints)), dict(zip(lay.names, lay.end_sites))


# ----------------------------------------------------------------------------- FK
def test_cmu_bvh_fk_matches_an_independent_reader(cmu_bvh):
    """Every frame of 01_01.bvh: joint positions, rotations and End Sites agree with the
    ``bvh`` package's parse composed by scipy's Euler code to 1e-9 file units."""
    sk, m = cmu_bvh
    names, P, R, ends = independent_fk(bvh_path().read_text())
    assert len(names) == 31 and m.n_frames == 2752
    pose = motion_fk(sk, m)
    joint, end = _by_joint(sk)
    assert sk.names[joint["Hips"]] == "root" and sk.names[joint["LeftToeBase"]] == "LeftToeBase"
    err_p = max(np.abs(P[n] - pose.start[:, joint[n]]).max() for n in names)
    err_r = max(np.abs(R[n] - pose.rotation[:, joint[n]]).max() for n in names)
    err_e = max(np.abs(ends[n] - pose.end[:, end[n]]).max() for n in ends)
    assert sorted(ends) == ["Head", "LFingers", "LThumb", "LeftToeBase", "RFingers", "RThumb", "RightToeBase"]
    assert err_p < 1e-9 and err_e < 1e-9 and err_r < 1e-12, (err_p, err_e, err_r)


def test_bvhio_agrees_on_the_first_frames(tmp_path, cmu_bvh):
    """bvhio reads the file and does its own FK (float32, PyGLM): same joints, same places."""
    import bvhio

    path = tmp_path / "head.bvh"
    path.write_text(head_lines(bvh_path(), 60))
    sk, m = read_bvh(path)
    assert np.array_equal(m.angles, cmu_bvh[1].angles[:60])
    root = bvhio.readAsHierarchy(str(path))
    joints = {j.Name: j for j, _, _ in root.layout()}
    joint, _ = _by_joint(sk)
    assert sorted(joints) == sorted(joint)
    pose = motion_fk(sk, m)
    err = 0.0
    for f in range(0, 60, 3):
        root.loadPose(f)
        for n, j in joints.items():
            err = max(err, np.abs(np.array(j.PositionWorld) - pose.start[f, joint[n]]).max())
    assert err < 1e-4, err  # float32 round-off of positions up to ~40 units


def test_mixamo_like_rig_maps_every_joint(tmp_path):
    """Hips and chest with children at different OFFSETs, a 6-channel non-root joint,
    0-channel joints, a ROOT OFFSET, CRLF and tabs: FK agrees with the independent FK."""
    text = mixamo_like(8)
    sk, m = parse_bvh(text, "rig.bvh")
    names, P, R, ends = independent_fk(text)
    pose = motion_fk(sk, m)
    joint, end = _by_joint(sk)
    for n in names:
        np.testing.assert_allclose(pose.start[:, joint[n]], P[n], atol=1e-9)
        np.testing.assert_allclose(pose.rotation[:, joint[n]], R[n], atol=1e-12)
    for n in ends:
        np.testing.assert_allclose(pose.end[:, end[n]], ends[n], atol=1e-9)
    ns = MIXAMO_NS
    # zero-dof bones carry the OFFSETs a branching joint's children sit at
    assert f"{ns}LeftUpLeg.offset" in sk.index and sk.dofs[sk.index[f"{ns}LeftUpLeg.offset"]] == ()
    assert sk.parents[sk.index[f"{ns}LeftUpLeg.offset"]] == 0 and sk.length[0] == 0
    assert sk.length[sk.index[f"{ns}Spine2"]] == 0  # its children (neck, shoulders) sit apart
    # channels -> dofs: rotations in the order they apply, positions as tx ty tz
    assert sk.dofs[0] == ("tx", "ty", "tz", "ry", "rx", "rz")
    assert sk.dofs[sk.index[f"{ns}LeftUpLeg"]] == ("tx", "ty", "tz", "ry", "rx", "rz")
    assert sk.dofs[sk.index[f"{ns}LeftLeg"]] == ("rz", "rx", "ry")
    assert sk.dofs[sk.index[f"{ns}HeadTop_End"]] == ()
    assert m.translation is not None and np.abs(m.translation).max() < 1.0  # channel - OFFSET
    assert m.fps == 30.0


# ----------------------------------------------------------------------------- round trips
def test_an_unchanged_clip_writes_back_its_own_bytes(cmu_bvh, tmp_path):
    sk, m = cmu_bvh
    assert bvh_bytes(sk, m) == bvh_path().read_bytes()
    text = mixamo_like(6)
    sk2, m2 = parse_bvh(text)
    assert bvh_bytes(sk2, m2) == text.encode()  # CRLF and tabs kept


def test_changed_values_rewrite_only_their_text(cmu_bvh):
    sk, m = cmu_bvh
    j = sk.index["LeftUpLeg"]
    angles = m.angles.copy()
    angles[100:104, j, 0] = np.deg2rad(np.rad2deg(angles[100:104, j, 0]) + 1.25)
    out = format_bvh(sk, m.with_changes(angles=angles)).splitlines()
    src = bvh_path().read_text().splitlines()
    changed = [i for i, (a, b) in enumerate(zip(out, src)) if a != b]
    body = src.index("MOTION") + 3  # first frame line
    assert len(out) == len(src) and changed == list(range(body + 100, body + 104))
    col = 3 + 3 + 3 + 2  # root 6, LHipJoint 3, LeftUpLeg: Zrotation Yrotation Xrotation
    for i in changed:
        a, b = out[i].split(), src[i].split()
        assert [k for k in range(len(a)) if a[k] != b[k]] == [col]
        assert float(a[col]) == pytest.approx(float(b[col]) + 1.25, abs=1e-9)
    _, back = parse_bvh("\n".join(out) + "\n")
    assert np.array_equal(back.angles, angles) and np.array_equal(back.root, m.root)


@pytest.mark.parametrize("which", ["cmu", "mixamo"])
def test_read_write_read_is_exact(which, rng, cmu_bvh):
    """A motion with any values a file can hold (angles that are degrees, translations
    that are a channel value minus its OFFSET) reads back bit for bit from fresh text."""
    if which == "cmu":
        sk, m = cmu_bvh
        m = m.take(np.arange(40))
    else:
        sk, _ = parse_bvh(mixamo_like(40))
        m = parse_bvh(mixamo_like(40, seed=11))[1]  # other translations, from another file
    T = m.n_frames
    deg = rng.uniform(-180, 180, m.angles.shape) * sk.dof_mask
    root = m.root + rng.normal(0, 3, (T, 3))
    x = m.with_changes(angles=np.deg2rad(deg), root=root, source=None, fps=29.97)
    tr = x.translation
    sk2, y = parse_bvh(format_bvh(sk, x))
    assert sk2.names == sk.names and sk2.dofs == sk.dofs
    assert np.array_equal(sk2.direction, sk.direction) and np.array_equal(sk2.length, sk.length)
    assert np.array_equal(y.angles, x.angles) and np.array_equal(y.root, x.root) and y.fps == x.fps
    if tr is not None:
        assert np.array_equal(y.translation, x.translation)


def test_an_asf_export_reads_back_as_the_same_bones(tmp_path, sk02, walk):
    """ASF -> BVH -> our reader: same bone names and FK (the root is ``root`` both ways)."""
    from retarget.bvh import write_bvh

    m = walk.take(np.arange(0, 343, 7))
    write_bvh(sk02, m, tmp_path / "w.bvh")
    sk, back = read_bvh(tmp_path / "w.bvh")
    assert sk.names == sk02.names
    a, b = motion_fk(sk02, m), motion_fk(sk, back)
    assert np.abs(a.start - b.start).max() < 1e-9 and np.abs(a.end - b.end).max() < 1e-9


# ----------------------------------------------------------------------------- units, fps
def test_units_are_guessed_from_the_rest_height(cmu_bvh):
    sk, _ = cmu_bvh
    u = sk.layout.units
    assert u["guessed"] and u["unit"].startswith("CMU") and sk.units_length == 0.45
    assert 1.3 < u["rest_height_m"] < 1.9
    rig = parse_bvh(mixamo_like(3))[0]
    assert rig.layout.units["unit"] == "cm" and rig.metres_per_unit == pytest.approx(0.01)
    assert 1.5 < rig.layout.units["rest_height_m"] < 1.9
    assert guess_units(1.75)[0] == "m" and guess_units(1750)[0] == "mm" and guess_units(68)[0] == "inch"
    given = read_bvh_skeleton(bvh_path(), metres_per_unit=0.02)
    assert given.metres_per_unit == pytest.approx(0.02) and not given.layout.units["guessed"]


@pytest.mark.parametrize("text, fps", [(".0083333", 120.0), ("0.033333", 30.0), ("0.0333667", 29.97),
                                       ("0.008333333333333333", 120.0), ("0.01", 100.0), ("0.041667", 24.0),
                                       ("0.03", 1 / 0.03), ("0.016683", 59.94)])
def test_frame_time_to_fps(text, fps):
    assert fps_from_frame_time(float(text), text) == fps


@pytest.mark.parametrize("fps", [24.0, 25.0, 29.97, 30.0, 59.94, 60.0, 120.0, 120.0005, 240.0, 7.3])
def test_written_frame_times_read_back_as_the_same_fps(fps):
    from retarget.bvh import _frame_time_text

    text = _frame_time_text(fps)
    assert fps_from_frame_time(float(text), text) == fps


# ----------------------------------------------------------------------------- errors
SMALL = """HIERARCHY
ROOT Hips
{
\tOFFSET 0 0 0
\tCHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation
\tJOINT Leg
\t{
\t\tOFFSET 0 -10 0
\t\tCHANNELS 3 Zrotation Xrotation Yrotation
\t\tEnd Site
\t\t{
\t\t\tOFFSET 0 -10 0
\t\t}
\t}
}
MOTION
Frames: 2
Frame Time: 0.01
1 2 3 4 5 6 7 8 9
1 2 3 4 5 6 7 8 9
"""


def test_the_small_sample_reads():
    sk, m = parse_bvh(SMALL, "s.bvh", metres_per_unit=0.01)
    # the ROOT has no vector: its child at a non-zero OFFSET hangs from a zero-dof bone
    assert sk.names == ("root", "Leg.offset", "Leg") and m.n_frames == 2 and m.fps == 100.0
    assert sk.dofs == (("tx", "ty", "tz", "ry", "rx", "rz"), (), ("ry", "rx", "rz"))
    assert np.allclose(np.rad2deg(m.angles[0, 2]), [8, 9, 7]) and np.allclose(m.root[0], [1, 2, 3])
    assert sk.length[1] == 10 and sk.length[2] == 10 and sk.metres_per_unit == pytest.approx(0.01)


@pytest.mark.parametrize("edit, line, words", [
    (lambda s: s.replace("\t}\n}\nMOTION", "\t}\nMOTION"), 15, "unbalanced braces"),
    (lambda s: s.replace("}\nMOTION", "}\n}\nMOTION"), 16, "unbalanced braces"),
    (lambda s: s.replace("1 2 3 4 5 6 7 8 9\n", "1 2 3 4 5 6 7 8\n", 1), 19, "has 8 values; the HIERARCHY has 9"),
    (lambda s: s.replace("CHANNELS 3 Zrotation Xrotation Yrotation", "CHANNELS 2 Zrotation Xrotation Yrotation"),
     9, "expected OFFSET, CHANNELS, JOINT, End Site"),
    (lambda s: s.replace("OFFSET 0 -10 0\n\t\tCHANNELS", "OFFSET 0 -1o 0\n\t\tCHANNELS"), 8, "expected a number"),
    (lambda s: s.replace("\n1 2 3 4 5 6 7 8 9\n", "\n1 2 3 4 x 6 7 8 9\n", 1), 19, "expected a number, found 'x'"),
    (lambda s: s.replace("\nMOTION\n", "\n"), 16, "expected MOTION"),
    (lambda s: s.replace("Frames: 2", "Frames: 3"), 20, "Frames: 3 but the file has 2 frame lines"),
    (lambda s: s.replace("Frames: 2", "Frames: 1"), 20, "more frame lines than Frames: 1"),
    (lambda s: s.replace("\n1 2 3 4 5 6 7 8 9\n", "\n1 2 3 4 nan 6 7 8 9\n", 1), 19, "finite"),
    (lambda s: s.replace("\n1 2 3 4 5 6 7 8 9\n", "\n1 2 3 4 inf 6 7 8 9\n", 1), 19, "finite"),
    (lambda s: s.replace("JOINT Leg", "JOINT Hips"), 6, "duplicate joint name 'Hips'"),
    (lambda s: s.replace("Xrotation Yrotation\n\t\tEnd", "Xrotation Wrotation\n\t\tEnd"), 9, "'Wrotation'"),
    (lambda s: s.replace("Zrotation Xrotation Yrotation\n\t\tEnd", "Zrotation Xrotation Zrotation\n\t\tEnd"), 9,
     "lists channel Zrotation twice"),
    (lambda s: s.replace("Frame Time: 0.01", "Frame Time: 0"), 18, "positive number of seconds"),
    (lambda s: s.replace("Frame Time: 0.01", "Frame Rate: 0.01"), 18, "expected 'Frame Time: seconds'"),
    (lambda s: s.replace("HIERARCHY", "HIERARCH"), 1, "expected HIERARCHY"),
    (lambda s: s.replace("JOINT Leg", "JOINT Left Leg"), 6, "names cannot hold spaces"),
    (lambda s: s.replace("\t\tOFFSET 0 -10 0\n\t\tCHANNELS", "\t\tCHANNELS"), 9, "Leg from line 6 has no OFFSET"),
    (lambda s: s.split("MOTION")[0], 15, "file ends where MOTION was expected"),
    (lambda s: s.replace("}\nMOTION", "}\nROOT B\n{\n}\nMOTION"), 16, "a second ROOT"),
    (lambda s: s.replace("Frames: 2", "Frames: 0"), 17, "at least one frame"),
    (lambda s: s.replace("Frames: 2", "Frames: two"), 17, "whole number of frames"),
    # more digits than Python converts to an int (4,300): the reader's own error, not int()'s ValueError
    (lambda s: s.replace("CHANNELS 3 Zrotation Xrotation Yrotation", "CHANNELS " + "1" * 4301, 1), 9,
     "needs a count 0..6"),
])
def test_malformed_files_give_one_line_errors(edit, line, words):
    text = edit(SMALL)
    assert text != SMALL
    with pytest.raises(ParseError) as err:
        parse_bvh(text, "bad.bvh")
    msg = str(err.value)
    assert "\n" not in msg and msg.startswith(f"bad.bvh:{line}: "), msg
    assert words in msg, msg


def test_file_level_errors(tmp_path):
    (tmp_path / "empty.bvh").write_text("  \n")
    with pytest.raises(ParseError, match=r"^empty\.bvh: empty file"):
        read_bvh(tmp_path / "empty.bvh")
    (tmp_path / "bin.bvh").write_bytes(b"HIERARCHY\n\x00\x01")
    with pytest.raises(ParseError, match=r"^bin\.bvh:2: binary data"):
        read_bvh(tmp_path / "bin.bvh")
    (tmp_path / "lat.bvh").write_bytes(SMALL.replace("Leg", "L\xe9g").encode("latin-1"))
    with pytest.raises(ParseError, match=r"^lat\.bvh:6: not UTF-8"):
        read_bvh(tmp_path / "lat.bvh")


def test_crlf_tabs_and_braces_on_name_lines():
    text = SMALL.replace("ROOT Hips\n{", "ROOT Hips {").replace("\t\t}\n\t}", "\t\t} }").replace("\n", "\r\n")
    text = text.replace("Frames: 2", "Frames:\t2").replace("Frame Time: 0.01", "Frame Time:\t0.01")
    sk, m = parse_bvh(text)
    ref_sk, ref = parse_bvh(SMALL)
    assert sk.names == ref_sk.names and np.array_equal(m.angles, ref.angles) and m.fps == ref.fps
    assert bvh_bytes(sk, m) == text.encode()


@pytest.mark.parametrize("layout", ["one space", "two spaces", "trailing space", "crlf", "tabs", "blank lines"])
@pytest.mark.parametrize("name", ["Leg", "Bein\u00e9"])  # a non-ASCII joint name: byte and character offsets differ
def test_any_spacing_reads_and_edits_alike(layout, name):
    # The reader's path for bodies one separator apart and its general one give the same
    # values; changed values are spliced into the text as written, in either case.
    sep, end = {"one space": (" ", "\n"), "two spaces": ("  ", "\n"), "trailing space": (" ", " \n"),
                "crlf": (" ", "\r\n"), "tabs": ("\t", "\n"), "blank lines": (" ", "\n")}[layout]

    def lines(rows):
        return "".join(sep.join(r) + end for r in rows) + ("\n\n" if layout == "blank lines" else "")

    rows = [["1", "2.5", "-3", "4", "5.25", "6", "7", "8", "9"], ["-1.5", "2", "3", "4", "5", "6", "7", "8", "-9.125"]]
    head = SMALL.split("MOTION")[0].replace("Leg", name) + "MOTION\nFrames: 2\nFrame Time: 0.01\n"
    text = head + lines(rows)
    sk, m = parse_bvh(text, "s.bvh")
    _, ref = parse_bvh(SMALL.split("MOTION")[0] + "MOTION\nFrames: 2\nFrame Time: 0.01\n"
                       + "".join(" ".join(r) + "\n" for r in rows))
    assert np.array_equal(m.angles, ref.angles) and np.array_equal(m.root, ref.root)
    assert bvh_bytes(sk, m) == text.encode()
    angles = m.angles.copy()
    angles[0, 0, 2] = np.deg2rad(4.75)  # the root's Zrotation, the frame's 4th value
    angles[1, sk.index[name], 1] = np.deg2rad(-9.5)  # the joint's Yrotation, the file's last value
    rows[0][3], rows[1][8] = "4.75", "-9.5"
    assert bvh_bytes(sk, m.with_changes(angles=angles)) == (head + lines(rows)).encode()


def test_a_bad_number_is_named_on_its_line_in_a_long_body(cmu_bvh):
    # the reader's path for bodies one separator apart names the line of a bad token
    text = bvh_path().read_text()
    lines = text.split("\n")
    k = lines.index("MOTION") + 3 + 2000  # frame 2000
    words = lines[k].split(" ")
    words[40] = "1.2.3"
    lines[k] = " ".join(words)
    with pytest.raises(ParseError, match=rf"^c\.bvh:{k + 1}: expected a number, found '1\.2\.3'$"):
        parse_bvh("\n".join(lines), "c.bvh")
    words[40] = "1e999"
    lines[k] = " ".join(words)
    with pytest.raises(ParseError, match=rf"^c\.bvh:{k + 1}: expected a finite number, found '1e999'$"):
        parse_bvh("\n".join(lines), "c.bvh")


# ----------------------------------------------------------------------------- fuzz
_FUZZ_BASE = None


def _fuzz_base() -> str:
    global _FUZZ_BASE
    if _FUZZ_BASE is None:
        _FUZZ_BASE = head_lines(bvh_path(), 12)
    return _FUZZ_BASE


_TOKENS = ["{", "}", "JOINT", "End", "Site", "OFFSET", "CHANNELS", "3", "0", "7", "-1e400", "nan", "MOTION",
           "Frames:", "Frame", "Time:", "Xrotation", "Yposition", "\r\n", "\n", "\t", " ", "1.5", "x", "", "\x00"]


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(st.tuples(st.floats(0, 1), st.integers(0, 3), st.sampled_from(_TOKENS)), min_size=1, max_size=4))
def test_mutated_real_files_raise_only_parse_errors(edits):
    """Deleting, duplicating or inserting text anywhere in a real BVH file: either it still
    reads (and then writes back and reads again to the same values) or ParseError."""
    text = _fuzz_base()
    for where, how, tok in edits:
        i = int(where * len(text))
        if how == 0:
            text = text[:i] + text[i + 1 + len(tok):]
        elif how == 1:
            text = text[:i] + tok + text[i:]
        elif how == 2:
            j = text.rfind("\n", 0, i) + 1
            k = text.find("\n", i) + 1 or len(text)
            text = text[:j] + text[j:k] + text[j:]  # a line twice
        else:
            text = text[:i] + tok + " " + text[i + 1:]
    try:
        sk, m = parse_bvh(text, "fuzz.bvh")
    except ParseError as e:
        assert "\n" not in str(e) and str(e).startswith("fuzz.bvh")
        return
    except RetargetError as e:  # any of the project's own errors is acceptable; nothing else
        assert str(e)
        return
    assert np.isfinite(m.angles).all() and np.isfinite(m.root).all()
    sk2, m2 = parse_bvh(format_bvh(sk, m.with_changes(source=None)))
    assert np.array_equal(m2.angles, m.angles) and np.array_equal(m2.root, m.root)
