"""Shared CLI plumbing: turning library errors into one-line messages and exit codes."""

from __future__ import annotations

import contextlib
import sys
import warnings

import typer

from ..errors import ConfigError, RetargetError

EXIT_OK = 0
EXIT_FAILED = 1  # some clip (or the one input) failed
EXIT_USAGE = 2  # bad command line or pipeline file


def fail(message: str, code: int) -> None:
    typer.echo(f"error: {message}", err=True)
    raise typer.Exit(code)


@contextlib.contextmanager
def friendly_errors(usage_errors=(ConfigError,)):
    """Print library errors as one line and exit: 2 for usage errors, 1 otherwise."""
    with warnings.catch_warnings():
        warnings.simplefilter("always")
        warnings.showwarning = lambda m, *a, **k: typer.echo(f"warning: {m}", err=True)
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
