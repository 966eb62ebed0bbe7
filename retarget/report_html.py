"""The run report page ``OUT/index.html``: one self-contained page for a finished run.

Reads ``OUT/summary.json`` and every ``OUT/<clip>/report.json`` (design section 7),
draws the per-clip plots that are missing or out of date (contact error and clearance
over frames, matplotlib Agg, written as ``OUT/<clip>/plots/*.png``; the batch runner
draws each clip's as it finishes, :func:`clip_plots`) and writes a page with no network
access: images and videos are referenced by relative paths, styles are inline, there
is no script.
Every piece of text from the JSON files is HTML-escaped.
"""

from __future__ import annotations

import html
import io
import json
import math
import threading
from pathlib import Path
from urllib.parse import quote

import numpy as np

from .acclaim import atomic_write_bytes, atomic_write_text
from .errors import ParseError

INDEX_NAME = "index.html"
PLOTS_DIR = "plots"
ERROR_PLOT = "error.png"
CLEARANCE_PLOT = "clearance.png"
SHEET = "preview/contact_sheet.png"
VIDEO = "preview/preview.mp4"

_CSS = """
body { font-family: system-ui, sans-serif; margin: 1.5em; color: #222; }
table { border-collapse: collapse; margin-bottom: 2em; }
th, td { border: 1px solid #ccc; padding: 0.3em 0.6em; text-align: right; }
th { background: #f0f0f0; }
td.text { text-align: left; }
tr.failed td { background: #fde8e8; }
.status-ok { color: #1a7f37; } .status-failed { color: #c62828; font-weight: bold; }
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
    """(before, after) foot skate [m] from a report summary (the pipeline's
    ``feet.skate_before.total_m`` / ``feet.skate_after.total_m``), or (None, None)."""
    feet = summary.get("feet")
    if not isinstance(feet, dict):
        return None, None

    def total(key):
        v = feet.get(key)
        return _num(v.get("total_m") if isinstance(v, dict) else None)

    return total("skate_before"), total("skate_after")


def frame_series(report: dict) -> dict:
    """Per-frame arrays from a report's ``frames`` list.

    Returns frame (F,) int, error_m (F,) float, min_clearance_m (F,) float (nan where
    null: no obstacles), rolled_back (F,) bool.
    """
    rows = report.get("frames") if isinstance(report, dict) else None
    rows = [r for r in rows if isinstance(r, dict)] if isinstance(rows, list) else []
    def col(key):
        return np.array([np.nan if _num(r.get(key)) is None else _num(r.get(key)) for r in rows], float)
    frame = np.array([int(r["frame"]) if isinstance(r.get("frame"), int) else i for i, r in enumerate(rows)], int)
    return {"frame": frame, "error_m": col("error_m"), "min_clearance_m": col("min_clearance_m"),
            "rolled_back": np.array([r.get("status") == "rolled_back" for r in rows], bool)}


_figures: dict = {}  # (ylabel, title) -> (figure, axes, line), reused plot after plot
_figures_lock = threading.Lock()


def _figure(ylabel: str, title: str):
    """The figure for one kind of plot, made on first use. A new figure would lay out
    its ticks and labels again (about 40% of a plot's time); a kept one changes only its
    data, limits, rolled-back bands and zero line."""
    key = (ylabel, title)
    if key not in _figures:
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure

        fig = Figure(figsize=(6.0, 2.4), dpi=100)
        # Fixed margins that fit the labels of these plots (tight_layout would measure
        # the text by drawing the figure once more: a third of the plot's time).
        fig.subplots_adjust(left=0.16, right=0.98, bottom=0.19, top=0.89)
        FigureCanvasAgg(fig)
        ax = fig.add_subplot(1, 1, 1)
        (line,) = ax.plot([], [], color="#2b6cb0", linewidth=1.0)
        ax.set_xlabel("frame")
        ax.set_ylabel(ylabel)
        ax.set_title(title, fontsize=9)
        ax.grid(alpha=0.3)
        _figures[key] = (fig, ax, line)
    return _figures[key]


def _plot_png(frame, values, rolled, ylabel: str, title: str, zero_line: bool) -> bytes:
    with _figures_lock:
        fig, ax, line = _figure(ylabel, title)
        for artist in list(ax.collections) + ax.lines[1:]:  # the last plot's bands and zero line
            artist.remove()
        if ax.get_legend() is not None:
            ax.get_legend().remove()
        line.set_data(frame, values)
        ax.relim()
        ax.autoscale_view()
        if rolled.any():
            top = np.nanmax(values) if np.isfinite(values).any() else 1.0
            bottom = min(0.0, np.nanmin(values)) if np.isfinite(values).any() else 0.0
            ax.fill_between(frame, bottom, top, where=rolled, color="#e53e3e", alpha=0.25, step="mid",
                            label="rolled back", linewidth=0)
            ax.legend(loc="upper right", fontsize=7)
        if zero_line:
            ax.axhline(0.0, color="#c62828", linewidth=0.8, linestyle="--")
        buf = io.BytesIO()
        fig.savefig(buf, format="png")
        return buf.getvalue()


def write_plots(clip_dir: Path, report: dict) -> list[Path]:
    """Contact-error and clearance plots of one clip into ``clip_dir/plots``; returns the files."""
    s = frame_series(report)
    if len(s["frame"]) == 0:
        return []
    written = []
    plots = Path(clip_dir) / PLOTS_DIR
    err = s["error_m"] * 1000.0
    path = plots / ERROR_PLOT
    atomic_write_bytes(path, _plot_png(s["frame"], err, s["rolled_back"], "contact error [mm]",
                                       "max contact error per frame (0 where no contact is active)", False))
    written.append(path)
    if np.isfinite(s["min_clearance_m"]).any():
        path = plots / CLEARANCE_PLOT
        atomic_write_bytes(path, _plot_png(s["frame"], s["min_clearance_m"], s["rolled_back"], "clearance [m]",
                                           "min bone clearance to obstacles (< 0: penetration)", True))
        written.append(path)
    return written


def clip_plots(clip_dir: Path) -> list[Path]:
    """The plots of the clip whose ``report.json`` is in ``clip_dir``, drawn unless
    they are already newer than that report; returns the files."""
    return _current_plots(clip_dir, read_json(Path(clip_dir) / "report.json"))


def _current_plots(clip_dir: Path, report: dict) -> list[Path]:
    """The clip's plots: the ones already drawn when they are newer than its
    report.json (the batch runner draws them as each clip finishes), else drawn now."""
    plots = Path(clip_dir) / PLOTS_DIR
    made = [p for p in (plots / ERROR_PLOT, plots / CLEARANCE_PLOT) if p.is_file()]
    report_time = (Path(clip_dir) / "report.json").stat().st_mtime
    if made and all(p.stat().st_mtime >= report_time for p in made):
        return made
    return write_plots(clip_dir, report)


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
        plots = _current_plots(clip_dir, report) if report is not None else []
        entries.append((entry, str(name), clip_dir, report, plots))
    page = _page(summary, entries, out_dir)
    path = out_dir / INDEX_NAME
    atomic_write_text(path, page)
    return path


def _page(summary: dict, entries, out_dir: Path) -> str:
    skate = any(foot_skate(r.get("summary", {}) if isinstance(r, dict) else {}) != (None, None)
                for _, _, _, r, _ in entries)
    head = ["clip", "status", "reason", "frames", "stable", "rolled back", "max error [mm]",
            "min clearance [m]"] + (["foot skate before [m]", "foot skate after [m]"] if skate else []) + ["seconds"]
    rows = []
    for entry, name, clip_dir, report, _ in entries:
        rs = report.get("summary", {}) if isinstance(report, dict) else {}
        rs = rs if isinstance(rs, dict) else {}
        status = str(entry.get("status", ""))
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
            cells += [_cell(_fmt(before)), _cell(_fmt(after))]
        cells.append(_cell(_fmt(entry.get("seconds", rs.get("seconds")), digits=3)))
        cls = ' class="failed"' if status == "failed" else ""
        rows.append(f"<tr{cls}>" + "".join(cells) + "</tr>")

    sections = []
    for entry, name, clip_dir, report, plots in entries:
        parts = [f'<section class="clip" id="clip-{html.escape(quote(name), quote=True)}">',
                 f"<h2>{html.escape(name)}</h2>"]
        if entry.get("status") == "failed":
            parts.append(f'<p class="status-failed">failed: {html.escape(str(entry.get("reason", "")))}</p>')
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
    failed = sum(1 for e, *_ in entries if e.get("status") == "failed")
    title = f"retarget run: {out_dir.resolve().name}"
    return "\n".join([
        "<!DOCTYPE html>", '<html lang="en">', "<head>", '<meta charset="utf-8">',
        f"<title>{html.escape(title)}</title>",
        '<link rel="icon" href="data:,">',
        f"<style>{_CSS}</style>", "</head>", "<body>",
        f"<h1>{html.escape(title)}</h1>",
        f"<p>{n} clips, {n - failed} done, {failed} failed.</p>",
        '<table id="clips">', "<thead><tr>" + "".join(f"<th>{html.escape(h)}</th>" for h in head) + "</tr></thead>",
        "<tbody>", *rows, "</tbody>", "</table>", *sections, "</body>", "</html>", "",
    ])
