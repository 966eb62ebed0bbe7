"""Clip and bone names that are HTML reach index.html as text: a real run on a CMU clip
copied under a hostile name, checked in the page source and in headless Chromium."""

from __future__ import annotations

import html
import json
import time
from pathlib import Path

import pytest
from typer.testing import CliRunner

from retarget.cli.app import app
from tests.conftest import cmu_path
from tests.test_report_html import chromium_driver

# Each would change the page's title if the browser ran it as markup.
SUBJECT = "<img src=x onerror=\"document.title='pwned'\">"
CLIP = f"{SUBJECT}_01.amc"
BONE = "<svg/onload=document.title='bone'>"  # no spaces: an ASF bone name is one token
OUT = "<img src=y onerror=document.title='out'>"  # the output folder's name is the page's title


def hostile_run(root: Path) -> Path:
    """02.asf / 02_01.amc copied as SUBJECT.asf / CLIP with lhand renamed BONE, run with a
    contact on that bone the hand cannot reach (so the reason, with the bone's name, is in
    the page), into a folder named OUT; returns that folder."""
    clips = root / "clips"
    clips.mkdir()
    (clips / f"{SUBJECT}.asf").write_text(cmu_path("02.asf").read_text().replace("lhand", BONE))
    (clips / CLIP).write_text(cmu_path("02_01.amc").read_text().replace("lhand", BONE))
    job = root / "job.toml"
    job.write_text(f'[input]\nclips = "clips"\n[[contacts]]\neffector = {json.dumps(BONE)}\nstart = "lclavicle"\n'
                   "frames = [100, 110]\ntarget = [0.0, 3.0, 0.0]\n")
    out = root / OUT
    res = CliRunner().invoke(app, ["run", str(job), "--out", str(out), "--workers", "1"])
    assert res.exit_code == 0, res.output
    (clip,) = json.loads((out / "summary.json").read_text())["clips"]
    assert clip["status"] == "review" and BONE in clip["reason"], clip  # the name reached the summary as is
    return out


def test_hostile_names_are_escaped_in_the_page_source(tmp_path):
    page = (hostile_run(tmp_path) / "index.html").read_text()
    for name in (CLIP, BONE, OUT):
        assert html.escape(name) in page  # shown, as text
    assert "<img src=x" not in page and "<svg/onload" not in page and "onerror=\"" not in page
    assert "<script" not in page


@pytest.mark.browser
def test_no_script_runs_in_headless_chromium(tmp_path):
    out = hostile_run(tmp_path)
    with chromium_driver(tmp_path) as driver:
        driver.get((out / "index.html").resolve().as_uri())
        time.sleep(0.5)  # an <img src=x> would fail to load and fire its onerror by now
        assert driver.title == f"retarget run: {OUT}"  # the folder's name as text, no script set it
        assert driver.execute_script(
            "return document.querySelectorAll('script, [onerror], [onload], img[src=\"x\"]').length;") == 0
        text = driver.find_element("tag name", "body").text
        assert f"input file: {CLIP}" in text  # the clip's real name, as text
        assert f"contact {BONE} met on 0 of" in text
        images = driver.execute_script(
            "return Array.from(document.images).map(i => [i.getAttribute('src'), i.complete, i.naturalWidth]);")
        assert all(done and width > 0 for _, done, width in images), images  # every image loads
        assert [e for e in driver.get_log("browser") if e["level"] in ("SEVERE", "ERROR")] == []
