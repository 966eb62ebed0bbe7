"""Where a job's clips run: this process plus a local ``spawn`` process pool, or a Dask cluster.

An executor takes the clips still to run, a clip function ``run(task) -> ClipSummary``
(picklable: the runner's ``run_clip`` with the job's configuration bound) and a *sink*
for the results, and returns when every clip has been handed to the sink. The sink
(``runner._Sink``) is called with each finished clip's summary:

- ``sink(s)``: a clip that ran in this process or came back from Dask (its report
  plots are checked, then it is recorded);
- ``sink.record(s)`` from the pool's feeder thread, then ``sink.draw_plots(s)`` from
  this process's main thread, between its own clips (it may return ``s`` failed);
- ``sink.lost(task, reason)``: the summary of a clip whose worker process died twice
  (its outputs are removed).

Clips are handed out as workers free up (one running per process locally, ``2 x`` the
cluster's threads on Dask) and results are taken as they complete, so memory does not
grow with the number of clips.
"""

from __future__ import annotations

import collections
import concurrent.futures as cf
import contextlib
import functools
import gc
import math
import multiprocessing
import os
import queue
import sys
import threading
import warnings

from ..errors import ConfigError
from . import stages
from .config import PipelineConfig
from .summary import one_line

# How long --scheduler waits [s] for a Dask scheduler to answer (connect and handshake),
# and then for its first worker; the environment variables override them.
SCHEDULER_TIMEOUT_ENV, SCHEDULER_TIMEOUT = "RETARGET_SCHEDULER_TIMEOUT", 10.0
WORKERS_TIMEOUT_ENV, WORKERS_TIMEOUT = "RETARGET_WORKERS_TIMEOUT", 60.0


# ------------------------------------------------------------------- local
class _TaskList:
    """The clips still to start (largest first), shared by the threads that hand them out.

    ``take()`` gives the largest clip left, ``take(smallest=True)`` the smallest: this
    process, which also checks every finished clip's plots, takes the small ones, so it
    is never long away from that queue and the spawned workers get the long clips.
    """

    def __init__(self, tasks):
        self._left = collections.deque(tasks)
        self._lock = threading.Lock()

    def take(self, smallest: bool = False):
        with self._lock:
            if not self._left:
                return None
            return self._left.pop() if smallest else self._left.popleft()

    def close(self) -> None:
        with self._lock:
            self._left.clear()


