"""Reading and writing Acclaim ASF (skeleton) and AMC (motion) files.

Parsers follow the file: units, root order and axis, each bone's axis order and dof
order are read, not assumed. Every problem is a :class:`ParseError` naming the file
and the 1-based line. Unknown top-level ``:sections`` are skipped with a
:class:`ParseWarning` (other tools add ``:skin`` and the like); unknown keywords
inside a bone block are errors, because a typo there changes the skeleton.
"""

from __future__ import annotations

import functools
import math
import os
import re
import tempfile
import warnings
from pathlib import Path

import numpy as np

from .errors import ParseError
from .skeleton import ALL_DOFS, Motion, Skeleton

MSG_EMPTY = "empty file, expected an Acclaim {kind} file"
MSG_BINARY = "binary data (NUL byte), expected an Acclaim {kind} text file"
MSG_NUMBER = "expected a number, found {token!r}"
MSG_FINITE = "expected a finite number, found {token!r}"
MSG_COUNT = "{what} needs {need} values, got {got}"
MSG_UNKNOWN_BONE_AMC = "bone {bone!r} is not in the skeleton{hint}"
_PAIR = re.compile(r"\(\s*([^()\s]+)\s+([^()\s]+)\s*\)")
_BONE_KEYS = ("id", "name", "direction", "length", "axis", "dof", "limits", "bodymass", "cofmass")
_ROOT_KEYS = ("order", "axis", "position", "orientation")
_SECTIONS = (":version", ":name", ":units", ":documentation", ":root", ":bonedata", ":hierarchy")


class ParseWarning(UserWarning):
    """Something in a file was skipped without changing what it means."""


def _read_text(path, kind: str) -> str:
    data = Path(path).read_bytes()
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


def _strip(line: str) -> str:
    i = line.find("#")
    return (line if i < 0 else line[:i]).strip()


def _number(token: str, path, line: int, finite: bool = True) -> float:
    try:
        v = float(token)
    except ValueError:
        raise ParseError(path, line, MSG_NUMBER.format(token=token)) from None
    if finite and not math.isfinite(v):
        raise ParseError(path, line, MSG_FINITE.format(token=token))
    return v


def _numbers(tokens, n: int, what: str, path, line: int) -> list[float]:
    if len(tokens) != n:
        raise ParseError(path, line, MSG_COUNT.format(what=what, need=n, got=len(tokens)))
    return [_number(t, path, line) for t in tokens]


def _order_token(token: str, path, line: int, what: str) -> str:
    t = token.upper()
    if not t or any(c not in "XYZ" for c in t) or len(set(t)) != len(t):
        raise ParseError(path, line, f"{what} order must be letters from XYZ without repeats, found {token!r}")
    return t


# ---------------------------------------------------------------------------- ASF
def read_asf(path) -> Skeleton:
    """Read an ASF skeleton file (CRLF, comments and uneven spacing allowed)."""
    text = _read_text(path, "ASF")
    return parse_asf(text, path)


