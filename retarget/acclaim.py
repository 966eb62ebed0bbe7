"""Reading and writing Acclaim ASF (skeleton) and AMC (motion) files.

Parsers follow the file: units, root order and axis, each bone's axis order and dof
order are read, not assumed. Every problem is a :class:`ParseError` naming the file
and the 1-based line. Unknown top-level ``:sections`` are skipped with a
:class:`ParseWarning` (other tools add ``:skin`` and the like); unknown keywords
inside a bone block are errors, because a typo there changes the skeleton.

An AMC is read by a vectorised fast path when its body has the regular layout real
captures have (one frame-number line, then one ``name v1 v2 ...`` line per bone, single
spaces); anything else (comments, blank lines, tabs, any fault) goes to the
line-by-line parser, which is the reference: it accepts the same files, gives the same
Motion, and is the one that words every error. Both run in time linear in the file.

Files larger than a sane capture are refused with a one-line error: see the ``MAX_*``
limits below (README "Parser choices"). Error messages quote at most
:data:`QUOTE_CHARS` characters of a token.

Writing keeps what was read: a Motion read from a file carries its text
(:class:`AmcSource`), and :func:`format_amc` writes every value no stage changed as its
input text, the header lines and line endings as they were; only changed values get
new text, the shortest that reads back exactly.
"""

from __future__ import annotations

import array
import itertools
import math
import re
import warnings
from collections.abc import Iterator
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from . import numtext
from .atomic import atomic_write_chunks, atomic_write_text
from .errors import ParseError, choices_text
from .ranges import MAX_VALUE, METRES_PER_UNIT_RANGE
from .skeleton import ALL_DOFS, INCHES_TO_METRES, Motion, Skeleton

#: Limits per file: what a sane capture can hold. Beyond them a file is refused with a
#: one-line ParseError, so no input costs unbounded time or memory.
MAX_FILE_BYTES = 2**31 - 1  # bytes per ASF or AMC file (2 GiB)
MAX_LINE_CHARS = 1_000_000  # characters per line
MAX_NUMBER_CHARS = 100  # characters per number (a float64 needs at most 24)
MAX_NAME_CHARS = 100  # characters per bone name
MAX_FRAME_DIGITS = 9  # digits per AMC frame number
MAX_BONES = 20_000  # bones per ASF, root included
MAX_FRAMES = 2_000_000  # frames per AMC (4.6 hours at 120 frames/s)
MAX_CELLS = 32_000_000  # AMC frames x skeleton bones (the angle array: 24 bytes a cell, 768 MB)
#: error messages quote at most this many characters of a token
QUOTE_CHARS = 80

MSG_EMPTY = "empty file, expected an Acclaim {kind} file"
MSG_BINARY = "binary data (NUL byte), expected an Acclaim {kind} text file"
MSG_NUMBER = "expected a number, found {token}"
MSG_FINITE = "expected a finite number, found {token}"
MSG_COUNT = "{what} needs {need} values, got {got}"
MSG_UNKNOWN_BONE_AMC = "bone {bone} is not in the skeleton{hint}"
MSG_LONG_LINE = "line of {n:,} characters: at most {limit:,} per line"
MSG_LONG_NUMBER = "number of {n:,} characters: at most {limit} per number"
MSG_RANGE = "{what} value {token} is out of range: at most {limit:,.0f} in magnitude"
_PAIR = re.compile(r"\(\s*([^()\s]+)\s+([^()\s]+)\s*\)")
_BONE_KEYS = ("id", "name", "direction", "length", "axis", "dof", "limits", "bodymass", "cofmass")
_ROOT_KEYS = ("order", "axis", "position", "orientation")
_SECTIONS = (":version", ":name", ":units", ":documentation", ":root", ":bonedata", ":hierarchy")


class ParseWarning(UserWarning):
    """Something in a file was skipped without changing what it means."""


def _quote(token: str) -> str:
    """``repr(token)`` for an error message, cut so the quote shows at most
    :data:`QUOTE_CHARS` characters, escapes included (a megabyte token or a foreign
    binary line gives a short, printable excerpt)."""
    if len(token) <= QUOTE_CHARS and len(repr(token)) <= QUOTE_CHARS + 2:
        return repr(token)
    cut = token[:QUOTE_CHARS]
    while len(repr(cut)) > QUOTE_CHARS + 2:
        cut = cut[:-1]
    return f"{cut!r}... ({len(token):,} characters)"


def _read_bytes(path, kind: str) -> bytes:
    path = Path(path)
    size = path.stat().st_size if path.is_file() else 0
    if size > MAX_FILE_BYTES:
        raise ParseError(path, None, f"{size:,} bytes: an {kind} file may hold at most {MAX_FILE_BYTES:,}")
    data = path.read_bytes()
    if len(data) > MAX_FILE_BYTES:
        raise ParseError(path, None, f"more than {MAX_FILE_BYTES:,} bytes: too large for an {kind} file")
    return data


def _decode(data: bytes, path, kind: str) -> str:
    if not data.strip():
        raise ParseError(path, None, MSG_EMPTY.format(kind=kind))
    if b"\x00" in data:
        line = data[: data.index(b"\x00")].count(b"\n") + 1
        raise ParseError(path, line, MSG_BINARY.format(kind=kind))
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as e:
        line = data[: e.start].count(b"\n") + 1
        raise ParseError(path, line, f"not UTF-8/ASCII text (byte 0x{data[e.start]:02x}), expected an Acclaim {kind} file") from None


def _read_text(path, kind: str) -> str:
    return _decode(_read_bytes(path, kind), path, kind)


def _strip(line: str) -> str:
    i = line.find("#")
    return (line if i < 0 else line[:i]).strip()


def _check_line_lengths(lines, path, first_line: int = 1) -> None:
    """A ParseError at the first line longer than :data:`MAX_LINE_CHARS`."""
    if lines and max(map(len, lines)) > MAX_LINE_CHARS:
        n = next(i for i, l in enumerate(lines) if len(l) > MAX_LINE_CHARS)
        raise ParseError(path, first_line + n, MSG_LONG_LINE.format(n=len(lines[n]), limit=MAX_LINE_CHARS))


def _number(token: str, path, line: int, finite: bool = True) -> float:
    try:
        v = float(token)
    except ValueError:
        raise ParseError(path, line, MSG_NUMBER.format(token=_quote(token))) from None
    if len(token) > MAX_NUMBER_CHARS:
        raise ParseError(path, line, MSG_LONG_NUMBER.format(n=len(token), limit=MAX_NUMBER_CHARS))
    if finite and not math.isfinite(v):
        raise ParseError(path, line, MSG_FINITE.format(token=_quote(token)))
    return v


def _numbers(tokens, n: int, what: str, path, line: int) -> list[float]:
    if len(tokens) != n:
        raise ParseError(path, line, MSG_COUNT.format(what=what, need=n, got=len(tokens)))
    try:  # the common case in one pass; any doubt goes token by token for the exact error
        values = list(map(float, tokens))
        if all(map(math.isfinite, values)) and max(map(len, tokens), default=0) <= MAX_NUMBER_CHARS:
            return values
    except ValueError:
        pass
    return [_number(t, path, line) for t in tokens]


def _bounded(values: list[float], tokens, what: str, path, line: int) -> list[float]:
    """``values`` when each is within :data:`MAX_VALUE` in magnitude (beyond it FK
    could overflow), else a ParseError quoting the first that is not."""
    for v, tok in zip(values, tokens):
        if abs(v) > MAX_VALUE:
            raise ParseError(path, line, MSG_RANGE.format(what=what, token=_quote(tok), limit=MAX_VALUE))
    return values


def _units_length(v: float, token: str, path, line: int) -> float:
    """ASF ``:units length`` L, when 0.0254 / L metres per unit lies in METRES_PER_UNIT_RANGE."""
    lo, hi = METRES_PER_UNIT_RANGE
    if not INCHES_TO_METRES / hi <= v <= INCHES_TO_METRES / lo:
        raise ParseError(path, line, f"units length {_quote(token)} is out of range: "
                                     f"{INCHES_TO_METRES / hi:g} to {INCHES_TO_METRES / lo:g} "
                                     f"({lo:g} to {hi:g} m per unit)")
    return v


def _order_token(token: str, path, line: int, what: str) -> str:
    t = token.upper()
    if not t or any(c not in "XYZ" for c in t) or len(set(t)) != len(t):
        raise ParseError(path, line, f"{what} order must be letters from XYZ without repeats, found {_quote(token)}")
    return t


