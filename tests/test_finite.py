"""Finite or refused (issue 20.3): numbers that would make FK or the solver's arithmetic
overflow are one-line errors where they are read, and a clip whose result holds a
non-finite value fails with a reason instead of being called ok."""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import pytest

from retarget import ranges
from retarget.acclaim import parse_amc, parse_asf
from retarget.bvh_read import parse_bvh
from retarget.errors import ConfigError, ParseError
from retarget.ik.config import SolverConfig
from retarget.pipeline import config_from_dict, prepare, run_job, stages, verdicts
from retarget.pipeline.verdicts import NonFiniteResult, require_finite
from tests.conftest import TINY_ASF

ROOT = Path(__file__).resolve().parents[1]
SAMPLE = ROOT / "data" / "clips"
TINY_AMC = """:FULLY-SPECIFIED
:DEGREES
1
root 0 0 0 0 0 0
upper 10 20 30
lower 5 -5
hand 7
2
root 1 2 3 4 5 6
upper 11 21 31
lower 6 -6
hand 8
"""
BVH = """HIERARCHY
ROOT Hips
{
  OFFSET 0 0 0
  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation
  JOINT Leg
  {
    OFFSET 0 -40 0
    CHANNELS 3 Zrotation Xrotation Yrotation
    End Site
    {
      OFFSET 0 -40 0
    }
  }
}
MOTION
Frames: 2
Frame Time: 0.0083333
0 90 0 0 0 0 10 0 0
1 90 0 0 0 0 20 0 0
"""


def _replace_line(text: str, start: str, new: str) -> tuple[str, int]:
    """``text`` with its first line starting (after spaces) with ``start`` replaced; and that line's number."""
    lines = text.splitlines(True)
    n = next(i for i, l in enumerate(lines) if l.strip().startswith(start))
    lines[n] = new + "\n"
    return "".join(lines), n + 1


# ---------------------------------------------------------------------------- ASF
@pytest.mark.parametrize("start,new,what", [
    ("length 1.0", "  length 1e-320", "units length '1e-320' is out of range: 2.54e-06 to 25400"),
    ("length 1.0", "  length 1e300", "units length '1e300' is out of range"),
    ("direction 0 1 0", "    direction 1.797e308 0 0", "direction value '1.797e308' is out of range: at most 1,000,000,000"),
    ("length 2", "    length 2e9", "length value '2e9' is out of range"),
    ("position 0 0 0", "  position 0 -1e300 0", "root position value '-1e300' is out of range"),
    ("orientation 10 -20 30", "  orientation 10 -20 3e10", "root orientation value '3e10' is out of range"),
    ("axis 15 0 -40 ZXY", "    axis 15 0 -4e10 ZXY", "axis value '-4e10' is out of range"),
])
def test_asf_numbers_that_would_overflow_fk_name_their_line(start, new, what):
    text, line = _replace_line(TINY_ASF, start, new)
    with pytest.raises(ParseError) as err:
        parse_asf(text, "bad.asf")
    assert err.value.line == line
    assert str(err.value).startswith(f"bad.asf:{line}: {what}")
    assert "\n" not in str(err.value)


def test_asf_values_at_the_limits_load_and_give_finite_fk():
    text, _ = _replace_line(TINY_ASF, "length 2", "    length 1e9")
    text, _ = _replace_line(text, "direction 0 1 0", "    direction 0 1e9 0")
    text, _ = _replace_line(text, "length 1.0", "  length 2.54e-6")  # 10,000 m per unit
    sk = parse_asf(text, "edge.asf")
    assert sk.metres_per_unit == pytest.approx(1e4)
    from retarget.kinematics import motion_fk
    from retarget.skeleton import zero_motion

    pose = motion_fk(sk, zero_motion(sk, 2))
    assert np.isfinite(pose.start).all() and np.isfinite(pose.end).all()
    # the 1e9 x 1e9 bone is there, nothing was clipped: its end lies 1e18 units from its start
    assert np.linalg.norm(pose.end[0, 1] - pose.start[0, 1]) == pytest.approx(1e18)


