"""ASF/AMC reading and writing: real CMU files, hand-checkable facts, round trips, bad input."""

from __future__ import annotations

import math
import time
import warnings

import numpy as np
import pytest

from retarget.acclaim import (
    ParseWarning, format_amc, format_asf, parse_amc, parse_asf, read_amc, read_asf, representable, write_amc,
)
from retarget.errors import ParseError
from tests.conftest import CMU, TINY_ASF, cmu_path

CLIPS = {"01_01.amc": 2751, "02_01.amc": 343, "02_03.amc": 173, "02_04.amc": 483, "02_05.amc": 1854,
         "02_06.amc": 2235, "03_01.amc": 432}


@pytest.mark.parametrize("clip,frames", sorted(CLIPS.items()))
def test_every_cmu_clip_loads(clip, frames):
    sk = read_asf(cmu_path(clip[:2] + ".asf"))
    m = read_amc(cmu_path(clip), sk)
    assert m.n_frames == frames
    assert m.first_frame == 1
    assert np.isfinite(m.angles).all() and np.isfinite(m.root).all()
    # The AMC lists root + the 28 bones with dofs, in its own order (not the ASF's).
    assert len(m.bone_order) == 29
    assert [sk.names[b] for b in m.bone_order[:4]] == ["root", "lowerback", "upperback", "thorax"]


def test_asf_facts_checked_by_hand(sk02):
    assert sk02.n_bones == 31
    assert sk02.names[:3] == ("root", "lhipjoint", "lfemur")
    assert sk02.units_length == 0.45
    assert sk02.metres_per_unit == pytest.approx(0.056444, abs=1e-6)
    assert sk02.dofs[0] == ("tx", "ty", "tz", "rx", "ry", "rz")
    assert sk02.dofs[sk02.bone("lhipjoint")] == ()
    assert sk02.dofs[sk02.bone("lfoot")] == ("rx", "rz")
    assert sk02.dofs[sk02.bone("ltibia")] == ("rx",)
    lf = sk02.bone("lfemur")
    assert sk02.dof_limits[lf] == ((-160.0, 20.0), (-70.0, 70.0), (-60.0, 70.0))
    np.testing.assert_allclose(np.rad2deg(sk02.limits[lf]), [[-160, 20], [-70, 70], [-60, 70]])
    assert sk02.length[lf] == 7.59371
    np.testing.assert_array_equal(sk02.direction[lf], [0.34202, -0.939693, 0])
    np.testing.assert_array_equal(sk02.axis_values[lf], [0, 0, 20])
    assert sk02.names[sk02.parents[lf]] == "lhipjoint"
    assert [sk02.names[c] for c in sk02.children(sk02.bone("thorax"))] == ["lowerneck", "lclavicle", "rclavicle"]
    # Unlimited dofs are (-inf, inf); bones without dofs are unmasked.
    assert not sk02.dof_mask[sk02.bone("lhipjoint")].any()
    assert sk02.dof_mask[sk02.bone("lfoot")].tolist() == [True, False, True]
    # Exponent numbers like 7.62852e-016 parse.
    assert abs(sk02.axis_values).max() < 1000


def test_amc_values_checked_by_hand(sk02, walk):
    # 02_01.amc frame 1: root 10.4194 16.7048 -30.1003 -2.48972 -9.82194 -3.00914
    np.testing.assert_array_equal(walk.root[0], [10.4194, 16.7048, -30.1003])
    np.testing.assert_array_equal(walk.angles[0, 0], np.deg2rad([-2.48972, -9.82194, -3.00914]))
    # rclavicle -1.6201e-014 -1.43125e-014 (dofs ry rz)
    rc = sk02.bone("rclavicle")
    np.testing.assert_array_equal(walk.angles[0, rc], np.deg2rad([0, -1.6201e-14, -1.43125e-14]))
    # lfoot -12.1104 13.478 (dofs rx rz): ry stays 0
    lfoot = sk02.bone("lfoot")
    np.testing.assert_array_equal(walk.angles[0, lfoot], np.deg2rad([-12.1104, 0, 13.478]))
    assert walk.fps == 120 and walk.duration == pytest.approx(343 / 120)


