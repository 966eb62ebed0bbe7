"""Compute once: one FK of a clip's input for every stage, each target file parsed once per
process, the job's obstacles built once, and plot arrays taken from the stages."""

from __future__ import annotations

import numpy as np
import pytest

from retarget import contacts as contacts_mod
from retarget import feet as feet_mod
from retarget import report_html
from retarget.ik import continuity
from retarget.pipeline import check, load, prepare, solve, targets, write
from retarget.pipeline import stages
from tests.conftest import cmu_path

FEET_JOB = """
[input]
clips = "clips"
[solver]
epsilon = 0.0003
[feet]
enabled = true
"""


def _clips(d, names):
    (d / "clips").mkdir()
    for f in names:
        (d / "clips" / f).symlink_to(cmu_path(f))


@pytest.fixture(scope="module")
def feet_job(tmp_path_factory):
    d = tmp_path_factory.mktemp("once")
    _clips(d, ("02.asf", "02_03.amc"))
    (d / "feet.toml").write_text(FEET_JOB)
    return prepare(d / "feet.toml")


def test_the_input_is_posed_once_for_feet_solve_and_check(feet_job, monkeypatch):
    cfg, task = feet_job.config, feet_job.tasks[0]
    loaded = load(task, cfg)
    posed = []  # every FK of the input motion itself, by any stage
    ends, points = continuity.bone_ends_m, feet_mod._fk_points

    def count_ends(sk, motion):
        posed.append(("bone_ends_m", motion is loaded.motion))
        return ends(sk, motion)

    def count_points(sk, motion, *a):
        posed.append(("feet", motion is loaded.motion))
        return points(sk, motion, *a)

    monkeypatch.setattr(continuity, "bone_ends_m", count_ends)
    monkeypatch.setattr(feet_mod, "_fk_points", count_points)
    tg = targets(loaded, cfg)
    assert tg.feet.contacts and tg.bone_ends.shape == (loaded.motion.n_frames, loaded.skeleton.n_bones, 3)
    result = check(solve(tg, cfg), cfg)
    assert result.feet["plants"]
    of_input = [what for what, is_input in posed if is_input]
    assert of_input == ["bone_ends_m"], posed
    # the bone ends handed along are the FK of the input, value for value
    assert np.array_equal(tg.bone_ends, ends(loaded.skeleton, loaded.motion))
    assert not tg.bone_ends.flags.writeable


def test_the_handed_bone_ends_give_the_same_feet_as_fk(feet_job):
    cfg, task = feet_job.config, feet_job.tasks[0]
    loaded = load(task, cfg)
    a = feet_mod.detect(loaded.skeleton, loaded.motion, cfg.feet)
    b = feet_mod.detect(loaded.skeleton, loaded.motion, cfg.feet,
                        continuity.bone_ends_m(loaded.skeleton, loaded.motion))
    assert [p.name for p in a.contacts] == [p.name for p in b.contacts] and a.contacts
    for x, y in zip(a.contacts, b.contacts):
        assert np.array_equal(x.frames, y.frames) and np.array_equal(x.target, y.target)


def test_a_target_file_is_parsed_once_per_process(tmp_path, monkeypatch):
    _clips(tmp_path, ("02.asf", "02_01.amc", "02_03.amc"))
    csv = tmp_path / "hand.csv"
    csv.write_text("frame,x,y,z\n" + "".join(f"{f},0.3,1.0,0.2\n" for f in range(20, 40)))
    (tmp_path / "job.toml").write_text('[input]\nclips = "clips"\n[[contacts]]\neffector = "lhand"\n'
                                       'start = "lclavicle"\ntarget_file = "hand.csv"\n')
    contacts_mod._target_files.clear()
    parsed = []
    parse = contacts_mod._parse_target_file
    monkeypatch.setattr(contacts_mod, "_parse_target_file", lambda p, k: parsed.append(p) or parse(p, k))
    job = prepare(tmp_path / "job.toml")  # validation: without a skeleton, then per skeleton
    for task in job.tasks:  # every clip's contacts
        tg = targets(load(task, job.config), job.config)
        assert np.allclose(tg.contacts[0].target[tg.contacts[0].frames == 30], [0.3, 1.0, 0.2])
    assert len(job.tasks) == 2 and len(parsed) == 1
    # an edited file is read again, and its bad row still names file and line
    csv.write_text("frame,x,y,z\n20,0.3,oops,0.2\n")
    with pytest.raises(Exception, match=r"hand.csv:2: "):
        prepare(tmp_path / "job.toml")
    assert len(parsed) == 2


