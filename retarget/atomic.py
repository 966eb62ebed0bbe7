"""Atomic file writes: every output goes through a temp file in its folder, then a rename.

Readers see the old file or the whole new one, never a part. Temp files are named
``.NAME.TOKEN-XXXXXXXX.tmp`` (:data:`TEMP_RE`), ``TOKEN`` being the run's (a ``retarget
run`` sets its lock's, :func:`temp_token_of`) or else this process's, so a cleanup can
delete exactly the temp files of a run it knows to be over and never a file of the
user's or of a run still going (``pipeline/outdir.py``; docs/pipeline.md, "What a run
writes and deletes"). New files get the mode a plain ``open()`` would give them.

Only the standard library is imported here: every module that writes uses this one.
"""

from __future__ import annotations

import contextlib
import contextvars
import functools
import os
import re
import secrets
import tempfile
from collections.abc import Iterable
from pathlib import Path

#: A temp-file token: 12 hex digits (``secrets.token_hex(6)``)
TEMP_TOKEN_RE = re.compile(r"^[0-9a-f]{12}$")
#: A temp file of ours: :func:`temp_prefix`, then mkstemp's letters, then ``.tmp``
#: (``.mp4`` for a video being encoded)
TEMP_RE = re.compile(r"^\.(?P<name>.+)\.(?P<token>[0-9a-f]{12})-[a-z0-9_]+\.(?:tmp|mp4)$")
_PROCESS_TOKEN = secrets.token_hex(6)
_RUN_TOKEN: contextvars.ContextVar = contextvars.ContextVar("retarget_temp_token", default=None)


@functools.lru_cache(maxsize=1)
def _umask() -> int:
    # Read once: os.umask can only be read by setting it, which is not thread-safe.
    mask = os.umask(0)
    os.umask(mask)
    return mask


def new_file_mode() -> int:
    """The mode ``open(path, "w")`` gives a new file here: 0666 less the umask."""
    return 0o666 & ~_umask()


def temp_token() -> str:
    """The token in the names of the temp files written now (12 hex digits)."""
    return _RUN_TOKEN.get() or _PROCESS_TOKEN


@contextlib.contextmanager
def temp_token_of(token: str | None):
    """Name the temp files written in this block (this thread) with ``token``; None keeps the current one."""
    if token is not None and not TEMP_TOKEN_RE.match(token):
        raise ValueError(f"temp token must be 12 hex digits, got {token!r}")
    reset = _RUN_TOKEN.set(token or _RUN_TOKEN.get())
    try:
        yield
    finally:
        _RUN_TOKEN.reset(reset)


def temp_prefix(name: str, token: str | None = None) -> str:
    """``.NAME.TOKEN-``: how the temp file for a file ``name`` starts (mkstemp adds the rest).

    token : None: :func:`temp_token` (the run's or this process's)
    """
    return f".{name}.{token or temp_token()}-"


def atomic_write_bytes(path, data: bytes, durable: bool = True) -> None:
    """Write ``data`` to ``path`` so readers see the old file or the whole new one.

    An OSError (a full disk: ENOSPC from the write, the fsync or the rename) names
    ``path``, not the temp file, and leaves no temp file behind. ``durable=False``
    skips the fsync (10-20 ms on a busy disk) for files that are redrawn whenever they
    are found incomplete, such as the report plots.
    """
    atomic_write_chunks(path, (data,), durable)


def atomic_write_chunks(path, chunks: Iterable[bytes], durable: bool = True) -> None:
    """:func:`atomic_write_bytes` of the concatenated ``chunks``, written as they come, so
    a long file is never whole in memory (an exception while they are made leaves the old
    file and no temp file)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    try:
        fd, tmp = tempfile.mkstemp(prefix=temp_prefix(path.name), suffix=".tmp", dir=path.parent)
    except OSError as e:
        raise _naming(e, path) from None
    try:
        # mkstemp makes the file 0600; give it the mode a plain open() would (umask applies).
        os.fchmod(fd, new_file_mode())
        with os.fdopen(fd, "wb") as f:
            for data in chunks:
                f.write(data)
            f.flush()
            if durable:
                os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException as e:
        Path(tmp).unlink(missing_ok=True)
        if isinstance(e, OSError):
            raise _naming(e, path) from None
        raise


def atomic_write_text(path, text: str, durable: bool = True) -> None:
    """:func:`atomic_write_bytes` of ``text`` encoded as UTF-8."""
    atomic_write_bytes(path, text.encode("utf-8"), durable)


def _naming(e: OSError, path: Path) -> OSError:
    """``e`` as the same OSError subclass, naming ``path`` (a write error such as ENOSPC
    names no file; a rename error names the temp file)."""
    if e.errno is None:
        return e
    return OSError(e.errno, e.strerror or os.strerror(e.errno), str(path))