# ---------------------------------------------------------------------------- ASF
def read_asf(path) -> Skeleton:
    """Read an ASF skeleton file (CRLF, comments and uneven spacing allowed)."""
    text = _read_text(path, "ASF")
    return parse_asf(text, path)


def parse_asf(text: str, path=None) -> Skeleton:
    """Parse ASF text; ``path`` only names the source in errors."""
    raw = text.splitlines()
    _check_line_lengths(raw, path)
    stripped = list(map(str.strip, raw))
    lines = [(_strip(l) if "#" in l else l, n) for n, l in enumerate(stripped, start=1) if l]
    lines = [(l, n) for l, n in lines if l]
    if not lines:
        raise ParseError(path, None, MSG_EMPTY.format(kind="ASF"))
    head = dict(version="1.10", name="", mass=1.0, length=1.0, angle="deg", doc=[])
    root = dict(order=None, axis="XYZ", position=[0.0, 0.0, 0.0], orientation=[0.0, 0.0, 0.0])
    bones: list[dict] = []
    hierarchy: list[tuple[str, list[str], int]] = []
    seen_sections = set()
    i, n_lines = 0, len(lines)

    def section_end(j):
        while j < n_lines and not lines[j][0].startswith(":"):
            j += 1
        return j

    while i < n_lines:
        line, ln = lines[i]
        if not line.startswith(":"):
            raise ParseError(path, ln, f"expected a :section keyword ({', '.join(_SECTIONS)}), found {_quote(line.split()[0])}")
        key, _, rest = line.partition(" ")
        key, rest = key.lower(), rest.strip()
        end = section_end(i + 1)
        body = lines[i + 1 : end]
        if key in seen_sections and key != ":documentation":
            raise ParseError(path, ln, f"section {key} appears twice")
        seen_sections.add(key)
        if key == ":version":
            head["version"] = rest
        elif key == ":name":
            head["name"] = rest
        elif key == ":documentation":
            head["doc"] += ([rest] if rest else []) + [l for l, _ in body]
        elif key == ":units":
            entries = ([(rest, ln)] if rest else []) + body
            for l, n in entries:
                t = l.split()
                if len(t) != 2:
                    raise ParseError(path, n, f"a :units line needs a name and a value, found {_quote(l)}")
                name = t[0].lower()
                if name == "angle":
                    if t[1].lower() not in ("deg", "rad"):
                        raise ParseError(path, n, f"angle unit must be deg or rad, found {_quote(t[1])}")
                    head["angle"] = t[1].lower()
                elif name in ("mass", "length"):
                    v = _number(t[1], path, n)
                    if v <= 0:
                        raise ParseError(path, n, f"units {name} must be positive, found {_quote(t[1])}")
                    head[name] = _units_length(v, t[1], path, n) if name == "length" else v
                else:
                    warnings.warn(ParseWarning(f"{_where(path, n)}: unknown unit {_quote(t[0])} skipped"), stacklevel=2)
        elif key == ":root":
            _parse_root(([(rest, ln)] if rest else []) + body, root, path)
        elif key == ":bonedata":
            bones = _parse_bones(body, path)
        elif key == ":hierarchy":
            hierarchy = _parse_hierarchy(body, path, ln)
        else:
            warnings.warn(ParseWarning(f"{_where(path, ln)}: unknown section {_quote(key)} skipped"), stacklevel=2)
        i = end

    for need in (":root", ":bonedata", ":hierarchy"):
        if need not in seen_sections:
            raise ParseError(path, lines[-1][1], f"missing section {need}")
    if root["order"] is None:
        raise ParseError(path, None, ":root has no 'order' line")
    return _build_skeleton(head, root, bones, hierarchy, path)


def _where(path, line) -> str:
    return f"{Path(path).name if path else '<text>'}:{line}"


def _parse_root(entries, root, path):
    for l, n in entries:
        t = l.split()
        k = t[0].lower()
        if k == "order":
            toks = [x.lower() for x in t[1:]]
            bad = [x for x in toks if x not in ("tx", "ty", "tz", "rx", "ry", "rz")]
            if bad or not toks or len(set(toks)) != len(toks):
                raise ParseError(path, n, f"root order takes distinct TX TY TZ RX RY RZ, found {_quote(' '.join(t[1:]))}")
            root["order"] = toks
        elif k == "axis":
            if len(t) != 2:
                raise ParseError(path, n, MSG_COUNT.format(what="root axis", need=1, got=len(t) - 1))
            root["axis"] = _order_token(t[1], path, n, "root axis")
        elif k in ("position", "orientation"):
            root[k] = _bounded(_numbers(t[1:], 3, f"root {k}", path, n), t[1:], f"root {k}", path, n)
        else:
            raise ParseError(path, n, f"unknown :root keyword {_quote(t[0])}; expected one of {', '.join(_ROOT_KEYS)}")


def _parse_bones(body, path) -> list[dict]:
    bones = []
    cur = None
    i = 0
    while i < len(body):
        l, n = body[i]
        t = l.split()
        k = t[0].lower()
        if k == "begin":
            if cur is not None:
                raise ParseError(path, n, "'begin' inside a bone block; expected 'end' first")
            cur = dict(line=n, dof=(), limits=None, axis=([0.0, 0.0, 0.0], "XYZ"))
        elif k == "end":
            if cur is None:
                raise ParseError(path, n, "'end' without 'begin'")
            for req in ("name", "direction", "length"):
                if req not in cur:
                    raise ParseError(path, n, f"bone block from line {cur['line']} has no {req!r}")
            lim = cur["limits"]
            if lim is not None and len(lim[0]) != len(cur["dof"]):
                raise ParseError(path, lim[1], f"bone {_quote(cur['name'])} has {len(cur['dof'])} dofs but {len(lim[0])} limits")
            if len(bones) + 1 >= MAX_BONES:
                raise ParseError(path, n, f"more than {MAX_BONES:,} bones: the limit per ASF file")
            bones.append(cur)
            cur = None
        elif cur is None:
            raise ParseError(path, n, f"expected 'begin' of a bone block, found {_quote(t[0])}")
        elif k == "id":
            cur["id"] = t[1] if len(t) > 1 else ""
        elif k == "name":
            if len(t) != 2:
                raise ParseError(path, n, MSG_COUNT.format(what="name", need=1, got=len(t) - 1))
            if len(t[1]) > MAX_NAME_CHARS:
                raise ParseError(path, n, f"bone name of {len(t[1]):,} characters: at most {MAX_NAME_CHARS} per name")
            cur["name"] = t[1]
            cur["name_line"] = n
        elif k == "direction":
            cur["direction"] = _bounded(_numbers(t[1:], 3, "direction", path, n), t[1:], "direction", path, n)
        elif k == "length":
            (cur["length"],) = _bounded(_numbers(t[1:], 1, "length", path, n), t[1:], "length", path, n)
            if cur["length"] < 0:
                raise ParseError(path, n, f"length must not be negative, found {_quote(t[1])}")
        elif k == "axis":
            if len(t) != 5:
                raise ParseError(path, n, "axis needs 3 angles and an order (e.g. 'axis 0 0 20 XYZ'), "
                                          f"got {len(t) - 1} values")
            cur["axis"] = (_bounded(_numbers(t[1:4], 3, "axis", path, n), t[1:4], "axis", path, n),
                           _order_token(t[4], path, n, "axis"))
        elif k == "dof":
            toks = [x.lower() for x in t[1:]]
            bad = [x for x in toks if x not in ALL_DOFS]
            if bad:
                raise ParseError(path, n, f"unknown dof {_quote(bad[0])}; dofs: {', '.join(ALL_DOFS)}")
            if len(set(toks)) != len(toks) or not toks:
                raise ParseError(path, n, f"dof line must list distinct dofs, found {_quote(' '.join(t[1:]))}")
            cur["dof"] = tuple(toks)
        elif k == "limits":
            text = l[len(t[0]):]
            j = i
            need = len(cur["dof"])
            pairs = _PAIR.findall(text)
            while len(pairs) < need and j + 1 < len(body) and body[j + 1][0].startswith("("):
                j += 1
                text += " " + body[j][0]
                pairs = _PAIR.findall(text)
            leftover = _PAIR.sub("", text).strip()
            if leftover:
                raise ParseError(path, body[j][1], f"limits take '(min max)' pairs, found {_quote(leftover)}")
            lim = []
            for a, b in pairs:
                lo, hi = _number(a, path, n, finite=False), _number(b, path, n, finite=False)
                if math.isnan(lo) or math.isnan(hi) or lo > hi:
                    raise ParseError(path, n, f"limit pair ({a} {b}) needs min <= max")
                lim.append((lo, hi))
            cur["limits"] = (lim, n)
            i = j
        elif k in ("bodymass", "cofmass"):
            (cur[k],) = _numbers(t[1:], 1, k, path, n)
        else:
            raise ParseError(path, n, f"unknown bone keyword {_quote(t[0])}; expected one of {', '.join(_BONE_KEYS)}")
        i += 1
    if cur is not None:
        raise ParseError(path, body[-1][1] if body else None, f"bone block from line {cur['line']} has no 'end' (truncated file?)")
    return bones


