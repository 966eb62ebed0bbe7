"""Clip verdicts (design section 4b): per-contact records and ``ok`` / ``review`` / ``failed``.

A clip is ``ok`` when every contact is met on every frame it is active, no frame is
rolled back or penetrates an obstacle, no step of its motion goes more than
``continuity.TOLERANCE_M`` (1 cm) beyond what its goals ask (design section 4), every
figure is finite and nothing raised a warning; ``review`` when it was processed but something in it needs a person; ``failed``
when it could not be processed, and also when any value of its motion or figures is not
finite (:func:`require_finite`: such a result is never written). The verdict carries ``warnings`` (list of str) and a
one-line ``reason`` ("" for ok clips) that the run's summary, progress lines and index
page show.
"""

from __future__ import annotations

import math

import numpy as np

from ..errors import RetargetError
from ..ik.continuity import TOLERANCE_M

OK, REVIEW, FAILED = "ok", "review", "failed"
STATUSES = (OK, REVIEW, FAILED)
#: statuses of clips that were processed (outputs written, plots drawn, resumable)
PROCESSED = (OK, REVIEW)
#: how many contacts (and warnings) a reason names before it says how many more there are
LISTED = 3


def contact_records(contacts, errors_m: list, status: np.ndarray, epsilon: float) -> list[dict]:
    """One record per contact, as ``report.json`` ``summary.contacts`` holds them.

    contacts : ContactTargets (hand contacts, then foot plants), C of them
    errors_m : [(K_c,) [m] per contact] each contact's distance from its blended goal in the
        written motion on each of its ``frames`` (``ik.contact_errors(...).per_contact``)
    status : (T,) str, the frames' stability status ("ok" | "rolled_back" | "free")
    epsilon : [m] a contact is met on a frame when its error is within it
    returns : [{"name", "effector", "frames", "met", "rolled_back", "worst_error_m"}, ...];
        ``frames`` counts the frames the contact is active on (its ``frames``), ``met``
        and ``rolled_back`` are counted among those
    """
    rolled = np.asarray(status).astype(str) == "rolled_back"
    out = []
    for c, ct in enumerate(contacts):
        f = np.asarray(ct.frames, dtype=np.int64)
        e = np.asarray(errors_m[c])
        out.append({"name": ct.label, "effector": ct.effector, "frames": int(len(f)),
                    "met": int(np.count_nonzero(e <= epsilon)), "rolled_back": int(np.count_nonzero(rolled[f])),
                    "worst_error_m": float(e.max()) if len(f) else 0.0})
    return out


def plant_warnings(feet) -> list[str]:
    """A warning for each foot plant of a ``summary.feet`` block that is not pinned
    (``plants[i].status`` "restored" or "left_alone"; "kept", a plant already still in the
    input, needs no one; a block without statuses gives none)."""
    plants = feet.get("plants") if isinstance(feet, dict) else None
    if not isinstance(plants, list):
        return []
    out = []
    for p in plants:
        if not isinstance(p, dict) or p.get("status", "pinned") in ("pinned", "kept"):
            continue  # "kept": already still in the input, so kept as captured
        why = str(p.get("reason") or "").strip()
        out.append(f"foot plant {p.get('name', '?')} {str(p['status']).replace('_', ' ')}" + (f": {why}" if why else ""))
    return out


class NonFiniteResult(RetargetError):
    """A clip's result holds a value that is not finite: the clip fails with this reason.

    parts : the names of the parts that hold one (``("motion", "feet figures")``)
    """

    def __init__(self, parts, detail: str = ""):
        self.parts = tuple(parts)
        named = [p + (detail if i == 0 else "") for i, p in enumerate(self.parts)]  # detail: of the first part
        super().__init__(f"non-finite values in the {', '.join(named)}; the clip is not written")


def _finite_tree(x) -> bool:
    """Whether every number in a JSON-like tree (dicts, lists, numbers, arrays) is finite."""
    if isinstance(x, dict):
        return all(_finite_tree(v) for v in x.values())
    if isinstance(x, (list, tuple)):
        return all(_finite_tree(v) for v in x)
    if isinstance(x, np.ndarray):
        return x.dtype.kind not in "fc" or bool(np.isfinite(x).all())
    if isinstance(x, (float, np.floating)):
        return math.isfinite(x)
    return True