# ---------------------------------------------------------------------------- AMC
def test_amc_values_beyond_the_limit_name_their_line(tiny):
    text = TINY_AMC.replace("root 1 2 3 4 5 6", "root 1 1e308 3 4 5 6")
    with pytest.raises(ParseError) as err:
        parse_amc(text, tiny, "bad.amc")
    assert str(err.value) == "bad.amc:9: 'root' value '1e308' is out of range: at most 1,000,000,000 in magnitude"
    text = TINY_AMC.replace("lower 5 -5", "lower 5 -2e9")  # an angle [deg]
    with pytest.raises(ParseError, match=r"^bad\.amc:6: 'lower' value '-2e9' is out of range"):
        parse_amc(text, tiny, "bad.amc")
    # the same file with comments and odd spacing (the line-by-line reader) gives the same line
    text = TINY_AMC.replace("root 1 2 3 4 5 6", "root  1   1e308 3 4 5 6  # far").replace(":DEGREES", ":DEGREES\n# c")
    with pytest.raises(ParseError, match=r"^bad\.amc:10: 'root' value '1e308'"):
        parse_amc(text, tiny, "bad.amc")


def test_amc_values_at_the_limit_load(tiny):
    m = parse_amc(TINY_AMC.replace("root 1 2 3 4 5 6", "root 1e9 -1e9 3 4 5 6").replace("hand 8", "hand -1e9"),
                  tiny, "edge.amc")
    assert m.root[1, 0] == 1e9 and m.root[1, 1] == -1e9
    assert np.rad2deg(m.angles[1, 3, 2]) == pytest.approx(-1e9)


# ---------------------------------------------------------------------------- BVH
@pytest.mark.parametrize("old,new,line,what", [
    ("OFFSET 0 -40 0\n    CHANNELS", "OFFSET 0 -1.797e308 0\n    CHANNELS", 8,
     "OFFSET of Leg: value '-1.797e308' is out of range: at most 1,000,000,000 in magnitude"),
    ("OFFSET 0 -40 0\n    }", "OFFSET 0 -40 5e9\n    }", 12, "End Site OFFSET of Leg: value '5e9' is out of range"),
    ("1 90 0 0 0 0 20 0 0", "1 90 0 0 0 0 2e10 0 0", 20, "value '2e10' is out of range"),
    ("Frame Time: 0.0083333", "Frame Time: 1e-320", 18, "Frame Time: '1e-320' s is out of range: 1e-05 to 10 s"),
])
def test_bvh_numbers_that_would_overflow_fk_name_their_line(old, new, line, what):
    assert old in BVH
    with pytest.raises(ParseError) as err:
        parse_bvh(BVH.replace(old, new, 1), "bad.bvh")
    assert err.value.line == line
    assert str(err.value).startswith(f"bad.bvh:{line}: {what}")


def test_bvh_within_the_limits_reads():
    sk, m = parse_bvh(BVH, "ok.bvh")
    assert m.n_frames == 2 and m.fps == pytest.approx(120)


