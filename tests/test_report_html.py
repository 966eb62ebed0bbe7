"""OUT/index.html from summary.json and report.json files written here; checked in Chromium too."""

from __future__ import annotations

import contextlib
import html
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
            summary["feet"] = {"ground_m": 0.0, "points": ["ankle", "toe"], "skate_before_mps": 0.12,
                               "skate_after_mps": 0.0021, "travel_before_m": 0.3, "travel_after_m": 0.005,
                               "worst_travel_after_m": 0.002, "plants": []}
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


REVIEW_REASON = "contact lhand met on 30 of 71 frames (41 rolled back, worst 0.446 m); " + EVIL


def make_mixed_run(out: Path) -> Path:
    """:func:`make_run` plus 02_05, a clip that needs review (between the others by name)."""
    make_run(out)
    d = out / "02_05"
    d.mkdir()
    summary = {"status": "review", "warnings": [EVIL], "reason": REVIEW_REASON, "frames": 20, "stable": 16,
               "rolled_back": 4, "max_error_m": 0.446, "mean_error_m": 0.1, "min_clearance_m": None,
               "penetrating_frames": 0, "limit_violations": 0, "seconds": 1.0}
    (d / "report.json").write_text(json.dumps({"clip": "02_05", "frames": _frames(20, rolled=(1, 2, 3, 4),
                                                                                  clearance=False),
                                               "fps": 120.0, "summary": summary}))
    data = json.loads((out / "summary.json").read_text())
    data["clips"].insert(2, {"clip": "02_05", "status": "review", "warnings": [EVIL], "reason": REVIEW_REASON,
                             "frames": 20, "stable": 16, "rolled_back": 4, "seconds": 1.0})
    (out / "summary.json").write_text(json.dumps(data))
    return out


def row_names(page: str) -> list[str]:
    body = page.split("<tbody>")[1].split("</tbody>")[0]
    return re.findall(r'<a href="#clip-[^"]*">([^<]*)</a>', body)


def test_index_lists_failed_then_review_then_ok_with_reasons(tmp_path):
    page = write_index(make_mixed_run(tmp_path)).read_text()
    assert row_names(page) == ["02_09", "02_05", "02_01", "02_03"]  # in name order within a status
    body = page.split("<tbody>")[1].split("</tbody>")[0]
    review = next(r for r in body.split("</tr>") if "02_05" in r)
    assert '<tr class="review">' in review and '<td class="text status-review">review</td>' in review
    assert html.escape(REVIEW_REASON) in review  # the reason is in the table, escaped
    assert "<script>" not in page and page.count("&lt;script&gt;") >= 3
    assert "4 clips: 2 ok, 1 review, 1 failed." in page
    # The clips' sections follow the same order, and a review clip says why in its section too.
    assert [page.index(f'id="clip-{n}"') for n in ("02_09", "02_05", "02_01", "02_03")] == sorted(
        page.index(f'id="clip-{n}"') for n in ("02_09", "02_05", "02_01", "02_03"))
    assert f'<p class="status-review">review: {html.escape(REVIEW_REASON)}</p>' in page


def test_index_lists_every_clip_and_escapes_text(tmp_path):
    page = write_index(make_run(tmp_path)).read_text()
    body = page.split("<tbody>")[1].split("</tbody>")[0]
    assert body.count("<tr") == 3
    assert "<script>" not in page and "&lt;script&gt;" in page
    assert 'src="02_01/preview/contact_sheet.png"' in page and 'src="02_01/preview/preview.mp4"' in page
    assert 'src="02_03/preview/contact_sheet.png"' not in page
    # max error and foot skate in mm, mm/s
    assert "foot skate before [mm/s]" in page and ">120<" in page and ">2.1<" in page and ">10.5<" in page
    assert not re.search(r"(src|href)=\"(https?:)?//", page)  # nothing from the network


SVG = "{http://www.w3.org/2000/svg}"


def svg_tree(path: Path):
    """A plot file parsed as XML (a malformed one fails here)."""
    import xml.etree.ElementTree as ET

    return ET.parse(path).getroot()


