"""Resume checks what is on disk (each output's size and sha256) and fingerprints only what
acts on a clip: contacts and target files that apply to it, render settings only when on."""

from __future__ import annotations

import json
import stat
from pathlib import Path

from retarget.pipeline import prepare, run_job
from retarget.pipeline.config import file_sha256
from retarget.pipeline.outputs import MARKER, MARKER_VERSION, applies, config_sha256
from retarget.pipeline.progress import NoProgress
from tests.test_faults_disk import RENDER, make_job

CSV_ROWS = "frame,x,y,z\n10,0.1,1.0,0.2\n11,0.1,1.0,0.2\n12,0.1,1.0,0.2\n"
CONTACT = ('[[contacts]]\neffector = "lhand"\nstart = "lclavicle"\ntarget_file = "lhand.csv"\n'
           'clips = ["02_01"]\n')


def run(job_file: Path, out: Path):
    return run_job(prepare(job_file), out, workers=1, progress=NoProgress)


def resumed(res) -> dict:
    return {c.clip: c.resumed for c in res.clips}


def test_marker_records_every_output_size_and_digest(tmp_path):
    out = tmp_path / "out"
    run(make_job(tmp_path, RENDER.format(video="false")), out)
    marker = json.loads((out / "02_03" / MARKER).read_text())
    assert marker["version"] == MARKER_VERSION == 3
    outputs = marker["outputs"]
    assert {"02_03.amc", "report.json", "pipeline.toml", "preview/contact_sheet.png",
            "preview/frame_00000.png"} <= set(outputs)
    for name, rec in outputs.items():
        f = out / "02_03" / name
        assert rec == {"size": f.stat().st_size, "sha256": file_sha256(f)}


def test_truncated_or_changed_output_is_redone(tmp_path):
    job = make_job(tmp_path, RENDER.format(video="false"))
    out = tmp_path / "out"
    run(job, out)
    amc = out / "02_03" / "02_03.amc"
    good = amc.read_bytes()
    amc.write_bytes(good[:1000])  # truncated: still there, not whole
    frame = out / "02_01" / "preview" / "frame_00060.png"
    png = bytearray(frame.read_bytes())
    png[-20] ^= 0xFF  # same size, one byte different
    frame.write_bytes(bytes(png))
    again = run(job, out)
    assert resumed(again) == {"02_01": False, "02_03": False}
    assert amc.read_bytes() == good
    assert resumed(run(job, out)) == {"02_01": True, "02_03": True}  # and then it is complete again


def test_a_target_file_redoes_only_the_clips_its_contact_applies_to(tmp_path):
    job = make_job(tmp_path, CONTACT)
    (tmp_path / "lhand.csv").write_text(CSV_ROWS)
    out = tmp_path / "out"
    run(job, out)
    (tmp_path / "lhand.csv").write_text(CSV_ROWS.replace("0.2\n", "0.25\n"))
    assert resumed(run(job, out)) == {"02_01": False, "02_03": True}
    # widening the contact's clips to 02_03 does not redo 02_01 (its contact is unchanged)
    job.write_text(job.read_text().replace('clips = ["02_01"]', 'clips = ["02_01", "02_03"]'))
    assert resumed(run(job, out)) == {"02_01": True, "02_03": False}
    # what was resumed is what a fresh run writes: each pipeline.toml holds only what acts on its clip
    fresh = tmp_path / "fresh"
    run(job, fresh)
    for c in ("02_01", "02_03"):
        assert (out / c / "pipeline.toml").read_bytes() == (fresh / c / "pipeline.toml").read_bytes()
        assert (out / c / f"{c}.amc").read_bytes() == (fresh / c / f"{c}.amc").read_bytes()
    assert "[[contacts]]" in (out / "02_03" / "pipeline.toml").read_text()


def test_render_settings_count_only_when_rendering(tmp_path):
    job = make_job(tmp_path, "[render]\nenabled = false\nevery = 10\n")
    out = tmp_path / "out"
    run(job, out)
    job.write_text(job.read_text().replace("every = 10", "every = 3"))
    assert resumed(run(job, out)) == {"02_01": True, "02_03": True}
    assert "every" not in (out / "02_01" / "pipeline.toml").read_text()  # off: [render] enabled = false alone
    job.write_text(job.read_text().replace("enabled = false", "enabled = true\nsize = [64, 48]")
                   .replace("every = 3", "every = 100"))
    assert resumed(run(job, out)) == {"02_01": False, "02_03": False}
    job.write_text(job.read_text().replace("every = 100", "every = 90"))
    assert resumed(run(job, out)) == {"02_01": False, "02_03": False}


def test_applies_and_config_digest_per_clip(tmp_path):
    assert applies({"clips": ["02_*"]}, "02_01") and not applies({"clips": ["02_*"]}, "90_02")
    assert applies({}, "90_02") and applies({"clips": ["90_02"]}, None)
    job = make_job(tmp_path, CONTACT)
    (tmp_path / "lhand.csv").write_text(CSV_ROWS)
    cfg = prepare(job).config
    a = {c: config_sha256(cfg, "x.amc", "x.asf", c) for c in ("02_01", "02_03")}
    assert a["02_01"] != a["02_03"]
    (tmp_path / "lhand.csv").write_text(CSV_ROWS + "13,0.1,1.0,0.2\n")
    cfg = prepare(job).config
    assert config_sha256(cfg, "x.amc", "x.asf", "02_03") == a["02_03"]
    assert config_sha256(cfg, "x.amc", "x.asf", "02_01") != a["02_01"]


def test_every_output_follows_the_umask(tmp_path):
    out = tmp_path / "out"
    run(make_job(tmp_path, RENDER.format(video="true")), out)
    modes = {str(p.relative_to(out)): stat.S_IMODE(p.stat().st_mode) for p in out.rglob("*") if p.is_file()}
    assert "02_03/preview/preview.mp4" in modes
    assert set(modes.values()) == {modes["summary.json"]}, modes


def test_an_obstacle_limited_to_a_clip_counts_for_that_clip_only(tmp_path):
    sphere = '[[obstacles]]\nsphere = {{ center = [0.0, 5.0, 0.0], radius = {r} }}\nclips = ["02_01"]\n'
    job = make_job(tmp_path, sphere.format(r=0.1))
    before = {c: config_sha256(prepare(job).config, "x.amc", "x.asf", c) for c in ("02_01", "02_03")}
    job.write_text(job.read_text().replace("radius = 0.1", "radius = 0.2"))
    after = {c: config_sha256(prepare(job).config, "x.amc", "x.asf", c) for c in ("02_01", "02_03")}
    assert after["02_03"] == before["02_03"] and after["02_01"] != before["02_01"]