def run_local(tasks, run, cfg: PipelineConfig, workers: int, sink) -> None:
    """``run`` each of ``tasks`` on ``workers`` processes: this one and ``workers - 1`` spawned ones.

    This process is one of the workers. Its main thread (the one that owns its GL
    context when previews are rendered) runs clips and, between them, draws the report
    plots of the clips the pool finished; a feeder thread keeps each spawned process
    busy with one clip. Both hand out clips on demand from one size-sorted list: the
    pool takes the largest left, this process the smallest. A spawned process costs
    ~0.2 s to start and import; this one has paid that already. The spawned processes
    start with the obstacles this one loaded (no trimesh import, no mesh file read), and
    every process runs its native thread pools on ``cores // workers`` threads
    (:func:`native_threads`).
    """
    todo = _TaskList(tasks)
    if workers <= 1:
        while (t := todo.take()) is not None:
            sink(run(t))
        return
    to_draw: queue.SimpleQueue = queue.SimpleQueue()  # pool results whose plots are not drawn yet; None: no more

    def from_pool(s) -> None:
        sink.record(s)
        to_draw.put(s)

    pool_done = False

    def draw_pool_plots(wait: bool) -> None:
        """Draw the plots of the pool's finished clips: those in so far, or (``wait``)
        every one until the pool's last clip is in."""
        nonlocal pool_done
        while not pool_done and (wait or not to_draw.empty()):
            s = to_draw.get()
            pool_done = s is None
            if s is not None:
                sink.draw_plots(s)

    errors: list[BaseException] = []
    feeder = threading.Thread(target=_feed_pool, name="retarget-pool-feeder", daemon=True,
                              args=(workers - 1, todo, run, cfg, from_pool, to_draw, errors, sink.lost,
                                    _loaded_obstacles(cfg)))
    with native_threads(max(1, (os.cpu_count() or 1) // workers)):
        feeder.start()
        try:
            while True:
                draw_pool_plots(wait=False)
                if (t := todo.take(smallest=True)) is None:
                    break
                sink(run(t))
            draw_pool_plots(wait=True)
        finally:
            todo.close()  # after an error here the feeder starts nothing new and ends when its clips do
            feeder.join()
    if errors:
        raise errors[0]


# The thread pools of native code a clip may use: libigl's (mesh distance queries; all
# cores by default), Mesa llvmpipe's (previews), OpenMP's and the BLAS libraries'.
NATIVE_THREAD_VARS = ("IGL_NUM_THREADS", "LP_NUM_THREADS", "OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS",
                      "MKL_NUM_THREADS")


@contextlib.contextmanager
def native_threads(n: int):
    """Size the native thread pools to ``n`` threads per process while several worker
    processes share the machine, so that they do not oversubscribe its cores.

    Sets each of :data:`NATIVE_THREAD_VARS` that is not set already (a value the user
    set is kept) for the block, then removes it again. The spawned workers inherit the
    values from their start; in this process they hold for libraries not yet started
    (libigl reads its variable at its first parallel query, once per process).
    """
    added = [k for k in NATIVE_THREAD_VARS if k not in os.environ]
    for k in added:
        os.environ[k] = str(n)
    try:
        yield
    finally:
        for k in added:
            os.environ.pop(k, None)


WORKER_DIED = ("its worker process died while running it, twice (killed for lack of memory? "
               "a crash in native code?)")


def _loaded_obstacles(cfg: PipelineConfig):
    """The job's obstacles as loaded in this process (validation loaded them already), for
    the pool's workers; None when they no longer load (each clip then fails with why)."""
    try:
        return stages.obstacles(cfg)
    except (ConfigError, OSError):
        return None


def _pool(slots: int, cfg: PipelineConfig, obstacles) -> cf.ProcessPoolExecutor:
    """``slots`` spawned worker processes; each starts with this process's loaded
    obstacles (when given) instead of loading the mesh files with trimesh again."""
    init = dict(initializer=stages.preload_obstacles, initargs=(cfg, obstacles)) if obstacles else {}
    return cf.ProcessPoolExecutor(max_workers=slots, mp_context=multiprocessing.get_context("spawn"), **init)


def _feed_pool(slots, todo, run, cfg, collect, to_draw, errors, lost, obstacles) -> None:
    """Keep ``slots`` spawned processes busy, one clip each; ``collect`` each result.

    When a worker process dies (the OS killed it, native code crashed), the pool is
    broken: the clips it was running go back to the front of the list and a new pool
    takes over. A clip that was running in two broken pools is recorded as failed
    (``lost(task, WORKER_DIED)`` gives its summary).
    """
    deaths: collections.Counter = collections.Counter()
    again: list = []  # clips to run again after their pool broke

    def outcome(f, task) -> None:
        if not isinstance(f.exception(), cf.process.BrokenProcessPool):
            res = f.result()
            collect(res.again(worker_deaths=deaths[task.name]) if deaths[task.name] else res)
            return
        deaths[task.name] += 1
        if deaths[task.name] < 2:
            again.append(task)
            return
        collect(lost(task, WORKER_DIED))

    try:
        while True:
            with _pool(slots, cfg, obstacles) as pool:
                running: dict = {}
                while True:
                    while len(running) < slots and (t := again.pop() if again else todo.take()) is not None:
                        running[pool.submit(run, t)] = t
                    if not running:
                        return
                    done, _ = cf.wait(running, return_when=cf.FIRST_COMPLETED)
                    broken = any(isinstance(f.exception(), cf.process.BrokenProcessPool) for f in done)
                    if broken:
                        done, _ = cf.wait(running)  # a broken pool ends every clip it holds
                    for f in done:
                        outcome(f, running.pop(f))
                    if broken:
                        break  # on to a new pool
    except BaseException as e:  # an error while collecting, an interrupt: the main thread re-raises it
        errors.append(e)
        todo.close()
    finally:
        to_draw.put(None)


# ------------------------------------------------------------------- Dask
def _seconds_from_env(name: str, default: float) -> float:
    """A timeout [s] from environment variable ``name`` (a number > 0), else ``default``."""
    text = os.environ.get(name, "").strip()
    if not text:
        return default
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not (math.isfinite(value) and value > 0):
        raise ConfigError(name, f"must be a number of seconds > 0, got {text!r}", value=text)
    return value


async def _identify(address: str, seconds: float) -> dict:
    """The ``identity`` reply of whatever listens at ``address`` (a Dask scheduler says
    ``{"type": "Scheduler", ...}``), all within ``seconds``. Connecting alone is not
    enough: a server that accepts and then says nothing (or HTTP) would hang the client."""
    import asyncio  # here, not at the top: it costs every `retarget run` ~40 ms of start-up

    from distributed import Security
    from distributed.comm import connect

    # the client's TLS settings from the Dask configuration, as Client itself would use (tls://)
    tls = Security().get_connection_args("client")

    async def ask():
        comm = await connect(address, timeout=seconds, **tls)
        try:
            await comm.write({"op": "identity"})
            return await comm.read()
        finally:
            comm.abort()

    return await asyncio.wait_for(ask(), seconds)


def _identify_quietly(address: str, seconds: float) -> dict:
    """:func:`_identify` on an event loop of its own. A connection cut off by the timeout
    in the middle of its handshake is left to the garbage collector by distributed; it is
    collected here, so no ResourceWarning about it turns up later in the job."""
    import asyncio  # only --scheduler needs it (see _identify)

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ResourceWarning)
        try:
            return asyncio.run(_identify(address, seconds))
        finally:
            gc.collect()


def _dask_client(distributed, address: str):
    """A Client of the Dask scheduler at ``address`` that has at least one worker.

    Anything else is a ConfigError (CLI exit 2) within the timeouts: nothing answering
    (a closed port, a silent or HTTP server) within ``RETARGET_SCHEDULER_TIMEOUT``
    seconds (default 10), a reply that is not a scheduler's (garbage bytes, a worker), or
    no worker within ``RETARGET_WORKERS_TIMEOUT`` seconds (default 60).
    """
    connect_s = _seconds_from_env(SCHEDULER_TIMEOUT_ENV, SCHEDULER_TIMEOUT)
    workers_s = _seconds_from_env(WORKERS_TIMEOUT_ENV, WORKERS_TIMEOUT)
    import asyncio  # only --scheduler needs it (see _identify)

    # In a thread of its own: asyncio.run needs a thread without a running event loop.
    with cf.ThreadPoolExecutor(1) as ex:
        fut = ex.submit(_identify_quietly, address, connect_s)
        try:
            reply = fut.result()
        except (TimeoutError, asyncio.TimeoutError, OSError) as e:
            timed_out = isinstance(e, TimeoutError) or "timed out" in str(e).lower()
            detail = "" if timed_out or not str(e) else f": {one_line(e)}"  # e.g. an unknown host name
            raise ConfigError("--scheduler", f"no Dask scheduler answered at {address} within {connect_s:g} s "
                                             f"({SCHEDULER_TIMEOUT_ENV}){detail}", value=address) from None
        except Exception as e:  # bytes that do not decode as Dask messages, a malformed address
            raise ConfigError("--scheduler", f"{address} is not a Dask scheduler: {one_line(e)}",
                              value=address) from None
    kind = reply.get("type") if isinstance(reply, dict) else None
    if kind != "Scheduler":
        what = f"a Dask {kind}" if isinstance(kind, str) else "something else"
        raise ConfigError("--scheduler", f"{address} is not a Dask scheduler: it answered as {what}",
                          value=address)
    try:
        client = distributed.Client(address, timeout=f"{connect_s}s")
    except Exception as e:
        raise ConfigError("--scheduler", f"cannot connect to the Dask scheduler at {address}: {one_line(e)}",
                          value=address) from None
    try:
        client.wait_for_workers(1, timeout=workers_s)
    except TimeoutError:
        client.close()
        raise ConfigError("--scheduler", f"the Dask scheduler at {address} has no workers: none joined within "
                                         f"{workers_s:g} s ({WORKERS_TIMEOUT_ENV}); start one with "
                                         f"'dask worker {address}'", value=address) from None
    except BaseException:
        client.close()
        raise
    return client


def run_dask(tasks, run, address: str, sink) -> None:
    """``run`` each of ``tasks`` on the Dask cluster whose scheduler is at ``address``
    (:func:`_dask_client`), ``2 x`` its threads at a time; each result to ``sink``."""
    try:
        import distributed
    except ImportError:
        raise ConfigError("--scheduler", "needs dask distributed: pip install 'dask[distributed]'") from None
    client = _dask_client(distributed, address)
    try:
        n = max(1, sum(client.nthreads().values()))
        it = iter(tasks)
        first = [client.submit(on_dask_worker, run, t, pure=False) for _, t in zip(range(2 * n), it)]
        ac = distributed.as_completed(first)
        for fut in ac:
            res = fut.result()
            fut.release()
            nxt = next(it, None)
            if nxt is not None:
                ac.add(client.submit(on_dask_worker, run, nxt, pure=False))
            sink(res)
    finally:
        client.close()


def on_dask_worker(run, task):
    """``run(task)`` in a Dask worker process, its allocator tuned first (:func:`numpy_malloc`)."""
    numpy_malloc()
    return run(task)


#: glibc ``mallopt`` parameters (malloc.h) and the values set: the largest that glibc's
#: own dynamic thresholds reach on 64-bit Linux (an array up to 32 MiB comes from the
#: heap and freed memory goes back to the system once 64 MiB are free at its top)
_M_TRIM_THRESHOLD, _M_MMAP_THRESHOLD = -1, -3
_TRIM_BYTES, _MMAP_BYTES = 64 << 20, 32 << 20


@functools.lru_cache(maxsize=1)
def numpy_malloc() -> bool:
    """Give glibc's malloc thresholds for numpy back to this process when its environment
    fixed them (``MALLOC_TRIM_THRESHOLD_`` and friends: Dask's nanny starts every worker
    with ``MALLOC_TRIM_THRESHOLD_=65536``). A fixed threshold turns off glibc's dynamic
    ones, so every array over 128 KiB is mapped and unmapped again and its pages are
    faulted in anew: a feet clip spent 25% of its CPU in the kernel and ran 1.36x longer
    (docs/pipeline.md, "Dask"). Once per process; returns whether it changed anything.
    """
    if not sys.platform.startswith("linux") or not any(
            k in os.environ for k in ("MALLOC_TRIM_THRESHOLD_", "MALLOC_MMAP_THRESHOLD_", "MALLOC_TOP_PAD_")):
        return False
    import ctypes

    mallopt = getattr(ctypes.CDLL(None), "mallopt", None)  # glibc's; absent elsewhere
    if mallopt is None:
        return False
    return bool(mallopt(_M_MMAP_THRESHOLD, _MMAP_BYTES)) and bool(mallopt(_M_TRIM_THRESHOLD, _TRIM_BYTES))