def path_points(root) -> list[np.ndarray]:
    """The data line's pieces (between NaN gaps) as (N, 2) pixel arrays."""
    (line,) = [e for e in root.iter(SVG + "path") if e.get("stroke") == "#2b6cb0"]
    pieces = []
    for piece in line.get("d").split("M")[1:]:
        pts = piece.replace("L", " ").split()
        pieces.append(np.array([[float(v) for v in q.split(",")] for q in pts if "," in q]))
    return pieces


def tick_labels(root, anchor: str) -> list[tuple[float, float, str]]:
    """(x, y, text) of the numeric labels anchored at ``anchor``: ``end`` for the y axis's
    ticks, ``middle`` for the frame axis's (and other centred numbers)."""
    def numeric(s):
        try:
            float(s)
        except (TypeError, ValueError):
            return False
        return True

    return [(float(e.get("x")), float(e.get("y")), e.text) for e in root.iter(SVG + "text")
            if e.get("text-anchor") == anchor and numeric(e.text)]


def test_plots_are_svgs_and_clearance_only_with_obstacles(tmp_path):
    out = make_run(tmp_path)
    (out / "02_01" / "plots").mkdir()
    (out / "02_01" / "plots" / "error.png").write_bytes(b"an older version's plot")
    write_index(out)
    err = svg_tree(out / "02_01" / "plots" / "error.svg")
    assert err.tag == SVG + "svg" and err.get("width") == "600" and err.get("height") == "240"
    assert err.find(SVG + "title").text.startswith("max contact error per frame")
    (line,) = path_points(err)
    assert len(line) == 20  # one point a frame
    assert (out / "02_01" / "plots" / "clearance.svg").is_file()
    assert (out / "02_03" / "plots" / "error.svg").is_file()
    assert not (out / "02_03" / "plots" / "clearance.svg").exists()
    assert not (out / "02_01" / "plots" / "error.png").exists()  # the old PNG is gone
    page = (out / "index.html").read_text()
    assert "no obstacles: no clearance plot" in page and 'src="02_01/plots/error.svg"' in page


def test_a_line_plot_reads_back_through_its_own_ticks():
    # Map each point's pixel back to data with the plot's own tick labels (two labelled
    # ticks per axis fix the linear map): it must give the frames and values drawn.
    from retarget.report_html import _plot_svg

    frame = np.arange(40, 160)
    values = np.sin(frame / 9.0) * 40.0 + 5.0
    values[70:75] = np.nan  # a gap: two pieces
    rolled = (frame > 100) & (frame < 120)
    root = _svg_root(_plot_svg(frame, values, rolled, "clearance [m]", "min clearance", True))
    pieces = path_points(root)
    assert [len(p) for p in pieces] == [70, 45]
    ys = tick_labels(root, "end")
    xs = tick_labels(root, "middle")
    (ya, va), (yb, vb) = [(y - 3.5, float(s)) for _, y, s in (ys[0], ys[-1])]  # 3.5: baseline below the tick
    (xa, fa), (xb, fb) = [(x, float(s)) for x, _, s in (xs[0], xs[-1])]
    pts = np.concatenate(pieces)
    data_x = fa + (pts[:, 0] - xa) * (fb - fa) / (xb - xa)
    data_y = va + (pts[:, 1] - ya) * (vb - va) / (yb - ya)
    keep = np.isfinite(values)
    np.testing.assert_allclose(data_x, frame[keep], atol=0.2)
    np.testing.assert_allclose(data_y, values[keep], atol=0.2)
    assert min(float(s) for *_, s in ys) <= -35.0 and max(float(s) for *_, s in ys) >= 45.0
    # one red band for frames 101-119, from 100.5 to 119.5 on the frame axis
    (band,) = [e for e in root.iter(SVG + "rect") if e.get("fill") == "#e53e3e" and e.get("width") != "10"]
    left = fa + (float(band.get("x")) - xa) * (fb - fa) / (xb - xa)
    right = fa + (float(band.get("x")) + float(band.get("width")) - xa) * (fb - fa) / (xb - xa)
    assert abs(left - 100.5) < 0.2 and abs(right - 119.5) < 0.2
    # the dashed zero line sits where the ticks put 0
    (zero,) = [e for e in root.iter(SVG + "line") if e.get("stroke-dasharray")]
    assert abs(va + (float(zero.get("y1")) - ya) * (vb - va) / (yb - ya)) < 0.05


