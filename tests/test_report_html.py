"""OUT/index.html from summary.json and report.json files written here; checked in Chromium too."""

from __future__ import annotations

import json
import os
import re
import shutil
from pathlib import Path

import numpy as np
import pytest

from retarget.errors import ParseError
from retarget.report_html import write_index
from retarget.render.output import VideoWriter, contact_sheet, write_png

EVIL = '<script>alert("x")</script> & more'


def _frames(n, rolled=(), clearance=True):
    return [{"frame": i, "status": "rolled_back" if i in rolled else ("ok" if i % 3 else "free"),
             "error_m": 0.0005 + 0.01 * (i in rolled), "iterations": 3,
             "min_clearance_m": (0.2 - 0.01 * i) if clearance else None,
             "reason": "error 0.02 m > epsilon 0.001 m" if i in rolled else ""} for i in range(n)]


def make_run(out: Path) -> Path:
    """A finished run's output folder: two clips done (one with previews), one failed."""
    rng = np.random.default_rng(3)
    clips = []
    for name, with_preview, skate in (("02_01", True, True), ("02_03", False, False)):
        d = out / name
        (d / "preview").mkdir(parents=True)
        summary = {"frames": 20, "stable": 18, "rolled_back": 2, "max_error_m": 0.0105, "mean_error_m": 0.002,
                   "min_clearance_m": 0.01 if with_preview else None, "penetrating_frames": 0,
                   "limit_violations": 0, "seconds": 1.5}
        if skate:
            summary["feet"] = {"plants": 3, "skate_before": {"total_m": 0.12}, "skate_after": {"total_m": 0.01}}
        report = {"clip": name, "frames": _frames(20, rolled=(5, 6), clearance=with_preview), "fps": 120.0,
                  "summary": summary}
        (d / "report.json").write_text(json.dumps(report))
        if with_preview:
            thumb = (rng.uniform(0, 255, (24, 32, 3))).astype(np.uint8)
            write_png(d / "preview" / "contact_sheet.png", contact_sheet([thumb] * 3))
            with VideoWriter(d / "preview" / "preview.mp4", fps=12) as v:
                for k in range(6):
                    v.append(np.full((48, 64, 3), 40 * k, np.uint8))
        clips.append({"clip": name, "status": "ok", "reason": "", "frames": 20, "stable": 18,
                      "rolled_back": 2, "seconds": 1.5})
    clips.append({"clip": "02_09", "status": "failed", "reason": EVIL, "frames": 0, "stable": 0,
                  "rolled_back": 0, "seconds": 0.1})
    (out / "summary.json").write_text(json.dumps({"clips": clips, "ok": 2, "failed": 1}))
    return out


def test_index_lists_every_clip_and_escapes_text(tmp_path):
    page = write_index(make_run(tmp_path)).read_text()
    body = page.split("<tbody>")[1].split("</tbody>")[0]
    assert body.count("<tr") == 3
    assert "<script>" not in page and "&lt;script&gt;" in page
    assert 'src="02_01/preview/contact_sheet.png"' in page and 'src="02_01/preview/preview.mp4"' in page
    assert 'src="02_03/preview/contact_sheet.png"' not in page
    assert "foot skate before [m]" in page and ">0.12<" in page and ">10.5<" in page  # max error in mm
    assert not re.search(r"(src|href)=\"(https?:)?//", page)  # nothing from the network


def test_plots_are_pngs_and_clearance_only_with_obstacles(tmp_path):
    import imageio.v3 as iio

    out = make_run(tmp_path)
    write_index(out)
    err = iio.imread(out / "02_01" / "plots" / "error.png")
    assert err.ndim == 3 and err.shape[0] > 100 and err.std() > 5
    assert (out / "02_01" / "plots" / "clearance.png").is_file()
    assert (out / "02_03" / "plots" / "error.png").is_file()
    assert not (out / "02_03" / "plots" / "clearance.png").exists()
    assert "no obstacles: no clearance plot" in (out / "index.html").read_text()