def test_amc_round_trip_is_bit_exact(sk02, walk):
    again = parse_amc(format_amc(walk, sk02), sk02)
    assert np.array_equal(again.angles, walk.angles) and np.array_equal(again.root, walk.root)
    assert again.bone_order == walk.bone_order and again.header == walk.header
    assert again.first_frame == walk.first_frame


def test_round_trip_of_arbitrary_angles_after_snapping(sk02, walk, rng):
    noisy = walk.with_changes(angles=walk.angles + rng.normal(0, 0.3, walk.angles.shape) * sk02.dof_mask)
    snapped = representable(noisy)
    assert np.abs(snapped.angles - noisy.angles).max() < 1e-15
    again = parse_amc(format_amc(snapped, sk02), sk02)
    assert np.array_equal(again.angles, snapped.angles)


def test_radians_amc_round_trip(tiny, rng):
    from retarget.skeleton import zero_motion

    m = zero_motion(tiny, 5).with_changes(angle_unit="rad")
    m = m.with_changes(angles=rng.normal(size=m.angles.shape) * tiny.dof_mask, root=rng.normal(size=(5, 3)))
    text = format_amc(m, tiny)
    assert ":RADIANS" in text
    again = parse_amc(text, tiny)
    assert np.array_equal(again.angles, m.angles) and again.angle_unit == "rad"


@pytest.mark.parametrize("name", ["01.asf", "02.asf", "03.asf"])
def test_asf_round_trip_is_bit_exact(name):
    sk = read_asf(cmu_path(name))
    again = parse_asf(format_asf(sk))
    for field in ("parents", "direction", "length", "axis_values", "position", "limits", "C", "dof_mask"):
        assert np.array_equal(getattr(sk, field), getattr(again, field)), field
    assert again.names == sk.names and again.dofs == sk.dofs and again.dof_limits == sk.dof_limits
    assert again.axis_order == sk.axis_order and again.hierarchy == sk.hierarchy


def test_tiny_skeleton_orders_are_read_not_assumed(tiny):
    assert tiny.dofs[0] == ("tx", "ty", "tz", "rz", "rx", "ry")
    assert tiny.axis_order == ("ZXY", "ZXY", "XYZ", "YZX")
    assert tiny.rot_order[0] == "ZXY" and tiny.rot_order[1] == "ZXY" and tiny.rot_order[2] == "YXZ"
    assert tiny.dof_limits[3] == ((-math.inf, math.inf),)
    m = parse_amc(":FULLY-SPECIFIED\n:DEGREES\n1\nroot 1 2 3 10 20 30\nupper 1 2 3\nlower 4 5\nhand 6\n", tiny)
    np.testing.assert_array_equal(m.root[0], [1, 2, 3])
    np.testing.assert_allclose(np.rad2deg(m.angles[0, 0]), [20, 30, 10])  # order RZ RX RY
    np.testing.assert_allclose(np.rad2deg(m.angles[0, 1]), [2, 3, 1])  # dof rz rx ry
    np.testing.assert_allclose(np.rad2deg(m.angles[0, 2]), [5, 4, 0])  # dof ry rx


def test_root_order_with_rotations_first(tiny):
    text = TINY_ASF.replace("order TX TY TZ RZ RX RY", "order RX RY RZ TX TY TZ")
    sk = parse_asf(text)
    m = parse_amc("1\nroot 10 20 30 1 2 3\nupper 0 0 0\nlower 0 0\nhand 0\n", sk)
    np.testing.assert_array_equal(m.root[0], [1, 2, 3])
    np.testing.assert_allclose(np.rad2deg(m.angles[0, 0]), [10, 20, 30])


