"""Small SVG charts drawn straight from arrays: the run report's plots (``report_html``).

A plot is text: axes, ticks, grid and labels are laid out here with fixed sizes and the
browser draws the text, so a plot costs a few milliseconds and no plotting library (the
matplotlib figures it replaces took longer than the solve on long clips, and the import
alone ~1 s). Coordinates are SVG pixels, y down; ``Axes`` maps data to them.
"""

from __future__ import annotations

import html
import math

import numpy as np

FONT = "DejaVu Sans, Helvetica, Arial, sans-serif"
INK = "#222"
GRID = "#e2e2e2"
FRAME = "#888"


def esc(text) -> str:
    """Text for an SVG element or attribute (quotes too)."""
    return html.escape(str(text), quote=True)


def num(v: float) -> str:
    """A pixel coordinate, to 0.1 px."""
    return f"{v:.1f}"


class Axes:
    """The plot area ``(left, top, width, height)`` [px] showing ``xlim`` x ``ylim``
    (data units; ``log_y``: ylim > 0, decades equally spaced)."""

    def __init__(self, left, top, width, height, xlim, ylim, log_y=False):
        self.left, self.top, self.width, self.height = left, top, width, height
        self.xlim, self.ylim, self.log_y = xlim, ylim, log_y
        self._y = (np.log10(ylim[0]), np.log10(ylim[1])) if log_y else ylim

    @property
    def right(self):
        return self.left + self.width

    @property
    def bottom(self):
        return self.top + self.height

    def px(self, x):
        """x pixel(s) of data x (array or float)."""
        x0, x1 = self.xlim
        return self.left + (np.asarray(x, float) - x0) / (x1 - x0) * self.width

    def py(self, y):
        """y pixel(s) of data y."""
        y = np.log10(np.asarray(y, float)) if self.log_y else np.asarray(y, float)
        y0, y1 = self._y
        return self.bottom - (y - y0) / (y1 - y0) * self.height


def nice_ticks(lo: float, hi: float, target: int = 5) -> tuple[np.ndarray, float]:
    """Round tick values covering [lo, hi] (steps 1, 2 or 5 x 10^k, about ``target``
    ticks) and the step; the first and last tick enclose the range."""
    if not hi > lo:
        hi = lo + 1.0
    gaps = max(target - 1, 1)
    power = 10.0 ** math.floor(math.log10((hi - lo) / gaps))
    # the round step whose number of gaps over the range is nearest the target's
    step = min((m * power for m in (1.0, 2.0, 5.0, 10.0)), key=lambda s: abs((hi - lo) / s - gaps))
    first, last = math.floor(lo / step + 1e-9), math.ceil(hi / step - 1e-9)
    return np.arange(first, last + 1) * step, step


def tick_label(v: float, step: float) -> str:
    """``v`` with as many decimals as the tick step needs (never ``-0``)."""
    decimals = max(0, -math.floor(math.log10(step) + 1e-9))
    text = f"{v:.{decimals}f}"
    return text.lstrip("-") if float(text) == 0 else text


def envelope(x: np.ndarray, y: np.ndarray, columns: int) -> np.ndarray:
    """Indices of the points of one unbroken line to draw: all of them when there are
    few, else, per pixel column, its first, lowest, highest and last point in x order,
    so that a one-frame spike still shows. x increasing (F,), y (F,) finite."""
    n = len(x)
    if n <= 4 * columns or x[-1] == x[0]:
        return np.arange(n)
    col = np.minimum(((x - x[0]) / (x[-1] - x[0]) * columns).astype(int), columns - 1)
    starts = np.flatnonzero(np.r_[True, col[1:] != col[:-1]])
    ends = np.r_[starts[1:], n] - 1
    by_value = np.lexsort((y, col))  # within a column (stable, contiguous): lowest first
    return np.unique(np.concatenate([starts, ends, by_value[starts], by_value[ends]]))


def runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """(first, last) index of each run of True in ``mask`` (F,) bool."""
    m = np.r_[False, np.asarray(mask, bool), False]
    edges = np.flatnonzero(m[1:] != m[:-1])
    return [(int(a), int(b) - 1) for a, b in zip(edges[::2], edges[1::2])]


def line_path(ax: Axes, x: np.ndarray, y: np.ndarray) -> str:
    """An SVG path ``d`` through (x, y), broken where y is NaN; long lines are thinned
    to their per-pixel envelope (:func:`envelope`)."""
    parts = []
    for a, b in runs(np.isfinite(y)):
        xs, ys = x[a:b + 1], y[a:b + 1]
        keep = envelope(xs, ys, max(int(ax.width), 1))
        px, py = ax.px(xs[keep]), ax.py(ys[keep])
        # .tolist(): Python floats format 1.6x faster than numpy scalars
        pts = [f"{u:.1f},{v:.1f}" for u, v in zip(px.tolist(), py.tolist())]
        parts.append("M" + pts[0] + ("L" + " ".join(pts[1:]) if len(pts) > 1 else "h0.01"))
    return "".join(parts)


def text(x, y, s, size=10, anchor="middle", colour=INK, extra="") -> str:
    """A ``<text>`` of ``s`` (escaped) at (x, y) [px, baseline]; ``extra``: more attributes."""
    return (f'<text x="{num(x)}" y="{num(y)}" font-size="{size}" text-anchor="{anchor}" fill="{colour}"'
            f'{extra}>{esc(s)}</text>')


def y_axis(ax: Axes, ticks, labels, label: str, grid: bool = True) -> list[str]:
    """Horizontal grid lines, tick labels left of the axes and the rotated axis label."""
    out = []
    for t, s in zip(ticks, labels):
        y = float(ax.py(t))
        if grid:
            out.append(f'<line x1="{num(ax.left)}" y1="{num(y)}" x2="{num(ax.right)}" y2="{num(y)}" stroke="{GRID}"/>')
        out.append(f'<line x1="{num(ax.left - 4)}" y1="{num(y)}" x2="{num(ax.left)}" y2="{num(y)}" stroke="{FRAME}"/>')
        out.append(text(ax.left - 6, y + 3.5, s, anchor="end"))
    cy = ax.top + ax.height / 2
    out.append(text(14, cy, label, size=11, extra=f' transform="rotate(-90 14 {num(cy)})"'))
    return out


def x_axis(ax: Axes, ticks, labels, label: str | None, grid: bool = True) -> list[str]:
    """Vertical grid lines, tick labels under the axes and the axis label."""
    out = []
    for t, s in zip(ticks, labels):
        x = float(ax.px(t))
        if grid:
            out.append(f'<line x1="{num(x)}" y1="{num(ax.top)}" x2="{num(x)}" y2="{num(ax.bottom)}" stroke="{GRID}"/>')
        out.append(f'<line x1="{num(x)}" y1="{num(ax.bottom)}" x2="{num(x)}" y2="{num(ax.bottom + 4)}" stroke="{FRAME}"/>')
        out.append(text(x, ax.bottom + 15, s))
    if label:
        out.append(text(ax.left + ax.width / 2, ax.bottom + 30, label, size=11))
    return out


def frame_box(ax: Axes) -> str:
    """The axes' outline (drawn last, over bars and bands)."""
    return (f'<rect x="{num(ax.left)}" y="{num(ax.top)}" width="{num(ax.width)}" height="{num(ax.height)}" '
            f'fill="none" stroke="{FRAME}"/>')


