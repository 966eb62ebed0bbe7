"""The run report page ``OUT/index.html``: one self-contained page for a finished run.

Reads ``OUT/summary.json`` and every ``OUT/<clip>/report.json`` (design section 7),
draws the per-clip plots that are missing or out of date (contact error and clearance
over frames, each foot plant's travel before and after cleanup from ``summary.feet``;
SVG drawn from the arrays by :mod:`retarget.svgplot`, written as
``OUT/<clip>/plots/*.svg``; the batch runner draws each clip's as it finishes,
:func:`clip_plots`) and writes a page with no network
access: images and videos are referenced by relative paths, styles are inline, there
is no script.
Every piece of text from the JSON files is HTML-escaped.
"""

from __future__ import annotations

import html
import json
import math
from itertools import repeat
from pathlib import Path
from urllib.parse import quote

import numpy as np

from . import svgplot
from .atomic import atomic_write_text
from .errors import ConfigError, ParseError

INDEX_NAME = "index.html"
PLOTS_DIR = "plots"
ERROR_PLOT = "error.svg"
CLEARANCE_PLOT = "clearance.svg"
FEET_PLOT = "feet.svg"
OLD_PLOTS = ("error.png", "clearance.png", "feet.png")  # drawn by earlier versions; removed on redraw
SHEET = "preview/contact_sheet.png"
VIDEO = "preview/preview.mp4"

_CSS = """
body { font-family: system-ui, sans-serif; margin: 1.5em; color: #222; }
table { border-collapse: collapse; margin-bottom: 2em; }
th, td { border: 1px solid #ccc; padding: 0.3em 0.6em; text-align: right; }
th { background: #f0f0f0; }
td.text { text-align: left; }
tr.failed td { background: #fde8e8; }
tr.review td { background: #fff4d6; }
.status-ok { color: #1a7f37; } .status-failed { color: #c62828; font-weight: bold; }
tr.review td.status-review { color: #7a4a00; background: #ffd866; font-weight: bold; }
.status-review { color: #7a4a00; font-weight: bold; }
section.clip { border-top: 2px solid #ddd; padding-top: 0.5em; margin-top: 1.5em; }
section.clip img, section.clip video { max-width: 100%; margin: 0.3em 0; }
.plots img { max-width: 48%; }
.note { color: #666; }
"""


def read_json(path: Path):
    """A JSON file; a bad one is a ParseError naming the file (and line)."""
    try:
        text = path.read_text(encoding="utf-8")
    except UnicodeDecodeError as e:
        raise ParseError(path, None, f"not UTF-8 text ({e.reason})") from None
    try:
        return json.loads(text)
    except json.JSONDecodeError as e:
        raise ParseError(path, e.lineno, f"invalid JSON: {e.msg}") from None


def _num(v):
    """A finite float, or None (JSON null, missing, inf, nan, not a number)."""
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        return None
    return float(v) if math.isfinite(v) else None


def _fmt(v, scale=1.0, digits=4) -> str:
    v = _num(v)
    return "–" if v is None else f"{v * scale:.{digits}g}"


def _safe_clip_dir(out_dir: Path, name) -> Path | None:
    """The clip's folder if the name is a plain folder name inside OUT, else None."""
    if not isinstance(name, str) or not name or name in (".", "..") or "/" in name or "\\" in name:
        return None
    return out_dir / name


def foot_skate(summary: dict) -> tuple:
    """(before, after) foot skate [m/s] from a report summary (the pipeline's
    ``feet.skate_before_mps`` / ``feet.skate_after_mps``: the mean horizontal speed of
    the planted foot points), or (None, None)."""
    feet = summary.get("feet")
    if not isinstance(feet, dict):
        return None, None
    return _num(feet.get("skate_before_mps")), _num(feet.get("skate_after_mps"))


