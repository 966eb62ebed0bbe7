"""What a run shows while it goes: one line per clip in a log, a progress bar on a terminal.

A progress display is a context manager made with the number of clips,
``progress(total)``; the runner calls ``update(summary)`` with each finished clip's
:class:`~retarget.pipeline.summary.ClipSummary`, and ``note(line)`` for a clip that
failed after it was counted (its plots could not be written).
"""

from __future__ import annotations

import sys
import time

from . import verdicts
from .summary import ClipSummary


class PlainProgress:
    """One log line per clip: ``[3/10] 02_05 ok 1854 frames 2.1 s``, ``[4/10] 02_01
    review 343 frames 0.4 s: contact lhand met on ...``, ``[5/10] 02_09 failed: ...``."""

    def __init__(self, total: int, stream=None):
        self.total, self.n, self.stream = total, 0, stream or sys.stderr

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False

    def update(self, s: ClipSummary) -> None:
        self.n += 1
        if s.was_processed:
            tail = f"{s.status} {s.frames} frames {s.seconds:.1f} s" + (" (already done)" if s.resumed else "")
            if s.status == verdicts.REVIEW:
                tail += f": {s.reason}"
        else:
            tail = f"failed: {s.reason}"
        print(f"[{self.n}/{self.total}] {s.clip} {tail}", file=self.stream, flush=True)

    def note(self, line: str) -> None:
        """A line about a clip already counted (it failed later: its plots were not written)."""
        print(line, file=self.stream, flush=True)


class NoProgress(PlainProgress):
    """Reports nothing: for library use and benchmarks (``run_job(..., progress=NoProgress)``)."""

    def update(self, s: ClipSummary) -> None:
        self.n += 1

    def note(self, line: str) -> None:
        return


class RichProgress:
    """A rich progress bar on a terminal: clips done, frames/s, ETA."""

    def __init__(self, total: int):
        from rich.console import Console  # here: a run in a log never imports rich
        from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

        self.total = total
        self.frames = 0
        self.t0 = time.perf_counter()
        self.bar = Progress(TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(),
                            TextColumn("{task.fields[fps]}"), TimeRemainingColumn(),
                            console=Console(stderr=True), transient=False)
        self.task = None

    def __enter__(self):
        self.bar.__enter__()
        self.task = self.bar.add_task("clips", total=self.total, fps="")
        return self

    def __exit__(self, *exc):
        return self.bar.__exit__(*exc)

    def update(self, s: ClipSummary) -> None:
        if not s.resumed:
            self.frames += s.frames
        rate = self.frames / max(time.perf_counter() - self.t0, 1e-9)
        if s.status != verdicts.OK:
            status = s.status if s.status in verdicts.STATUSES else verdicts.FAILED
            self.bar.console.print(f"{s.clip} {status}: {s.reason}", markup=False, highlight=False)
        self.bar.update(self.task, advance=1, description=s.clip, fps=f"{rate:,.0f} frames/s")

    def note(self, line: str) -> None:
        self.bar.console.print(line, markup=False, highlight=False)


def make_progress(total: int, tty: bool | None = None):
    """A :class:`RichProgress` on a terminal (``tty``: stderr is one), else :class:`PlainProgress`."""
    tty = sys.stderr.isatty() if tty is None else tty
    return RichProgress(total) if tty else PlainProgress(total)