def test_a_long_line_keeps_its_spikes():
    # 6,000 frames on ~520 pixel columns: the line is thinned per column, but a one-frame
    # spike and dip still reach their pixel rows.
    from retarget.report_html import _plot_svg

    frame = np.arange(6000)
    values = np.full(6000, 1.0)
    values[1234], values[4321] = 9.0, -3.0
    root = _svg_root(_plot_svg(frame, values, np.zeros(6000, bool), "error [mm]", "t", False))
    (line,) = path_points(root)
    assert len(line) < 3000  # thinned
    ys = tick_labels(root, "end")
    (ya, va), (yb, vb) = [(y - 3.5, float(s)) for _, y, s in (ys[0], ys[-1])]
    drawn = va + (line[:, 1] - ya) * (vb - va) / (yb - ya)
    assert abs(drawn.max() - 9.0) < 0.05 and abs(drawn.min() + 3.0) < 0.05


def _svg_root(text: str):
    import xml.etree.ElementTree as ET

    return ET.fromstring(text)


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


@contextlib.contextmanager
def chromium_driver(tmp_path):
    """A headless Chromium WebDriver (the test is skipped when there is none, failed under CI)."""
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
        yield driver
    finally:
        driver.quit()


@pytest.mark.browser
def test_page_in_headless_chromium(tmp_path):
    page = write_index(make_run(tmp_path / "out"))
    with chromium_driver(tmp_path) as driver:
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


@pytest.mark.browser
def test_review_and_failed_clips_come_first_and_stand_out_in_chromium(tmp_path):
    page = write_index(make_mixed_run(tmp_path / "out"))
    with chromium_driver(tmp_path) as driver:
        driver.get(page.resolve().as_uri())
        rows = driver.find_elements("css selector", "table#clips tbody tr")
        cells = [r.find_elements("css selector", "td") for r in rows]
        assert [(c[0].text, c[1].text) for c in cells] == [
            ("02_09", "failed"), ("02_05", "review"), ("02_01", "ok"), ("02_03", "ok")]
        assert cells[1][2].text == REVIEW_REASON and cells[0][2].text == EVIL  # as text, not as markup
        assert cells[2][2].text == ""

        def background(el):
            return driver.execute_script("return getComputedStyle(arguments[0]).backgroundColor;", el)

        # The review status cell has a colour of its own: not its row's, not the ok or failed rows'.
        colours = [background(cells[1][1]), background(cells[1][2]), background(cells[2][1]), background(cells[0][1])]
        assert len(set(colours)) == 4, colours
        assert driver.execute_script("return document.querySelectorAll('script').length;") == 0


def feet_summary(rows) -> dict:
    """``summary.feet`` in report.json's format for foot plants (design section 9), from
    (foot, point, bone, first, last, travel_before_m, travel_after_m, status) rows."""
    fps = 120.0
    plants = []
    for n, (foot, point, bone, first, last, before, after, status) in enumerate(rows):
        seconds = (last - first + 1) / fps
        plants.append({"name": f"foot:{bone}#{n}", "foot": foot, "point": point, "bone": bone, "first": first,
                       "last": last, "frames": last - first + 1, "status": status,
                       "reason": "" if status == "pinned" else f"{status}: travels {before:.2f} m",
                       "travel_before_m": before, "travel_after_m": after,
                       "skate_before_mps": before / seconds, "skate_after_mps": after / seconds})
    seconds = sum(p["frames"] for p in plants) / fps
    return {"ground_m": 0.01, "points": ["ankle", "toe"],
            "skate_before_mps": sum(p["travel_before_m"] for p in plants) / seconds,
            "skate_after_mps": sum(p["travel_after_m"] for p in plants) / seconds,
            "travel_before_m": sum(p["travel_before_m"] for p in plants),
            "travel_after_m": sum(p["travel_after_m"] for p in plants),
            "worst_travel_after_m": max(p["travel_after_m"] for p in plants), "plants": plants}


