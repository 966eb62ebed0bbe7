"""The output folder as a place we share with the user: one run at a time, nothing
written through a link out of it, nothing deleted that is not ours.

- :class:`RunLock`: ``OUT/.retarget.lock`` holds the running job's pid, host, start
  time and token. A second run into the same folder stops with :class:`OutLocked` (a
  ConfigError: exit 2) naming the holder. The lock of a run that is gone (same host, its
  process no longer running) is taken over; one from another host is not, as its
  process cannot be checked from here.
- Temp files of atomic writes carry the run's token in their name
  (:func:`retarget.atomic.temp_prefix`); :func:`sweep_temporaries` deletes exactly those
  of given tokens: this run's, and those of a dead run whose lock it took over.
- :func:`refuse_links`: before the first clip, every path the job will write is checked:
  a symlink inside OUT is followed only when it stays inside OUT, and no output file is
  itself a symlink (a write would land wherever it points).
- :func:`remove_preview`, :func:`remove_plots`: delete our own files there, by name.
"""

from __future__ import annotations

import errno
import functools
import json
import os
import secrets
import socket
import tempfile
import time
import warnings
from dataclasses import dataclass
from pathlib import Path

from .. import clips
from ..atomic import TEMP_RE, TEMP_TOKEN_RE, new_file_mode, temp_prefix, temp_token_of
from ..errors import ConfigError
from ..render.files import FRAME_RE, SHEET_NAME, VIDEO_NAME
from ..report_html import CLEARANCE_PLOT, ERROR_PLOT, FEET_PLOT, INDEX_NAME, OLD_PLOTS, PLOTS_DIR
from .outputs import MARKER, inside

LOCK_NAME = ".retarget.lock"
SUMMARY_NAME = "summary.json"
PREVIEW_DIR = "preview"
PREVIEW_FILES = (VIDEO_NAME, SHEET_NAME)
PLOT_FILES = (ERROR_PLOT, CLEARANCE_PLOT, FEET_PLOT) + tuple(OLD_PLOTS)  # and what earlier versions drew
_READ_TRIES = 20  # x 50 ms: how long a lock that is being written may stay unreadable

MSG_HELD = ("{out} is in use by another run (pid {pid} on this host, started {started}; lock file {lock}): "
            "wait for it to end")
MSG_HELD_ELSEWHERE = ("{out} is in use by another run (pid {pid} on host {host}, started {started}; lock file {lock}); "
                      "a run on another host is not checked from here: if it is no longer running, delete {lock}")
MSG_NOT_A_LOCK = "{lock} is not a lock file of this program; if no run is using {out}, delete it"
MSG_UNREADABLE = "cannot read the lock file {lock}: {why}; if no run is using {out}, delete it"
MSG_RACE = "could not take the lock {lock}: other runs keep taking it"
MSG_CANNOT_LOCK = "cannot write the lock file {lock}: {why}"
MSG_TOOK_OVER = "{out}: took over the lock of a run that is no longer running (pid {pid}, started {started})"


# ------------------------------------------------------------------- the lock
@dataclass(frozen=True)
class Holder:
    """Who holds a lock: process id, host name, start time (UTC, ISO 8601), the run's
    temp-file token, and the process's start time as the kernel counts it (``/proc``;
    tells a reused pid apart; None where there is no ``/proc``)."""

    pid: int
    host: str
    started: str
    token: str
    proc_start: str | None = None

    def to_json(self) -> bytes:
        return (json.dumps({"program": "retarget run", "pid": self.pid, "host": self.host, "started": self.started,
                            "token": self.token, "proc_start": self.proc_start}, indent=1) + "\n").encode()

    @classmethod
    def from_json(cls, raw: bytes) -> "Holder | None":
        """The holder a lock file names, or None when it is not a lock of ours (or half written)."""
        try:
            d = json.loads(raw)
        except ValueError:
            return None
        if not isinstance(d, dict):
            return None
        pid, host, started, token, start = (d.get(k) for k in ("pid", "host", "started", "token", "proc_start"))
        if (isinstance(pid, bool) or not isinstance(pid, int) or pid <= 0 or not isinstance(host, str)
                or not isinstance(started, str) or not isinstance(token, str) or not TEMP_TOKEN_RE.match(token)
                or not (start is None or isinstance(start, str))):
            return None
        return cls(pid, host, started, token, start)