def parse_asf(text: str, path=None) -> Skeleton:
    """Parse ASF text; ``path`` only names the source in errors."""
    lines = [(_strip(l), n + 1) for n, l in enumerate(text.splitlines())]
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
            raise ParseError(path, ln, f"expected a :section keyword ({', '.join(_SECTIONS)}), found {line.split()[0]!r}")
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
                    raise ParseError(path, n, f"a :units line needs a name and a value, found {l!r}")
                name = t[0].lower()
                if name == "angle":
                    if t[1].lower() not in ("deg", "rad"):
                        raise ParseError(path, n, f"angle unit must be deg or rad, found {t[1]!r}")
                    head["angle"] = t[1].lower()
                elif name in ("mass", "length"):
                    v = _number(t[1], path, n)
                    if v <= 0:
                        raise ParseError(path, n, f"units {name} must be positive, found {t[1]!r}")
                    head[name] = v
                else:
                    warnings.warn(ParseWarning(f"{_where(path, n)}: unknown unit {t[0]!r} skipped"), stacklevel=2)
        elif key == ":root":
            _parse_root(([(rest, ln)] if rest else []) + body, root, path)
        elif key == ":bonedata":
            bones = _parse_bones(body, path)
        elif key == ":hierarchy":
            hierarchy = _parse_hierarchy(body, path, ln)
        else:
            warnings.warn(ParseWarning(f"{_where(path, ln)}: unknown section {key!r} skipped"), stacklevel=2)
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
                raise ParseError(path, n, f"root order takes distinct TX TY TZ RX RY RZ, found {' '.join(t[1:])!r}")
            root["order"] = toks
        elif k == "axis":
            if len(t) != 2:
                raise ParseError(path, n, MSG_COUNT.format(what="root axis", need=1, got=len(t) - 1))
            root["axis"] = _order_token(t[1], path, n, "root axis")
        elif k in ("position", "orientation"):
            root[k] = _numbers(t[1:], 3, f"root {k}", path, n)
        else:
            raise ParseError(path, n, f"unknown :root keyword {t[0]!r}; expected one of {', '.join(_ROOT_KEYS)}")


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
                raise ParseError(path, lim[1], f"bone {cur['name']!r} has {len(cur['dof'])} dofs but {len(lim[0])} limits")
            bones.append(cur)
            cur = None
        elif cur is None:
            raise ParseError(path, n, f"expected 'begin' of a bone block, found {t[0]!r}")
        elif k == "id":
            cur["id"] = t[1] if len(t) > 1 else ""
        elif k == "name":
            if len(t) != 2:
                raise ParseError(path, n, MSG_COUNT.format(what="name", need=1, got=len(t) - 1))
            cur["name"] = t[1]
            cur["name_line"] = n
        elif k == "direction":
            cur["direction"] = _numbers(t[1:], 3, "direction", path, n)
        elif k == "length":
            (cur["length"],) = _numbers(t[1:], 1, "length", path, n)
            if cur["length"] < 0:
                raise ParseError(path, n, f"length must not be negative, found {t[1]!r}")
        elif k == "axis":
            if len(t) != 5:
                raise ParseError(path, n, "axis needs 3 angles and an order (e.g. 'axis 0 0 20 XYZ'), "
                                          f"got {len(t) - 1} values")
            cur["axis"] = (_numbers(t[1:4], 3, "axis", path, n), _order_token(t[4], path, n, "axis"))
        elif k == "dof":
            toks = [x.lower() for x in t[1:]]
            bad = [x for x in toks if x not in ALL_DOFS]
            if bad:
                raise ParseError(path, n, f"unknown dof {bad[0]!r}; dofs: {', '.join(ALL_DOFS)}")
            if len(set(toks)) != len(toks) or not toks:
                raise ParseError(path, n, f"dof line must list distinct dofs, found {' '.join(t[1:])!r}")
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
                raise ParseError(path, body[j][1], f"limits take '(min max)' pairs, found {leftover!r}")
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
            raise ParseError(path, n, f"unknown bone keyword {t[0]!r}; expected one of {', '.join(_BONE_KEYS)}")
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
            raise ParseError(path, n, f"expected 'begin' or 'end' in :hierarchy, found {t[0]!r}")
    if not closed:
        raise ParseError(path, body[-1][1] if body else ln, ":hierarchy has no 'begin ... end' block (truncated file?)")
    return rows