def frame_series(report: dict) -> dict:
    """Per-frame arrays from a report's ``frames`` list.

    Returns frame (F,) int, error_m (F,) float, min_clearance_m (F,) float (nan where
    null: no obstacles), rolled_back (F,) bool.
    """
    rows = report.get("frames") if isinstance(report, dict) else None
    rows = rows if isinstance(rows, list) else []
    if set(map(type, rows)) - {dict}:
        rows = [r for r in rows if isinstance(r, dict)]

    def values(key) -> list:
        return list(map(dict.get, rows, repeat(key)))  # a loop in C: a 2,000-frame report costs ~1 ms

    def col(key):
        # JSON numbers and nulls (nan) go to numpy at once; anything else is read by _num
        vals = values(key)
        if set(map(type, vals)) - {float, int, type(None)}:
            vals = [_num(v) for v in vals]
        a = np.array(vals, float)
        a[~np.isfinite(a)] = np.nan
        return a

    frame = values("frame")
    if set(map(type, frame)) - {int}:
        frame = [int(v) if isinstance(v, int) else i for i, v in enumerate(frame)]
    return {"frame": np.array(frame, int), "error_m": col("error_m"), "min_clearance_m": col("min_clearance_m"),
            "rolled_back": np.array(values("status")) == "rolled_back" if rows else np.zeros(0, bool)}


def _plot_svg(frame, values, rolled, ylabel: str, title: str, zero_line: bool) -> str:
    """One per-frame plot: ``values`` (F,) over ``frame`` (F,), rolled-back frames
    (``rolled`` (F,) bool) shaded red, a dashed zero line for clearance."""
    return svgplot.line_chart(frame, values, ylabel, title, shaded=rolled, shaded_label="rolled back",
                              zero_line=zero_line)


def foot_plants(report: dict) -> tuple[dict, list]:
    """A report's ``summary.feet`` (the clip-level skate figures) and its plant records
    (each with the keys the skate plot reads), or ({}, []) when it has none."""
    rs = report.get("summary") if isinstance(report, dict) else None
    feet = rs.get("feet") if isinstance(rs, dict) else None
    if not isinstance(feet, dict) or not isinstance(feet.get("plants"), list):
        return {}, []
    need = ("travel_before_m", "travel_after_m")
    plants = [p for p in feet["plants"] if isinstance(p, dict) and all(_num(p.get(k)) is not None for k in need)]
    return feet, plants


def _plant_label(p: dict) -> str:
    span = f"{p.get('first', '?')}-{p.get('last', '?')}"
    return f"{p.get('foot', p.get('name', ''))}\n{p.get('point', '')}\n{span}"


_STATUS_MARK = {"restored": ("restored", "#dd6b00"), "left_alone": ("left alone", "#6b7280"),
                "kept": ("kept (still)", "#7c8a99")}
FLOOR_MM = 0.1  # the skate plot's log axis starts here: an exact pin (0 mm) is drawn at it