def test_translation_and_length_dofs_are_parsed(tiny):
    text = TINY_ASF.replace("dof ry rx\n    limits (-10 150) (-60 60)", "dof tx ty tz l ry\n    limits (-1 1) (-1 1) (-1 1) (0 2) (-10 150)")
    sk = parse_asf(text)
    m = parse_amc("1\nroot 0 0 0 0 0 0\nupper 0 0 0\nlower 0.5 -0.25 1 0.75 30\nhand 0\n", sk)
    lower = sk.bone("lower")
    np.testing.assert_array_equal(m.translation[0, lower], [0.5, -0.25, 1])
    assert m.stretch[0, lower] == 0.75
    assert np.rad2deg(m.angles[0, lower, 1]) == pytest.approx(30)
    again = parse_amc(format_amc(m, sk), sk)
    assert np.array_equal(again.translation, m.translation) and np.array_equal(again.stretch, m.stretch)


def test_comments_anywhere_crlf_and_spacing(tiny):
    text = "#!OML:ASF x.asf\r\n# a comment\r\n:FULLY-SPECIFIED\r\n# between headers\r\n:DEGREES  \r\n1\r\n" \
           "root 0 0 0  0 0 0   # trailing\r\n  upper 1e-016 2 3\r\n# inside a frame\r\nlower 4 5\r\nhand 6\r\n2\r\n" \
           "root 0 0 0 0 0 0\r\nupper 1 2 3\r\nlower 4 5\r\nhand 7.5E+00\r\n"
    m = parse_amc(text, tiny)
    assert m.n_frames == 2 and m.header[0].startswith("#!OML")
    assert np.rad2deg(m.angles[1, 3, 2]) == pytest.approx(7.5)


# ----------------------------------------------------------------------------- bad input
def _amc_err(text, sk):
    with pytest.raises(ParseError) as e:
        parse_amc(text, sk, "clip.amc")
    return e.value


def _asf_err(text):
    with pytest.raises(ParseError) as e:
        parse_asf(text, "bad.asf")
    return e.value


GOOD_AMC = ":FULLY-SPECIFIED\n:DEGREES\n1\nroot 0 0 0 0 0 0\nupper 1 2 3\nlower 4 5\nhand 6\n" \
           "2\nroot 0 0 0 0 0 0\nupper 1 2 3\nlower 4 5\nhand 6\n"


def test_bad_amc_messages_name_file_line_and_problem(tiny):
    e = _amc_err(GOOD_AMC.replace("lower 4 5\nhand 6\n2", "lower 4\nhand 6\n2"), tiny)
    assert str(e) == "clip.amc:6: 'lower' needs 2 values, got 1"
    assert (e.path, e.line) == ("clip.amc", 6)
    e = _amc_err(GOOD_AMC.replace("hand 6\n2", "hand 6 7\n2"), tiny)
    assert str(e) == "clip.amc:7: 'hand' needs 1 values, got 2"
    e = _amc_err(GOOD_AMC.replace("upper 1 2 3\nlower 4 5\nhand 6\n2", "upper 1 x 3\nlower 4 5\nhand 6\n2"), tiny)
    assert str(e) == "clip.amc:5: expected a number, found 'x'"
    e = _amc_err(GOOD_AMC.replace("hand 6\n2", "hnd 6\n2"), tiny)
    assert str(e).startswith("clip.amc:7: bone 'hnd' is not in the skeleton; bones with dofs: root, upper, lower, hand")
    e = _amc_err(GOOD_AMC.replace("lower 4 5\nhand 6\n2", "lower nan 5\nhand 6\n2"), tiny)
    assert e.line == 6 and "finite" in str(e)
    e = _amc_err(GOOD_AMC.replace("hand 6\n2", "hand inf\n2"), tiny)
    assert e.line == 7 and "finite" in str(e)


