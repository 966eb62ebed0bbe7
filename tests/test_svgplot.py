"""The SVG chart primitives of the report plots: round ticks, the per-pixel thinning of
long lines, runs of flagged frames, a document that parses."""

from __future__ import annotations

import xml.etree.ElementTree as ET

import numpy as np
import pytest

from retarget import svgplot


@pytest.mark.parametrize("lo, hi", [(0.0, 0.98), (-35.3, 45.1), (40, 159), (0, 5969), (1e-5, 3e-5), (2.5, 2.5),
                                    (-1e6, 3e6)])
def test_ticks_are_round_and_cover_the_range(lo, hi):
    ticks, step = svgplot.nice_ticks(lo, hi)
    assert ticks[0] <= lo + 1e-12 and ticks[-1] >= hi - 1e-12 and 3 <= len(ticks) <= 8
    mantissa = step / 10 ** np.floor(np.log10(step))
    assert min(abs(mantissa - m) for m in (1, 2, 5, 10)) < 1e-6
    labels = [svgplot.tick_label(v, step) for v in ticks]
    assert len(set(labels)) == len(labels)  # enough decimals to tell them apart
    assert all(abs(float(s) - v) <= step * 1e-6 for s, v in zip(labels, ticks))
    assert not any(s.startswith("-0") and float(s) == 0 for s in labels)


def test_envelope_keeps_each_columns_extremes_in_order():
    rng = np.random.default_rng(7)
    x = np.arange(10_000, dtype=float)
    y = rng.normal(size=10_000)
    keep = svgplot.envelope(x, y, 100)
    assert np.all(np.diff(keep) > 0) and len(keep) <= 400 and keep[0] == 0 and keep[-1] == 9_999
    col = np.minimum((x / x[-1] * 100).astype(int), 99)
    for c in range(100):  # an independent per-column min and max
        idx = np.flatnonzero(col == c)
        assert idx[np.argmin(y[idx])] in keep and idx[np.argmax(y[idx])] in keep
    assert np.array_equal(svgplot.envelope(x[:300], y[:300], 100), np.arange(300))  # few points: all


def test_runs_of_flagged_frames():
    assert svgplot.runs(np.array([0, 1, 1, 0, 1, 0, 0, 1], bool)) == [(1, 2), (4, 4), (7, 7)]
    assert svgplot.runs(np.zeros(4, bool)) == [] and svgplot.runs(np.ones(3, bool)) == [(0, 2)]


def test_a_chart_is_a_standalone_svg_with_escaped_text():
    text = svgplot.line_chart(np.arange(5), np.array([1.0, np.nan, 2.0, 3.0, np.nan]), 'a <b> & "c"', "t < 1",
                              shaded=np.array([0, 0, 1, 1, 0], bool), shaded_label="rolled back")
    root = ET.fromstring(text)
    assert root.tag == "{http://www.w3.org/2000/svg}svg" and root.get("aria-label") == "t < 1"
    assert 'a <b> & "c"' in {e.text for e in root.iter("{http://www.w3.org/2000/svg}text")}
    assert text.endswith("</svg>\n")