def test_a_reused_plot_figure_draws_what_a_new_one_does():
    # The figures are kept from plot to plot: nothing of one plot (rolled-back bands,
    # legend, limits) may show in the next.
    from retarget import report_html

    frame = np.arange(120)
    quiet = (frame, np.linspace(0.0, 0.3, 120), np.zeros(120, bool))
    busy = (frame, np.sin(frame / 9.0) * 40.0 + 5.0, (frame > 30) & (frame < 70))
    args = ("clearance [m]", "min clearance", True)
    report_html._figures.clear()
    fresh = report_html._plot_png(*quiet, *args)
    report_html._figures.clear()
    fresh_busy = report_html._plot_png(*busy, *args)
    assert report_html._plot_png(*quiet, *args) == fresh
    assert report_html._plot_png(*busy, *args) == fresh_busy != fresh


def test_bad_summary_names_the_file(tmp_path):
    (tmp_path / "summary.json").write_text('{"clips": [')
    with pytest.raises(ParseError, match=r"summary.json:1: invalid JSON"):
        write_index(tmp_path)
    (tmp_path / "summary.json").write_text('{"nope": 1}')
    with pytest.raises(ParseError, match='"clips" list'):
        write_index(tmp_path)


def _chromium():
    for exe in ("chromium", "chromium-browser", "google-chrome"):
        path = shutil.which(exe)
        if path:
            return path, shutil.which("chromedriver")
    return None, shutil.which("chromedriver")


@pytest.mark.browser
def test_page_in_headless_chromium(tmp_path):
    browser, driver_path = _chromium()
    try:
        from selenium import webdriver
        from selenium.webdriver.chrome.service import Service
    except ImportError:
        browser = None
    if browser is None or driver_path is None:
        msg = "needs Debian chromium + chromium-driver and selenium (apt-get install -y chromium chromium-driver)"
        if os.environ.get("CI", "").lower() in ("1", "true", "yes"):
            pytest.fail(f"CI is set but the browser test cannot run: {msg}")
        pytest.skip(msg)
    page = write_index(make_run(tmp_path / "out"))
    opts = webdriver.ChromeOptions()
    opts.binary_location = browser
    for flag in ("--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                 "--disable-background-networking", "--disable-component-update", "--disable-sync",
                 "--disable-dev-shm-usage", f"--user-data-dir={tmp_path / 'profile'}"):
        opts.add_argument(flag)
    opts.set_capability("goog:loggingPrefs", {"browser": "ALL"})
    driver = webdriver.Chrome(service=Service(driver_path), options=opts)
    try:
        driver.set_page_load_timeout(30)
        driver.get(page.resolve().as_uri())
        rows = driver.find_elements("css selector", "table#clips tbody tr")
        assert len(rows) == 3
        images = driver.execute_script(
            "return Array.from(document.images).map(i => [i.getAttribute('src'), i.complete, i.naturalWidth]);")
        assert len(images) == 1 + 2 + 1  # one contact sheet, two plots for 02_01, one plot for 02_03
        assert all(done and width > 0 for _, done, width in images), images
        driver.set_script_timeout(20)
        video = driver.execute_async_script(
            "const done = arguments[arguments.length - 1]; const v = document.querySelector('video');"
            "if (v.readyState >= 1) { done([v.readyState, v.duration]); return; }"
            "v.addEventListener('loadedmetadata', () => done([v.readyState, v.duration]));"
            "v.addEventListener('error', () => done(['error', v.error && v.error.code]));"
            "v.load();")
        assert video[0] != "error" and video[1] > 0.3, video  # 6 frames at 12 fps
        errors = [e for e in driver.get_log("browser") if e["level"] in ("SEVERE", "ERROR")]
        assert errors == []
        assert driver.title.startswith("retarget run")
    finally:
        driver.quit()