def test_bad_amc_frames(tiny):
    e = _amc_err(GOOD_AMC.replace("\n2\n", "\n3\n"), tiny)
    assert str(e) == "clip.amc:8: frame number 3 follows 1: frames must be consecutive"
    e = _amc_err(GOOD_AMC + "1\nroot 0 0 0 0 0 0\nupper 1 2 3\nlower 4 5\nhand 6\n", tiny)
    assert "frame number 1 follows 2" in str(e)
    e = _amc_err(GOOD_AMC.rsplit("hand", 1)[0], tiny)  # truncated: last frame lacks a bone
    assert str(e) == "clip.amc:8: frame 2 lacks bones hand (truncated file?)"
    e = _amc_err(GOOD_AMC.replace("hand 6\n2", "hand 6\nhand 6\n2"), tiny)
    assert "appears twice in frame 1" in str(e)
    e = _amc_err(":FULLY-SPECIFIED\n:DEGREES\n", tiny)
    assert "no frames" in str(e)
    e = _amc_err(":FULLY-SPECIFIED\nroot 0 0 0 0 0 0\n", tiny)
    assert str(e) == "clip.amc:2: expected a frame number, found 'root'"


def test_empty_binary_and_truncated_files(tmp_path, tiny):
    (tmp_path / "empty.amc").write_bytes(b"")
    with pytest.raises(ParseError, match=r"^empty.amc: empty file"):
        read_amc(tmp_path / "empty.amc", tiny)
    (tmp_path / "bin.asf").write_bytes(b"\x7fELF\x02\x01\x00\x00garbage\xff\xfe")
    with pytest.raises(ParseError, match=r"^bin.asf:1: binary data"):
        read_asf(tmp_path / "bin.asf")
    (tmp_path / "latin.asf").write_bytes(b":version 1.10\n:name \xe9\xff\n")
    with pytest.raises(ParseError, match=r"^latin.asf:2: not UTF-8"):
        read_asf(tmp_path / "latin.asf")
    cut = cmu_path("02.asf").read_text()[:2000]
    (tmp_path / "cut.asf").write_text(cut)
    with pytest.raises(ParseError, match=r"^cut.asf:\d+: "):
        read_asf(tmp_path / "cut.asf")


def test_bad_asf_messages():
    e = _asf_err(TINY_ASF.replace("    root upper\n", "    root uper\n"))
    assert str(e).startswith("bad.asf:44: hierarchy names unknown bone 'uper'; bones: root, upper, lower, hand")
    e = _asf_err(TINY_ASF.replace("    root upper\n    upper lower\n", "    upper lower\n    lower upper\n")
                 .replace("    lower hand\n", "    root hand\n"))
    assert "two parents" in str(e) or "cycle" in str(e)
    e = _asf_err(TINY_ASF.replace("name lower", "name upper"))
    assert str(e) == "bad.asf:26: duplicate bone 'upper'"
    e = _asf_err(TINY_ASF.replace("limits (-10 150) (-60 60)", "limits (-10 150)"))
    assert str(e) == "bad.asf:31: bone 'lower' has 2 dofs but 1 limits"
    e = _asf_err(TINY_ASF.replace("length 1.5", "length 1.5x"))
    assert str(e) == "bad.asf:28: expected a number, found '1.5x'"
    e = _asf_err(TINY_ASF.replace("direction 0.6 0.8 0", "direction 0.6 0.8"))
    assert str(e) == "bad.asf:27: direction needs 3 values, got 2"
    e = _asf_err(TINY_ASF.replace("length 2", "length nan"))
    assert "finite" in str(e)
    e = _asf_err(TINY_ASF.replace("    dof rz\n", "    dof rz qq\n"))
    assert "unknown dof 'qq'" in str(e)
    e = _asf_err(TINY_ASF.replace("    length 0.5\n", "    lenght 0.5\n"))
    assert str(e).startswith("bad.asf:37: unknown bone keyword 'lenght'; expected one of id, name, direction")
    e = _asf_err(TINY_ASF.replace("axis 0 30 0 XYZ", "axis 0 30 0 XYQ"))
    assert "order must be letters from XYZ" in str(e)


def test_cycle_is_reported():
    text = TINY_ASF.replace("    root upper\n    upper lower\n    lower hand\n",
                            "    root hand\n    upper lower\n    lower upper\n")
    e = _asf_err(text)
    assert "two parents" not in str(e)
    assert "cycle" in str(e)