def _parse_hierarchy(body, path, ln):
    rows = []
    inside = False
    closed = False
    for l, n in body:
        t = l.split()
        if t[0].lower() == "begin" and len(t) == 1 and not inside:
            inside = True
        elif t[0].lower() == "end" and len(t) == 1 and inside:
            inside, closed = False, True
        elif inside:
            rows.append((t[0], t[1:], n))
        else:
            raise ParseError(path, n, f"expected 'begin' or 'end' in :hierarchy, found {_quote(t[0])}")
    if not closed:
        raise ParseError(path, body[-1][1] if body else ln, ":hierarchy has no 'begin ... end' block (truncated file?)")
    return rows


def _build_skeleton(head, root, bones, hierarchy, path) -> Skeleton:
    names = ["root"]
    lines = {"root": None}
    for b in bones:
        if b["name"] in lines:
            raise ParseError(path, b["name_line"], f"duplicate bone {_quote(b['name'])}")
        names.append(b["name"])
        lines[b["name"]] = b["line"]
    index = {nm: i for i, nm in enumerate(names)}
    parents = [-2] * len(names)
    parents[0] = -1
    for parent, kids, n in hierarchy:
        if parent not in index:
            raise ParseError(path, n, f"hierarchy names unknown bone {_quote(parent)}; bones: {choices_text(names)}")
        for kid in kids:
            if kid not in index:
                raise ParseError(path, n, f"hierarchy names unknown bone {_quote(kid)}; bones: {choices_text(names)}")
            if kid == "root":
                raise ParseError(path, n, "hierarchy makes 'root' a child")
            if parents[index[kid]] != -2:
                raise ParseError(path, n, f"bone {_quote(kid)} has two parents in :hierarchy")
            parents[index[kid]] = index[parent]
    for j, p in enumerate(parents):
        if p == -2:
            raise ParseError(path, lines[names[j]], f"bone {_quote(names[j])} has no parent in :hierarchy")
    # Every chain must reach the root. A walk stops at the first bone known to reach it,
    # so the check is linear in the bone count however deep the chains are.
    reaches_root = [False] * len(names)
    reaches_root[0] = True
    for j in range(len(names)):
        walk, on_walk, p = [], set(), j
        while not reaches_root[p]:
            if p in on_walk:
                raise ParseError(path, hierarchy[-1][2] if hierarchy else None,
                                 f"hierarchy has a cycle through bone {_quote(names[j])}")
            on_walk.add(p)
            walk.append(p)
            p = parents[p]
        for b in walk:
            reaches_root[b] = True
    direction = np.array([[0.0, 0.0, 0.0]] + [b["direction"] for b in bones])
    length = np.array([0.0] + [b["length"] for b in bones])
    axis_values = np.array([root["orientation"]] + [b["axis"][0] for b in bones], dtype=np.float64)
    axis_order = [root["axis"]] + [b["axis"][1] for b in bones]
    dofs = [tuple(root["order"])] + [b["dof"] for b in bones]
    limits = [()] + [tuple(b["limits"][0]) if b["limits"] else () for b in bones]
    return Skeleton(
        names=tuple(names), parents=np.array(parents), direction=direction, length=length,
        axis_values=axis_values, axis_order=tuple(axis_order), dofs=tuple(dofs),
        dof_limits=tuple(limits), position=np.array(root["position"], float),
        units_length=head["length"], units_mass=head["mass"], angle_unit=head["angle"],
        name=head["name"], version=head["version"], documentation=tuple(head["doc"]),
        ids=(None,) + tuple(b.get("id") for b in bones),
        bodymass=(None,) + tuple(b.get("bodymass") for b in bones),
        cofmass=(None,) + tuple(b.get("cofmass") for b in bones),
        hierarchy=tuple((p, tuple(k)) for p, k, _ in hierarchy),
    )


def _fmt(v: float) -> str:
    """Shortest text that reads back as the same float64."""
    if v == 0:
        return "0"
    r = repr(float(v))
    return r[:-2] if r.endswith(".0") else r


def format_asf(sk: Skeleton) -> str:
    """ASF text for a skeleton; ``parse_asf(format_asf(s))`` reproduces ``s`` exactly."""
    out = ["# ASF written by retarget", f":version {sk.version}", f":name {sk.name}", ":units",
           f"  mass {_fmt(sk.units_mass)}", f"  length {_fmt(sk.units_length)}", f"  angle {sk.angle_unit}"]
    if sk.documentation:
        out.append(":documentation")
        out += [f"  {d}" for d in sk.documentation]
    out += [":root", "  order " + " ".join(d.upper() for d in sk.dofs[0]), f"  axis {sk.axis_order[0]}",
            "  position " + " ".join(_fmt(v) for v in sk.position),
            "  orientation " + " ".join(_fmt(v) for v in sk.axis_values[0]), ":bonedata"]
    for j in range(1, sk.n_bones):
        out += ["  begin"]
        if sk.ids[j] is not None:
            out.append(f"    id {sk.ids[j]}")
        out += [f"    name {sk.names[j]}", "    direction " + " ".join(_fmt(v) for v in sk.direction[j]),
                f"    length {_fmt(sk.length[j])}",
                "    axis " + " ".join(_fmt(v) for v in sk.axis_values[j]) + f" {sk.axis_order[j]}"]
        if sk.bodymass[j] is not None:
            out.append(f"    bodymass {_fmt(sk.bodymass[j])}")
        if sk.cofmass[j] is not None:
            out.append(f"    cofmass {_fmt(sk.cofmass[j])}")
        if sk.dofs[j]:
            out.append("    dof " + " ".join(sk.dofs[j]))
        for k, (lo, hi) in enumerate(sk.dof_limits[j]):
            out.append(("    limits " if k == 0 else "           ") + f"({_fmt(lo)} {_fmt(hi)})")
        out.append("  end")
    out += [":hierarchy", "  begin"]
    for p, kids in sk.hierarchy:  # at most 1000 children a line: lines stay far below MAX_LINE_CHARS
        out += [f"    {p} {' '.join(kids[i: i + 1000])}" for i in range(0, len(kids), 1000)]
    out += ["  end", ""]
    return "\n".join(out)


def write_asf(sk: Skeleton, path) -> None:
    """Write an ASF file atomically."""
    atomic_write_text(path, format_asf(sk))


# ---------------------------------------------------------------------------- AMC
_SLOTS = {d: k for k, d in enumerate(("rx", "ry", "rz", "tx", "ty", "tz", "l"))}
_CHUNK_BYTES = 1 << 21  # the vectorised reader takes about this much text at a time
_MIN_CHUNK = 1 << 14  # ... and halves down to this around a fault


@dataclass(frozen=True, eq=False)
class AmcSource:
    """An AMC file's text as read, and the values read from it, so a writer can give it back.

    text : the whole file; body : offset in ``text`` of the first frame's line
    newline : the body's line ending, "\\r\\n" or "\\n"
    frame_start : (T + 1,) int64 offsets in ``text`` of each frame's first line, then
        ``len(text)``; None when the frames are not this file's (after ``Motion.take``)
    regular : the body is exactly a frame-number line and one ``name v1 v2 ...`` line per
        bone in ``bone_order``, single spaces, ``newline`` endings: rebuilt from tokens
    root, angles, translation, stretch : the arrays as read; a value still equal to these
        (bit for bit) is written as its input text
    dofs, bone_order, angle_unit, first_frame, header : the layout the text has
    """

    text: str
    body: int
    newline: str
    frame_start: np.ndarray | None
    regular: bool
    root: np.ndarray
    angles: np.ndarray
    translation: np.ndarray | None
    stretch: np.ndarray | None
    dofs: tuple
    bone_order: tuple
    angle_unit: str
    first_frame: int
    header: tuple

    def without_frames(self) -> "AmcSource":
        """This source for a motion with other frames: header and line endings only."""
        return AmcSource(self.text[: self.body], self.body, self.newline, None, False, self.root[:0],
                         self.angles[:0], None, None, self.dofs, self.bone_order, self.angle_unit,
                         self.first_frame, self.header)

    def fits(self, motion: Motion, sk: Skeleton) -> bool:
        """Whether ``motion`` has this file's frames and layout, value for value."""
        return (self.frame_start is not None and motion.n_frames == len(self.frame_start) - 1
                and motion.first_frame == self.first_frame and motion.angle_unit == self.angle_unit
                and tuple(motion.bone_order) == self.bone_order and sk.dofs == self.dofs
                and motion.angles.shape == self.angles.shape)


