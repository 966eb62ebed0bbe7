"""``--scheduler`` with an address that is not a Dask scheduler with workers: one line, exit 2,
within the stated timeouts (RETARGET_SCHEDULER_TIMEOUT, RETARGET_WORKERS_TIMEOUT; 1 s here)."""

from __future__ import annotations

import gc
import http.server
import socket
import socketserver
import threading
import time
import warnings

import pytest
from typer.testing import CliRunner

from retarget.cli.app import app
from retarget.errors import ConfigError
from retarget.pipeline import executors, prepare, run_job
from retarget.pipeline.progress import NoProgress
from tests.test_faults_disk import make_job

import distributed  # noqa: E402  (a dependency: dask[distributed])

TIMEOUT_S = 1.0
SLACK_S = 4.0  # thread and event-loop start, the CLI's own start-up


@pytest.fixture
def fast(monkeypatch):
    monkeypatch.setenv(executors.SCHEDULER_TIMEOUT_ENV, str(TIMEOUT_S))
    monkeypatch.setenv(executors.WORKERS_TIMEOUT_ENV, str(TIMEOUT_S))


def _serve(handle):
    """A TCP server on 127.0.0.1 calling ``handle(conn)`` per connection, in a daemon
    thread; returns its address and a function that closes it and every connection."""
    srv = socket.socket()
    srv.bind(("127.0.0.1", 0))
    srv.listen(8)
    kept = []

    def loop():
        while True:
            try:
                conn, _ = srv.accept()
            except OSError:
                return
            kept.append(conn)  # stays open: a silent server must not close on us
            handle(conn)

    def close():
        srv.close()
        for conn in kept:
            conn.close()

    threading.Thread(target=loop, daemon=True).start()
    return f"tcp://127.0.0.1:{srv.getsockname()[1]}", close


@pytest.fixture
def closed_port():
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()  # nothing listens there now
    return f"tcp://127.0.0.1:{port}"


@pytest.fixture
def garbage_server():
    def handle(conn):
        conn.sendall(b"\xff" * 64 + b"not a dask frame\n" * 8)

    address, close = _serve(handle)
    yield address
    close()


@pytest.fixture
def small_garbage_server():
    """Answers 8 bytes that read as a small frame count, then nothing: a reader would wait."""
    def handle(conn):
        conn.sendall((1).to_bytes(8, "little"))

    address, close = _serve(handle)
    yield address
    close()


@pytest.fixture
def silent_server():
    address, close = _serve(lambda conn: None)
    yield address
    close()


@pytest.fixture
def http_server(tmp_path):
    class Quiet(http.server.SimpleHTTPRequestHandler):
        def log_message(self, *args):  # not on the test's stderr
            return

    srv = socketserver.ThreadingTCPServer(("127.0.0.1", 0), Quiet)
    srv.daemon_threads = True
    threading.Thread(target=srv.serve_forever, daemon=True).start()
    yield f"tcp://127.0.0.1:{srv.server_address[1]}"
    srv.shutdown()
    srv.server_close()


@pytest.fixture(scope="module")
def job_file(tmp_path_factory):
    return make_job(tmp_path_factory.mktemp("sched"))


def run_cli(job_file, out, address):
    # Sockets that earlier tests left to the garbage collector are collected now, not
    # while the CLI prints every warning as a line of its own.
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ResourceWarning)
        gc.collect()
    t0 = time.monotonic()
    res = CliRunner().invoke(app, ["run", str(job_file), "--out", str(out), "--scheduler", address])
    return res, time.monotonic() - t0


def assert_one_line_exit_2(res, seconds: float, limit: float, *expect: str) -> str:
    assert res.exit_code == 2, res.output
    assert seconds < limit, f"took {seconds:.1f} s"
    lines = [ln for ln in res.output.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("error: --scheduler: "), res.output
    for text in expect:
        assert text in lines[0], lines[0]
    return lines[0]


@pytest.mark.parametrize("server", ["closed_port", "silent_server", "http_server", "small_garbage_server"])
def test_nothing_dask_answering_is_exit_2_within_the_connect_timeout(request, fast, job_file, tmp_path, server):
    address = request.getfixturevalue(server)
    res, seconds = run_cli(job_file, tmp_path / "o", address)
    assert_one_line_exit_2(res, seconds, TIMEOUT_S + SLACK_S,
                           f"no Dask scheduler answered at {address} within 1 s (RETARGET_SCHEDULER_TIMEOUT)")
    assert not (tmp_path / "o" / "summary.json").exists()


def test_garbage_bytes_are_not_a_scheduler(fast, job_file, tmp_path, garbage_server):
    res, seconds = run_cli(job_file, tmp_path / "o", garbage_server)
    line = assert_one_line_exit_2(res, seconds, TIMEOUT_S + SLACK_S, f"{garbage_server} is not a Dask scheduler")
    assert "Traceback" not in res.output and "EiB" not in line


def test_a_scheduler_without_workers_is_exit_2_after_the_workers_timeout(fast, job_file, tmp_path):
    with distributed.LocalCluster(n_workers=0, processes=False, dashboard_address=None) as cluster:
        address = cluster.scheduler_address
        res, seconds = run_cli(job_file, tmp_path / "o", address)
    line = assert_one_line_exit_2(res, seconds, 2 * TIMEOUT_S + SLACK_S,
                                  f"the Dask scheduler at {address} has no workers: none joined within 1 s "
                                  "(RETARGET_WORKERS_TIMEOUT)")
    assert f"dask worker {address}" in line
    assert seconds >= TIMEOUT_S  # it did wait for a worker


def test_a_worker_address_is_not_a_scheduler(fast, job_file, tmp_path):
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=False,
                                  dashboard_address=None) as cluster:
        address = next(iter(cluster.scheduler_info["workers"]))
        res, seconds = run_cli(job_file, tmp_path / "o", address)
    assert_one_line_exit_2(res, seconds, TIMEOUT_S + SLACK_S, f"{address} is not a Dask scheduler: it answered as "
                                                              "a Dask Worker")


def test_a_bad_timeout_value_names_the_variable(monkeypatch, job_file, tmp_path, closed_port):
    monkeypatch.setenv(executors.SCHEDULER_TIMEOUT_ENV, "soon")
    job = prepare(job_file)
    with pytest.raises(ConfigError, match="RETARGET_SCHEDULER_TIMEOUT: must be a number of seconds > 0, got 'soon'"):
        run_job(job, tmp_path / "o", scheduler=closed_port, progress=NoProgress)


def test_default_timeouts_are_the_documented_ones(monkeypatch):
    monkeypatch.delenv(executors.SCHEDULER_TIMEOUT_ENV, raising=False)
    assert executors._seconds_from_env(executors.SCHEDULER_TIMEOUT_ENV, executors.SCHEDULER_TIMEOUT) == 10.0
    assert executors.WORKERS_TIMEOUT == 60.0
    monkeypatch.setenv(executors.WORKERS_TIMEOUT_ENV, "2.5")
    assert executors._seconds_from_env(executors.WORKERS_TIMEOUT_ENV, executors.WORKERS_TIMEOUT) == 2.5