def test_unknown_section_is_a_warning_not_an_error():
    text = TINY_ASF.replace(":root", ":skin skin.obj\n:root")
    with warnings.catch_warnings(record=True) as w:
        warnings.simplefilter("always")
        sk = parse_asf(text, "s.asf")
    assert sk.n_bones == 4
    assert any(isinstance(x.message, ParseWarning) and "unknown section ':skin'" in str(x.message) for x in w)


def test_write_amc_refuses_nan(tiny):
    from retarget.skeleton import zero_motion

    m = zero_motion(tiny, 2)
    bad = m.angles.copy()
    bad[1, 1, 0] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        format_amc(m.with_changes(angles=bad), tiny)


def test_written_file_is_atomic_and_complete(tmp_path, sk02, walk):
    out = tmp_path / "sub" / "w.amc"
    write_amc(walk, sk02, out)
    assert not list(out.parent.glob("*.tmp"))
    assert np.array_equal(read_amc(out, sk02).angles, walk.angles)


def test_cmu_folder_is_present():
    assert (CMU / "02.asf").exists()


def test_written_files_get_the_usual_permissions(tmp_path, sk02, walk):
    import os
    import stat

    out = tmp_path / "w.amc"
    write_amc(walk.take([0]), sk02, out)
    mask = os.umask(0)
    os.umask(mask)
    assert stat.S_IMODE(out.stat().st_mode) == 0o666 & ~mask


def test_a_file_cut_mid_line_says_truncated(tmp_path, sk02):
    cut = cmu_path("02_04.amc").read_bytes()[:50000]
    (tmp_path / "cut.amc").write_bytes(cut)
    with pytest.raises(ParseError, match=r"^cut.amc:\d+: .*\(truncated file\?\)$"):
        read_amc(tmp_path / "cut.amc", sk02)


# ----------------------------------------------------------------------------- fast reader, exact text
from retarget import acclaim  # noqa: E402
from retarget.acclaim import _parse_amc_lines, amc_bytes  # noqa: E402


def _same_motion(a, b) -> bool:
    bits = lambda x: None if x is None else x.view(np.int64)  # noqa: E731
    return (all(np.array_equal(bits(getattr(a, f)), bits(getattr(b, f)))
                for f in ("root", "angles", "translation", "stretch"))
            and (a.bone_order, a.header, a.first_frame, a.angle_unit) == (b.bone_order, b.header, b.first_frame,
                                                                          b.angle_unit))


@pytest.mark.parametrize("clip", sorted(CLIPS))
def test_fast_reader_equals_the_line_reader_and_writes_the_file_back(clip):
    sk = read_asf(cmu_path(clip[:2] + ".asf"))
    raw = cmu_path(clip).read_bytes()
    fast = read_amc(cmu_path(clip), sk)
    assert fast.source.regular  # the whole clip went through the vectorised reader
    assert _same_motion(fast, _parse_amc_lines(raw.decode(), sk))
    assert amc_bytes(fast, sk) == raw  # CRLF, the #!OML header, every value's text


IRREGULAR = {
    "comment": lambda ls: ls[:40] + ["# a comment", ls[40] + "   # trailing"] + ls[41:],
    "blank lines": lambda ls: ls[:70] + ["", "   "] + ls[70:],
    "tabs and spaces": lambda ls: ls[:100] + ["\t" + ls[100].replace(" ", " \t ")] + ls[101:],
    "LF from here": lambda ls: ls,
}