def read_amc(path, skeleton: Skeleton, fps: float = 120.0) -> Motion:
    """Read an AMC motion for ``skeleton``. Frames must be numbered consecutively."""
    return parse_amc(_read_text(path, "AMC"), skeleton, path, fps=fps)


def parse_amc(text: str, sk: Skeleton, path=None, fps: float = 120.0) -> Motion:
    """Parse AMC text into a Motion (angles [rad], translations [file units]).

    The Motion carries the text (``Motion.source``) for :func:`format_amc`.
    """
    motion = _AmcReader(text, sk, path).read(fps)
    _check_magnitudes(motion, path)
    return motion


def _check_magnitudes(motion: Motion, path) -> None:
    """A ParseError at the first AMC value beyond :data:`MAX_VALUE` in magnitude
    (in file units or the file's angle unit): beyond it FK could overflow. The arrays
    are tested at once; only a clip that fails is searched for the line."""
    angle_limit = np.deg2rad(MAX_VALUE) if motion.angle_unit == "deg" else MAX_VALUE
    extra = [x for x in (motion.translation, motion.stretch) if x is not None]
    if (np.abs(motion.angles).max(initial=0.0) <= angle_limit and np.abs(motion.root).max(initial=0.0) <= MAX_VALUE
            and all(np.abs(x).max(initial=0.0) <= MAX_VALUE for x in extra)):
        return  # the common case, one reduction per array (a NaN fails it: the full check below runs)
    big = (np.abs(motion.angles) > angle_limit).any(axis=(1, 2)) | (np.abs(motion.root) > MAX_VALUE).any(axis=1)
    if motion.translation is not None:
        big |= (np.abs(motion.translation) > MAX_VALUE).any(axis=(1, 2))
    if motion.stretch is not None:
        big |= (np.abs(motion.stretch) > MAX_VALUE).any(axis=1)
    src = motion.source
    if not big.any() or src is None or src.frame_start is None:
        return
    f = int(np.flatnonzero(big)[0])
    lo, hi = int(src.frame_start[f]), int(src.frame_start[f + 1])
    first_line = src.text.count("\n", 0, lo) + 1
    for k, line in enumerate(src.text[lo:hi].splitlines()[1:], start=first_line + 1):
        parts = line.split("#")[0].split()
        for tok in parts[1:]:
            if abs(float(tok)) > MAX_VALUE:
                raise ParseError(path, k, MSG_RANGE.format(what=_quote(parts[0]), token=_quote(tok),
                                                          limit=MAX_VALUE))