# ---------------------------------------------------------------------------- pipeline keys
@pytest.mark.parametrize("data,key,text", [
    ({"solver": {"step": 1e308}}, "solver.step", "must be at most 2, got 1e+308"),
    ({"solver": {"step": 2.5}}, "solver.step", "must be at most 2"),
    ({"solver": {"step": 1e-300}}, "solver.step", "must be at least 0.001"),
    ({"solver": {"damping": 1e-300}}, "solver.damping", "must be at least 1e-06 [m] (or 0)"),
    ({"solver": {"damping": 11.0}}, "solver.damping", "must be at most 10 [m]"),
    ({"solver": {"epsilon": 20.0}}, "solver.epsilon", "must be at most 10 [m]"),
    ({"solver": {"max_iterations": 10_001}}, "solver.max_iterations", "must be at most 10000"),
    ({"input": {"fps": 1e-300}}, "input.fps", "must be 0.1 to 100000 [frames/s]"),
    ({"input": {"metres_per_unit": 1e300}}, "input.metres_per_unit", "must be 1e-06 to 10000 [m per file unit]"),
    ({"input": {"bvh_metres_per_unit": 1e-9}}, "input.bvh_metres_per_unit", "must be 1e-06 to 10000"),
    ({"feet": {"enabled": True, "ground_m": 1e300}}, "feet.ground_m", "1e+300 is out of range: no number in a "
                                                                     "pipeline file may exceed 1,000,000,000"),
    ({"feet": {"enabled": True, "ground_m": float("inf")}}, "feet.ground_m", "must be a finite number"),
    ({"stability": {"max_jump_deg": 1e300}}, "stability.max_jump_deg", "out of range"),
    ({"contacts": [{"effector": "lhand", "start": "lclavicle", "target": [0.0, 2e9, 0.0]}]}, "contacts[0].target",
     "2000000000.0 is out of range"),
    ({"obstacles": [{"sphere": {"center": [0.0, 0.0, 0.0], "radius": 1e300}}]}, "obstacles[0].sphere.radius",
     "out of range"),
])
def test_pipeline_numbers_have_a_range(data, key, text, tmp_path):
    with pytest.raises(ConfigError) as err:
        config_from_dict(data, tmp_path, tmp_path / "job.toml")
    assert err.value.key == key
    assert text in str(err.value)
    assert str(err.value).startswith(f"job.toml: {key}: ")


def test_solver_ranges_hold_their_ends():
    assert SolverConfig(step=2.0, damping=0.0, epsilon=10.0, max_iterations=10_000).step == 2.0
    assert SolverConfig(step=1e-3, damping=1e-6).damping == 1e-6


def test_a_target_file_beyond_the_range_names_its_line(tmp_path):
    (tmp_path / "t.csv").write_text("frame,x,y,z\n0,0.1,0.2,0.3\n1,0.1,1e300,0.3\n")
    with pytest.raises(ConfigError) as err:
        config_from_dict({"contacts": [{"effector": "lhand", "start": "lclavicle", "target_file": "t.csv"}]},
                         tmp_path, tmp_path / "job.toml")
    assert err.value.key == "contacts[0].target_file"
    assert "t.csv:3: target ['0.1', '1e300', '0.3'] is out of range: at most 1,000,000,000 m" in str(err.value)


# ---------------------------------------------------------------------------- jobs
def _short_clip(folder: Path, frames: int = 30, asf_edit=None) -> None:
    """90.asf and the first ``frames`` frames of 90_01.amc (the sample walk) in ``folder``."""
    folder.mkdir(parents=True, exist_ok=True)
    asf = (SAMPLE / "90.asf").read_text()
    (folder / "90.asf").write_text(asf_edit(asf) if asf_edit else asf)
    lines, n = [], 0
    for line in (SAMPLE / "90_01.amc").read_text().splitlines(True):
        if line.strip().isdigit():
            n += 1
        if n > frames:
            break
        lines.append(line)
    (folder / "90_01.amc").write_text("".join(lines))


def _feet_job(tmp_path: Path, clips: Path) -> Path:
    p = tmp_path / "job.toml"
    p.write_text(f'[input]\nclips = "{clips.name}"\n[feet]\nenabled = true\n')
    return p


def test_a_skeleton_of_infinite_units_fails_its_clip_at_load_without_warnings(tmp_path):
    _short_clip(tmp_path / "clips", asf_edit=lambda a: a.replace("  length 0.45\n", "  length 1e-320\n", 1))
    assert "length 1e-320" in (tmp_path / "clips" / "90.asf").read_text()
    job = prepare(_feet_job(tmp_path, tmp_path / "clips"))
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        result = run_job(job, tmp_path / "out", workers=1)
    (clip,) = result.clips
    assert clip.status == "failed"
    line = next(i for i, l in enumerate((tmp_path / "clips" / "90.asf").read_text().splitlines(), 1)
                if "1e-320" in l)
    assert clip.reason.startswith(f"90.asf:{line}: units length '1e-320' is out of range")
    assert not [w for w in caught if issubclass(w.category, RuntimeWarning)]
    assert not (tmp_path / "out" / "90_01" / "90_01.amc").exists()