@pytest.mark.parametrize("kind", sorted(IRREGULAR))
def test_irregular_files_read_like_the_line_reader_and_write_back(kind, sk02):
    lines = cmu_path("02_03.amc").read_bytes().decode().split("\r\n")
    text = "\r\n".join(IRREGULAR[kind](lines))
    if kind == "LF from here":
        text = text[:5000] + text[5000:].replace("\r\n", "\n")
    m = parse_amc(text, sk02)
    assert not m.source.regular and _same_motion(m, _parse_amc_lines(text, sk02))
    assert format_amc(m, sk02) == text
    # one value changed: its token gets new text in place, every other byte stays
    b = sk02.bone("lowerback")
    ang = m.angles.copy()
    ang[1, b, 0] = np.deg2rad(12.25)
    out = format_amc(m.with_changes(angles=ang), sk02)
    assert _same_motion(parse_amc(out, sk02), m.with_changes(angles=ang))
    old_line = [x for x in text.splitlines() if x.strip().startswith("lowerback")][1]
    new_line = [x for x in out.splitlines() if x.strip().startswith("lowerback")][1]
    assert new_line == old_line.replace(old_line.split()[1], "12.25", 1)
    assert out.replace(new_line, old_line, 1) == text


def test_changed_values_get_shortest_text_the_rest_keeps_its_own(sk02):
    raw = cmu_path("02_01.amc").read_bytes().decode()
    m = parse_amc(raw, sk02)
    lf = sk02.bone("lfemur")
    ang = m.angles.copy()
    ang[10:20, lf, 0] += 0.01  # frames 11..20, lfemur rx
    # as the pipeline does (stages._keep_exact): snap what changed, keep the input's own values
    snapped = representable(m.with_changes(angles=ang))
    moved = m.with_changes(angles=np.where(ang == m.angles, m.angles, snapped.angles))
    out = format_amc(moved, sk02)
    old_lines, new_lines = raw.split("\r\n"), out.split("\r\n")
    assert len(old_lines) == len(new_lines) and out.count("\r\n") == out.count("\n")
    changed = [(a, b) for a, b in zip(old_lines, new_lines) if a != b]
    assert len(changed) == 10 and all(a.startswith("lfemur ") for a, _ in changed)
    degrees = acclaim._exact_degrees(moved.angles[10:20, lf, 0])
    for (a, b), d in zip(changed, degrees):  # rx has new text, the shortest; ry and rz keep theirs
        (_, ax, ay, az), (_, bx, by, bz) = a.split(), b.split()
        assert (ay, az) == (by, bz) and ax != bx
        assert bx == repr(float(d)) and np.deg2rad(float(bx)) == np.deg2rad(d)
    back = parse_amc(out, sk02)
    assert np.array_equal(back.angles, moved.angles) and np.array_equal(back.root, moved.root)
    # the tiny exponent values keep their C-style text where nothing changed them
    assert "rclavicle -1.6201e-014 -1.43125e-014" in out


def test_a_motion_without_its_file_is_written_fresh(sk02, walk):
    fresh = walk.with_changes(source=None)
    text = format_amc(fresh, sk02)
    assert text.startswith(walk.header[0] + "\n:FULLY-SPECIFIED\n:DEGREES\n1\nroot ")
    assert "\r" not in text
    assert _same_motion(parse_amc(text, sk02), walk)
    part = walk.take(np.arange(5))  # other frames: the file's header and line endings, new body
    text = format_amc(part, sk02)
    assert text.startswith(cmu_path("02_01.amc").read_bytes().decode().split("1\r\n")[0])
    assert text.count("\r\n") == text.count("\n") and parse_amc(text, sk02).n_frames == 5


# ----------------------------------------------------------------------------- limits and hostile input
def _one_line(e: ParseError) -> str:
    s = str(e)
    assert "\n" not in s and s.startswith(("clip.amc", "bad.asf"))
    return s


def test_frame_numbers_must_be_decimal_and_short(tiny):
    e = _amc_err(GOOD_AMC.replace("\n2\n", "\n" + "9" * 5000 + "\n"), tiny)
    assert _one_line(e) == "clip.amc:8: frame number of 5,000 digits: at most 9"
    e = _amc_err(GOOD_AMC.replace("\n1\n", "\n\u00b2\n"), tiny)  # '²' passes isdigit(), not int()
    assert _one_line(e) == "clip.amc:3: expected a frame number, found '\u00b2'"
    e = _amc_err(GOOD_AMC.replace("\n2\n", "\n\u00b2\n"), tiny)
    assert _one_line(e).startswith("clip.amc:8: bone '\u00b2' is not in the skeleton")
    # decimal digits of any script are numbers, as int() reads them
    assert parse_amc(GOOD_AMC.replace("\n2\n", "\n\uff12\n"), tiny).n_frames == 2


