"""ClipSummary: what a clip reports to the run, and the JSON it is written as (summary.json,
the completion marker)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from retarget.errors import ParseError
from retarget.pipeline import prepare, run_job
from retarget.pipeline.outputs import MARKER
from retarget.pipeline.progress import NoProgress
from retarget.pipeline.stages import ClipTask
from retarget.pipeline.summary import ClipFigures, ClipSummary, one_line, run_summary
from tests.conftest import cmu_path

TASK = ClipTask(name="02_01", amc="/c/02_01.amc", asf="/c/02.asf", warnings=("w1",))
REPORT_SUMMARY = {"frames": 343, "stable": 330, "rolled_back": 13, "max_error_m": 0.111, "mean_error_m": 0.01,
                  "min_clearance_m": None, "penetrating_frames": 0, "limit_violations": 2, "status": "review",
                  "warnings": ["w1"], "reason": "contact lhand met on 38 of 51 frames", "contacts": []}


def test_a_processed_clip_s_json_has_the_documented_keys_in_order():
    s = ClipSummary.processed(TASK, "/c/02.asf", "h:1", REPORT_SUMMARY, {"load": 0.12345678, "total": 1.0000004})
    assert s.figures == ClipFigures(330, 13, 0.111, None, 0, 2)
    assert list(s.to_json()) == ["clip", "amc", "skeleton", "worker", "status", "warnings", "reason", "frames",
                                 "stable", "rolled_back", "max_error_m", "min_clearance_m", "penetrating_frames",
                                 "limit_violations", "timings", "resumed"]
    assert s.to_json()["timings"] == {"load": 0.123457, "total": 1.0}  # to the microsecond
    assert s.to_json()["warnings"] == ["w1"] and s.seconds == 1.0 and s.was_processed
    # the marker leaves out what describes a run, not the outputs
    assert list(s.marker_json()) == list(s.to_json())[:-1]
    again = s.again(resumed=True, worker_deaths=1).to_json()
    assert again["resumed"] is True and list(again)[-2:] == ["resumed", "worker_deaths"]


def test_a_failed_clip_s_json_has_resumed_before_timings_and_no_figures():
    s = ClipSummary.failed(TASK, "02_01.amc:3: bad", {"total": 0.5}, "h:1")
    assert s.to_json() == {"clip": "02_01", "amc": "/c/02_01.amc", "skeleton": "/c/02.asf", "worker": "h:1",
                           "status": "failed", "warnings": ["w1"], "reason": "02_01.amc:3: bad", "frames": 0,
                           "resumed": False, "timings": {"total": 0.5}}
    assert list(s.to_json())[-2:] == ["resumed", "timings"] and not s.was_processed


@pytest.mark.parametrize("s", [
    ClipSummary.processed(TASK, "/c/02.asf", "h:1", REPORT_SUMMARY, {"total": 2.0}),
    ClipSummary.processed(TASK, "/c/02.asf", "h:1", {**REPORT_SUMMARY, "min_clearance_m": -0.004}, {}),
    ClipSummary.failed(TASK, "why", {}, "").again(worker_deaths=1),
])
def test_from_json_reads_back_what_to_json_wrote(s):
    text = json.dumps(s.to_json())
    back = ClipSummary.from_json(json.loads(text))
    assert back == s and json.dumps(back.to_json()) == text


@pytest.mark.parametrize("edit, words", [
    (lambda d: d.pop("status"), "'status' missing"),
    (lambda d: d.update(frames="343"), "'frames': unexpected str"),
    (lambda d: d.update(stable=True), "'stable': unexpected bool"),
    (lambda d: d.update(warnings=[1]), "'warnings'"),
    (lambda d: d.update(timings={"total": "1"}), "'timings'"),
])
def test_from_json_names_what_is_wrong(edit, words):
    d = ClipSummary.processed(TASK, "/c/02.asf", "h:1", REPORT_SUMMARY, {"total": 2.0}).to_json()
    edit(d)
    with pytest.raises(ValueError, match=words):
        ClipSummary.from_json(d)
    with pytest.raises(ValueError, match="expected an object, got list"):
        ClipSummary.from_json([d])


def test_run_summary_counts_the_records():
    ok = ClipSummary.processed(TASK, "/c/02.asf", "h:1", {**REPORT_SUMMARY, "status": "ok"}, {})
    resumed = ok.again(clip="02_03", frames=173, resumed=True)
    failed = ClipSummary.failed(ClipTask("02_09", "/c/02_09.amc", "/c/02.asf"), "bad", {}, "h:1")
    d = run_summary("/j.toml", [ok, resumed, failed], 1.23456789, workers=2)
    assert d["counts"] == {"clips": 3, "ok": 2, "review": 0, "failed": 1, "resumed": 1, "frames": 343 + 173}
    assert d["clips"][2] == failed.to_json() and d["seconds"] == 1.234568
    assert (d["pipeline"], d["workers"], d["scheduler"]) == ("/j.toml", 2, None)


def test_one_line_reasons():
    assert one_line(ParseError("/x/02_09.amc", 201, "expected a number")) == "02_09.amc:201: expected a number"
    assert one_line(OSError(28, "No space left\non device", "/out/r.json")) == "/out/r.json: No space left on device"
    assert one_line(ValueError("bad\n  value")) == "ValueError: bad value" and one_line(KeyError()) == "KeyError"


def _job(tmp_path: Path) -> Path:
    clips = tmp_path / "clips"
    clips.mkdir()
    for f in ("02.asf", "02_03.amc"):
        (clips / f).symlink_to(cmu_path(f))
    job = tmp_path / "job.toml"
    job.write_text('[input]\nclips = "clips"\n')
    return job


def test_a_resumed_clip_is_listed_as_the_run_that_made_it(tmp_path):
    job = prepare(_job(tmp_path))
    first = run_job(job, tmp_path / "out", workers=1, progress=NoProgress)
    before = json.loads((tmp_path / "out" / "summary.json").read_text())["clips"]
    again = run_job(job, tmp_path / "out", workers=1, progress=NoProgress)
    after = json.loads((tmp_path / "out" / "summary.json").read_text())["clips"]
    assert [c.resumed for c in again.clips] == [True]
    assert after == [{**before[0], "resumed": True}]  # the same record, key for key
    assert again.clips[0] == first.clips[0].again(resumed=True)


def test_a_marker_whose_summary_does_not_read_back_redoes_the_clip(tmp_path):
    job = prepare(_job(tmp_path))
    run_job(job, tmp_path / "out", workers=1, progress=NoProgress)
    marker = tmp_path / "out" / "02_03" / MARKER
    data = json.loads(marker.read_text())
    data["summary"] = ["not", "a", "summary"]  # an edited marker: the job neither crashes nor trusts it
    marker.write_text(json.dumps(data))
    again = run_job(job, tmp_path / "out", workers=1, progress=NoProgress)
    assert [(c.status, c.resumed) for c in again.clips] == [("ok", False)]
    assert json.loads(marker.read_text())["summary"]["clip"] == "02_03"  # written again