def test_obstacles_are_built_once_per_job(tmp_path, monkeypatch):
    _clips(tmp_path, ("02.asf", "02_03.amc"))
    (tmp_path / "job.toml").write_text('[input]\nclips = "clips"\n[[obstacles]]\n'
                                       'sphere = { center = [0.0, 1.0, 0.0], radius = 0.1 }\n')
    built = []
    import retarget.obstacles as obstacles_mod

    make = obstacles_mod.obstacle_from_config
    monkeypatch.setattr(obstacles_mod, "obstacle_from_config", lambda *a: built.append(a) or make(*a))
    job = prepare(tmp_path / "job.toml")
    first = stages.obstacles(job.config)
    tg = targets(load(job.tasks[0], job.config), job.config)
    assert len(built) == 1 and tg.obstacles[0] is first[0]


def test_plot_series_are_the_reports_arrays(feet_job, tmp_path):
    cfg, task = feet_job.config, feet_job.tasks[0]
    result = check(solve(targets(load(task, cfg), cfg), cfg), cfg)
    write(result, cfg, tmp_path)
    back = report_html.frame_series(report_html.read_json(tmp_path / "report.json"))
    mine = stages.plot_series(result)
    assert mine.keys() == back.keys()
    for k in back:
        assert np.array_equal(mine[k], back[k], equal_nan=k != "rolled_back" and k != "frame"), k


def test_report_rows_are_encoded_as_json_dumps_encodes_each_row(feet_job):
    import json

    from retarget.pipeline.outputs import _jsonable, report_bytes

    cfg, task = feet_job.config, feet_job.tasks[0]
    rep = stages.report(check(solve(targets(load(task, cfg), cfg), cfg), cfg), 0.5)
    # plus the values a report may hold: no obstacle near (inf), quotes, non-ASCII, a % sign
    rep["frames"][0].update(min_clearance_m=float("inf"), reason='a "b" \\ é 5%s', error_m=float("nan"))
    want = json.dumps(_jsonable({k: v for k, v in rep.items() if k != "frames"}), indent=1, allow_nan=False)
    rows = ",\n  ".join(json.dumps(_jsonable(f), allow_nan=False) for f in rep["frames"])
    assert report_bytes(rep) == (want[:-2] + ',\n "frames": [\n  ' + rows + "\n ]\n}\n").encode()
    assert json.loads(report_bytes(rep))["frames"][0]["min_clearance_m"] is None
    rep["frames"][1]["iterations"] = 2.5  # a column of mixed kinds: encoded row by row, the same text
    assert json.loads(report_bytes(rep))["frames"][1]["iterations"] == 2.5


def test_a_check_with_nothing_rolled_back_measures_its_pose_once(monkeypatch):
    import importlib
    from pathlib import Path

    from retarget import stability

    metrics = importlib.import_module("retarget.ik.metrics")

    root = Path(__file__).resolve().parents[1]
    job = prepare(root / "pipelines" / "reach_avoid.toml")  # 90_02: the arm kept clear of a ball and a table
    cfg = job.config
    tg = targets(load(job.tasks[0], cfg), cfg)
    solved = solve(tg, cfg)
    calls = []
    clearance = metrics.active_clearance
    monkeypatch.setattr(metrics, "active_clearance", lambda *a: calls.append(1) or clearance(*a))

    def run():
        calls.clear()
        return stability.check(tg.loaded.skeleton, tg.loaded.motion, solved.solution, list(tg.all_contacts),
                               cfg.solver, cfg.stability, obstacles=tg.obstacles)

    once = run()
    assert not (once.status == "rolled_back").any() and np.isfinite(once.min_clearance_m).any()
    assert len(calls) == 1  # the candidate is the final motion: its clearance is measured once
    monkeypatch.setattr(stability, "_same_pose", lambda a, b: False)
    twice = run()
    assert len(calls) == 2
    assert np.array_equal(once.min_clearance_m, twice.min_clearance_m)
    assert np.array_equal(once.error_m, twice.error_m)