def _feet_svg(feet: dict, plants: list) -> str:
    """Grouped bars, one pair per plant: the foot point's horizontal travel over the plant
    in the input and in the written motion [mm, log axis]; restored and left-alone
    plants marked (bar colour and a fourth line under the plant). Each bar's tooltip
    gives the plant and both travels."""
    n = len(plants)
    before = np.array([_num(p["travel_before_m"]) for p in plants]) * 1000.0
    after = np.array([_num(p["travel_after_m"]) for p in plants]) * 1000.0
    status = [str(p.get("status", "pinned")) for p in plants]
    written, grey = "#2b6cb0", "#a0a7b4"
    width, height = max(600, 140 + 50 * n), 300
    top_mm = float(max(before.max(initial=0.0), after.max(initial=0.0), 1.0)) * 6.0  # room for the legend
    ax = svgplot.Axes(75, 27, width - 75 - 15, height - 27 - 90, (-0.6, n - 0.4), (FLOOR_MM, top_mm), log_y=True)
    parts = []
    tb, ta = _num(feet.get("travel_before_m")), _num(feet.get("travel_after_m"))
    if tb is not None and ta is not None:
        parts.append(f"all plants {tb * 1000:.0f} -> {ta * 1000:.1f} mm")
    sb, sa = _num(feet.get("skate_before_mps")), _num(feet.get("skate_after_mps"))
    if sb is not None and sa is not None:
        parts.append(f"skate {sb * 1000:.1f} -> {sa * 1000:.2f} mm/s")
    title = "foot-point travel over each plant" + (f": {'; '.join(parts)}" if parts else "")
    body = [svgplot.text(width / 2, 16, title, size=12)]
    decades = 10.0 ** np.arange(round(np.log10(FLOOR_MM)), np.floor(np.log10(top_mm)) + 1)
    body += svgplot.y_axis(ax, decades, [f"{v:g}" for v in decades], "travel [mm]")
    bar_w = 0.4 * ax.width / (n + 0.2)
    floor_y = ax.bottom
    for i, p in enumerate(plants):
        label = _plant_label(p).split("\n") + ([_STATUS_MARK[status[i]][0]] if status[i] in _STATUS_MARK else [])
        colour = _STATUS_MARK.get(status[i], ("", written))[1]
        tip = svgplot.esc(f"{' '.join(label)}: input {before[i]:.1f} mm, written {after[i]:.1f} mm")
        for off, v, fill in ((-0.2, before[i], grey), (0.2, after[i], colour)):
            x, y = float(ax.px(i + off)) - bar_w / 2, float(ax.py(max(v, FLOOR_MM)))
            body.append(f'<rect x="{svgplot.num(x)}" y="{svgplot.num(y)}" width="{svgplot.num(bar_w)}" '
                        f'height="{svgplot.num(max(floor_y - y, 0.0))}" fill="{fill}"><title>{tip}</title></rect>')
            if v < FLOOR_MM:  # a bar at the floor would read as missing
                body.append(svgplot.text(x + bar_w / 2, float(ax.py(FLOOR_MM * 1.15)) - 1, f"<{FLOOR_MM:g}", size=8))
        cx = float(ax.px(i))
        body.append(f'<line x1="{svgplot.num(cx)}" y1="{svgplot.num(ax.bottom)}" x2="{svgplot.num(cx)}" '
                    f'y2="{svgplot.num(ax.bottom + 4)}" stroke="{svgplot.FRAME}"/>')
        ink = _STATUS_MARK[status[i]][1] if status[i] in _STATUS_MARK else svgplot.INK
        body += [svgplot.text(cx, ax.bottom + 15 + 11 * k, line, size=9, colour=ink) for k, line in enumerate(label)]
    body.append(svgplot.frame_box(ax))
    items = [(grey, 1, "input"), (written, 1, "written")]
    items += [(_STATUS_MARK[s][1], 1, f"written, {_STATUS_MARK[s][0]}")
              for s in ("restored", "kept", "left_alone") if s in status]
    body += svgplot.legend(ax.right - 6, ax.top + 6, items)
    return svgplot.document(width, height, title, body)


def _plot_names(report: dict, s: dict | None = None) -> list[str]:
    """The plots a report has data for: contact error (any frames), clearance (obstacles),
    foot skate (plant records in ``summary.feet``); ``s``: its :func:`frame_series`."""
    s = frame_series(report) if s is None else s
    names = [ERROR_PLOT] if len(s["frame"]) else []
    if np.isfinite(s["min_clearance_m"]).any():
        names.append(CLEARANCE_PLOT)
    if foot_plants(report)[1]:
        names.append(FEET_PLOT)
    return names


def write_plots(clip_dir: Path, report: dict, series: dict | None = None) -> list[Path]:
    """Contact-error, clearance and foot-skate plots of one clip into ``clip_dir/plots``;
    returns the files. ConfigError when ``plots`` is a symlink that leads out of the
    folder holding ``clip_dir`` (OUT): plots are never written through it."""
    s = frame_series(report) if series is None else series  # series: the report's frame_series
    names = _plot_names(report, s)
    written = []
    plots = Path(clip_dir) / PLOTS_DIR
    _refuse_link_out(Path(clip_dir).parent, plots)
    if ERROR_PLOT in names:
        err = s["error_m"] * 1000.0
        path = plots / ERROR_PLOT
        atomic_write_text(path, _plot_svg(s["frame"], err, s["rolled_back"], "contact error [mm]",
                                          "max contact error per frame (0 where no contact is active)", False),
                          durable=False)  # redrawn when found cut short (_whole)
        written.append(path)
    if CLEARANCE_PLOT in names:
        path = plots / CLEARANCE_PLOT
        atomic_write_text(path, _plot_svg(s["frame"], s["min_clearance_m"], s["rolled_back"], "clearance [m]",
                                          "min bone clearance to obstacles (< 0: penetration)", True),
                          durable=False)
        written.append(path)
    if FEET_PLOT in names:
        path = plots / FEET_PLOT
        atomic_write_text(path, _feet_svg(*foot_plants(report)), durable=False)
        written.append(path)
    for old in OLD_PLOTS:  # the PNG plots of an earlier version would sit beside these, unused
        if (plots / old).is_file() and not (plots / old).is_symlink():
            (plots / old).unlink()
    return written