def _frame_limit(sk: Skeleton) -> int:
    return max(1, min(MAX_FRAMES, MAX_CELLS // sk.n_bones))


def _msg_frame_limit(sk: Skeleton) -> str:
    return (f"more than {_frame_limit(sk):,} frames: the limit per AMC file for a skeleton of "
            f"{sk.n_bones:,} bones (frames <= {MAX_FRAMES:,}, frames x bones <= {MAX_CELLS:,})")


def _is_frame_number(token: str) -> bool:
    # isdecimal, not isdigit: int() takes exactly the decimal digits (any script), while
    # isdigit() also passes superscripts like '²' that int() refuses.
    return token.isdecimal()


def _check_frame_digits(token: str, path, line: int) -> int:
    if len(token) > MAX_FRAME_DIGITS:
        raise ParseError(path, line, f"frame number of {len(token):,} digits: at most {MAX_FRAME_DIGITS}")
    return int(token)


def _bones_with_dofs(sk: Skeleton) -> str:
    return choices_text(n for n, d in zip(sk.names, sk.dofs) if d)


def _motion_from_table(sk: Skeleton, table: np.ndarray, cols, unit: str, **kw) -> Motion:
    """Assemble a Motion from the values as the file holds them.

    table : (T, C) float64, column c the values of dof cols[c] = (bone, dof name)
    """
    T, J = table.shape[0], sk.n_bones
    has_t = any(d in ("tx", "ty", "tz") for dofs in sk.dofs[1:] for d in dofs)
    has_l = any("l" in dofs for dofs in sk.dofs[1:])
    slot = np.array([_SLOTS[d] for _, d in cols], np.int64)
    bone = np.array([j for j, _ in cols], np.int64)
    angles = np.zeros((T, J, 3))
    root = np.zeros((T, 3))
    translation = np.zeros((T, J, 3)) if has_t else None
    stretch = np.zeros((T, J)) if has_l else None
    a = np.flatnonzero(slot < 3)
    _copy_columns(angles.reshape(T, J * 3), bone[a] * 3 + slot[a], table, a)
    if unit == "deg":
        np.deg2rad(angles, out=angles)  # elementwise: the same bits as converting each value
    r = np.flatnonzero((slot >= 3) & (slot < 6) & (bone == 0))
    root[:, slot[r] - 3] = table[:, r]
    if has_t:
        t = np.flatnonzero((slot >= 3) & (slot < 6) & (bone > 0))
        _copy_columns(translation.reshape(T, J * 3), bone[t] * 3 + slot[t] - 3, table, t)
    if has_l:
        s = np.flatnonzero((slot == 6) & (bone > 0))
        _copy_columns(stretch, bone[s], table, s)
    return Motion(root=root, angles=angles, translation=translation, stretch=stretch, angle_unit=unit, **kw)


def _copy_columns(dest: np.ndarray, to: np.ndarray, table: np.ndarray, cols: np.ndarray) -> None:
    """dest[:, to] = table[:, cols], as slices where both run on by one (a bone's x y z):
    a few block copies instead of one strided pass over ``dest`` per column."""
    if not len(cols):
        return
    cut = np.flatnonzero((np.diff(to) != 1) | (np.diff(cols) != 1)) + 1
    for lo, hi in zip(np.concatenate([[0], cut]).tolist(), np.concatenate([cut, [len(cols)]]).tolist()):
        dest[:, to[lo]: to[hi - 1] + 1] = table[:, cols[lo]: cols[hi - 1] + 1]


def _with_source(motion: Motion, text: str, body: int, newline: str, frame_start, regular: bool,
                 sk: Skeleton) -> Motion:
    src = AmcSource(text, body, newline, np.asarray(frame_start, np.int64), regular, motion.root, motion.angles,
                    motion.translation, motion.stretch, sk.dofs, motion.bone_order, motion.angle_unit,
                    motion.first_frame, motion.header)
    # The reader's own new Motion: attach without a copy of its arrays (they are shared, read-only).
    object.__setattr__(motion, "source", src)
    return motion


# ----------------------------------------------------------------------------- AMC: reading
def _parse_amc_lines(text: str, sk: Skeleton, path=None, fps: float = 120.0) -> Motion:
    """The reader with every line read one at a time: the reference the fast path is
    tested against (same Motion, same errors)."""
    return _AmcReader(text, sk, path).read(fps, vectorised=False)


class _AmcReader:
    """The state of one AMC being read, fed by two readers of the same format.

    The body is taken a chunk of about :data:`_CHUNK_BYTES` at a time. A chunk of whole
    regular frames (a frame-number line, then the first frame's bone lines in its order,
    single spaces, plain numbers) is read vectorised; a chunk that is not is halved until
    what comes before the fault is read so, and the fault is read line by line, up to the
    next frame line past a stretch that grows while the file stays irregular.
    Both append the same records (frames, bone lines, values) in file order, and every
    error is worded by the line reader or by :meth:`_finish` over all of them, so the
    result and the messages do not depend on which reader read what.
    """

    def __init__(self, text: str, sk: Skeleton, path):
        self.text, self.sk, self.path = text, sk, path
        self.counts = [len(d) for d in sk.dofs]
        self.limit = _frame_limit(sk)
        self.unit, self.header = "deg", []
        self.frame_numbers, self.frame_lines, self.frame_offsets = array.array("q"), array.array("q"), array.array("q")
        # Bone lines and values, in file order. A stretch the line reader read is
        # (bones, line numbers, values); a regular chunk is (order, frames, first frame's
        # line, values (frames, dofs), first frame's index): its records stay implicit.
        # Every frame lies wholly in one of them.
        self.segments = []
        self.bone_of, self.line_of = array.array("q"), array.array("q")
        self.values, self.pending, self.pending_from = [], [], 0
        self.number_error = None
        self.ln = 0  # lines read so far
        self.all_regular = True
        self.crlf = None
        self.order = None  # the bone order of frame 0, when a regular chunk read it

    # -- driving
    def read(self, fps: float, vectorised: bool = True) -> Motion:
        """The Motion (or the file's first error); ``vectorised=False`` reads every line
        one at a time (the reference the tests compare the fast path with)."""
        n = len(self.text)
        pos = self._header()
        size, stretch = _CHUNK_BYTES, _MIN_CHUNK
        while pos < n:
            if vectorised:
                got = self._regular(pos, size)
                if got is not None:
                    pos, size, stretch = got, _CHUNK_BYTES, _MIN_CHUNK
                    continue
                if size > _MIN_CHUNK:  # halve: the frames before the fault still go vectorised
                    size //= 2
                    continue
            self.all_regular = False
            pos = self._by_lines(pos, pos + stretch)  # just past the fault
            self._flush()
            size, stretch = _CHUNK_BYTES, min(2 * stretch, 1 << 26)  # a file irregular throughout: soon all by lines
        self._flush()
        self._close_lines()
        return self._finish(fps)

    def _header(self) -> int:
        """Read header lines (comments, :keywords) up to the first frame number; returns
        that line's offset (the text's length when there is none)."""
        for line, start, _ in _lines(self.text):
            self.ln += 1
            if len(line) > MAX_LINE_CHARS:
                raise ParseError(self.path, self.ln, MSG_LONG_LINE.format(n=len(line), limit=MAX_LINE_CHARS))
            stripped = line.rstrip()
            bare = _strip(stripped)
            if not bare:
                if stripped.strip().startswith("#"):
                    self.header.append(stripped.strip())
                continue
            if bare.startswith(":"):
                key = bare.split()[0].upper()
                if key == ":DEGREES":
                    self.unit = "deg"
                elif key == ":RADIANS":
                    self.unit = "rad"
                elif key != ":FULLY-SPECIFIED":
                    warnings.warn(ParseWarning(f"{_where(self.path, self.ln)}: unknown AMC keyword {_quote(key)} "
                                               "skipped"), stacklevel=4)
                continue
            if not _is_frame_number(bare):
                raise ParseError(self.path, self.ln, f"expected a frame number, found {_quote(bare.split()[0])}")
            self.ln -= 1  # the body readers read this line again
            return start
        return len(self.text)

    # -- the vectorised reader
    def _regular(self, pos: int, size: int) -> int | None:
        """Read whole regular frames from ``pos`` (about ``size`` characters); the offset
        after them, or None."""
        text = self.text
        end = text.find("\n", pos + size)
        end = len(text) if end < 0 else end + 1
        piece = text[pos:end]
        if not piece.isascii() or "#" in piece:
            return None
        # The chunk's own first frame gives its layout: the records are the line reader's
        # whatever the order; the file is regular only if every chunk has the same one.
        layout = _regular_layout(piece, self.sk)
        if layout is None:
            return None
        order = layout[0]
        data = piece.encode("ascii")
        arr = np.frombuffer(data, np.uint8)
        seps = np.flatnonzero(arr <= 32)  # spaces, line ends and any other control byte
        kinds = arr[seps]
        newlines = np.flatnonzero(kinds == 10)
        L = len(order) + 1
        k = len(newlines) // L
        if k == 0:
            return None
        crlf = bool(seps[newlines[0]] > 0 and arr[seps[newlines[0]] - 1] == 13)
        if self.crlf is None:
            self.crlf = crlf
        if crlf != self.crlf:
            return None
        t = len(self.frame_numbers)
        if t + k > self.limit:
            return None
        n_seps = int(newlines[k * L - 1]) + 1
        stop = int(seps[n_seps - 1]) + 1
        first = self.frame_numbers[-1] + 1 if t else None
        got = _regular_chunk(arr, numtext.padded(memoryview(data)[:stop]), seps[:n_seps], kinds[:n_seps], k, int(crlf), order,
                             [self.counts[j] for j in order], self.sk, first)
        if got is None:
            return None
        values, first, frame_starts = got
        if self.order is None and not self.frame_numbers:
            self.order = order
        elif order != self.order:
            self.all_regular = False
        self._flush()
        self._close_lines()
        self.segments.append((np.array(order, np.int64), k, self.ln + 1, values.reshape(k, -1), t))
        self.frame_numbers.frombytes((first + np.arange(k, dtype=np.int64)).tobytes())
        self.frame_lines.frombytes((self.ln + 1 + L * np.arange(k, dtype=np.int64)).tobytes())
        self.frame_offsets.frombytes((pos + frame_starts).astype(np.int64).tobytes())
        self.ln += k * L
        return pos + stop

    # -- the line reader
    def _by_lines(self, pos: int, stop: int) -> int:
        """Read lines from ``pos`` up to the first frame line at or after ``stop``; returns
        that line's offset (the text's length at the end)."""
        text, sk, path = self.text, self.sk, self.path
        index, counts = sk.index, self.counts
        bone_of, line_of, pending = self.bone_of, self.line_of, self.pending
        ln = self.ln
        for lines, starts, last_block in _blocks(text, pos):
            if max(map(len, lines), default=0) > MAX_LINE_CHARS:  # checked a block at a time, in C
                k = next(i for i, x in enumerate(lines) if len(x) > MAX_LINE_CHARS)
                raise ParseError(path, ln + k + 1, MSG_LONG_LINE.format(n=len(lines[k]), limit=MAX_LINE_CHARS))
            n_block = len(lines)
            for k, line in enumerate(lines):
                if "#" in line:
                    line = line[: line.index("#")]
                parts = line.split()
                if not parts:
                    ln += 1
                    continue
                name = parts[0]
                if len(parts) == 1 and name.isdecimal():
                    if starts[k] >= stop:
                        self.ln = ln
                        return starts[k]
                    ln += 1
                    if len(self.frame_numbers) >= self.limit:
                        raise ParseError(path, ln, _msg_frame_limit(sk))
                    self.frame_numbers.append(_check_frame_digits(name, path, ln))
                    self.frame_lines.append(ln)
                    self.frame_offsets.append(starts[k])
                    continue
                ln += 1
                b = index.get(name)
                last = last_block and k == n_block - 1
                if b is None or not counts[b]:
                    if name.startswith(":"):
                        raise ParseError(path, ln, f"keyword {_quote(name)} after the first frame")
                    hint = " (it has no dofs)" if b is not None else f"; bones with dofs: {_bones_with_dofs(sk)}"
                    raise ParseError(path, ln, MSG_UNKNOWN_BONE_AMC.format(bone=_quote(name), hint=hint)
                                     + self._truncated(last))
                if len(parts) - 1 != counts[b]:
                    raise ParseError(path, ln, MSG_COUNT.format(what=_quote(name), need=counts[b], got=len(parts) - 1)
                                     + self._truncated(last))
                del parts[0]
                pending += parts
                bone_of.append(b)
                line_of.append(ln)
                if len(pending) >= 1 << 16:
                    self.ln = ln
                    self._flush()
        self.ln = ln
        return len(text)

    def _close_lines(self) -> None:
        """End the line reader's current stretch of bone lines (numbers already flushed)."""
        if len(self.bone_of):
            self.segments.append((np.frombuffer(self.bone_of, np.int64), np.frombuffer(self.line_of, np.int64),
                                  np.concatenate(self.values)))
            self.bone_of, self.line_of = array.array("q"), array.array("q")
        self.values = []
        self.pending_from = 0

    def _truncated(self, last: bool) -> str:
        # A line cut short at the end of a file that does not end in a newline.
        return " (truncated file?)" if last and not self.text.endswith(("\n", "\r")) else ""

    def _flush(self) -> None:
        # Numbers are converted in blocks (bounded memory); a bad one is reported only
        # after the structure checks, the order of precedence the errors have.
        if not self.pending:
            self.pending_from = len(self.line_of)
            return
        vals, bad = _convert_values(self.pending)
        self.values.append(vals)
        if bad and self.number_error is None:
            self.number_error = _first_bad_number(self.text, self.line_of[self.pending_from:], self.path)
        self.pending.clear()
        self.pending_from = len(self.line_of)

    # -- the checks over the whole file, and the Motion
    def _finish(self, fps: float) -> Motion:
        sk, path = self.sk, self.path
        T = len(self.frame_numbers)
        if T == 0:
            raise ParseError(path, None, "no frames: expected frame numbers followed by bone lines")
        fn = np.frombuffer(self.frame_numbers, np.int64)
        frame_lines = self.frame_lines
        bad = np.flatnonzero(np.diff(fn) != 1)
        if bad.size:
            k = bad[0] + 1
            raise ParseError(path, frame_lines[k], f"frame number {fn[k]} follows {fn[k - 1]}: frames must be consecutive")
        if not self.segments:
            raise ParseError(path, frame_lines[0], f"frame {fn[0]} lists no bones; expected a line for each of "
                                                   f"{_bones_with_dofs(sk)}")
        if self.number_error is not None:
            raise self.number_error
        if self.all_regular:  # every frame lists frame 0's order once, finite plain numbers: nothing to check
            table = np.concatenate([seg[3] for seg in self.segments])
            cols = [(j, d) for j in self.order for d in sk.dofs[j]]
            m = _motion_from_table(sk, table, cols, self.unit, fps=fps, first_frame=int(fn[0]),
                                   bone_order=tuple(self.order), header=tuple(self.header))
            frame_start = np.append(np.frombuffer(self.frame_offsets, np.int64), len(self.text))
            return _with_source(m, self.text, int(frame_start[0]), "\r\n" if self.crlf else "\n", frame_start,
                                True, sk)
        return self._finish_mixed(fps, T, fn)

    def _finish_mixed(self, fps: float, T: int, fn: np.ndarray) -> Motion:
        """The checks and the Motion when the line reader read some of the file.

        Regular chunks were checked as they were read (finite plain numbers, each frame
        its chunk's order once), so only the line reader's frames are searched for
        duplicates, and a regular chunk lacks bones only as a whole.
        """
        sk, path, J = self.sk, self.path, self.sk.n_bones
        counts = np.array(self.counts)
        frame_lines = np.frombuffer(self.frame_lines, np.int64)
        lines_read = [seg for seg in self.segments if len(seg) == 3]
        for bones, lines, values in lines_read:  # the first non-finite value, in file order
            if not np.isfinite(values).all():
                k = np.searchsorted(np.cumsum(counts[bones]), np.flatnonzero(~np.isfinite(values))[0], side="right")
                raise ParseError(path, int(lines[k]), MSG_FINITE.format(token=_quote(sk.names[bones[k]] + " value")))
        bone_of = np.concatenate([seg[0] for seg in lines_read] or [np.zeros(0, np.int64)])
        line_of = np.concatenate([seg[1] for seg in lines_read] or [np.zeros(0, np.int64)])
        frame_of = np.searchsorted(frame_lines, line_of) - 1  # the frame line above each bone line
        key = frame_of * J + bone_of
        srt = np.sort(key)
        dup = srt[1:][srt[1:] == srt[:-1]]
        if dup.size:
            f, b = divmod(int(dup.min()), J)
            k = np.flatnonzero(key == dup.min())[1]
            raise ParseError(path, int(line_of[k]), f"bone {_quote(sk.names[b])} appears twice in frame {fn[f]}")
        present = np.zeros(J, bool)
        present[bone_of] = True
        for seg in self.segments:
            if len(seg) == 5:
                present[seg[0]] = True
        n_present = int(present.sum())
        # The first frame lacking a bone: in a line-read stretch, or a whole regular chunk.
        listed = np.bincount(frame_of, minlength=T)
        for seg in self.segments:
            if len(seg) == 5:
                order, k, _, _, t0 = seg
                listed[t0: t0 + k] = len(order)
        short = np.flatnonzero(listed < n_present)
        if short.size:
            f = int(short[0])
            seg = next((s for s in self.segments if len(s) == 5 and s[4] <= f < s[4] + s[1]), None)
            have = set(seg[0].tolist()) if seg is not None else set(bone_of[frame_of == f].tolist())
            names = [sk.names[b] for b in np.flatnonzero(present) if b not in have]
            raise ParseError(path, int(frame_lines[f]), f"frame {fn[f]} lacks bones {', '.join(names)} (truncated file?)")
        # Every frame lists every present bone once: fill a (T, dofs) table, a column per dof.
        first = self.segments[0]
        order = (tuple(int(b) for b in first[0]) if len(first) == 5 else
                 tuple(int(b) for b in bone_of[frame_of == 0]))
        col_of = np.full(J, -1, np.int64)
        col_of[present] = np.cumsum(counts * present)[present] - counts[present]
        table = np.empty((T, int((counts * present).sum())))
        for seg in self.segments:
            if len(seg) == 5:  # a regular chunk: its columns, in its order, are runs of the table's
                order_r, k, _, values, t0 = seg
                to = np.concatenate([col_of[b] + np.arange(counts[b]) for b in order_r])
                _copy_columns(table[t0: t0 + k], to, values, np.arange(values.shape[1]))
            else:
                bones, lines, values = seg
                cnt = counts[bones]
                off = np.cumsum(cnt) - cnt
                rows = np.repeat(np.searchsorted(frame_lines, lines) - 1, cnt)
                cols = np.repeat(col_of[bones] - off, cnt) + np.arange(len(values))
                table[rows, cols] = values
        cols = [(int(b), d) for b in np.flatnonzero(present) for d in sk.dofs[b]]
        m = _motion_from_table(sk, table, cols, self.unit, fps=fps, first_frame=int(fn[0]), bone_order=order,
                               header=tuple(self.header))
        frame_start = np.append(np.frombuffer(self.frame_offsets, np.int64), len(self.text))
        return _with_source(m, self.text, int(frame_start[0]), _newline_of(self.text), frame_start, False, sk)


def _regular_layout(piece: str, sk: Skeleton):
    """The bone order and value counts of the first frame of ``piece``, when regular."""
    index = sk.index
    order, counts, seen = [], [], set()
    nl = piece.find("\n")
    if nl < 0 or not piece[:nl].rstrip("\r").isdigit():
        return None
    pos = nl + 1
    while pos < len(piece):
        end = piece.find("\n", pos)
        if end < 0:
            return None
        line = piece[pos:end].rstrip("\r")
        if line.isdigit():
            break
        parts = line.split(" ")
        b = index.get(parts[0])
        if b is None or not sk.dofs[b] or len(parts) - 1 != len(sk.dofs[b]) or b in seen:
            return None
        seen.add(b)
        order.append(b)
        counts.append(len(sk.dofs[b]))
        pos = end + 1
    return (order, counts) if order else None


def _regular_chunk(arr, buf, seps, kinds, k, crlf, order, counts, sk, first):
    """Values (k * nv,) of the k whole regular frames at the start of ``arr``, the first
    frame number (``first``, or read when None) and each frame's start offset; None if
    any line is not regular.

    seps : offsets of every byte <= 32 in the frames' text (the last is the k-th frame's
    last line end), kinds : those bytes. Regular means: per frame, the separators are a
    frame line's end, then per bone of ``order`` one space per value and a line end
    (``\\r\\n`` when ``crlf``), every token between them non-empty; bone lines start
    with their names, frame lines are consecutive numbers, values plain finite decimals.
    """
    nl = b"\r\n" if crlf else b"\n"
    per_frame = nl + b"".join(b" " * c + nl for c in counts)
    S = len(per_frame)
    if len(seps) != k * S or seps[0] == 0:
        return None
    if not np.array_equal(kinds.reshape(k, S), np.broadcast_to(np.frombuffer(per_frame, np.uint8), (k, S))):
        return None
    if crlf:
        gap = np.diff(seps)
        if not (gap[kinds[:-1] == 13] == 1).all():  # no byte between a CR and its LF
            return None
        ends = seps[kinds != 10]  # a token ends at a space or a CR; the next starts after it (and the LF)
        starts = np.empty_like(ends)
        starts[0] = 0
        starts[1:] = ends[:-1] + 1 + (arr[ends[:-1]] == 13)
    else:
        ends = seps
        starts = np.empty_like(ends)
        starts[0] = 0
        starts[1:] = ends[:-1] + 1
    length = ends - starts
    if length.min() <= 0:
        return None
    L = len(order) + 1
    nv = sum(counts)
    row = np.arange(k, dtype=np.int64)[:, None] * (L + nv)  # each frame's first token
    name_col = np.cumsum([1] + [1 + c for c in counts[:-1]])
    value_col = np.concatenate([np.arange(c) + n + 1 for c, n in zip(counts, name_col)]).astype(np.int64)
    # each bone line starts with its name: the token's length and bytes, 8 at a time
    # (flat gathers: a 2-D fancy index would cost a transposed copy)
    names = [sk.names[j].encode("utf-8") for j in order]
    name_tok = (row + name_col).ravel()
    if not np.array_equal(length[name_tok].reshape(k, L - 1), np.broadcast_to([len(n) for n in names], (k, L - 1))):
        return None
    words = numtext._words(buf)
    P = numtext.PAD
    for w in range(0, max(map(len, names)), 8):
        cols = [i for i, n in enumerate(names) if len(n) > w]
        want = np.array([int.from_bytes(names[i][w: w + 8], "little") for i in cols], np.uint64)
        mask = np.array([(1 << (8 * len(names[i][w: w + 8]))) - 1 for i in cols], np.uint64)
        got = words[starts[(row + name_col[cols]).ravel()] + (P + w)].reshape(k, len(cols))
        if not np.array_equal(got & mask, np.broadcast_to(want, (k, len(cols)))):
            return None
    fs, fl = starts[row[:, 0]], length[row[:, 0]]  # frame-number lines: ASCII digits, consecutive
    if fl.max() > MAX_FRAME_DIGITS or not _all_digits(arr, fs, fl):
        return None
    numbers, _ = numtext.parse_decimals(buf, P + fs, fl)
    first = int(numbers[0]) if first is None else first
    if not np.array_equal(numbers, first + np.arange(k)):
        return None
    value_tok = (row + value_col).ravel()
    vlen = length[value_tok]
    if vlen.max() > MAX_NUMBER_CHARS:
        return None
    values, plain = numtext.parse_decimals(buf, P + starts[value_tok], vlen)
    if not plain.all() or not np.isfinite(values).all():
        return None
    return values, first, fs


def _all_digits(arr, start, length) -> bool:
    """Whether every byte of the tokens (length <= 9) is an ASCII digit."""
    cols = np.arange(int(length.max()))
    inside = cols[None, :] < length[:, None]
    b = arr[np.minimum(start[:, None] + cols, len(arr) - 1)]
    return bool((((b >= 48) & (b <= 57)) | ~inside).all())


def _blocks(text: str, pos: int = 0):
    """The text's lines from ``pos`` (a line start), exactly as ``str.splitlines`` cuts
    them, a block at a time (blocks end right after a newline, so no line is split):
    (its lines without line ends, each line's start offset, is the last block)."""
    n = len(text)
    size = 1 << 12  # small first: a header reader stops after a few lines (2 MB split costs ~10 ms)
    while pos < n:
        end = text.find("\n", pos + size)
        end = n if end < 0 else end + 1
        block = text[pos:end]
        starts = list(itertools.accumulate(map(len, block.splitlines(True)), initial=pos))
        yield block.splitlines(), starts, end == n
        pos = end
        size = min(2 * size, 1 << 20)


def _lines(text: str):
    """(line, start offset, is last) for every line as ``str.splitlines`` cuts them."""
    for lines, starts, last_block in _blocks(text):
        for k, line in enumerate(lines):
            yield line, starts[k], last_block and k == len(lines) - 1


def _newline_of(text: str) -> str:
    return "\r\n" if "\r\n" in text[:100_000] else "\n"


def _convert_values(tokens: list) -> tuple[np.ndarray, bool]:
    """tokens -> float64 as float() reads them, and whether any token is bad or too long."""
    try:
        vals = np.fromiter(map(float, tokens), np.float64, count=len(tokens))
    except ValueError:
        return np.zeros(len(tokens)), True
    return vals, max(map(len, tokens), default=0) > MAX_NUMBER_CHARS


def _first_bad_number(text: str, lines, path) -> ParseError | None:
    """The ParseError of the first bad number on the given (1-based, ascending) lines."""
    wanted = iter(lines)
    target = next(wanted, None)
    for ln, (line, _, _) in enumerate(_lines(text), start=1):
        if target is None:
            break
        if ln != target:
            continue
        for tok in line.split("#")[0].split()[1:]:
            try:
                _number(tok, path, ln, finite=False)
            except ParseError as e:
                return e
        target = next(wanted, None)
    return None


# ----------------------------------------------------------------------------- AMC: writing
def _exact_degrees(x: np.ndarray) -> np.ndarray:
    """Degrees ``d`` with ``np.deg2rad(d) == x`` where one exists (else the nearest)."""
    return numtext.preimage(np.deg2rad, x, np.rad2deg(x))


def representable(motion: Motion) -> Motion:
    """The motion with angles snapped to values a ``:DEGREES`` AMC can hold exactly.

    Any float64 radian value is not the image of a float64 degree value, so a solved
    motion is snapped (by at most one ulp) before it is written and reported: then
    ``read_amc(write_amc(m)) == m`` bit for bit.
    """
    if motion.angle_unit != "deg":
        return motion
    return motion.with_changes(angles=np.deg2rad(np.rad2deg(motion.angles)))


def _columns(motion: Motion, sk: Skeleton, order, arrays=None) -> tuple[np.ndarray, np.ndarray]:
    """The values in the file's layout, as the motion holds them ([rad] for angles).

    returns : (T, nv) float64 and, per column, whether it is an angle
    """
    root, angles, translation, stretch = arrays or (motion.root, motion.angles, motion.translation, motion.stretch)
    T = angles.shape[0]
    cols, is_angle = [], []
    for j in order:
        for d in sk.dofs[j]:
            s = _SLOTS[d]
            if s < 3:
                cols.append(angles[:, j, s])
            elif s < 6:
                cols.append(root[:, s - 3] if j == 0 else
                            (np.zeros(T) if translation is None else translation[:, j, s - 3]))
            else:
                cols.append(np.zeros(T) if stretch is None else stretch[:, j])
            is_angle.append(s < 3)
    return (np.stack(cols, axis=1) if cols else np.zeros((T, 0))), np.array(is_angle, bool)


def _file_values(values: np.ndarray, is_angle: np.ndarray, unit: str) -> np.ndarray:
    """Motion values -> the numbers the file holds ([deg] for angles in a :DEGREES file)."""
    if unit != "deg" or not is_angle.any():
        return values
    out = values.copy()
    out[..., is_angle] = _exact_degrees(values[..., is_angle])
    return out


def format_amc(motion: Motion, sk: Skeleton) -> str:
    """AMC text in the input's layout (header, unit, bone order, line endings).

    A motion read from a file (``motion.source``) gets that file's text back for every
    value no stage changed; changed values get the shortest text that reads back to them.
    """
    return amc_bytes(motion, sk).decode("utf-8")


def amc_bytes(motion: Motion, sk: Skeleton) -> bytes:
    """:func:`format_amc` as UTF-8 bytes (what :func:`write_amc` writes)."""
    return b"".join(amc_chunks(motion, sk))


def amc_chunks(motion: Motion, sk: Skeleton) -> Iterator[bytes]:
    """:func:`amc_bytes` in pieces of at most :data:`WRITE_CHUNK_FRAMES` frames' text, so
    a long clip's file is never whole in memory (:func:`write_amc` writes them as they come).

    A motion holding NaN or inf is a ValueError here, before the first piece.
    """
    if not np.isfinite(motion.angles).all() or not np.isfinite(motion.root).all():
        raise ValueError("motion holds NaN or inf; refusing to write it")
    src = motion.source
    if isinstance(src, AmcSource) and src.fits(motion, sk):
        return _source_chunks(motion, sk, src)
    return _fresh_amc(motion, sk, src if isinstance(src, AmcSource) else None)


def _source_chunks(motion: Motion, sk: Skeleton, src: AmcSource) -> Iterator[bytes]:
    """The input file's text with the values no stage changed as they were (see :func:`format_amc`)."""
    order = src.bone_order
    T = motion.n_frames
    spans = [(a, min(T, a + WRITE_CHUNK_FRAMES)) for a in range(0, T, WRITE_CHUNK_FRAMES)]

    def changes(a: int, b: int) -> tuple:
        """The file's values on frames [a, b), which of its columns are angles, which values changed."""
        new, is_angle = _columns(motion, sk, order, _frames_of(motion.root, motion.angles, motion.translation,
                                                                motion.stretch, a, b))
        old, _ = _columns(motion, sk, order, _frames_of(src.root, src.angles, src.translation, src.stretch, a, b))
        return new, is_angle, new.view(np.int64) != old.view(np.int64)

    head = _header_text(motion, src).encode("utf-8")
    if head == src.text[: src.body].encode("utf-8") and not any(changes(a, b)[2].any() for a, b in spans):
        step = 1 << 23  # the file as read, 8 M characters at a time
        for i in range(0, len(src.text), step):
            yield src.text[i: i + step].encode("utf-8")
        return
    yield head
    if not src.regular:
        new, is_angle, changed = changes(0, T)
        yield _edited_body(src, sk, new, changed, is_angle, motion.angle_unit).encode("utf-8")
        return
    # in chunks of frames (no value spans two frames: the same bytes), so the gather's
    # per-value offsets stay bounded on a long clip (~10 kB a frame at once)
    fs = src.frame_start
    for a, b in spans:
        new, is_angle, changed = changes(a, b)
        yield _regular_body(replace(src, text=src.text[fs[a]:fs[b]], body=0), new, changed, is_angle,
                            motion.angle_unit)


def _frames_of(root, angles, translation, stretch, a: int, b: int) -> tuple:
    """Frames [a, b) of a motion's arrays (None stays None)."""
    return tuple(None if x is None else x[a:b] for x in (root, angles, translation, stretch))


def _header_text(motion: Motion, src: AmcSource | None) -> str:
    """The input's header lines as they were when they still say the same, else new ones."""
    if src is not None and src.header == tuple(motion.header) and src.angle_unit == motion.angle_unit:
        return src.text[: src.body]
    nl = src.newline if src is not None else "\n"
    keys = [":FULLY-SPECIFIED", ":DEGREES" if motion.angle_unit == "deg" else ":RADIANS"]
    return nl.join(list(motion.header) + keys) + nl


#: frames of a regular AMC body edited at a time (:func:`amc_bytes`)
WRITE_CHUNK_FRAMES = 8192


def _regular_body(src: AmcSource, new: np.ndarray, changed: np.ndarray, is_angle: np.ndarray, unit: str) -> bytes:
    """The body of a regular file with the changed values' text replaced, in one gather.

    The text between two changed values is copied as one run of the input, so the work
    grows with the number of changed values, not of all values.
    """
    data = src.text[src.body:].encode("ascii")
    arr = np.frombuffer(data, np.uint8)
    seps = np.flatnonzero(arr <= 32)  # spaces and line ends: every value is a space and the token after it
    is_sp = np.flatnonzero(arr[seps] == 32)
    which = np.flatnonzero(changed.ravel())  # values in file order = spaces in file order
    start = seps[is_sp[which]] + 1
    end = seps[is_sp[which] + 1]
    pieces = numtext.shortest_pieces(_file_values(new.ravel()[which], np.tile(is_angle, len(new))[which], unit))
    return numtext.splice(arr, start, end, pieces).tobytes()


_TOKEN = re.compile(r"\S+")


def _edited_body(src: AmcSource, sk: Skeleton, new, changed, is_angle, unit) -> str:
    """The body of an irregular file (comments, spacing): frames without a change are
    copied; in the others each changed value's token is replaced in place."""
    text = src.text
    fs = src.frame_start
    column = {}
    c = 0
    for j in src.bone_order:
        for k in range(len(sk.dofs[j])):
            column[(j, k)] = c
            c += 1
    rows = np.flatnonzero(changed.any(axis=1))
    which = np.flatnonzero(changed[rows].ravel())
    flat_new = new[rows].ravel()[which]
    texts = numtext.shortest_strings(_file_values(flat_new, np.tile(is_angle, len(rows))[which], unit))
    r_idx, c_idx = np.divmod(which, new.shape[1])
    replacement = {(int(rows[r]), int(cc)): tx for r, cc, tx in zip(r_idx.tolist(), c_idx.tolist(), texts)}
    out, prev = [], int(fs[0])
    for t in rows.tolist():
        out.append(text[prev: fs[t]])
        for line in text[fs[t]: fs[t + 1]].splitlines(keepends=True):
            content = line.split("#", 1)[0]
            toks = list(_TOKEN.finditer(content))
            b = sk.index.get(toks[0].group()) if toks else None
            if b is None or len(toks) == 1:
                out.append(line)
                continue
            pieces, last = [], 0
            for k, m in enumerate(toks[1:]):
                tx = replacement.get((t, column.get((b, k), -1)))
                if tx is not None:
                    pieces += [line[last: m.start()], tx]
                    last = m.end()
            out.append("".join(pieces) + line[last:])
        prev = int(fs[t + 1])
    out.append(text[prev:])
    return "".join(out)


def _fresh_amc(motion: Motion, sk: Skeleton, src: AmcSource | None) -> Iterator[bytes]:
    """A whole AMC from the arrays: the header, then :data:`WRITE_CHUNK_FRAMES` frames at a time."""
    T = motion.n_frames
    order = motion.bone_order or tuple(j for j in range(sk.n_bones) if sk.dofs[j])
    nl = (src.newline if src is not None else "\n").encode()
    yield _header_text(motion, src).encode("utf-8")
    for a in range(0, T, WRITE_CHUNK_FRAMES):
        yield _fresh_frames(motion, sk, order, nl, a, min(T, a + WRITE_CHUNK_FRAMES))


def _fresh_frames(motion: Motion, sk: Skeleton, order, nl: bytes, a: int, b: int) -> bytes:
    """Frames [a, b) of an AMC body from the arrays: frame numbers, one line per bone, in one gather."""
    T = b - a
    new, is_angle = _columns(motion, sk, order, _frames_of(motion.root, motion.angles, motion.translation,
                                                            motion.stretch, a, b))
    nv = new.shape[1]
    pieces = numtext.shortest_pieces(_file_values(new, is_angle, motion.angle_unit).ravel())
    numbers = motion.first_frame + np.arange(a, b, dtype=np.int64)
    frames = numtext.digits_text(numbers)
    nd = numtext.digit_count(numbers)
    names = b"".join(sk.names[j].encode("utf-8") + b" " for j in order)
    name_len = np.array([len(sk.names[j].encode("utf-8")) + 1 for j in order], np.int64)
    consts = b" " + nl
    f0 = len(pieces.pool)
    n0 = f0 + frames.size
    c0 = n0 + len(names)
    pool = np.concatenate([pieces.pool, frames.ravel(), np.frombuffer(names + consts, np.uint8)])
    # per frame: number, newline, then per bone its name and per value (text, exponent, separator)
    counts = [len(sk.dofs[j]) for j in order]
    K = 2 + len(order) + 3 * nv
    name_start = n0 + np.cumsum(name_len) - name_len
    # the columns of one frame's ranges: constant ones (names, separators) and the values'
    name_col = 2 + np.cumsum([0] + [1 + 3 * c for c in counts[:-1]])
    value_col = np.concatenate([col + 1 + 3 * np.arange(c) for col, c in zip(name_col, counts)]).astype(np.int64)
    last = np.concatenate([np.arange(c) == c - 1 for c in counts])  # a bone line's last value: a newline follows
    row_start = np.zeros(K, np.int64)
    row_len = np.zeros(K, np.int64)
    row_start[1], row_len[1] = c0 + 1, len(nl)
    row_start[name_col], row_len[name_col] = name_start, name_len
    row_start[value_col + 2] = np.where(last, c0 + 1, c0)
    row_len[value_col + 2] = np.where(last, len(nl), 1)
    start = np.broadcast_to(row_start, (T, K)).copy()
    length = np.broadcast_to(row_len, (T, K)).copy()
    start[:, 0] = f0 + np.arange(T) * 20 + 20 - nd
    length[:, 0] = nd
    ps = pieces.start.reshape(T, nv, 2)
    pl = pieces.length.reshape(T, nv, 2)
    for k in (0, 1):  # a value's text and its exponent
        start[:, value_col + k] = ps[:, :, k]
        length[:, value_col + k] = pl[:, :, k]
    return numtext.gather_ranges(pool, start.ravel(), length.ravel()).tobytes()


def write_amc(motion: Motion, sk: Skeleton, path) -> None:
    """Write an AMC file atomically (temp file, then rename), a chunk of frames at a time."""
    atomic_write_chunks(path, amc_chunks(motion, sk))