class OutLocked(ConfigError):
    """``--out`` is in use by another run (``holder``; None when the lock file is not readable)."""

    def __init__(self, message: str, out, holder: Holder | None = None):
        super().__init__("--out", message, value=str(out))
        self.holder = holder


class StaleLockWarning(UserWarning):
    """The lock of a run that is no longer running was taken over."""


def _proc_stat(pid: int) -> tuple[str, str] | None:
    """(state, start time [clock ticks after boot]) of process ``pid`` from ``/proc``;
    None if there is no such process or no ``/proc``."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    fields = stat[stat.rfind(")") + 2:].split()  # the name in (...) may hold spaces
    return (fields[0], fields[19]) if len(fields) > 19 else None


def _proc_start(pid: int) -> str | None:
    stat = _proc_stat(pid)
    return stat[1] if stat is not None else None


def _same_process(h: Holder) -> bool:
    """Whether the existing process ``h.pid`` is the one that took the lock: not a zombie,
    and (where ``/proc`` tells) started when the lock says."""
    stat = _proc_stat(h.pid)
    if stat is None:
        return True  # no /proc: that the pid exists is all we can tell
    state, start = stat
    return state != "Z" and (h.proc_start is None or start == h.proc_start)


def _running(h: Holder) -> bool:
    """Whether the process of a lock taken on this host still runs (a zombie does not;
    a pid now used by another process does not)."""
    if os.name == "nt":
        return True  # os.kill(pid, 0) would send that process a Ctrl-C there: never taken over automatically
    try:
        os.kill(h.pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # another user's process: it exists
        return _same_process(h)
    return _same_process(h)


def _held_message(path: Path, h: Holder, here: str) -> str:
    return (MSG_HELD if h.host == here else MSG_HELD_ELSEWHERE).format(
        out=path.parent, pid=h.pid, host=h.host, started=h.started, lock=path)


class RunLock:
    """``OUT/.retarget.lock`` for the length of a run: ``with RunLock(out) as lock: ...``.

    The lock file is written whole under a temp name and then hard-linked to its place,
    which fails when a lock is there already (on a file system without hard links it is
    created with O_EXCL). ``token`` is this run's temp-file token; ``dead_tokens`` those of
    dead runs whose locks were taken over (their temp files may be deleted).
    """

    def __init__(self, out):
        self.out = Path(out)
        self.path = self.out / LOCK_NAME
        self.token = secrets.token_hex(6)
        self.dead_tokens: set[str] = set()
        self.held = False

    def __enter__(self) -> "RunLock":
        return self.acquire()

    def __exit__(self, *exc) -> bool:
        self.release()
        return False

    def acquire(self) -> "RunLock":
        """Take the lock (making the folder if need be) or raise OutLocked naming its holder."""
        self.out.mkdir(parents=True, exist_ok=True)
        here = socket.gethostname()
        me = Holder(os.getpid(), here, time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()), self.token,
                    _proc_start(os.getpid()))
        for _ in range(10):  # each turn ends with the lock ours, an error, or a lock that just went away
            try:
                created = self._create(me.to_json())
            except OSError as e:  # a full disk, a read-only folder: nothing can run here
                raise ConfigError("--out", MSG_CANNOT_LOCK.format(lock=self.path, why=e.strerror or e),
                                  value=str(self.out)) from None
            if created:
                self.held = True
                return self
            holder = self._read()
            if holder is None:
                continue
            if holder.host == here and not _running(holder):
                self._take_over(holder)
                continue
            raise OutLocked(_held_message(self.path, holder, here), self.out, holder)
        raise OutLocked(MSG_RACE.format(lock=self.path), self.out)

    def release(self) -> None:
        """Delete the lock file if it is still ours."""
        if not self.held:
            return
        self.held = False
        try:
            holder = Holder.from_json(self.path.read_bytes())
        except OSError:
            return  # gone already (deleted by hand)
        if holder is not None and holder.token == self.token:
            self.path.unlink(missing_ok=True)

    def _temp(self, data: bytes) -> Path:
        fd, tmp = tempfile.mkstemp(prefix=temp_prefix(LOCK_NAME, self.token), suffix=".tmp", dir=self.out)
        try:
            with os.fdopen(fd, "wb") as f:
                os.fchmod(f.fileno(), new_file_mode())
                f.write(data)
                f.flush()
                os.fsync(f.fileno())
        except BaseException:
            os.unlink(tmp)
            raise
        return Path(tmp)

    def _create(self, data: bytes) -> bool:
        """Put a lock holding ``data`` in place; False when there is one already."""
        tmp = self._temp(data)
        try:
            os.link(tmp, self.path)
            return True
        except FileExistsError:
            return False
        except OSError as e:
            if e.errno not in (errno.EPERM, errno.EOPNOTSUPP, errno.ENOTSUP, errno.EMLINK, errno.ENOSYS):
                raise
        finally:
            tmp.unlink(missing_ok=True)
        try:  # no hard links here: create it exclusively (a reader may see it half written: _read waits)
            fd = os.open(self.path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, new_file_mode())
        except FileExistsError:
            return False
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        return True

    def _read(self) -> Holder | None:
        """The lock's holder; None when the lock went away meanwhile."""
        for _ in range(_READ_TRIES):
            try:
                raw = self.path.read_bytes()
            except FileNotFoundError:
                return None
            except OSError as e:
                raise OutLocked(MSG_UNREADABLE.format(lock=self.path, why=e.strerror, out=self.out), self.out) from None
            holder = Holder.from_json(raw)
            if holder is not None:
                return holder
            time.sleep(0.05)
        raise OutLocked(MSG_NOT_A_LOCK.format(lock=self.path, out=self.out), self.out)

    def _take_over(self, stale: Holder) -> None:
        """Remove the lock of ``stale``, a run that is gone, unless another run took it first."""
        grave = self.out / f"{temp_prefix(LOCK_NAME, self.token)}stale.tmp"
        try:
            os.rename(self.path, grave)  # atomic: of two runs taking over, one moves the stale lock
        except FileNotFoundError:
            return
        try:
            moved = Holder.from_json(grave.read_bytes())
            if moved != stale:
                # a live run's lock, put in place after we read the stale one: give it back
                try:
                    os.link(grave, self.path)
                except FileExistsError:
                    return  # a third run holds it now: the next turn names that one
                except OSError:  # no hard links on this file system
                    os.rename(grave, self.path)
                return
        finally:
            grave.unlink(missing_ok=True)
        self.dead_tokens.add(stale.token)
        warnings.warn(StaleLockWarning(MSG_TOOK_OVER.format(out=self.out, pid=stale.pid, started=stale.started)),
                      stacklevel=3)


