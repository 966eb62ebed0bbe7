"""Clip verdicts (design 4b) on real CMU clips: per-contact records checked against an
independent FK of the written file, ok / review / failed, --strict, the closing line."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from retarget.acclaim import read_amc
from retarget.cli.app import app
from retarget.kinematics import forward_kinematics
from retarget.pipeline import verdicts
from tests.conftest import cmu_path
from tests.test_runner import make_clips

WINDOW = (130, 200)  # 02_01 walks past a fixed point: the hand reaches it only mid-window
FAR = [0.8, 0.95, 0.1]  # [m] the fixed left-hand target
NEAR = ([200, 240], [0.85, 0.95, 0.6])  # a window and target the hand reaches on every frame
BLEND = 5  # the default blend_frames


def contact(frames, target, clips=None) -> str:
    only = f"clips = {json.dumps(clips)}\n" if clips else ""
    return (f'[[contacts]]\neffector = "lhand"\nstart = "lclavicle"\nframes = {list(frames)}\n'
            f"target = {list(target)}\n{only}")


def job(root: Path, body: str, clips: str = "clips", name: str = "job.toml") -> Path:
    p = root / name
    p.write_text(f'[input]\nclips = "{clips}"\n' + body)
    return p


def run(*args):
    return CliRunner().invoke(app, ["run", *map(str, args)])


def walk_dir(root: Path) -> Path:
    d = root / "clips"
    d.mkdir()
    for f in ("02.asf", "02_01.amc"):
        (d / f).symlink_to(cmu_path(f))
    return d


def smoothstep(x):
    return x * x * (3.0 - 2.0 * x)


def independent_errors(sk, src, written, frames, target) -> tuple[np.ndarray, np.ndarray]:
    """The frames a [lo, hi] window with the default ease covers, and the left hand's
    distance [m] from its blended goal there, from our own FK of both motions."""
    lo, hi = frames
    k = np.arange(1, BLEND + 1)  # distance from the window
    ramp = smoothstep((BLEND + 1 - k) / (BLEND + 1))
    f = np.concatenate([lo - k[::-1], np.arange(lo, hi + 1), hi + k])
    w = np.concatenate([ramp[::-1], np.ones(hi - lo + 1), ramp])
    hand = sk.bone("lhand")
    p_in = forward_kinematics(sk, src.root, src.angles).end[f, hand] * sk.metres_per_unit
    p_out = forward_kinematics(sk, written.root, written.angles).end[f, hand] * sk.metres_per_unit
    goal = p_in + w[:, None] * (np.asarray(target) - p_in)
    return f, np.linalg.norm(p_out - goal, axis=1)


@pytest.fixture(scope="module")
def far_run(tmp_path_factory):
    root = tmp_path_factory.mktemp("far")
    walk_dir(root)
    p = job(root, contact(WINDOW, FAR))
    res = run(p, "--out", root / "out", "--workers", 1)
    return p, root / "out", res


def test_a_target_partly_out_of_reach_needs_review_with_counts_an_independent_fk_confirms(far_run, sk02, walk):
    p, out, res = far_run
    assert res.exit_code == 0, res.output  # review is not a failure
    rep = json.loads((out / "02_01" / "report.json").read_text())
    s = rep["summary"]
    written = read_amc(out / "02_01" / "02_01.amc", sk02)
    frames, dist = independent_errors(sk02, walk, written, WINDOW, FAR)
    eps = 0.001  # the solver's default epsilon [m]
    status = np.array([r["status"] for r in rep["frames"]])
    (rec,) = s["contacts"]
    met = int((dist <= eps).sum())
    assert 0 < met < len(frames)  # partly out of reach: some frames met, some not
    assert rec == {"name": "lhand", "effector": "lhand", "frames": len(frames), "met": met,
                   "rolled_back": int((status[frames] == "rolled_back").sum()),
                   "worst_error_m": pytest.approx(dist.max(), abs=1e-9)}
    assert s["status"] == "review" and s["warnings"] == []
    assert s["reason"] == (f"contact lhand met on {met} of {len(frames)} frames "
                           f"({rec['rolled_back']} rolled back, worst {dist.max():.3g} m)")
    # Every clip-level key of before is still there.
    for key in ("frames", "stable", "rolled_back", "max_error_m", "mean_error_m", "min_clearance_m",
                "penetrating_frames", "limit_violations", "seconds"):
        assert key in s
    summary = json.loads((out / "summary.json").read_text())
    (clip,) = summary["clips"]
    assert (clip["status"], clip["warnings"], clip["reason"]) == ("review", [], s["reason"])
    assert summary["counts"]["review"] == 1 and summary["counts"]["ok"] == summary["counts"]["failed"] == 0
    assert "1 clip: 0 ok, 1 review, 0 failed" in res.output
    assert "02_01 review 343 frames" in res.output and s["reason"] in res.output
    # A review clip is a processed clip: plots drawn, and a rerun skips it as complete.
    assert (out / "02_01" / "plots" / "error.svg").is_file()
    again = run(p, "--out", out, "--workers", 1)
    assert again.exit_code == 0 and "(already done)" in again.output
    (clip,) = json.loads((out / "summary.json").read_text())["clips"]
    assert clip["resumed"] is True and clip["status"] == "review" and clip["reason"] == s["reason"]


def test_strict_exits_1_when_a_clip_needs_review(far_run):
    p, out, _ = far_run
    res = run(p, "--out", out, "--workers", 1, "--strict")
    assert res.exit_code == 1 and "0 ok, 1 review, 0 failed" in res.output


def test_a_reachable_target_is_ok_even_under_strict(tmp_path, sk02, walk):
    walk_dir(tmp_path)
    res = run(job(tmp_path, contact(*NEAR)), "--out", tmp_path / "out", "--workers", 1, "--strict")
    assert res.exit_code == 0, res.output
    s = json.loads((tmp_path / "out" / "02_01" / "report.json").read_text())["summary"]
    written = read_amc(tmp_path / "out" / "02_01" / "02_01.amc", sk02)
    frames, dist = independent_errors(sk02, walk, written, NEAR[0], NEAR[1])
    assert dist.max() <= 0.001
    assert s["status"] == "ok" and s["reason"] == "" and s["warnings"] == []
    assert s["contacts"] == [{"name": "lhand", "effector": "lhand", "frames": len(frames), "met": len(frames),
                              "rolled_back": 0, "worst_error_m": pytest.approx(dist.max(), abs=1e-9)}]
    assert "1 clip: 1 ok, 0 review, 0 failed" in res.output


def test_the_closing_line_and_summary_count_ok_review_failed(tmp_path):
    make_clips(tmp_path)  # 02_01, 02_03, 02_04 and a broken 02_09
    p = job(tmp_path, contact(WINDOW, FAR, clips=["02_01"]))  # the far target on 02_01 only
    res = run(p, "--out", tmp_path / "out", "--workers", 1)
    assert res.exit_code == 1, res.output  # a clip failed
    assert "4 clips: 2 ok, 1 review, 1 failed; outputs in" in res.output.splitlines()[-1]
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert {c["clip"]: c["status"] for c in summary["clips"]} == {
        "02_01": "review", "02_03": "ok", "02_04": "ok", "02_09": "failed"}
    assert {k: summary["counts"][k] for k in ("ok", "review", "failed")} == {"ok": 2, "review": 1, "failed": 1}
    assert all(c["warnings"] == [] for c in summary["clips"])
    # The index lists failed, then review, then ok clips, each with its reason.
    page = (tmp_path / "out" / "index.html").read_text()
    body = page.split("<tbody>")[1].split("</tbody>")[0]
    names = ["02_09", "02_01", "02_03", "02_04"]
    assert sorted(names, key=body.index) == names
    assert "contact lhand met on" in body and "expected a number" in body


def test_a_skeleton_of_another_subject_is_a_warning(tmp_path):
    d = tmp_path / "clips"
    d.mkdir()
    (d / "02_03.amc").symlink_to(cmu_path("02_03.amc"))
    (d / "performer.asf").symlink_to(cmu_path("02.asf"))  # the only .asf, but not named 02
    p = job(tmp_path, "")
    res = run(p, "--out", tmp_path / "out", "--workers", 1)
    assert res.exit_code == 0, res.output
    (clip,) = json.loads((tmp_path / "out" / "summary.json").read_text())["clips"]
    warning = "skeleton performer.asf paired as the only .asf in the folder, but 02_03.amc names subject 02"
    assert clip["status"] == "review" and clip["warnings"] == [warning] and clip["reason"] == warning
    s = json.loads((tmp_path / "out" / "02_03" / "report.json").read_text())["summary"]
    assert (s["status"], s["warnings"], s["reason"]) == ("review", [warning], warning)
    assert s["contacts"] == [] and s["rolled_back"] == 0  # nothing else is wrong with it
    assert run(p, "--out", tmp_path / "out", "--workers", 1, "--strict").exit_code == 1
    # Its subject's own skeleton beside it is paired without a warning.
    (d / "02.asf").symlink_to(cmu_path("02.asf"))
    res = run(p, "--out", tmp_path / "out", "--workers", 1, "--strict")
    assert res.exit_code == 0, res.output
    (clip,) = json.loads((tmp_path / "out" / "summary.json").read_text())["clips"]
    assert clip["status"] == "ok" and clip["warnings"] == [] and clip["resumed"] is False


def test_foot_plants_have_records_and_unpinned_plants_are_warnings(tmp_path):
    walk_dir(tmp_path)
    res = run(job(tmp_path, '[solver]\nmethod = "dls"\n[feet]\nenabled = true\n'), "--out", tmp_path / "out",
              "--workers", 1)
    assert res.exit_code == 0, res.output
    s = json.loads((tmp_path / "out" / "02_01" / "report.json").read_text())["summary"]
    plants = [c for c in s["contacts"] if c["name"].startswith("foot:")]
    assert len(plants) == len(s["contacts"]) >= 2  # a walk plants both feet
    assert {c["effector"][0] for c in plants} == {"l", "r"}  # left and right foot bones
    assert all(0 <= c["rolled_back"] <= c["frames"] and 0 <= c["met"] <= c["frames"] for c in plants)
    # the plants the solver held (all but those left alone) are the contacts, by name
    solved = [p["name"] for p in s["feet"]["plants"] if p["status"] != "left_alone"]
    assert sorted(c["name"] for c in plants) == sorted(solved)
    # A plant that [feet] restored or left alone is something a person should look at
    # (summary.feet.plants[i].status is pinned | restored | left_alone).
    feet = {"plants": [{"name": "foot:ltoes#0", "status": "pinned", "reason": ""},
                       {"name": "foot:rtoes#1", "status": "restored", "reason": "written skate > input"},
                       {"name": "foot:ltoes#2", "status": "left_alone", "reason": ""}]}
    warnings = verdicts.plant_warnings(feet)
    assert warnings == ["foot plant foot:rtoes#1 restored: written skate > input", "foot plant foot:ltoes#2 left alone"]
    v = verdicts.verdict({**s, "feet": feet}, warnings)
    assert v["status"] == "review" and v["reason"].endswith("; ".join(warnings))
    assert verdicts.plant_warnings({"plants": 3}) == []  # the older block without per-plant records


def test_a_reason_names_the_worst_contacts_first_and_counts_the_rest():
    recs = [{"name": f"foot:ltoes#{i}", "effector": "ltoes", "frames": 40, "met": 40 - i, "rolled_back": i,
             "worst_error_m": 0.01 * i} for i in range(6)]
    v = verdicts.verdict({"contacts": recs, "rolled_back": 15, "penetrating_frames": 2, "min_clearance_m": -0.004,
                          "limit_violations": 0})
    assert v["status"] == "review"
    assert v["reason"] == ("contact foot:ltoes#5 met on 35 of 40 frames (5 rolled back, worst 0.05 m); "
                           "contact foot:ltoes#4 met on 36 of 40 frames (4 rolled back, worst 0.04 m); "
                           "contact foot:ltoes#3 met on 37 of 40 frames (3 rolled back, worst 0.03 m); "
                           "2 more contacts missed or rolled back; 2 frames penetrate an obstacle (by up to 0.004 m)")
    clean = verdicts.verdict({"contacts": recs[:1], "rolled_back": 0, "penetrating_frames": 0, "limit_violations": 0})
    assert clean == {"status": "ok", "warnings": [], "reason": ""}
    # a non-finite value is never ok nor review (issue 20): the clip failed
    assert verdicts.verdict({"contacts": [], "rolled_back": 0}, finite=False)["status"] == "failed"
    many = [f"foot plant foot:ltoes#{i} left alone" for i in range(5)]
    v = verdicts.verdict({"contacts": [], "rolled_back": 0}, many)
    assert v["warnings"] == many and v["reason"] == "; ".join(many[:3] + ["2 more warnings"])


def test_progress_lines_show_review_clips_with_their_reason(capsys):
    from retarget.pipeline.progress import make_progress
    from retarget.pipeline.summary import ClipSummary

    rows = [ClipSummary("a", "a.amc", "s.asf", "h:1", "ok", frames=10, timings={"total": 0.5}),
            ClipSummary("b", "b.amc", "s.asf", "h:1", "review",
                        reason="contact lhand met on 3 of 9 frames (6 rolled back, worst 0.2 m)", frames=12,
                        timings={"total": 0.25}),
            ClipSummary("c", "c.amc", "s.asf", "h:1", "failed", reason="c.amc:3: bad [x]")]
    for tty in (False, True):
        with make_progress(3, tty=tty) as bar:
            for r in rows:
                bar.update(r)
        err = capsys.readouterr().err
        if tty:  # the bar, plus a line for each clip that is not ok
            assert bar.frames == 22
            assert "b review: contact lhand met on 3 of 9 frames" in err and "c failed: c.amc:3: bad [x]" in err
            assert "a ok" not in err
        else:
            assert "[1/3] a ok 10 frames 0.5 s\n" in err
            assert "[2/3] b review 12 frames 0.2 s: contact lhand met on 3 of 9 frames (6 rolled back, worst 0.2 m)" in err
            assert "[3/3] c failed: c.amc:3: bad [x]" in err


def test_a_step_beyond_the_continuity_bound_needs_review():
    base = {"contacts": [], "rolled_back": 0, "penetrating_frames": 0, "limit_violations": 0}
    assert verdicts.verdict({**base, "max_added_step_m": 0.0099, "max_added_step_frame": 10})["status"] == "ok"
    v = verdicts.verdict({**base, "max_added_step_m": 0.0269, "max_added_step_frame": 674})
    assert v == {"status": "review", "warnings": [], "reason": "the motion steps 0.0269 m beyond what its goals ask "
                                                               "from frame 674 to 675 (continuity: within 0.01 m)"}


def test_the_reported_worst_step_is_where_an_independent_fk_finds_it(tmp_path, sk02):
    """A hand window on the 02_05 punch with a ball that the input arm passes through: the
    arm leaves the ball as the contact starts and steps more than 1 cm beyond its goals;
    the report names the figure and the frame our own FK of the written file finds."""
    from tests.test_continuity import independent_excess, window

    d = tmp_path / "clips"
    d.mkdir()
    for f in ("02.asf", "02_05.amc"):
        (d / f).symlink_to(cmu_path(f))
    target = [1.0227, 1.1466, 0.196]
    body = (contact((680, 735), target) + '[[obstacles]]\nname = "ball"\n'
            'sphere = { center = [0.7623, 1.0516, 0.0976], radius = 0.03 }\nthreshold = 0.03\n')
    res = run(job(tmp_path, body), "--out", tmp_path / "out", "--workers", 1)
    assert res.exit_code == 0, res.output
    s = json.loads((tmp_path / "out" / "02_05" / "report.json").read_text())["summary"]
    src = read_amc(cmu_path("02_05.amc"), sk02)
    written = read_amc(tmp_path / "out" / "02_05" / "02_05.amc", sk02)
    ex = independent_excess(sk02, src, written, [window("lhand", "lclavicle", src.n_frames, 680, 735, target)])
    assert ex.max() > 0.01 and s["status"] == "review"
    assert s["max_added_step_m"] == pytest.approx(ex.max(), abs=1e-6)
    f = int(np.argmax(ex))
    assert s["max_added_step_frame"] == f and f"from frame {f} to {f + 1}" in s["reason"]