def _build_skeleton(head, root, bones, hierarchy, path) -> Skeleton:
    names = ["root"]
    lines = {"root": None}
    for b in bones:
        if b["name"] in lines:
            raise ParseError(path, b["name_line"], f"duplicate bone {b['name']!r}")
        names.append(b["name"])
        lines[b["name"]] = b["line"]
    index = {nm: i for i, nm in enumerate(names)}
    parents = [-2] * len(names)
    parents[0] = -1
    for parent, kids, n in hierarchy:
        if parent not in index:
            raise ParseError(path, n, f"hierarchy names unknown bone {parent!r}; bones: {', '.join(names)}")
        for kid in kids:
            if kid not in index:
                raise ParseError(path, n, f"hierarchy names unknown bone {kid!r}; bones: {', '.join(names)}")
            if kid == "root":
                raise ParseError(path, n, "hierarchy makes 'root' a child")
            if parents[index[kid]] != -2:
                raise ParseError(path, n, f"bone {kid!r} has two parents in :hierarchy")
            parents[index[kid]] = index[parent]
    for j, p in enumerate(parents):
        if p == -2:
            raise ParseError(path, lines[names[j]], f"bone {names[j]!r} has no parent in :hierarchy")
    for j in range(len(names)):  # cycle check: every chain must reach the root
        seen, p = set(), j
        while p >= 0:
            if p in seen:
                raise ParseError(path, hierarchy[-1][2] if hierarchy else None,
                                 f"hierarchy has a cycle through bone {names[j]!r}")
            seen.add(p)
            p = parents[p]
    J = len(names)
    direction = np.zeros((J, 3))
    length = np.zeros(J)
    axis_values = np.zeros((J, 3))
    axis_values[0] = root["orientation"]
    axis_order = [root["axis"]]
    dofs = [tuple(root["order"])]
    limits = [()]
    for j, b in enumerate(bones, start=1):
        direction[j] = b["direction"]
        length[j] = b["length"]
        axis_values[j] = b["axis"][0]
        axis_order.append(b["axis"][1])
        dofs.append(b["dof"])
        limits.append(tuple(b["limits"][0]) if b["limits"] else ())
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
    out += [f"    {p} {' '.join(k)}" for p, k in sk.hierarchy]
    out += ["  end", ""]
    return "\n".join(out)


def write_asf(sk: Skeleton, path) -> None:
    """Write an ASF file atomically."""
    atomic_write_text(path, format_asf(sk))


# ---------------------------------------------------------------------------- AMC
_SLOTS = {d: k for k, d in enumerate(("rx", "ry", "rz", "tx", "ty", "tz", "l"))}


def read_amc(path, skeleton: Skeleton, fps: float = 120.0) -> Motion:
    """Read an AMC motion for ``skeleton``. Frames must be numbered consecutively."""
    return parse_amc(_read_text(path, "AMC"), skeleton, path, fps=fps)