def test_a_frame_with_no_bones_is_an_error(tiny):
    e = _amc_err("1\n2\n3\n", tiny)
    assert _one_line(e) == "clip.amc:1: frame 1 lists no bones; expected a line for each of root, upper, lower, hand"


def test_messages_quote_at_most_80_characters_of_a_token(tiny):
    e = _amc_err(GOOD_AMC.replace("hand 6\n2", "h" * 3_000 + " 6\n2"), tiny)
    assert len(str(e)) < 250 and "... (3,000 characters)" in _one_line(e)
    e = _amc_err(GOOD_AMC.replace("upper 1 2 3", "upper 1 " + "x" * 500 + " 3"), tiny)
    assert _one_line(e) == f"clip.amc:5: expected a number, found {'x' * 80!r}... (500 characters)"
    e = _asf_err(TINY_ASF.replace("    root upper\n", "    root " + "u" * 400 + "\n"))
    assert "... (400 characters)" in _one_line(e)


def test_lines_numbers_and_names_have_limits(tiny):
    e = _amc_err(GOOD_AMC.replace("hand 6\n2", "hand 6 " + "#" * 1_000_001 + "\n2"), tiny)
    assert _one_line(e) == "clip.amc:7: line of 1,000,008 characters: at most 1,000,000 per line"
    e = _amc_err(GOOD_AMC.replace("upper 1 2 3", "upper 1 " + "1" * 150 + " 3"), tiny)
    assert _one_line(e) == "clip.amc:5: number of 150 characters: at most 100 per number"
    e = _asf_err(TINY_ASF.replace("name hand", "name " + "h" * 101).replace("lower hand", "lower " + "h" * 101))
    assert _one_line(e) == "bad.asf:35: bone name of 101 characters: at most 100 per name"
    e = _asf_err(TINY_ASF.replace("length 1.5", "length 1." + "5" * 120))
    assert _one_line(e) == "bad.asf:28: number of 122 characters: at most 100 per number"


def test_bone_frame_and_size_limits(tiny, tmp_path, monkeypatch):
    monkeypatch.setattr(acclaim, "MAX_BONES", 3)
    e = _asf_err(TINY_ASF)
    assert _one_line(e) == "bad.asf:41: more than 3 bones: the limit per ASF file"  # at the third bone's end
    monkeypatch.setattr(acclaim, "MAX_FRAMES", 1)
    e = _amc_err(GOOD_AMC, tiny)
    assert _one_line(e).startswith("clip.amc:8: more than 1 frames: the limit per AMC file for a skeleton of 4 bones")
    monkeypatch.setattr(acclaim, "MAX_FILE_BYTES", 100)
    (tmp_path / "big.amc").write_text(GOOD_AMC * 2)
    size = len(GOOD_AMC) * 2
    with pytest.raises(ParseError, match=rf"^big.amc: {size} bytes: an AMC file may hold at most 100$"):
        read_amc(tmp_path / "big.amc", tiny)


def _chain_asf(n: int, wide: bool = False) -> str:
    bones = "".join(f"  begin\n    id {i}\n    name b{i}\n    direction 0 1 0\n    length 1\n    axis 0 0 0 XYZ\n"
                    f"    dof rx ry rz\n    limits (-180 180)\n           (-180 180)\n           (-180 180)\n  end\n"
                    for i in range(1, n))
    rows = ("    root " + " ".join(f"b{i}" for i in range(1, n)) + "\n" if wide else
            "    root b1\n" + "".join(f"    b{i} b{i + 1}\n" for i in range(1, n - 1)))
    return (":version 1.10\n:name big\n:units\n  mass 1.0\n  length 1.0\n  angle deg\n:root\n"
            "  order TX TY TZ RX RY RZ\n  axis XYZ\n  position 0 0 0\n  orientation 0 0 0\n:bonedata\n"
            + bones + ":hierarchy\n  begin\n" + rows + "  end\n")