def lock_token(out) -> str | None:
    """The token of the run holding ``OUT``'s lock (None: no lock of ours there)."""
    try:
        holder = Holder.from_json((Path(out) / LOCK_NAME).read_bytes())
    except OSError:
        return None
    return holder.token if holder is not None else None


def with_run_token(run_clip):
    """Decorate a clip task ``f(task, cfg, out, ...)``: the temp files it writes carry the
    token of the run holding ``out``'s lock, in whichever process or thread it runs."""
    @functools.wraps(run_clip)
    def task(t, cfg, out, *args, **kwargs):
        with temp_token_of(lock_token(out)):
            return run_clip(t, cfg, out, *args, **kwargs)
    return task


# ------------------------------------------------------------------- temp files
def _entries(folder: Path) -> dict:
    """``{name: os.DirEntry}`` of a folder (one directory read; {} when it is not one)."""
    try:
        with os.scandir(folder) as it:
            return {e.name: e for e in it}
    except (FileNotFoundError, NotADirectoryError):
        return {}


def sweep_temporaries(out: Path, tokens) -> list[Path]:
    """Delete the temp files named with one of ``tokens`` in the folders a job writes in
    (OUT, each clip folder, its preview/ and plots/; no link followed); returns them. A
    file of any other name, or of another run's token, is left alone."""
    tokens = set(tokens)
    removed = []
    if not tokens:
        return removed

    def sweep(entries: dict) -> None:
        for e in entries.values():
            m = TEMP_RE.match(e.name)
            if m and m["token"] in tokens and e.is_file(follow_symlinks=False):
                os.unlink(e.path)
                removed.append(Path(e.path))

    top = _entries(Path(out))
    sweep(top)
    for d in top.values():
        if d.is_dir(follow_symlinks=False):
            inner = _entries(Path(d.path))
            sweep(inner)
            for sub in (PREVIEW_DIR, PLOTS_DIR):
                if sub in inner and inner[sub].is_dir(follow_symlinks=False):
                    sweep(_entries(Path(inner[sub].path)))
    return removed