def _refuse_link_out(root: Path, folder: Path) -> None:
    root, where = root.resolve(), folder.resolve()
    if where != root and root not in where.parents:
        raise ConfigError("--out", f"refusing to write plots into {folder}: it leads to {where}, outside the "
                                   f"output folder {root}; remove the link or point it inside")


def clip_plots(clip_dir: Path) -> list[Path]:
    """The plots of the clip whose ``report.json`` is in ``clip_dir``, drawn unless
    they are already newer than that report; returns the files."""
    return _current_plots(clip_dir, read_json(Path(clip_dir) / "report.json"))


def _current_plots(clip_dir: Path, report: dict) -> list[Path]:
    """The clip's plots: the ones already drawn when every plot its report has data for
    is there, whole and newer than its report.json (the batch runner draws them as each
    clip finishes), else drawn now."""
    plots = Path(clip_dir) / PLOTS_DIR
    series = frame_series(report)
    want = [plots / name for name in _plot_names(report, series)]
    report_time = (Path(clip_dir) / "report.json").stat().st_mtime
    if want and all(p.is_file() and p.stat().st_mtime >= report_time and _whole(p) for p in want):
        return want
    return write_plots(clip_dir, report, series)


_SVG_END = b"</svg>\n"


def _whole(path: Path) -> bool:
    """Whether a plot file ends as :func:`svgplot.document` ends one. Plots are written
    without an fsync (they can always be drawn again), so after a crash one may be
    empty or cut short; it is then redrawn."""
    with open(path, "rb") as f:
        f.seek(0, 2)
        if f.tell() < len(_SVG_END):
            return False
        f.seek(-len(_SVG_END), 2)
        return f.read() == _SVG_END


def _href(*parts: str) -> str:
    return "/".join(quote(p) for p in parts)


def _cell(v, cls: str = "") -> str:
    c = f' class="{cls}"' if cls else ""
    return f"<td{c}>{html.escape(str(v))}</td>"


def write_index(out_dir: Path) -> Path:
    """Build ``OUT/index.html`` (and the per-clip plots) from ``OUT/summary.json``; returns its path."""
    out_dir = Path(out_dir)
    summary_path = out_dir / "summary.json"
    summary = read_json(summary_path)
    clips = summary.get("clips") if isinstance(summary, dict) else None
    if not isinstance(clips, list):
        raise ParseError(summary_path, None, 'expected an object with a "clips" list')
    entries = []
    for entry in clips:
        if not isinstance(entry, dict):
            raise ParseError(summary_path, None, "every item of \"clips\" must be an object")
        name = entry.get("clip", "")
        clip_dir = _safe_clip_dir(out_dir, name)
        report = None
        if clip_dir is not None and (clip_dir / "report.json").is_file():
            report = read_json(clip_dir / "report.json")
            if not isinstance(report, dict):
                raise ParseError(clip_dir / "report.json", None, "expected a JSON object")
        try:
            plots = _current_plots(clip_dir, report) if report is not None else []
        except OSError:  # a full disk: the page is still written, this clip without its plots
            plots = []
        entries.append((entry, str(name), clip_dir, report, plots))
    page = _page(summary, entries, out_dir)
    path = out_dir / INDEX_NAME
    atomic_write_text(path, page)
    return path


#: the table's order: clips that need a person first (failed, then review), then ok
STATUS_ORDER = {"failed": 0, "review": 1, "ok": 2}


def _status(entry: dict) -> str:
    """A clip's status as the page shows it: ok, review, or failed (anything else)."""
    status = entry.get("status")
    return status if status in STATUS_ORDER else "failed"