def test_a_direction_of_1e308_fails_its_clip_naming_the_line(tmp_path):
    def huge(asf):
        text, _ = _replace_line(asf, "direction 0 -1 0", "    direction 1.797e308 0 0")
        return text

    _short_clip(tmp_path / "clips", asf_edit=huge)
    result = run_job(prepare(_feet_job(tmp_path, tmp_path / "clips")), tmp_path / "out", workers=1)
    (clip,) = result.clips
    assert clip.status == "failed" and result.exit_code == 1
    assert "90.asf:" in clip.reason and "direction value '1.797e308' is out of range" in clip.reason


def test_a_non_finite_result_fails_the_clip_and_writes_nothing(tmp_path, monkeypatch):
    _short_clip(tmp_path / "clips")
    job = prepare(_feet_job(tmp_path, tmp_path / "clips"))
    real = stages.ik.contact_errors

    def poisoned(*a, **kw):
        errors = real(*a, **kw)
        per_contact = [np.array(e) for e in errors.per_contact]
        per_contact[0][0] = np.nan  # a figure of the report that is not finite
        return errors._replace(per_contact=per_contact)

    monkeypatch.setattr(stages.ik, "contact_errors", poisoned)
    result = run_job(job, tmp_path / "out", workers=1)
    (clip,) = result.clips
    assert clip.status == "failed"
    assert clip.reason == "non-finite values in the contact errors; the clip is not written"
    assert not (tmp_path / "out" / "90_01" / "90_01.amc").exists()
    assert not (tmp_path / "out" / "90_01" / "report.json").exists()
    monkeypatch.setattr(stages.ik, "contact_errors", real)  # the same job without the poison is processed
    again = run_job(job, tmp_path / "out", workers=1)
    assert again.clips[0].status in verdicts.PROCESSED


def test_require_finite_names_the_parts_and_the_first_frame():
    angles = np.zeros((10, 4, 3))
    angles[[4, 7], 2, 1] = np.inf
    with pytest.raises(NonFiniteResult) as err:
        require_finite((angles, np.zeros((10, 3)), None), feet_figures={"skate_mps": [0.1, float("nan")]},
                       contact_errors=np.zeros((10, 2)))
    assert err.value.parts == ("motion", "feet figures")
    assert str(err.value) == ("non-finite values in the motion (2 frames, the first 4), feet figures; "
                              "the clip is not written")
    require_finite((np.zeros((3, 2, 3)),), figures={"a": 1.0, "b": None, "c": [1, 2]})  # all finite: no error


def test_a_summary_with_a_non_finite_figure_is_never_ok_nor_review():
    summary = {"contacts": [], "rolled_back": 0, "max_error_m": float("inf")}
    v = verdicts.verdict(summary)
    assert v["status"] == "failed"
    assert "non-finite values" in v["reason"]
    assert verdicts.verdict({"contacts": [], "rolled_back": 0, "max_error_m": 0.5})["status"] == "ok"


def test_ranges_are_consistent():
    lo, hi = ranges.METRES_PER_UNIT_RANGE
    assert 0 < lo < 0.0254 / 0.45 < hi  # CMU's unit is inside
    assert ranges.FPS_RANGE[0] < 120 < ranges.FPS_RANGE[1]
    # a chain of 20,000 bones of the largest length and direction in the largest unit squares finitely
    assert (20_000 * ranges.MAX_VALUE ** 2 * 3 ** 0.5 * hi) ** 2 < 1e60