# ------------------------------------------------------------------- links
def is_preview_file(name: str) -> bool:
    """A file name a preview writes: ``frame_NNNNN.png``, ``preview.mp4``, ``contact_sheet.png``."""
    return name in PREVIEW_FILES or bool(FRAME_RE.match(name))


def is_plot_file(name: str) -> bool:
    return name in PLOT_FILES


def clip_files(name: str) -> tuple:
    """The files a clip writes in its own folder (besides preview/ and plots/)."""
    return clips.output_names(name) + ("report.json", "pipeline.toml", MARKER)


def _check_links(out: Path, entries: dict, ours) -> None:
    """:func:`inside` for each symlink among ``entries`` whose name is ``ours`` (an entry
    that is no link lies where its folder does, which is checked already)."""
    for e in entries.values():
        if e.is_symlink() and ours(e.name):
            inside(out, Path(e.path))


def refuse_links(out: Path, tasks) -> None:
    """Raise ConfigError when a path the job would write leads out of ``out`` through a
    symlink, or is a symlink to a file: summary.json, index.html, each clip's folder, its
    files, its preview/ and plots/ and the files of ours in them. One directory read
    per folder (a thousand clips with previews: well under a second)."""
    out = Path(out)
    top = _entries(out)
    names = {t.name for t in tasks}
    _check_links(out, top, lambda n: n in (SUMMARY_NAME, INDEX_NAME) or n in names)
    for t in tasks:
        if t.name not in top:
            continue
        clip = _entries(Path(top[t.name].path))  # a link to a folder in OUT is followed (checked above)
        files = set(clip_files(t.name))
        _check_links(out, clip, lambda n: n in files or n in (PREVIEW_DIR, PLOTS_DIR))
        for sub, ours in ((PREVIEW_DIR, is_preview_file), (PLOTS_DIR, is_plot_file)):
            if sub in clip:
                _check_links(out, _entries(Path(clip[sub].path)), ours)


# ------------------------------------------------------------------- removal
def _remove_ours(folder: Path, ours, rmdir: bool) -> None:
    folder = Path(folder)
    if not folder.is_dir() or folder.is_symlink():
        return
    for p in folder.iterdir():
        if ours(p.name) and p.is_file() and not p.is_symlink():
            p.unlink(missing_ok=True)
    if rmdir and not any(folder.iterdir()):
        folder.rmdir()


def remove_preview(folder: Path, rmdir: bool = False) -> None:
    """Delete the preview files of ours in ``folder`` (and the folder, when ``rmdir`` and it is then empty)."""
    _remove_ours(folder, is_preview_file, rmdir)


def remove_plots(folder: Path, rmdir: bool = False) -> None:
    """Delete the plots of ours in ``folder`` (and the folder, when ``rmdir`` and it is then empty)."""
    _remove_ours(folder, is_plot_file, rmdir)
