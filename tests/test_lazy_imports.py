"""What a clip costs a worker process in imports: a feet job loads no scipy, no plotting
or rendering library and no CLI framework; the feet floor that replaced scipy's
percentile filter gives its numbers exactly."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from retarget import feet

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize("n, window, percentile", [(2000, 120, 5.0), (9000, 61, 37.5), (50, 20, 0.0),
                                                   (300, 240, 100.0), (5000, 4095, 5.0), (4097, 7, 50.0)])
def test_the_feet_floor_is_scipys_percentile_filter(n, window, percentile):
    from scipy.ndimage import percentile_filter

    rng = np.random.default_rng(n)
    height = rng.normal(size=n).cumsum() * 0.01
    height[::7] = height[3]  # ties
    expected = percentile_filter(height, percentile, size=window | 1, mode="nearest")
    assert np.array_equal(feet._floor(height, window, percentile), expected)


def test_a_feet_clip_loads_no_scipy_plotting_rendering_or_cli_library(tmp_path):
    # nor the previews' scene code or the obstacles' (a job without them never needs either)
    code = ("import sys\n"
            "from retarget.pipeline import prepare\n"
            "from retarget.pipeline.runner import run_clip\n"
            f"job = prepare({str(ROOT / 'pipelines' / 'foot_skate.toml')!r})\n"
            f"s = run_clip(job.tasks[0], job.config, {str(tmp_path)!r})\n"
            "heavy = ('scipy', 'matplotlib', 'trimesh', 'pyrender', 'typer', 'pydantic', 'asyncio', 'dask',\n"
            "         'retarget.render.scene', 'retarget.render.backend', 'retarget.obstacles')\n"
            "print(s.status, s.frames, *[m for m in heavy if m in sys.modules])\n")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    words = done.stdout.split()
    assert len(words) >= 2 and words[0] in ("ok", "review") and int(words[1]) > 0, done.stdout + done.stderr
    assert words[2:] == [], f"loaded: {words[2:]}"
