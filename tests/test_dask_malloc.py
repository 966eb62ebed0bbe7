"""Dask workers get glibc's malloc thresholds back (executors.numpy_malloc)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

# An allocation pattern of the solver: arrays of ~1.6 MB made and freed over and over.
_LOOP = r'''
import resource, sys
import numpy as np
sys.path.insert(0, sys.argv[2])
if sys.argv[1] == "tuned":
    from retarget.pipeline.executors import numpy_malloc
    assert numpy_malloc()
r0 = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
for _ in range(300):
    a = np.ones((200, 1000)); b = a * 2.0; del a, b
print(resource.getrusage(resource.RUSAGE_SELF).ru_minflt - r0)
'''


def _page_faults(mode: str, env: dict) -> int:
    out = subprocess.run([sys.executable, "-c", _LOOP, mode, str(ROOT)], env=env, capture_output=True, text=True,
                         check=True)
    return int(out.stdout.split()[-1])


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc's mallopt")
def test_a_dask_nanny_trim_threshold_is_undone():
    env = {**os.environ, "MALLOC_TRIM_THRESHOLD_": "65536"}  # what Dask's nanny sets in every worker
    plain, tuned = _page_faults("plain", env), _page_faults("tuned", env)
    assert tuned * 20 < plain, (plain, tuned)  # every array's pages faulted in anew, or not


def test_without_such_a_setting_nothing_changes(monkeypatch):
    from retarget.pipeline import executors

    for k in ("MALLOC_TRIM_THRESHOLD_", "MALLOC_MMAP_THRESHOLD_", "MALLOC_TOP_PAD_"):
        monkeypatch.delenv(k, raising=False)
    executors.numpy_malloc.cache_clear()
    try:
        assert executors.numpy_malloc() is False
    finally:
        executors.numpy_malloc.cache_clear()


def test_dask_tasks_tune_then_run(monkeypatch):
    from retarget.pipeline import executors

    calls = []
    monkeypatch.setattr(executors, "numpy_malloc", lambda: calls.append("tuned"))
    assert executors.on_dask_worker(lambda t: calls.append(t) or "done", "clip") == "done"
    assert calls == ["tuned", "clip"]
