"""The same clips on a Dask LocalCluster give the same outputs as the local runner."""

from __future__ import annotations

import json

import pytest

from retarget.pipeline import prepare, run_job
from retarget.pipeline.progress import NoProgress
from tests.test_runner import make_clips, outputs, pipeline

import distributed  # noqa: E402  (a dependency: dask[distributed])


@pytest.mark.slow
def test_dask_local_cluster_matches_local(tmp_path):
    make_clips(tmp_path)
    job = prepare(pipeline(tmp_path, "[feet]\nenabled = true\n"))  # the solver runs on the workers too
    local = run_job(job, tmp_path / "local", workers=1, progress=NoProgress)
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as cluster:
        remote = run_job(job, tmp_path / "dask", scheduler=cluster.scheduler_address, progress=NoProgress)
    assert local.exit_code == remote.exit_code == 1
    assert outputs(tmp_path / "dask") == outputs(tmp_path / "local")
    summary = json.loads((tmp_path / "dask" / "summary.json").read_text())
    assert summary["scheduler"].startswith("tcp://") and summary["workers"] is None
    statuses = [c["status"] for c in summary["clips"]]
    assert statuses == [c.status for c in local.clips]
    assert statuses[-1] == "failed" and all(s in ("ok", "review") for s in statuses[:-1])  # 02_09 is broken


def test_unreachable_scheduler_is_a_usage_error(tmp_path, monkeypatch):
    from retarget.errors import ConfigError
    from retarget.pipeline import executors

    monkeypatch.setenv(executors.SCHEDULER_TIMEOUT_ENV, "1")

    make_clips(tmp_path)
    job = prepare(pipeline(tmp_path))
    with pytest.raises(ConfigError, match="no Dask scheduler answered at tcp://127.0.0.1:1 within 1 s"):
        run_job(job, tmp_path / "o", scheduler="tcp://127.0.0.1:1", progress=NoProgress)
