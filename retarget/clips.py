"""Clips of either format: ASF/AMC or BVH, read into and written from the same records.

A ``.amc`` clip needs its ASF skeleton; a ``.bvh`` clip carries its own (a ``.bvh`` may
also serve as a skeleton only, e.g. a ``[retarget]`` target). Which format a written
clip takes (``[output] format``):

- ``"same"``: the format of the skeleton the motion is on -- BVH when that skeleton was
  read from a BVH file (a BVH clip, or any clip retargeted onto a BVH skeleton), else AMC;
- ``"amc"``: ``<clip>.amc``, plus ``<clip>.asf`` when the skeleton came from a BVH file
  (there is no ASF to pair the AMC with otherwise);
- ``"bvh"``: ``<clip>.bvh`` (an ASF skeleton is exported as ``retarget.bvh`` describes).
"""

from __future__ import annotations

import fnmatch
from pathlib import Path

from .acclaim import format_asf, read_amc, read_asf, write_amc
from .atomic import atomic_write_bytes
from .bvh import is_bvh, read_bvh, read_bvh_skeleton, write_bvh
from .errors import RetargetError
from .ranges import check_metres_per_unit
from .settings import rule
from .skeleton import INCHES_TO_METRES, Motion, Skeleton

FORMATS = ("same", "amc", "bvh")
SUFFIXES = (".amc", ".bvh")


def is_clip(path) -> bool:
    """Whether a path names a clip file (``.amc`` or ``.bvh``)."""
    return Path(path).suffix.lower() in SUFFIXES


#: A ``clips = [...]`` key of a ``[[contacts]]`` or ``[[obstacles]]`` entry: a non-empty
#: list of clip names or fnmatch patterns (``"90_02"``, ``"02_*"``); omitted: every clip.
CLIP_PATTERNS = rule(lambda v: isinstance(v, (list, tuple)) and v and all(isinstance(c, str) and c for c in v),
                     'must be a list of clip names or patterns (e.g. ["90_02", "02_*"])')


def applies_to(patterns, clip: str) -> bool:
    """Whether an entry limited to ``patterns`` (None: every clip) is meant for the clip
    named ``clip`` (its file's base name, case-sensitive); an empty ``clip`` (a library
    call that names none) takes every entry."""
    return patterns is None or not clip or any(fnmatch.fnmatchcase(clip, p) for p in patterns)


def read_skeleton_file(path, metres_per_unit: float | None = None) -> Skeleton:
    """The skeleton of an ``.asf`` or a ``.bvh`` file.

    metres_per_unit : [m per file unit] overrides the ASF's ``:units length`` or the
        BVH unit guess (``retarget.bvh_read.guess_units``); None keeps them
    """
    if metres_per_unit is not None:
        check_metres_per_unit(metres_per_unit)  # outside it, FK in metres could overflow
    if is_bvh(path):
        return read_bvh_skeleton(path, metres_per_unit)
    sk = read_asf(path)
    if metres_per_unit is not None:
        sk = sk.with_changes(units_length=INCHES_TO_METRES / metres_per_unit)
    return sk


def read_clip(clip, skeleton=None, fps: float = 120.0, metres_per_unit: float | None = None,
              bvh_metres_per_unit: float | None = None) -> tuple[Skeleton, Motion]:
    """A clip and its skeleton: ``.bvh`` (its own skeleton; ``skeleton`` ignored) or
    ``.amc`` with ``skeleton`` (an ``.asf`` path or a Skeleton).

    fps : frames per second of an AMC (a BVH gives its own ``Frame Time``)
    metres_per_unit, bvh_metres_per_unit : the ASF / BVH length unit overrides
    """
    if is_bvh(clip):
        return read_bvh(clip, bvh_metres_per_unit)
    if skeleton is None:
        raise ValueError(f"{Path(clip).name}: an AMC clip needs its ASF skeleton")
    sk = skeleton if isinstance(skeleton, Skeleton) else read_skeleton_file(skeleton, metres_per_unit)
    return sk, read_amc(clip, sk, fps=fps)


def output_format(sk: Skeleton, fmt: str = "same") -> str:
    """"amc" or "bvh": how a motion on ``sk`` is written under ``[output] format = fmt``."""
    if fmt not in FORMATS:
        raise ValueError(f"output format must be one of {', '.join(FORMATS)}, got {fmt!r}")
    if fmt != "same":
        return fmt
    return "bvh" if getattr(sk, "layout", None) is not None else "amc"


def output_names(name: str) -> tuple:
    """Every motion file :func:`write_motion` may write for clip ``name`` (to clean up)."""
    return (f"{name}.amc", f"{name}.bvh", f"{name}.asf")


def write_motion(folder, name: str, sk: Skeleton, motion: Motion, fmt: str = "same") -> list[str]:
    """Write a clip's motion into ``folder`` as ``<name>.amc`` or ``<name>.bvh`` (atomically).

    returns : the names of the files written (``<name>.asf`` too for an AMC of a BVH skeleton)
    """
    folder = Path(folder)
    kind = output_format(sk, fmt)
    if kind == "bvh":
        write_bvh(sk, motion, folder / f"{name}.bvh")
        return [f"{name}.bvh"]
    out = []
    if getattr(sk, "layout", None) is not None:
        atomic_write_bytes(folder / f"{name}.asf", format_asf(sk).encode("utf-8"))
        out.append(f"{name}.asf")
    write_amc(motion, sk, folder / f"{name}.amc")
    return [f"{name}.amc"] + out


def units_lines(paths, bvh_metres_per_unit: float | None = None) -> list[str]:
    """What to print about the BVH clips' length units: one line per guessed unit (how
    many clips, their rest heights), nothing when ``[input] bvh_metres_per_unit`` is set.

    paths : clip paths (the ``.bvh`` ones are read, their HIERARCHY only)
    """
    if bvh_metres_per_unit is not None:
        return []
    groups: dict = {}
    for p in paths:
        if not is_bvh(p):
            continue
        try:
            u = read_bvh_skeleton(p).layout.units
        except (RetargetError, OSError):  # a clip that does not read fails on its own, with its reason
            continue
        groups.setdefault((u["unit"], u["metres_per_unit"]), []).append((Path(p).stem, u["rest_height_m"]))
    out = []
    for (unit, mpu), rows in groups.items():
        names = ", ".join(n for n, _ in rows[:3]) + (", ..." if len(rows) > 3 else "")
        lo, hi = min(h for _, h in rows), max(h for _, h in rows)
        span = f"{lo:.2f} m" if abs(hi - lo) < 0.005 else f"{lo:.2f}-{hi:.2f} m"
        out.append(f"BVH units guessed for {len(rows)} clip{'s' if len(rows) > 1 else ''} ({names}): {unit}, "
                   f"{mpu:.6g} m per unit (rest height {span}); set [input] bvh_metres_per_unit to override")
    return out
