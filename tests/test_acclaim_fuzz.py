"""Property tests: mutated real files raise only ParseError (or load), never hang."""

from __future__ import annotations

import warnings

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from retarget.acclaim import format_amc, parse_amc, parse_asf, read_asf
from retarget.errors import ParseError
from retarget.skeleton import Motion
from tests.conftest import cmu_path

ASF_TEXT = cmu_path("02.asf").read_text()
AMC_LINES = cmu_path("02_03.amc").read_text().splitlines(keepends=True)[:3 + 30 * 12]  # 12 frames
AMC_TEXT = "".join(AMC_LINES)
SK = read_asf(cmu_path("02.asf"))

TOKENS = ["", " ", "\t", "#", "(", ")", ":", "begin", "end", "nan", "inf", "-1e309", "1e-016", "x", "root",
          "lfemur", ":bonedata", ":hierarchy", "dof", "limits", "axis", "\r\n", "\n", "0", "-0", "999999999"]


@st.composite
def mutated(draw, text):
    lines = text.splitlines(keepends=True)
    for _ in range(draw(st.integers(1, 4))):
        kind = draw(st.sampled_from(["delete", "duplicate", "swap", "token", "truncate", "bytes"]))
        if not lines:
            break
        i = draw(st.integers(0, len(lines) - 1))
        if kind == "delete":
            del lines[i]
        elif kind == "duplicate":
            lines.insert(i, lines[i])
        elif kind == "swap":
            j = draw(st.integers(0, len(lines) - 1))
            lines[i], lines[j] = lines[j], lines[i]
        elif kind == "token":
            parts = lines[i].split(" ")
            k = draw(st.integers(0, len(parts) - 1))
            parts[k] = draw(st.sampled_from(TOKENS) | st.text(max_size=6))
            lines[i] = " ".join(parts)
        elif kind == "truncate":
            cut = draw(st.integers(0, len(lines[i])))
            lines = lines[:i] + [lines[i][:cut]]
        else:
            lines[i] = draw(st.text(max_size=20)) + lines[i]
    return "".join(lines)


def _only_parse_errors(fn, text):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            return fn(text)
        except ParseError as e:
            assert str(e) and "\n" not in str(e)
            return None


@settings(max_examples=150, deadline=2000, suppress_health_check=[HealthCheck.too_slow])
@given(mutated(ASF_TEXT))
def test_mutated_asf_raises_only_parse_errors(text):
    sk = _only_parse_errors(lambda t: parse_asf(t, "m.asf"), text)
    if sk is not None:
        assert len(sk.names) == len(set(sk.names)) and sk.parents[0] == -1


@settings(max_examples=150, deadline=2000, suppress_health_check=[HealthCheck.too_slow])
@given(mutated(AMC_TEXT))
def test_mutated_amc_raises_only_parse_errors(text):
    m = _only_parse_errors(lambda t: parse_amc(t, SK, "m.amc"), text)
    if m is not None:
        assert np.isfinite(m.angles).all() and m.n_frames >= 1


@settings(max_examples=60, deadline=2000)
@given(st.lists(st.floats(-1e6, 1e6, allow_nan=False), min_size=6, max_size=6),
       st.lists(st.floats(-10, 10, allow_nan=False), min_size=62, max_size=62))
def test_written_amc_reads_back_exactly(root_and_rot, dofs):
    base = parse_amc(AMC_TEXT, SK)
    ang = np.zeros((1, SK.n_bones, 3))
    k = 0
    for j in range(1, SK.n_bones):
        for a in np.flatnonzero(SK.dof_mask[j]):
            ang[0, j, a] = dofs[k]
            k += 1
    ang[0, 0] = root_and_rot[3:]
    m = Motion(np.array([root_and_rot[:3]]), ang, bone_order=base.bone_order)
    from retarget.acclaim import representable

    m = representable(m)
    again = parse_amc(format_amc(m, SK), SK)
    assert np.array_equal(again.angles, m.angles) and np.array_equal(again.root, m.root)
