"""Shared CLI plumbing: turning library errors into one-line messages and exit codes."""

from __future__ import annotations

import contextlib
import os
import sys
import warnings
from enum import Enum
from pathlib import Path

from ..errors import ConfigError, RetargetError
from .direct import typer  # imported on first use: `retarget run` starts without it

EXIT_OK = 0
EXIT_FAILED = 1  # some clip (or the one input) failed
EXIT_USAGE = 2  # bad command line or pipeline file


class Units(str, Enum):
    """``--units``: lengths in the file's own units or in metres (``retarget fk``, ``retarget export``)."""

    file = "file"
    m = "m"


def fail(message: str, code: int) -> None:
    typer.echo(f"error: {message}", err=True)
    raise typer.Exit(code)


@contextlib.contextmanager
def friendly_errors(usage_errors=(ConfigError,)):
    """Print library errors as one line and exit: 2 for usage errors, 1 otherwise."""
    with warnings.catch_warnings():
        warnings.simplefilter("always")
        # print, not typer.echo: a warning must not import typer into `retarget run` (cli/direct.py)
        warnings.showwarning = lambda m, *a, **k: print(f"warning: {m}", file=sys.stderr, flush=True)
        try:
            yield
        except usage_errors as e:
            fail(str(e), EXIT_USAGE)
        except RetargetError as e:
            fail(str(e), EXIT_FAILED)
        except FileNotFoundError as e:
            fail(f"{e.filename}: no such file", EXIT_FAILED)
        except IsADirectoryError as e:
            fail(f"{e.filename}: is a folder, expected a file", EXIT_FAILED)
        except PermissionError as e:
            fail(f"{e.filename}: permission denied", EXIT_FAILED)
        except NotADirectoryError as e:  # the checks below catch this first for -o/--out/--to
            fail(f"{e.filename}: a part of this path is a file, not a folder", EXIT_FAILED)
        except FileExistsError as e:
            fail(f"{e.filename}: exists and is not a folder", EXIT_FAILED)
        except OSError as e:  # a full disk (ENOSPC), an I/O error: one line naming the file
            fail(" ".join((f"{e.filename}: {e.strerror}" if e.filename and e.strerror else str(e)).split()), EXIT_FAILED)


def _first_existing(path: Path) -> Path | None:
    """``path`` or the nearest of its parents that exists (None: none does)."""
    for p in (path, *path.parents):
        if os.path.lexists(p):
            return p
    return None


def check_out_folder(path: Path, option: str) -> None:
    """Exit 2 with one line when ``path`` cannot be an output folder: it is a file, or a
    file stands where one of its parents would be made. A missing folder is fine (made later)."""
    hit = _first_existing(Path(path))
    if hit is None or hit.is_dir():
        return
    if hit == Path(path):
        fail(f"{option}: {path} is a file, not a folder (a missing folder is made)", EXIT_USAGE)
    fail(f"{option}: {hit} is a file, so the folder {path} cannot be made", EXIT_USAGE)


def check_out_file(path: Path, option: str) -> None:
    """Exit 2 with one line when ``path`` cannot be an output file: it is a folder, or a
    file stands where one of its parents would be made. An existing file is replaced."""
    path = Path(path)
    if path.is_dir():
        fail(f"{option}: {path} is a folder; give a file name", EXIT_USAGE)
    if os.path.lexists(path):
        return
    hit = _first_existing(path.parent)
    if hit is not None and not hit.is_dir():
        fail(f"{option}: {hit} is a file, so {path} cannot be written", EXIT_USAGE)


def parse_frames(text: str | None, n_frames: int):
    """``--frames 0,10,99`` (also ranges ``10-20``) as a sorted index array, validated."""
    import numpy as np

    if text is None:
        return np.arange(n_frames)
    out = []
    for part in text.split(","):
        part = part.strip()
        if not part:
            continue
        try:
            if "-" in part[1:]:
                a, b = part.split("-", 1) if not part.startswith("-") else (part, None)
                out.extend(range(int(a), int(b) + 1))
            else:
                out.append(int(part))
        except (TypeError, ValueError):
            fail(f"--frames: {part!r} is not a frame number or range (e.g. 0,10,20-30)", EXIT_USAGE)
    bad = [f for f in out if not 0 <= f < n_frames]
    if bad:
        fail(f"--frames: frame {bad[0]} is outside the clip (0..{n_frames - 1})", EXIT_USAGE)
    if not out:
        fail("--frames: no frames given", EXIT_USAGE)
    return np.array(sorted(set(out)))


def is_tty() -> bool:
    return sys.stderr.isatty()