def parse_amc(text: str, sk: Skeleton, path=None, fps: float = 120.0) -> Motion:
    """Parse AMC text into a Motion (angles [rad], translations [file units])."""
    lines = text.splitlines()
    unit = "deg"
    header = []
    i = 0
    n_lines = len(lines)
    while i < n_lines:
        raw = lines[i].rstrip()
        line = _strip(raw)
        if not line:
            if raw.strip().startswith("#"):
                header.append(raw.strip())
            i += 1
            continue
        if line.startswith(":"):
            k = line.split()[0].upper()
            if k == ":DEGREES":
                unit = "deg"
            elif k == ":RADIANS":
                unit = "rad"
            elif k != ":FULLY-SPECIFIED":
                warnings.warn(ParseWarning(f"{_where(path, i + 1)}: unknown AMC keyword {k!r} skipped"), stacklevel=2)
            i += 1
            continue
        if line.isdigit():
            break
        raise ParseError(path, i + 1, f"expected a frame number, found {line.split()[0]!r}")
    counts = np.array([len(d) for d in sk.dofs])
    index = sk.index
    frame_numbers, frame_lines = [], []
    bone_of, frame_of, line_of, values = [], [], [], []
    t = -1

    def cut(ln: int) -> str:
        # The last line of a file that does not end in a newline was likely cut short.
        return " (truncated file?)" if ln == n_lines - 1 and not text.endswith(("\n", "\r")) else ""

    for ln in range(i, n_lines):
        line = lines[ln]
        if "#" in line:
            line = line[: line.index("#")]
        parts = line.split()
        if not parts:
            continue
        if len(parts) == 1 and parts[0].isdigit():
            frame_numbers.append(int(parts[0]))
            frame_lines.append(ln + 1)
            t += 1
            continue
        b = index.get(parts[0])
        if b is None or not counts[b]:
            if parts[0].startswith(":"):
                raise ParseError(path, ln + 1, f"keyword {parts[0]!r} after the first frame")
            hint = " (it has no dofs)" if b is not None else f"; bones with dofs: {', '.join(n for n, d in zip(sk.names, sk.dofs) if d)}"
            raise ParseError(path, ln + 1, MSG_UNKNOWN_BONE_AMC.format(bone=parts[0], hint=hint) + cut(ln))
        if len(parts) - 1 != counts[b]:
            raise ParseError(path, ln + 1, MSG_COUNT.format(what=repr(parts[0]), need=counts[b], got=len(parts) - 1)
                             + cut(ln))
        values += parts[1:]
        bone_of.append(b)
        frame_of.append(t)
        line_of.append(ln + 1)
    T = len(frame_numbers)
    if T == 0:
        raise ParseError(path, None, "no frames: expected frame numbers followed by bone lines")
    fn = np.array(frame_numbers)
    bad = np.flatnonzero(np.diff(fn) != 1)
    if bad.size:
        k = bad[0] + 1
        raise ParseError(path, frame_lines[k], f"frame number {fn[k]} follows {fn[k - 1]}: frames must be consecutive")
    try:
        flat = np.array(values, dtype=np.float64)
    except ValueError:
        _locate_bad_number(lines, line_of, path)
        raise
    bone_of = np.array(bone_of, np.int64)
    frame_of = np.array(frame_of, np.int64)
    line_of = np.array(line_of, np.int64)
    if not np.isfinite(flat).all():
        cnt = counts[bone_of]
        k = np.searchsorted(np.cumsum(cnt), np.flatnonzero(~np.isfinite(flat))[0], side="right")
        raise ParseError(path, int(line_of[k]), MSG_FINITE.format(token=lines[line_of[k] - 1].split()[0] + " value"))
    J = sk.n_bones
    occ = np.zeros((T, J), np.int64)
    np.add.at(occ, (frame_of, bone_of), 1)
    if (occ > 1).any():
        f, b = np.argwhere(occ > 1)[0]
        k = np.flatnonzero((frame_of == f) & (bone_of == b))[1]
        raise ParseError(path, int(line_of[k]), f"bone {sk.names[b]!r} appears twice in frame {fn[f]}")
    present = occ.any(axis=0)
    missing = (occ == 0) & present[None]
    if missing.any():
        f = int(np.argwhere(missing)[0][0])
        names = [sk.names[b] for b in np.flatnonzero(missing[f])]
        raise ParseError(path, frame_lines[f], f"frame {fn[f]} lacks bones {', '.join(names)} (truncated file?)")
    # Scatter every value to its (frame, bone, slot) cell in one call.
    slot = np.full((J, 7), -1)
    for j, dofs in enumerate(sk.dofs):
        for k, d in enumerate(dofs):
            slot[j, k] = _SLOTS[d]
    cnt = counts[bone_of]
    row = np.repeat(np.arange(len(bone_of)), cnt)
    k_in_line = np.arange(len(flat)) - np.repeat(np.cumsum(cnt) - cnt, cnt)
    dest = (frame_of[row] * J + bone_of[row]) * 7 + slot[bone_of[row], k_in_line]
    wide = np.zeros(T * J * 7)
    wide[dest] = flat
    wide = wide.reshape(T, J, 7)
    angles = np.deg2rad(wide[..., :3]) if unit == "deg" else wide[..., :3].copy()
    root = wide[:, 0, 3:6].copy()
    trans = wide[..., 3:6].copy()
    trans[:, 0] = 0.0
    has_t = any(d in ("tx", "ty", "tz") for dofs in sk.dofs[1:] for d in dofs)
    has_l = any("l" in dofs for dofs in sk.dofs[1:])
    first = np.flatnonzero(frame_of == 0)
    return Motion(
        root=root, angles=angles, fps=fps, translation=trans if has_t else None,
        stretch=wide[..., 6].copy() if has_l else None, first_frame=int(fn[0]),
        bone_order=tuple(int(b) for b in bone_of[first]), header=tuple(header), angle_unit=unit,
    )