def legend(right: float, top: float, items, size: int = 9) -> list[str]:
    """A row of colour patches with labels, ending at ``right`` [px]; items: (colour,
    opacity, label). Label widths are estimated (0.6 em a character)."""
    widths = [14 + 0.6 * size * len(label) + 10 for _, _, label in items]
    x = right - sum(widths)
    out = []
    for (colour, opacity, label), w in zip(items, widths):
        out.append(f'<rect x="{num(x)}" y="{num(top)}" width="10" height="10" fill="{colour}" '
                   f'fill-opacity="{opacity:g}"/>')
        out.append(text(x + 14, top + 9, label, size=size, anchor="start"))
        x += w
    return out


def document(width: int, height: int, title: str, body: list[str]) -> str:
    """A standalone SVG file (it opens by itself and as an ``<img>``)."""
    return "\n".join([
        f'<svg xmlns="http://www.w3.org/2000/svg" width="{width}" height="{height}" '
        f'viewBox="0 0 {width} {height}" font-family="{FONT}" role="img" aria-label="{esc(title)}">',
        f"<title>{esc(title)}</title>",
        f'<rect width="{width}" height="{height}" fill="#fff"/>',
        *body, "</svg>", ""])


def line_chart(x, y, ylabel: str, title: str, shaded=None, shaded_label: str = "", zero_line: bool = False,
               width: int = 600, height: int = 240) -> str:
    """A line of ``y`` (F,) over ``x`` (F,) increasing, NaN gaps left open, with the
    stretches where ``shaded`` (F,) bool is True shaded red across the axes (one
    stretch covers its frames +-0.5) and, with ``zero_line``, a dashed red line at 0
    (the y range then includes 0)."""
    x = np.asarray(x, float)
    y = np.asarray(y, float)
    finite = y[np.isfinite(y)]
    lo, hi = (float(finite.min()), float(finite.max())) if finite.size else (0.0, 1.0)
    if zero_line:
        lo, hi = min(lo, 0.0), max(hi, 0.0)
    if hi - lo < 1e-12 * max(1.0, abs(hi)):
        lo, hi = (lo - 1.0, hi + 1.0) if lo == 0 else (lo - abs(lo) * 0.1, hi + abs(hi) * 0.1)
    yt, ystep = nice_ticks(lo, hi)
    if len(x):
        x0, x1 = float(x[0]), float(x[-1])
    else:
        x0, x1 = 0.0, 1.0
    if x1 <= x0:
        x0, x1 = x0 - 0.5, x1 + 0.5
    xt, xstep = nice_ticks(x0, x1, target=7)
    xt = xt[(xt >= x0) & (xt <= x1)]
    ax = Axes(64, 26, width - 64 - 12, height - 26 - 40, (x0, x1), (float(yt[0]), float(yt[-1])))
    body = [text(width / 2, 16, title, size=12)]
    body += y_axis(ax, yt, [tick_label(t, ystep) for t in yt], ylabel)
    body += x_axis(ax, xt, [tick_label(t, xstep) for t in xt], "frame")
    if shaded is not None and np.any(shaded):
        for a, b in runs(shaded):
            left = max(float(ax.px(x[a] - 0.5)), ax.left)
            right = min(float(ax.px(x[b] + 0.5)), ax.right)
            body.append(f'<rect x="{num(left)}" y="{num(ax.top)}" width="{num(max(right - left, 0.5))}" '
                        f'height="{num(ax.height)}" fill="#e53e3e" fill-opacity="0.25"/>')
    if zero_line:
        yz = float(ax.py(0.0))
        body.append(f'<line x1="{num(ax.left)}" y1="{num(yz)}" x2="{num(ax.right)}" y2="{num(yz)}" '
                    f'stroke="#c62828" stroke-width="0.8" stroke-dasharray="4 3"/>')
    body.append(f'<path d="{line_path(ax, x, y)}" fill="none" stroke="#2b6cb0" stroke-width="1.2" '
                f'stroke-linejoin="round"/>')
    body.append(frame_box(ax))
    if shaded is not None and np.any(shaded):
        body += legend(ax.right - 6, ax.top + 6, [("#e53e3e", 0.25, shaded_label)])
    return document(width, height, title, body)
