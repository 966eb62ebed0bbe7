"""``[[contacts]]`` tables -> validated specs -> ContactTargets resolved against a clip.

Two steps, so a pipeline can reject a bad file before any clip runs:

- :func:`validate_contacts` (no motion needed): keys, types, bones and chain starts
  (when a skeleton is given), target files read and checked line by line.
- :func:`contacts_from_config` / :func:`resolve_contacts`: windows checked against the
  clip's length, pins read from the clip, blend ramps added.

Window-edge blending: a contact holds with weight 1 on its active frames. With
``blend_frames = B > 0`` (default 5) it also covers up to B frames before each run of
active frames and B after, where the weight eases 0 -> 1 (and back) with a smoothstep
``3x^2 - 2x^3``, ``x = k / (B + 1)`` for the k-th frame counted from the free side; the
target there is the run's first (or last) target. The IK blends from the input
position toward the target by that weight, so nothing pops where a window begins or
ends. ``blend_frames = 0`` switches hard. Ramps are clipped to the clip.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .clips import CLIP_PATTERNS, applies_to
from .errors import ConfigError, SkeletonError, choices_text
from .ranges import MAX_BLEND_FRAMES, MAX_VALUE
from .ik import ContactTargets
from .names import resolve_bone
from .settings import at_most, boolean, check_table, is_whole, keys_of, nonempty_string, resolve_path, rule, setting

TARGET_KINDS = ("target", "target_file", "pin")
DEFAULT_BLEND_FRAMES = 5


@dataclass(frozen=True, eq=False)
class ContactSpec:
    """One validated ``[[contacts]]`` entry, not yet tied to a clip.

    index : position in the ``[[contacts]]`` list (for error keys)
    window : (first, last) inclusive 0-based frames, or None for every frame
    kind : "target" | "target_file" | "pin"
    target : (3,) float [m] for kind "target"
    file_frames, file_targets, file_lines : (K,) int, (K, 3) float [m], (K,) int 1-based
        line numbers, for kind "target_file"
    clips : clip-name patterns (fnmatch, e.g. "90_02" or "02_*") the contact applies to,
        or None for every clip of the job
    """

    index: int
    effector: str
    start: str
    window: tuple | None
    kind: str
    blend_frames: int = DEFAULT_BLEND_FRAMES
    name: str = ""
    target: np.ndarray | None = None
    path: str = ""
    file_frames: np.ndarray | None = None
    file_targets: np.ndarray | None = None
    file_lines: np.ndarray | None = None
    clips: tuple | None = None

    def applies_to(self, clip: str) -> bool:
        """Whether this contact is meant for the clip named ``clip`` (its AMC base name)."""
        return applies_to(self.clips, clip)

    @property
    def key(self) -> str:
        return f"contacts[{self.index}]"


def _is_number(v) -> bool:
    return isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, bool)


# Target files read in this process: (resolved path, size, mtime_ns) -> (frames, targets,
# lines), read-only. Validation, each skeleton's check and each clip's contacts read a
# file once per process, not once each; an edited file is read again.
_target_files: dict = {}


def read_target_file(path: Path, key: str):
    """A per-frame target CSV -> frames (K,) int sorted, targets (K, 3) [m], lines (K,) 1-based.

    Rows are ``frame,x,y,z`` (frame 0-based, metres); one header line, blank lines and
    ``#`` comments are allowed. Bad rows raise one ConfigError(key, "FILE:LINE: ...")
    naming every one of them (:func:`rows_error`). A file is parsed once per process
    (the arrays returned are shared and read-only); a bad file is parsed again each time.
    """
    path = Path(path)
    try:
        st = path.stat()
        ident = (str(path.resolve()), st.st_size, st.st_mtime_ns)
    except OSError:
        ident = None  # the read below says why
    if ident in _target_files:
        return _target_files[ident]
    got = _parse_target_file(path, key)
    for a in got:
        a.flags.writeable = False
    if ident is not None:
        if len(_target_files) >= 64:
            _target_files.clear()
        _target_files[ident] = got
    return got


def _parse_target_file(path: Path, key: str):
    """:func:`read_target_file` without the cache."""
    try:
        data = path.read_bytes()
    except OSError as err:
        raise ConfigError(key, f"cannot read {path}: {err.strerror or err}", value=str(path)) from err
    try:
        text = data.decode("utf-8-sig")
    except UnicodeDecodeError as err:
        ln = data[: err.start].count(b"\n") + 1
        raise ConfigError(key, f"{path.name}:{ln}: not UTF-8 text (byte 0x{data[err.start]:02x}), expected a CSV "
                          "of frame,x,y,z rows", value=str(path)) from None
    frames, rows, lines = [], [], []
    seen: dict[int, int] = {}
    bad_rows: list[tuple[int, str]] = []  # (line, message): every bad row is reported, not the first only
    header_allowed = True
    for ln, raw in enumerate(text.splitlines(), start=1):
        line = raw.strip()
        if not line or line.startswith("#"):
            continue
        fields = [f.strip() for f in line.split(",")]
        numeric = True
        try:
            vals = [float(f) for f in fields]
        except ValueError:
            numeric = False
        if not numeric and header_allowed:
            header_allowed = False
            continue
        header_allowed = False
        problem = _row_problem(fields, vals if numeric else None, line, seen)
        if problem:
            bad_rows.append((ln, f"{path.name}:{ln}: {problem}"))
            continue
        frame = int(fields[0])
        seen[frame] = ln
        frames.append(frame)
        rows.append(vals[1:])
        lines.append(ln)
    if bad_rows:
        raise rows_error(key, bad_rows, str(path))
    if not frames:
        raise ConfigError(key, f"{path.name}: no rows frame,x,y,z", value=str(path))
    order = np.argsort(frames, kind="stable")
    return (np.asarray(frames, np.int64)[order], np.asarray(rows, np.float64)[order],
            np.asarray(lines, np.int64)[order])


def _row_problem(fields: list, vals: list | None, line: str, seen: dict) -> str:
    """What is wrong with one CSV row ("" when nothing): fields as split, vals their floats
    (None when some field is not a number), seen: frame -> line of the rows read so far."""
    if len(fields) != 4:
        return f"expected 4 values frame,x,y,z, got {len(fields)}: {_quote(line)}"
    if vals is None:
        return f"{_quote(next(f for f in fields if not _parses(f)))} is not a number"
    try:
        frame = int(fields[0])
    except ValueError:
        return f"frame {_quote(fields[0])} must be a whole number"
    if frame < 0:
        return f"frame {frame} must be >= 0 (frames are 0-based)"
    if not np.all(np.isfinite(vals[1:])):
        return f"target {[f if len(f) <= 24 else f[:24] + '...' for f in fields[1:]]} must be finite numbers [m]"
    if max(map(abs, vals[1:])) > MAX_VALUE:  # as any number of a pipeline file: keeps FK arithmetic finite
        return f"target {[f if len(f) <= 24 else f[:24] + '...' for f in fields[1:]]} is out of range: at most " \
               f"{MAX_VALUE:,.0f} m in magnitude"
    if frame in seen:
        return f"frame {frame} already given on line {seen[frame]}"
    return ""


MAX_LISTED_ROWS = 100  # bad rows given in full in one error; the rest are counted, with their lines


def rows_error(key: str, bad_rows: list, value=None) -> ConfigError:
    """One ConfigError for every bad row of a file: the row's own message when there is one,
    else ``N bad rows: msg; msg; ...`` (the first MAX_LISTED_ROWS in full, then how many
    more and on which lines).

    bad_rows : [(line, "FILE:LINE: message"), ...] in file order
    """
    if len(bad_rows) == 1:
        return ConfigError(key, bad_rows[0][1], value=value)
    shown = "; ".join(m for _, m in bad_rows[:MAX_LISTED_ROWS])
    rest = bad_rows[MAX_LISTED_ROWS:]
    if rest:
        shown += f"; and {len(rest)} more on lines {rest[0][0]}..{rest[-1][0]}"
    return ConfigError(key, f"{len(bad_rows)} bad rows: {shown}", value=value)


def _quote(text: str, limit: int = 80) -> str:
    """``repr`` of a token, cut to ``limit`` characters (a message stays one readable line)."""
    return repr(text) if len(text) <= limit else f"{text[:limit]!r}... ({len(text):,} characters)"


def _parses(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def _bone_name(k: str):
    return setting(dataclasses.MISSING, rule(lambda v: isinstance(v, str) and v != "", "must be a bone name (a string)"),
                   missing=f"missing; a contact needs {k}")


class ContactTable:
    """The keys of one ``[[contacts]]`` entry and their rules: a declaration that
    ``settings.check_table`` reads (a checked entry becomes a :class:`ContactSpec`).

    frames : [first, last] inclusive 0-based; target : [x, y, z] [m] world; target_file :
    a CSV of frame,x,y,z rows [m]; pin : hold the clip's own pose of the window's first
    frame; blend_frames : ramp length [frames]; name : report label (default: effector);
    clips : names or fnmatch patterns of the clips it is for
    """

    effector: str = _bone_name("effector")
    start: str = _bone_name("start")
    frames: tuple | None = setting(
        None, rule(lambda v: isinstance(v, (list, tuple)) and len(v) == 2 and all(is_whole(x) for x in v),
                   "must be [first, last], two whole frame numbers"),
        rule(lambda v: 0 <= v[0] <= v[1], "needs 0 <= first <= last (inclusive, 0-based)"),
        convert=lambda v: (int(v[0]), int(v[1])), optional=False)
    target: tuple | None = setting(
        None, rule(lambda v: isinstance(v, (list, tuple)) and len(v) == 3 and all(_is_number(x) for x in v),
                   "must be [x, y, z] in metres"),
        rule(lambda v: all(math.isfinite(x) for x in v), "must be finite numbers [m]"),
        convert=lambda v: np.array(v, dtype=np.float64), optional=False)
    target_file: str | None = setting(None, nonempty_string("must be a file path"), optional=False)
    pin: bool = setting(False, boolean())
    blend_frames: int = setting(DEFAULT_BLEND_FRAMES, rule(lambda v: is_whole(v) and v >= 0, "must be a whole number >= 0"),
                                at_most(MAX_BLEND_FRAMES, " frames", ","), convert=int)
    name: str | None = setting(None, nonempty_string(), optional=False)
    clips: tuple | None = setting(None, CLIP_PATTERNS, convert=tuple)


def _validate_one(table, i: int, sk, base_dir: Path) -> ContactSpec:
    key = f"contacts[{i}]"
    if not isinstance(table, dict):
        raise ConfigError(key, f"must be a table, got {table!r}", value=table)
    given = check_table(ContactTable, table, key)
    effector, start = given["effector"], given["start"]
    if sk is not None:  # names of another scheme (CMU names on a BVH skeleton) resolve to its bones
        effector, start = resolve_bone(sk, effector), resolve_bone(sk, start)
        if effector not in sk.names:
            raise ConfigError(f"{key}.effector", f"unknown bone {effector!r}; bones: {choices_text(sk.names)}",
                              value=effector, choices=sk.names)
        try:
            sk.chain(start, effector)
        except SkeletonError as err:
            if start not in sk.names:
                valid = [sk.names[j] for j in sk.ancestors(sk.bone(effector))]
                raise ConfigError(f"{key}.start", f"unknown bone {start!r}; valid starts for {effector!r}: "
                                  f"{', '.join(valid)}", value=start, choices=valid) from None
            raise ConfigError(f"{key}.start", str(err), value=start, choices=err.choices) from None
    kinds = [k for k in TARGET_KINDS if (k != "pin" and k in given) or (k == "pin" and given.get("pin"))]
    if len(kinds) != 1:
        got = ", ".join(kinds) if kinds else "none"
        raise ConfigError(key, f"needs exactly one of target, target_file, pin = true; got {got}",
                          choices=TARGET_KINDS)
    kind = kinds[0]
    common = dict(index=i, effector=effector, start=start, window=given.get("frames"), kind=kind,
                  blend_frames=given.get("blend_frames", DEFAULT_BLEND_FRAMES), name=given.get("name", table["effector"]),
                  clips=given.get("clips"))
    if kind == "target":
        return ContactSpec(target=given["target"], **common)
    if kind == "target_file":
        f = given["target_file"]
        path = resolve_path(base_dir, f)
        if not path.is_file():
            raise ConfigError(f"{key}.target_file", f"no such file: {path}", value=f)
        frames, targets, lines = read_target_file(path, f"{key}.target_file")
        return ContactSpec(path=str(path), file_frames=frames, file_targets=targets, file_lines=lines, **common)
    return ContactSpec(**common)


def validate_contacts(tables, sk=None, base_dir: Path = Path(".")) -> list[ContactSpec]:
    """Check every ``[[contacts]]`` entry without a clip; returns the parsed specs.

    tables : the TOML ``contacts`` array (list of dicts), or None
    sk : a Skeleton to check bone names and chain starts against, or None to skip that
    base_dir : folder that relative ``target_file`` paths are relative to
    Raises ConfigError whose key names the entry and field, e.g. ``contacts[0].target_file``.
    """
    if tables is None:
        return []
    if not isinstance(tables, (list, tuple)):
        raise ConfigError("contacts", "must be an array of tables ([[contacts]])", value=tables)
    return [_validate_one(t, i, sk, Path(base_dir)) for i, t in enumerate(tables)]


def smoothstep_ramp(blend: int) -> np.ndarray:
    """(B,) weights easing 0 -> 1 on the B frames before a held frame: ``3x^2 - 2x^3``, ``x = k / (B + 1)``."""
    x = np.arange(1, blend + 1) / (blend + 1)
    return x * x * (3.0 - 2.0 * x)


def blend_ramps(frames: np.ndarray, n_frames: int, blend: int):
    """Add eased ramps around each run of consecutive active frames.

    frames : (K,) int sorted unique active frames (weight 1)
    n_frames : clip length (ramps are clipped to 0..n_frames-1)
    blend : ramp length B [frames]
    returns : out_frames (M,) int sorted, weight (M,) in (0, 1], source (M,) int index
        into ``frames`` whose target each output frame uses
    """
    frames = np.asarray(frames, dtype=np.int64)
    if blend <= 0 or not len(frames):
        return frames, np.ones(len(frames)), np.arange(len(frames))
    breaks = np.flatnonzero(np.diff(frames) > 1)
    first = np.concatenate([[0], breaks + 1])  # index of each run's first frame
    last = np.concatenate([breaks, [len(frames) - 1]])
    # distance from the run, 1..B; no farther than the clip is long (a longer ramp's far
    # end lies outside it anyway, and a huge B must not allocate B frames per run)
    k = np.arange(1, min(blend, n_frames) + 1)
    x = (blend + 1 - k) / (blend + 1)  # smoothstep_ramp(blend)[::-1][:len(k)], bit for bit
    w = x * x * (3.0 - 2.0 * x)  # weight at distance k
    cand_f = [frames, (frames[first][:, None] - k).ravel(), (frames[last][:, None] + k).ravel()]
    cand_w = [np.ones(len(frames)), np.tile(w, len(first)), np.tile(w, len(last))]
    cand_s = [np.arange(len(frames)), np.repeat(first, len(k)), np.repeat(last, len(k))]
    f, wt, src = (np.concatenate(c) for c in (cand_f, cand_w, cand_s))
    keep = (f >= 0) & (f < n_frames)
    f, wt, src = f[keep], wt[keep], src[keep]
    order = np.lexsort((-wt, f))  # by frame, the heaviest first
    f, wt, src = f[order], wt[order], src[order]
    head = np.concatenate([[True], np.diff(f) > 0])
    return f[head], wt[head], src[head]


def resolve_contacts(specs, sk, motion, clip: str = "") -> list[ContactTargets]:
    """Validated specs -> ContactTargets on one clip (windows checked against its length)."""
    from .kinematics import motion_fk

    T = motion.n_frames
    where = f"clip {clip} " if clip else "the clip "
    out = []
    for s in specs:
        if not s.applies_to(clip):
            continue
        if s.window is not None and s.window[1] >= T:
            raise ConfigError(f"{s.key}.frames", f"window [{s.window[0]}, {s.window[1]}] is outside {where}"
                              f"({T} frames: 0..{T - 1})", value=list(s.window))
        lo, hi = s.window if s.window is not None else (0, T - 1)
        if s.kind == "target_file":
            inside = (s.file_frames >= lo) & (s.file_frames <= hi) if s.window else np.ones(len(s.file_frames), bool)
            beyond = s.file_frames[inside] >= T
            if np.any(beyond):
                order = np.argsort(s.file_lines[inside][beyond], kind="stable")  # in file order
                bad = [(int(ln), f"{Path(s.path).name}:{ln}: frame {fr} is outside {where}({T} frames: 0..{T - 1})")
                       for ln, fr in zip(s.file_lines[inside][beyond][order], s.file_frames[inside][beyond][order])]
                raise rows_error(f"{s.key}.target_file", bad, s.path)
            frames, targets = s.file_frames[inside], s.file_targets[inside]
            if not len(frames):
                raise ConfigError(f"{s.key}.target_file", f"{Path(s.path).name} lists no frame inside the "
                                  f"window [{lo}, {hi}]", value=s.path)
        else:
            frames = np.arange(lo, hi + 1)
            if s.kind == "target":
                targets = np.broadcast_to(s.target, (len(frames), 3))
            else:
                e = sk.bone(s.effector)
                pose = motion_fk(sk, motion, frames=slice(lo, lo + 1))
                targets = np.broadcast_to(pose.end[0, e] * sk.metres_per_unit, (len(frames), 3))
        f, w, src = blend_ramps(frames, T, s.blend_frames)
        out.append(ContactTargets(s.effector, s.start, f, np.array(targets[src]),
                                  None if s.blend_frames == 0 else w, s.name))
    return out


def contacts_from_config(tables, sk, motion, base_dir: Path, clip: str = "") -> list[ContactTargets]:
    """``[[contacts]]`` -> ContactTargets for one clip; errors name ``contacts[i].key`` (and the clip)."""
    return resolve_contacts(validate_contacts(tables, sk, base_dir), sk, motion, clip)


CONTACT_KEYS = keys_of(ContactTable)  # the keys a [[contacts]] entry may hold