def require_finite(motion_arrays, **figures) -> None:
    """Raise :class:`NonFiniteResult` unless every value of a clip's result is finite.

    motion_arrays : the written motion's arrays, each (T, ...) float (None: absent);
        the message names the first frame and how many frames hold a non-finite value
    figures : named parts of the report (arrays, numbers, dicts of figures); a part's
        name with underscores shown as spaces (``contact_errors`` -> "contact errors")
    """
    bad_frames = None
    for a in motion_arrays:
        if a is None:
            continue
        a = np.asarray(a, dtype=np.float64)
        bad = ~np.isfinite(a.reshape(len(a), -1)).all(axis=1) if a.size else np.zeros(len(a), bool)
        bad_frames = bad if bad_frames is None else bad_frames | bad
    parts = []
    detail = ""
    if bad_frames is not None and bad_frames.any():
        parts.append("motion")
        frames = np.flatnonzero(bad_frames)
        detail = f" ({len(frames)} frame{'s' if len(frames) != 1 else ''}, the first {int(frames[0])})"
    parts += [name.replace("_", " ") for name, v in figures.items() if not _finite_tree(v)]
    if parts:
        raise NonFiniteResult(parts, detail if parts[0] == "motion" else "")


def _g(x: float) -> str:
    return f"{x:.3g}"


def _contact_text(c: dict) -> str:
    rolled = f"{c['rolled_back']} rolled back, " if c["rolled_back"] else ""
    worst = c["worst_error_m"]
    worst_text = _g(worst) if worst is not None and math.isfinite(worst) else "non-finite"
    return f"contact {c['name']} met on {c['met']} of {c['frames']} frames ({rolled}worst {worst_text} m)"


def problems(summary: dict, finite: bool = True) -> list[str]:
    """What in a report summary needs a person, one short text each (empty: nothing).

    summary : a ``report.json`` summary with its ``contacts`` records
    finite : False when some value of the written motion or of its figures is not finite
    """
    out = []
    missed = [c for c in summary.get("contacts", []) if c["met"] < c["frames"] or c["rolled_back"]]
    missed.sort(key=lambda c: (c["met"] - c["frames"], -c["rolled_back"]))  # most frames missed first
    out += [_contact_text(c) for c in missed[:LISTED]]
    if len(missed) > LISTED:
        out.append(f"{len(missed) - LISTED} more contacts missed or rolled back")
    if summary.get("rolled_back") and not missed:
        out.append(f"{summary['rolled_back']} frames rolled back")
    pen = summary.get("penetrating_frames") or 0
    if pen:
        depth = summary.get("min_clearance_m")
        by = f" (by up to {_g(-depth)} m)" if isinstance(depth, (int, float)) and math.isfinite(depth) else ""
        out.append(f"{pen} frames penetrate an obstacle{by}")
    step = summary.get("max_added_step_m") or 0.0
    if step > TOLERANCE_M:
        at = summary.get("max_added_step_frame", -1)
        where = f" from frame {at} to {at + 1}" if isinstance(at, int) and at >= 0 else ""
        out.append(f"the motion steps {_g(step)} m beyond what its goals ask{where} (continuity: within "
                   f"{_g(TOLERANCE_M)} m)")
    if summary.get("limit_violations"):
        out.append(f"{summary['limit_violations']} dof values outside the range the limits policy allows")
    if not finite:
        out.append("non-finite values in the written motion or its errors")
    return out


def verdict(summary: dict, warnings=(), finite: bool = True) -> dict:
    """``{"status": "ok" | "review" | "failed", "warnings": [...], "reason": str}`` of a processed clip.

    The reason joins the problems (:func:`problems`) and the first :data:`LISTED`
    warnings (then how many more; ``warnings`` has them all) with "; "; it is "" for an
    ok clip. A clip with a non-finite value (``finite`` False, or a figure of
    ``summary`` that is not finite) is "failed", never "ok" or "review" (the pipeline
    stops such a clip before it writes anything: :func:`require_finite`).
    """
    warnings = [str(w) for w in warnings]
    finite = finite and _finite_tree(summary)
    found = problems(summary, finite)
    status = FAILED if not finite else REVIEW if found or warnings else OK
    named = warnings[:LISTED] + ([f"{len(warnings) - LISTED} more warnings"] if len(warnings) > LISTED else [])
    return {"status": status, "warnings": warnings, "reason": "; ".join(found + named)}


def counts(clips) -> dict:
    """``{"ok", "review", "failed"}``: how many clips (``summary.ClipSummary`` records) have each status."""
    out = dict.fromkeys(STATUSES, 0)
    for c in clips:
        out[c.status if c.status in out else FAILED] += 1
    return out


def closing_line(clips) -> str:
    """The run's last line, e.g. ``7 clips: 5 ok, 2 review, 0 failed``."""
    clips = list(clips)
    n = counts(clips)
    return f"{len(clips)} clip{'' if len(clips) == 1 else 's'}: {n[OK]} ok, {n[REVIEW]} review, {n[FAILED]} failed"