FEET_ROWS = [("ltoes", "toe", "ltoes", 12, 84, 0.060, 0.004, "pinned"),
             ("ltoes", "ankle", "ltibia", 10, 80, 0.031, 0.002, "pinned"),
             ("rtoes", "toe", "rtoes", 80, 146, 0.036, 0.040, "restored"),
             ("rtoes", "ankle", "rtibia", 90, 300, 0.210, 0.210, "left_alone")]


def feet_bars(root) -> dict:
    """fill colour -> [(x, top, height, width)] of the skate plot's bars [px], left to right."""
    bars: dict = {}
    for e in root.iter(SVG + "rect"):
        if e.find(SVG + "title") is not None:  # bars carry a tooltip; legend patches do not
            bars.setdefault(e.get("fill"), []).append(tuple(float(e.get(k)) for k in ("x", "y", "height", "width")))
    return bars


def test_skate_plot_per_clip_from_the_feet_records(tmp_path):
    out = make_run(tmp_path)
    report_path = out / "02_01" / "report.json"
    report = json.loads(report_path.read_text())
    rows = FEET_ROWS + [("rtoes", "toe", "rtoes", 320, 360, 0.012, 0.0, "pinned")]  # an exact pin: 0 mm
    report["summary"]["feet"] = feet_summary(rows)
    report_path.write_text(json.dumps(report))
    page = write_index(out).read_text()
    plot = out / "02_01" / "plots" / "feet.svg"
    assert plot.is_file() and 'src="02_01/plots/feet.svg"' in page
    assert not (out / "02_03" / "plots" / "feet.svg").exists()  # no plants there
    root = svg_tree(plot)
    assert int(root.get("width")) >= 600 and int(root.get("height")) >= 280
    bars = feet_bars(root)
    # input grey for all five, written blue for the three pinned, orange restored, slate left alone
    assert {k: len(v) for k, v in bars.items()} == {"#a0a7b4": 5, "#2b6cb0": 3, "#dd6b00": 1, "#6b7280": 1}
    # heights on the log axis: read each bar's top back through the decade tick labels
    ticks = {float(s): y - 3.5 for _, y, s in tick_labels(root, "end")}
    assert sorted(ticks) == [0.1, 1.0, 10.0, 100.0, 1000.0]
    px_per_decade = ticks[1.0] - ticks[10.0]

    def reads(top, want_mm):  # within 2%: pixels are written to 0.1 px
        return abs(0.1 * 10 ** ((ticks[0.1] - top) / px_per_decade) / want_mm - 1) < 0.02

    grey, blue = bars["#a0a7b4"], bars["#2b6cb0"]
    assert reads(grey[0][1], 60.0) and reads(blue[0][1], 4.0)  # ltoes toe 60 -> 4 mm
    assert reads(bars["#dd6b00"][0][1], 40.0) and reads(bars["#6b7280"][0][1], 210.0)
    assert grey[0][0] < blue[0][0] < grey[1][0]  # each written bar right of its input bar
    # the exact pin is drawn at the floor and labelled, so it does not read as missing
    assert blue[2][2] == 0.0 and reads(blue[2][1], 0.1)
    floor_labels = [e for e in root.iter(SVG + "text") if e.text == "<0.1"]
    assert len(floor_labels) == 1 and abs(float(floor_labels[0].get("x")) - (blue[2][0] + blue[2][3] / 2)) < 0.2
    # restored and left-alone plants say so under their bars, in their colour
    labels = {e.text: e.get("fill") for e in root.iter(SVG + "text")}
    assert labels["restored"] == "#dd6b00" and labels["left alone"] == "#6b7280"
    assert root.find(SVG + "title").text.startswith("foot-point travel over each plant: all plants 349 -> 256.0 mm")