def _page(summary: dict, entries, out_dir: Path) -> str:
    # stable: clips of one status stay in summary.json's (name) order
    entries = sorted(entries, key=lambda e: STATUS_ORDER[_status(e[0])])
    skate = any(foot_skate(r.get("summary", {}) if isinstance(r, dict) else {}) != (None, None)
                for _, _, _, r, _ in entries)
    head = ["clip", "status", "reason", "frames", "stable", "rolled back", "max error [mm]",
            "min clearance [m]"] + (["foot skate before [mm/s]", "foot skate after [mm/s]"] if skate else []) + ["seconds"]
    rows = []
    for entry, name, clip_dir, report, _ in entries:
        rs = report.get("summary", {}) if isinstance(report, dict) else {}
        rs = rs if isinstance(rs, dict) else {}
        status = _status(entry)
        anchor = f'<a href="#clip-{html.escape(quote(name), quote=True)}">{html.escape(name)}</a>'
        cells = [f'<td class="text">{anchor}</td>',
                 _cell(status, f"text status-{html.escape(status, quote=True)}"),
                 _cell(entry.get("reason", "") or "", "text"),
                 _cell(entry.get("frames", rs.get("frames", "–"))),
                 _cell(entry.get("stable", rs.get("stable", "–"))),
                 _cell(entry.get("rolled_back", rs.get("rolled_back", "–"))),
                 _cell(_fmt(rs.get("max_error_m"), 1000.0)),
                 _cell(_fmt(rs.get("min_clearance_m")))]
        if skate:
            before, after = foot_skate(rs)
            cells += [_cell(_fmt(before, 1000.0, 3)), _cell(_fmt(after, 1000.0, 3))]
        cells.append(_cell(_fmt(entry.get("seconds", rs.get("seconds")), digits=3)))
        cls = f' class="{status}"' if status != "ok" else ""
        rows.append(f"<tr{cls}>" + "".join(cells) + "</tr>")

    sections = []
    for entry, name, clip_dir, report, plots in entries:
        parts = [f'<section class="clip" id="clip-{html.escape(quote(name), quote=True)}">',
                 f"<h2>{html.escape(name)}</h2>"]
        source = entry.get("amc")
        if isinstance(source, str) and Path(source).stem != name:  # the folder name was made file-safe
            parts.append(f'<p class="note">input file: {html.escape(Path(source).name)}</p>')
        if _status(entry) != "ok":
            parts.append(f'<p class="status-{_status(entry)}">{_status(entry)}: '
                         f'{html.escape(str(entry.get("reason", "")))}</p>')
        media = False
        if clip_dir is not None and (clip_dir / SHEET).is_file():
            parts.append(f'<img class="sheet" src="{_href(name, *SHEET.split("/"))}" '
                         f'alt="{html.escape(name, quote=True)} contact sheet">')
            media = True
        if clip_dir is not None and (clip_dir / VIDEO).is_file():
            parts.append(f'<video controls preload="metadata" src="{_href(name, *VIDEO.split("/"))}"></video>')
            media = True
        if not media:
            parts.append('<p class="note">no preview (rendering off or the clip failed)</p>')
        if plots:
            parts.append('<div class="plots">' + "".join(
                f'<img src="{_href(name, PLOTS_DIR, p.name)}" alt="{html.escape(name, quote=True)} {p.stem} plot">'
                for p in plots) + "</div>")
            if not any(p.name == CLEARANCE_PLOT for p in plots):
                parts.append('<p class="note">no obstacles: no clearance plot</p>')
        parts.append("</section>")
        sections.append("\n".join(parts))

    n = len(entries)
    count = {s: sum(1 for e, *_ in entries if _status(e) == s) for s in STATUS_ORDER}
    title = f"retarget run: {out_dir.resolve().name}"
    return "\n".join([
        "<!DOCTYPE html>", '<html lang="en">', "<head>", '<meta charset="utf-8">',
        f"<title>{html.escape(title)}</title>",
        '<link rel="icon" href="data:,">',
        f"<style>{_CSS}</style>", "</head>", "<body>",
        f"<h1>{html.escape(title)}</h1>",
        f"<p>{n} clip{'' if n == 1 else 's'}: {count['ok']} ok, {count['review']} review, {count['failed']} failed.</p>",
        '<table id="clips">', "<thead><tr>" + "".join(f"<th>{html.escape(h)}</th>" for h in head) + "</tr></thead>",
        "<tbody>", *rows, "</tbody>", "</table>", *sections, "</body>", "</html>", "",
    ])