def _locate_bad_number(lines, line_of, path):
    for ln in line_of:
        for tok in lines[ln - 1].split("#")[0].split()[1:]:
            _number(tok, path, ln, finite=False)


def _exact_degrees(x: np.ndarray) -> np.ndarray:
    """Degrees ``d`` with ``np.deg2rad(d) == x`` where one exists (else the nearest)."""
    d = np.rad2deg(x)
    bad = np.deg2rad(d) != x
    for direction in (np.inf, -np.inf):
        cand = d.copy()
        for _ in range(4):
            if not bad.any():
                return d
            cand = np.nextafter(cand, direction)
            hit = bad & (np.deg2rad(cand) == x)
            d[hit] = cand[hit]
            bad &= ~hit
    return d


def representable(motion: Motion) -> Motion:
    """The motion with angles snapped to values a ``:DEGREES`` AMC can hold exactly.

    Any float64 radian value is not the image of a float64 degree value, so a solved
    motion is snapped (by at most one ulp) before it is written and reported: then
    ``read_amc(write_amc(m)) == m`` bit for bit.
    """
    if motion.angle_unit != "deg":
        return motion
    return motion.with_changes(angles=np.deg2rad(np.rad2deg(motion.angles)))


def format_amc(motion: Motion, sk: Skeleton) -> str:
    """AMC text in the input's layout (header comments, unit, bone order)."""
    if not np.isfinite(motion.angles).all() or not np.isfinite(motion.root).all():
        raise ValueError("motion holds NaN or inf; refusing to write it")
    T, J = motion.n_frames, sk.n_bones
    ang = _exact_degrees(motion.angles) if motion.angle_unit == "deg" else motion.angles
    order = motion.bone_order or tuple(j for j in range(J) if sk.dofs[j])
    cols, names = [], []
    for j in order:
        c = []
        for d in sk.dofs[j]:
            s = _SLOTS[d]
            if s < 3:
                c.append(ang[:, j, s])
            elif s < 6:
                c.append(motion.root[:, s - 3] if j == 0 else _or_zero(motion.translation, T, J)[:, j, s - 3])
            else:
                c.append(_or_zero_l(motion.stretch, T, J)[:, j])
        cols.append(np.stack(c, axis=1))
        names.append(sk.names[j])
    out = list(motion.header) + [":FULLY-SPECIFIED", ":DEGREES" if motion.angle_unit == "deg" else ":RADIANS"]
    # repr is the shortest text that reads back as the same float64; map keeps it in C.
    txt = [[nm + " " + " ".join(map(repr, row)) for row in col.tolist()] for nm, col in zip(names, cols)]
    for t in range(T):
        out.append(str(motion.first_frame + t))
        out.extend(col[t] for col in txt)
    out.append("")
    return "\n".join(out)


def _or_zero(a, T, J):
    return np.zeros((T, J, 3)) if a is None else a


def _or_zero_l(a, T, J):
    return np.zeros((T, J)) if a is None else a


def write_amc(motion: Motion, sk: Skeleton, path) -> None:
    """Write an AMC file atomically (temp file, then rename)."""
    atomic_write_text(path, format_amc(motion, sk))


def atomic_write_text(path, text: str) -> None:
    atomic_write_bytes(path, text.encode("utf-8"))


@functools.lru_cache(maxsize=1)
def _umask() -> int:
    # Read once: os.umask can only be read by setting it, which is not thread-safe.
    mask = os.umask(0)
    os.umask(mask)
    return mask


def atomic_write_bytes(path, data: bytes) -> None:
    """Write ``data`` to ``path`` so readers see the old file or the whole new one."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        # mkstemp makes the file 0600; give it the mode a plain open() would (umask applies).
        os.fchmod(fd, 0o666 & ~_umask())
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