def test_plot_text_from_the_report_is_escaped(tmp_path):
    out = make_run(tmp_path)
    report_path = out / "02_01" / "report.json"
    report = json.loads(report_path.read_text())
    report["summary"]["feet"] = feet_summary([(EVIL, "toe", "ltoes", 1, 9, 0.02, 0.001, "pinned")])
    report_path.write_text(json.dumps(report))
    write_index(out)
    text = (out / "02_01" / "plots" / "feet.svg").read_text()
    root = svg_tree(out / "02_01" / "plots" / "feet.svg")  # still well-formed XML
    assert "<script" not in text and not list(root.iter(SVG + "script"))
    assert EVIL in {e.text for e in root.iter(SVG + "text")}  # shown as text


def test_a_missing_skate_plot_is_drawn_even_when_the_others_are_fresh(tmp_path):
    from retarget.report_html import clip_plots

    out = make_run(tmp_path)
    d = out / "02_01"
    report = json.loads((d / "report.json").read_text())
    report["summary"]["feet"] = feet_summary(FEET_ROWS[:2])
    (d / "report.json").write_text(json.dumps(report))
    names = [p.name for p in clip_plots(d)]
    assert names == ["error.svg", "clearance.svg", "feet.svg"]
    (d / "plots" / "feet.svg").unlink()
    assert [p.name for p in clip_plots(d)] == names and (d / "plots" / "feet.svg").is_file()
    # a report in the older format (no plant records) has no skate plot, and no error
    report["summary"]["feet"] = {"plants": 3, "skate_before": {"total_m": 0.1}}
    (d / "report.json").write_text(json.dumps(report))
    assert [p.name for p in clip_plots(d)] == ["error.svg", "clearance.svg"]


def test_a_plot_cut_short_is_drawn_again(tmp_path):
    # Plots are written without an fsync: after a crash one may be empty or cut short
    # although newer than its report; it must not count as drawn.
    from retarget.report_html import clip_plots

    out = make_run(tmp_path)
    d = out / "02_01"
    clip_plots(d)
    whole = (d / "plots" / "error.svg").read_bytes()
    for broken in (b"", whole[: len(whole) // 2]):
        (d / "plots" / "error.svg").write_bytes(broken)
        clip_plots(d)
        assert (d / "plots" / "error.svg").read_bytes() == whole
    svg_tree(d / "plots" / "error.svg")


@pytest.mark.browser
def test_skate_plot_shows_in_chromium(tmp_path):
    import imageio.v3 as iio

    out = make_run(tmp_path / "out")
    report_path = out / "02_01" / "report.json"
    report = json.loads(report_path.read_text())
    report["summary"]["feet"] = feet_summary(FEET_ROWS)
    report_path.write_text(json.dumps(report))
    page = write_index(out)
    with chromium_driver(tmp_path) as driver:
        driver.get(page.resolve().as_uri())
        images = driver.execute_script(
            "return Array.from(document.images).map(i => [i.getAttribute('src'), i.complete, i.naturalWidth]);")
        feet = [i for i in images if i[0] == "02_01/plots/feet.svg"]
        assert len(feet) == 1 and feet[0][1] and feet[0][2] >= 600, images
        # The browser draws the SVG: the bars' colours are on screen, a blue written bar
        # for the pinned plants shorter than the grey input bar left of it.
        el = driver.find_element("css selector", 'img[src="02_01/plots/feet.svg"]')
        driver.execute_script("arguments[0].scrollIntoView({block: 'start'});", el)
        img = iio.imread(el.screenshot_as_png)[..., :3].astype(int)
        assert img.shape[0] >= 280, img.shape  # the whole plot is on screen

        def mask(hex_colour):
            rgb = np.array([int(hex_colour[i:i + 2], 16) for i in (1, 3, 5)])
            return np.abs(img - rgb).max(axis=-1) <= 3

        assert mask("#a0a7b4").sum() > 400 and mask("#2b6cb0").sum() > 200
        assert mask("#dd6b00").sum() > 200 and mask("#6b7280").sum() > 200
        blue, grey = mask("#2b6cb0").sum(axis=0), mask("#a0a7b4").sum(axis=0)  # bar height per column [px]
        first = np.flatnonzero(blue > 5)[0]
        assert 5 < blue[first + 2] < grey[first - 5] - 20
        # text is drawn too: dark pixels under the axes (the plant labels)
        assert (img[int(img.shape[0] * 0.75):].max(axis=-1) < 160).sum() > 150