def test_deep_and_wide_skeletons_parse_in_linear_time():
    def cost(n, wide):
        text = _chain_asf(n, wide)
        t = time.process_time()
        sk = parse_asf(text, "big.asf")
        return time.process_time() - t, sk

    small, _ = cost(1000, False)
    deep_s, deep = cost(16_000, False)
    wide_s, wide = cost(16_000, True)
    assert deep.n_bones == 16_000 and int(deep.depth.max()) == 15_999
    assert wide.n_bones == 16_000 and int(wide.depth.max()) == 1
    # 16x the bones: linear is 16x (the old cycle check and depths were 256x); CPU seconds
    assert deep_s < 40 * small and wide_s < 40 * small and deep_s < 10


def test_a_cycle_in_a_deep_chain_is_found_fast():
    # b1 -> b2 -> ... -> b15999 -> b1: every bone has one parent, none reaches the root
    text = _chain_asf(16_000).replace("    root b1\n", "    b15999 b1\n")
    t = time.process_time()
    e = _asf_err(text)
    assert time.process_time() - t < 10
    assert str(e) == f"bad.asf:{text.count(chr(10)) - 1}: hierarchy has a cycle through bone 'b1'"


@pytest.mark.slow
def test_a_100000_frame_clip_reads_and_writes_back(sk02):
    lines = cmu_path("02_01.amc").read_bytes().decode().split("\r\n")
    head, frame = lines[:3], lines[4:33]
    text = "\r\n".join(head + [x for t in range(1, 100_001) for x in [str(t)] + frame]) + "\r\n"
    t = time.process_time()
    m = parse_amc(text, sk02)
    assert m.n_frames == 100_000 and m.source.regular and time.process_time() - t < 30
    assert format_amc(m, sk02) == text
    # one comment in the middle: vectorised before and after it, same result as line by line
    mixed = text.replace("\r\n50000\r\n", "\r\n50000 # half way\r\n")
    got = parse_amc(mixed, sk02)
    assert not got.source.regular and np.array_equal(got.angles, m.angles) and format_amc(got, sk02) == mixed


SPOILED = {  # one byte-level fault deep in a regular CRLF file, at a bone line
    "lone CR": lambda l: l.replace(" ", "\r", 1),
    "byte between CR and LF": lambda l: l + "\r ",
    "double space": lambda l: l.replace(" ", "  ", 1),
    "leading space": lambda l: " " + l,
    "trailing space": lambda l: l + " ",
    "name with a suffix": lambda l: l.replace(" ", "x ", 1),
    "an extra value": lambda l: l + " 1.5",
    "LF alone": lambda l: l + "\n" + l,
    "a tab": lambda l: l.replace(" ", "\t", 1),
}


@pytest.mark.parametrize("kind", sorted(SPOILED))
def test_a_fault_inside_a_regular_file_reads_like_the_line_reader(kind, sk02):
    lines = cmu_path("02_03.amc").read_bytes().decode().split("\r\n")
    i = 3 + 150 * 30 + 7  # a bone line of frame 150 (of 173): the frames before it read vectorised
    lines[i] = SPOILED[kind](lines[i])
    text = "\r\n".join(lines)

    def outcome(read):
        try:
            return read(text, sk02, "m.amc")
        except ParseError as e:
            return str(e)

    fast, slow = outcome(parse_amc), outcome(_parse_amc_lines)
    if isinstance(fast, str) or isinstance(slow, str):
        assert fast == slow and "m.amc:" in fast
    else:
        assert not fast.source.regular and _same_motion(fast, slow)
        assert format_amc(fast, sk02) == text
