"""What one clip reports to the run: the :class:`ClipSummary` record.

A clip's summary is made once, where the clip ends (:func:`ClipSummary.processed` from
its ``report.json`` summary, :func:`ClipSummary.failed` with the reason it could not be
processed), and then only moved: returned by a worker, shown by the progress display,
stored in the clip's completion marker (``OUT/<clip>/.done.json``, :meth:`marker_json`)
and listed in ``OUT/summary.json`` (:meth:`to_json`). Its JSON keys are the ones
docs/pipeline.md lists, in the order summary.json has always had them; they are written
(and read back, :meth:`from_json`) only here.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields, replace

from ..errors import RetargetError
from . import verdicts


@dataclass(frozen=True)
class ClipFigures:
    """The check's figures of a processed clip, as its ``report.json`` summary has them.

    stable, rolled_back : frames kept / rolled back; max_error_m : [m] the worst contact
    error on an active frame; min_clearance_m : [m] the closest any bone came to an
    obstacle (None: no obstacle near); penetrating_frames : frames with a clearance < 0;
    limit_violations : dof values outside the range the limits policy allows
    """

    stable: int
    rolled_back: int
    max_error_m: float
    min_clearance_m: float | None
    penetrating_frames: int
    limit_violations: int


_FIGURES = tuple(f.name for f in fields(ClipFigures))
_NUMBER = (int, float)
_REQUIRED = object()  # from_json: a key without a default


def _rounded(timings: dict) -> dict:
    """Stage timings [s] to the microsecond (summary.json's precision)."""
    return {str(k): round(float(v), 6) for k, v in timings.items()}


@dataclass(frozen=True)
class ClipSummary:
    """One clip's outcome in the run (summary.json ``clips[i]``).

    clip : output folder name; amc : the input clip [path]; skeleton : the skeleton it
        was solved on [path] (the ``[retarget]`` target when given)
    worker : ``host:pid`` of the process that ran it ("" when its worker died)
    status : "ok" | "review" | "failed" (design section 4b); warnings : discovery and
        foot-plant warnings; reason : one line ("" for ok)
    frames : the clip's frame count (0 when it failed)
    figures : the check's figures (None: the clip failed before it was checked)
    timings : {stage: [s]} load, targets, solve, check, render, total (those reached)
    resumed : True when the outputs were complete already (the rest is then the
        summary of the run that made them)
    worker_deaths : how often a worker process died while running it (then it ran again)
    """

    clip: str
    amc: str
    skeleton: str
    worker: str
    status: str
    warnings: tuple = ()
    reason: str = ""
    frames: int = 0
    figures: ClipFigures | None = None
    timings: dict = field(default_factory=dict)
    resumed: bool = False
    worker_deaths: int = 0

    # ------------------------------------------------------------- made where a clip ends
    @classmethod
    def failed(cls, task, reason: str, timings: dict, worker: str) -> "ClipSummary":
        """The summary of a clip (a ``stages.ClipTask``) that failed: it wrote nothing that counts."""
        return cls(clip=task.name, amc=task.amc, skeleton=task.asf, worker=worker, status=verdicts.FAILED,
                   warnings=tuple(task.warnings), reason=reason, timings=_rounded(timings))

    @classmethod
    def processed(cls, task, skeleton: str, worker: str, report_summary: dict, timings: dict) -> "ClipSummary":
        """The summary of a clip that was processed, from its ``report.json`` ``summary``
        (``stages.report``), which holds the verdict and the figures."""
        rep = report_summary
        return cls(clip=task.name, amc=task.amc, skeleton=skeleton, worker=worker, status=rep["status"],
                   warnings=tuple(rep["warnings"]), reason=rep["reason"], frames=rep["frames"],
                   figures=ClipFigures(*(rep[k] for k in _FIGURES)), timings=_rounded(timings))

    def again(self, **changes) -> "ClipSummary":
        """This summary with some fields changed (``resumed=True``, ``worker_deaths=n``)."""
        return replace(self, **changes)

    @property
    def was_processed(self) -> bool:
        """Whether the clip's outputs were written (status ok or review)."""
        return self.status in verdicts.PROCESSED

    @property
    def seconds(self) -> float:
        """The clip's total time [s] (0 when it was not measured)."""
        return self.timings.get("total", 0.0)

    # ------------------------------------------------------------- JSON
    def to_json(self) -> dict:
        """summary.json's record of the clip (keys in the documented order)."""
        head = {"clip": self.clip, "amc": self.amc, "skeleton": self.skeleton, "worker": self.worker,
                "status": self.status, "warnings": list(self.warnings), "reason": self.reason,
                "frames": self.frames}
        if self.figures is None:  # a failed clip: no figures, and (as ever) resumed before timings
            out = {**head, "resumed": self.resumed, "timings": dict(self.timings)}
        else:
            out = {**head, **{k: getattr(self.figures, k) for k in _FIGURES}, "timings": dict(self.timings),
                   "resumed": self.resumed}
        if self.worker_deaths:
            out["worker_deaths"] = self.worker_deaths
        return out

    def marker_json(self) -> dict:
        """The record a clip's completion marker stores: :meth:`to_json` of the run that
        made the outputs, without ``resumed`` and ``worker_deaths`` (they describe a run)."""
        out = self.to_json()
        out.pop("resumed")
        out.pop("worker_deaths", None)
        return out

    @classmethod
    def from_json(cls, data) -> "ClipSummary":
        """The summary :meth:`to_json` (or :meth:`marker_json`) wrote; ValueError naming
        the first key that is missing or holds a value of the wrong kind."""
        if not isinstance(data, dict):
            raise ValueError(f"expected an object, got {type(data).__name__}")

        def take(key, kinds, default=_REQUIRED):
            if key not in data and default is not _REQUIRED:
                return default
            if key not in data:
                raise ValueError(f"{key!r} missing")
            v, kinds = data[key], kinds if isinstance(kinds, tuple) else (kinds,)
            if not isinstance(v, kinds) or (isinstance(v, bool) and bool not in kinds):  # (a bool is an int)
                raise ValueError(f"{key!r}: unexpected {type(v).__name__}")
            return v

        warnings, timings = take("warnings", list), take("timings", dict)
        if not all(isinstance(w, str) for w in warnings):
            raise ValueError("'warnings': expected strings")
        if not all(isinstance(v, _NUMBER) and not isinstance(v, bool) for v in timings.values()):
            raise ValueError("'timings': expected numbers")
        figures = None
        if "stable" in data:  # a processed clip's
            figures = ClipFigures(take("stable", int), take("rolled_back", int), take("max_error_m", _NUMBER),
                                  take("min_clearance_m", _NUMBER + (type(None),)),
                                  take("penetrating_frames", int), take("limit_violations", int))
        return cls(clip=take("clip", str), amc=take("amc", str), skeleton=take("skeleton", str),
                   worker=take("worker", str), status=take("status", str), warnings=tuple(warnings),
                   reason=take("reason", str), frames=take("frames", int), figures=figures, timings=dict(timings),
                   resumed=take("resumed", bool, False), worker_deaths=take("worker_deaths", int, 0))


def run_summary(pipeline: str, clips, seconds: float, workers=None, scheduler=None) -> dict:
    """summary.json: the pipeline file, every clip's record (in the order given), the
    counts, the run's time [s] and where it ran (``workers`` locally, or ``scheduler``)."""
    clips = list(clips)
    n = verdicts.counts(clips)
    return {
        "pipeline": pipeline,
        "clips": [c.to_json() for c in clips],
        "counts": {"clips": len(clips), "ok": n[verdicts.OK], "review": n[verdicts.REVIEW],
                   "failed": n[verdicts.FAILED], "resumed": sum(1 for c in clips if c.resumed),
                   "frames": sum(c.frames for c in clips)},
        "seconds": round(seconds, 6), "workers": workers, "scheduler": scheduler,
    }


def one_line(e: BaseException) -> str:
    """An exception as a clip's one-line reason: a RetargetError's message as it is, an
    OSError as ``file: what happened``, anything else prefixed with its type."""
    if isinstance(e, OSError) and e.filename and e.strerror:  # "/out/02_01/report.json: No space left on device"
        return " ".join(f"{e.filename}: {e.strerror}".split())
    text = " ".join(str(e).split())
    if isinstance(e, RetargetError):
        return text
    return f"{type(e).__name__}: {text}" if text else type(e).__name__
