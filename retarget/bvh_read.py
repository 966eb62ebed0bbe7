"""Reading BVH (Biovision hierarchy) clips into the same Skeleton / Motion records as ASF/AMC.

A BVH file carries its own skeleton (joints with an OFFSET from their parent, CHANNELS,
End Sites) and its motion (one line of channel values per frame). Semantics, as Blender
and ``bvhio`` read them:

- A joint's local rotation is the product of its rotation channels in the order they
  are listed (``Zrotation Xrotation Yrotation`` is ``Rz Rx Ry``, column vectors), degrees.
- A joint sits at ``parent position + parent world rotation @ o``, where ``o`` is its
  OFFSET with the axes it has position channels for replaced by their values; its world
  rotation is ``parent world rotation @ local rotation``. The ROOT likewise: its position
  channels replace its OFFSET on their axes.
- ``Frame Time`` is 1/fps.

How joints become Acclaim bones (docs/bvh.md has pictures of it). An Acclaim bone
rotates about its start and its children start at its end; a BVH joint rotates about
itself and its children sit at their OFFSETs from it. So:

- Each BVH joint J becomes the bone named J (the ROOT: ``root``, as in ASF; its BVH
  name resolves to it, ``retarget.names.resolve_bone``) that **starts at J**, turns with J's
  channels and ends where J's children (or its End Site) are: its vector is their
  common OFFSET. The world rotation of bone J is J's world rotation and the FK
  ``start`` of bone J is J's position, exactly the BVH FK.
- A joint whose children sit at different OFFSETs (Mixamo's ``Hips`` with legs and
  spine) ends where it starts (length 0), and each child at a non-zero OFFSET hangs
  from a zero-dof bone ``<child>.offset`` carrying that OFFSET (what the ASF calls a
  ``hipjoint``); an End Site among them becomes a zero-dof leaf ``<joint>.end``. The ROOT
  has no vector in Acclaim, so its children at non-zero OFFSETs always get one.
- Dofs: C = I for every bone, so the dof angles are the channel values themselves
  ([rad] inside). Rotation dofs are listed in the order they apply, which is the
  reverse of the channel order (``Zrotation Yrotation Xrotation`` -> ``rx ry rz``).
  Position channels of the ROOT are its ``tx ty tz`` (``Motion.root`` = the channel
  values, ``Skeleton.position`` = the ROOT OFFSET with those axes zeroed); position
  channels of other joints are their ``tx ty tz`` dofs, ``Motion.translation`` = channel
  value - OFFSET (zero when a file repeats the OFFSETs there, as many exporters do).
- Units: lengths stay in file units; ``Skeleton.units_length`` is set from the metres
  per unit given, or guessed from the rest pose's height (:func:`guess_units`).

The skeleton keeps a :class:`BvhLayout` (joints, channel names as written, End Sites,
OFFSETs as read) and the motion a :class:`BvhSource` (the file's text and values), so
``retarget.bvh.format_bvh`` writes the file back: unchanged values keep their text.

Errors are one-line :class:`~retarget.errors.ParseError` naming file and line.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from . import numtext
from .errors import ParseError
from .ranges import FPS_RANGE, MAX_VALUE, check_metres_per_unit
from .skeleton import INCHES_TO_METRES, Motion, Skeleton

#: Limits per file, as for ASF/AMC (README "Parser choices").
MAX_FILE_BYTES = 2**31 - 1
MAX_JOINTS = 20_000
MAX_FRAMES = 2_000_000
MAX_CELLS = 200_000_000  # frames x channels
QUOTE_CHARS = 80

CHANNELS = {"xposition": ("t", 0), "yposition": ("t", 1), "zposition": ("t", 2),
            "xrotation": ("r", 0), "yrotation": ("r", 1), "zrotation": ("r", 2)}
#: Suffixes of the zero-dof bones the reader adds (see the module docstring).
OFFSET_SUFFIX = ".offset"
END_SUFFIX = ".end"

#: Candidate file units for the guess: (name, ASF ``:units length`` L; metres per unit = 0.0254 / L).
UNIT_CANDIDATES = (
    ("m", 0.0254),
    ("dm", 0.254),
    ("CMU (1/0.45 inch)", 0.45),
    ("inch", 1.0),
    ("cm", 2.54),
    ("mm", 25.4),
)
#: [m] the height a guessed unit should give the rest pose (an adult standing).
HUMAN_HEIGHT_M = 1.7

MSG_NUMBER = "expected a number, found {token}"
MSG_FINITE = "expected a finite number, found {token}"
MSG_RANGE = "{what}value {token} is out of range: at most {limit:,.0f} in magnitude"


def _quote(token: str) -> str:
    if len(token) <= QUOTE_CHARS:
        return repr(token)
    return f"{token[:QUOTE_CHARS]!r}... ({len(token):,} characters)"


# ----------------------------------------------------------------------------- records
@dataclass(frozen=True, eq=False)
class BvhLayout:
    """How a Skeleton read from BVH maps back onto the file's joints (for writing BVH).

    names : (K,) the BVH joint names as written, in file (depth-first) order (the ROOT's
        bone is named ``root``, as in ASF; a non-root joint named ``root`` gets another name)
    joints : (K,) bone index of each BVH joint, in file order
    channels : per joint, its channel names as written (``("Xposition", ..., "Zrotation")``)
    end_sites : per joint, the bone whose END is its End Site, or -1 when it has none
    vectors : (J, 3) float [file units] per bone, its vector as the file gives it (an
        OFFSET or End Site; 0 for bones of length 0), exact where ``length * direction``
        may be off by an ulp
    direction, length : the bone arrays built from ``vectors``: a bone whose arrays still
        equal these is written with its ``vectors`` row
    root_offset : (3,) float, the ROOT OFFSET as written
    dofs : the skeleton's dofs when built (a skeleton with other dofs does not fit)
    units : how the length unit was chosen: ``{"metres_per_unit", "guessed", "unit",
        "rest_height_units", "rest_height_m", "rule"}``
    """

    names: tuple
    joints: tuple
    channels: tuple
    end_sites: tuple
    vectors: np.ndarray
    direction: np.ndarray
    length: np.ndarray
    root_offset: np.ndarray
    dofs: tuple
    units: dict

    def fits(self, sk: Skeleton) -> bool:
        """Whether ``sk`` still has the bones and dofs this layout was read with."""
        return (sk.n_bones == len(self.vectors) and sk.dofs == self.dofs
                and all(0 <= b < sk.n_bones for b in self.joints))


@dataclass(frozen=True, eq=False)
class BvhSource:
    """A BVH file's text and the values read from it, so a writer can give it back.

    text : the whole file; body : offset of the first frame line in ``text``
    tokens : :class:`TokenSpans`, where every value's text is; None for a motion with
        other frames (after ``Motion.take``) or a body that is not ASCII
    newline : "\\r\\n" or "\\n"; values : (T, C) float64, the numbers as read
    frame_time : the ``Frame Time`` text; fps : what it was read as
    layout : the BvhLayout of the skeleton read from the same file
    root, angles, translation : the Motion arrays as read; a value still equal to these
        (bit for bit) is written as the file's number
    """

    text: str
    body: int
    tokens: TokenSpans | None
    newline: str
    values: np.ndarray
    frame_time: str
    fps: float
    layout: BvhLayout
    root: np.ndarray
    angles: np.ndarray
    translation: np.ndarray | None

    def without_frames(self) -> "BvhSource":
        """This source for a motion with other frames: only the line endings still apply."""
        return BvhSource(self.text[: self.body], self.body, None, self.newline, self.values[:0],
                         self.frame_time, self.fps, self.layout, self.root[:0], self.angles[:0], None)

    def fits(self, motion: Motion, sk: Skeleton) -> bool:
        return (self.tokens is not None and sk.layout is self.layout
                and motion.n_frames == len(self.values))


# ----------------------------------------------------------------------------- reading
def read_bvh(path, metres_per_unit: float | None = None) -> tuple[Skeleton, Motion]:
    """Read a BVH file: its skeleton and motion.

    metres_per_unit : [m per file unit]; None guesses it from the rest pose's height
        (:func:`guess_units`; the choice is in ``skeleton.layout.units``)
    """
    return parse_bvh(_read_text(path), path, metres_per_unit)


def read_bvh_skeleton(path, metres_per_unit: float | None = None) -> Skeleton:
    """The skeleton of a BVH file (its HIERARCHY; the frame values are not parsed)."""
    text = _read_text(path)
    head = _parse_header(text, path)
    return _skeleton(head, path, metres_per_unit)[0]


def parse_bvh(text: str, path=None, metres_per_unit: float | None = None) -> tuple[Skeleton, Motion]:
    """Parse BVH text; ``path`` only names the source in errors."""
    head = _parse_header(text, path)
    sk, columns = _skeleton(head, path, metres_per_unit)
    values, tokens = _parse_values(text, head, path)
    motion = _motion(sk, head, columns, values)
    src = BvhSource(text, head.body, tokens, "\r\n" if "\r\n" in text[: head.body] else "\n",
                    values, head.frame_time_text, motion.fps, sk.layout, motion.root, motion.angles,
                    motion.translation)
    object.__setattr__(motion, "source", src)  # the reader's own new Motion: attach without a copy
    return sk, motion


def _read_text(path) -> str:
    path = Path(path)
    size = path.stat().st_size if path.is_file() else 0
    if size > MAX_FILE_BYTES:
        raise ParseError(path, None, f"{size:,} bytes: a BVH file may hold at most {MAX_FILE_BYTES:,}")
    data = path.read_bytes()
    if not data.strip():
        raise ParseError(path, None, "empty file, expected a BVH file")
    if b"\x00" in data:
        raise ParseError(path, data[: data.index(b"\x00")].count(b"\n") + 1, "binary data (NUL byte), expected a BVH text file")
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as e:
        line = data[: e.start].count(b"\n") + 1
        raise ParseError(path, line, f"not UTF-8/ASCII text (byte 0x{data[e.start]:02x}), expected a BVH file") from None
    return text[1:] if text.startswith("\ufeff") else text


@dataclass
class _Joint:
    name: str
    parent: int
    line: int
    offset: list | None = None
    channels: list | None = None  # channel names as written
    end: list | None = None  # End Site offset
    end_line: int = 0
    targets: list | None = None  # ("joint", index) / ("end", None), in file order


@dataclass
class _Header:
    joints: list
    frames: int
    frames_line: int
    frame_time: float
    frame_time_text: str
    body: int  # offset of the first frame line
    body_line: int  # its 1-based line number


def _tokens(text: str, path):
    """(token, line number, offset just past the token's line) for the header's tokens."""
    pos, n, line_no = 0, len(text), 0
    while pos < n:
        nl = text.find("\n", pos)
        end = n if nl < 0 else nl + 1
        line_no += 1
        line = text[pos:end]
        if len(line) > 1_000_000:
            raise ParseError(path, line_no, f"line of {len(line):,} characters in the HIERARCHY")
        for tok in line.split():
            yield tok, line_no, end
        pos = end


def _parse_header(text: str, path) -> _Header:
    """The HIERARCHY and the MOTION header lines, read as a token stream (so braces may
    share lines with names), without recursion (any depth)."""
    toks = _tokens(text, path)
    last = [0, 0]  # line number and line end of the last token taken

    def take(expected: str):
        for tok, ln, end in toks:
            last[0], last[1] = ln, end
            return tok, ln, end
        raise ParseError(path, last[0] or None, f"file ends where {expected} was expected (truncated file?)")

    def number(expected: str, finite=True) -> tuple[float, int]:
        tok, ln, _ = take(expected)
        try:
            v = float(tok)
        except ValueError:
            raise ParseError(path, ln, f"{expected}: " + MSG_NUMBER.format(token=_quote(tok))) from None
        if finite and not math.isfinite(v):
            raise ParseError(path, ln, f"{expected}: " + MSG_FINITE.format(token=_quote(tok)))
        if finite and abs(v) > MAX_VALUE:  # beyond it FK could overflow
            raise ParseError(path, ln, MSG_RANGE.format(what=f"{expected}: ", token=_quote(tok), limit=MAX_VALUE))
        return v, ln

    tok, ln, _ = take("HIERARCHY")
    if tok.upper() != "HIERARCHY":
        raise ParseError(path, ln, f"expected HIERARCHY at the start of a BVH file, found {_quote(tok)}")
    tok, ln, _ = take("ROOT")
    if tok.upper() != "ROOT":
        raise ParseError(path, ln, f"expected ROOT after HIERARCHY, found {_quote(tok)}")
    joints: list[_Joint] = []
    seen: dict = {}
    stack: list[int] = []

    def open_joint(kind: str, line: int) -> None:
        name, ln, _ = take(f"the {kind} name")
        if name in ("{", "}"):
            raise ParseError(path, ln, f"{kind} needs a name before {name!r}")
        if name in seen:
            raise ParseError(path, ln, f"duplicate joint name {_quote(name)} (first at line {seen[name]})")
        if len(joints) >= MAX_JOINTS:
            raise ParseError(path, ln, f"more than {MAX_JOINTS:,} joints: the limit per BVH file")
        brace, bl, _ = take("'{'")
        if brace != "{":
            raise ParseError(path, bl, f"expected '{{' after {kind} {name}, found {_quote(brace)}"
                             + (" (joint names cannot hold spaces)" if bl == ln else ""))
        seen[name] = ln
        parent = stack[-1] if stack else -1
        joints.append(_Joint(name, parent, ln, targets=[]))
        if parent >= 0:
            joints[parent].targets.append(("joint", len(joints) - 1))
        stack.append(len(joints) - 1)

    open_joint("ROOT", ln)
    while stack:
        j = joints[stack[-1]]
        tok, ln, _ = take(f"'}}' closing joint {j.name} from line {j.line}")
        key = tok.upper()
        if key == "OFFSET":
            if j.offset is not None:
                raise ParseError(path, ln, f"joint {j.name} has a second OFFSET")
            j.offset = [number(f"OFFSET of {j.name}")[0] for _ in range(3)]
        elif key == "CHANNELS":
            if j.channels is not None:
                raise ParseError(path, ln, f"joint {j.name} has a second CHANNELS line")
            ctok, cl, _ = take("the channel count")
            if not ctok.isdecimal() or len(ctok) > 1 or int(ctok) > 6:  # (4,300 digits would not even convert)
                raise ParseError(path, cl, f"CHANNELS of {j.name} needs a count 0..6, found {_quote(ctok)}")
            names = []
            for _ in range(int(ctok)):
                c, cl, _ = take(f"a channel name of {j.name}")
                if c.lower() not in CHANNELS:
                    raise ParseError(path, cl, f"CHANNELS {ctok} of {j.name} lists {len(names)} channel names, then "
                                               f"{_quote(c)}; channels: Xposition Yposition Zposition Xrotation "
                                               f"Yrotation Zrotation")
                if c.lower() in (x.lower() for x in names):
                    raise ParseError(path, cl, f"joint {j.name} lists channel {c} twice")
                names.append(c)
            j.channels = names
        elif key == "JOINT":
            _require_offset(j, path, ln)
            open_joint("JOINT", ln)
        elif key == "END":
            _require_offset(j, path, ln)
            site, sl, _ = take("'Site' after End")
            if site.upper() != "SITE":
                raise ParseError(path, sl, f"expected 'End Site', found 'End {site}'")
            if j.end is not None:
                raise ParseError(path, sl, f"joint {j.name} has a second End Site")
            brace, bl, _ = take("'{' of the End Site")
            if brace != "{":
                raise ParseError(path, bl, f"expected '{{' after End Site of {j.name}, found {_quote(brace)}")
            o, ol, _ = take("OFFSET of the End Site")
            if o.upper() != "OFFSET":
                raise ParseError(path, ol, f"End Site of {j.name} needs an OFFSET, found {_quote(o)}")
            j.end = [number(f"End Site OFFSET of {j.name}")[0] for _ in range(3)]
            j.end_line = sl
            j.targets.append(("end", None))
            close, cl, _ = take("'}' closing the End Site")
            if close != "}":
                raise ParseError(path, cl, f"expected '}}' closing the End Site of {j.name}, found {_quote(close)}")
        elif tok == "}":
            _require_offset(j, path, ln)
            stack.pop()
        elif key == "ROOT":
            raise ParseError(path, ln, f"ROOT inside joint {j.name}: unbalanced braces (a '}}' missing above?)")
        elif key == "MOTION":
            raise ParseError(path, ln, f"MOTION before joint {j.name} from line {j.line} is closed: "
                                       f"unbalanced braces (a '}}' missing?)")
        else:
            raise ParseError(path, ln, f"expected OFFSET, CHANNELS, JOINT, End Site or '}}' in joint {j.name}, "
                                       f"found {_quote(tok)}")
    tok, ln, _ = take("MOTION")
    if tok.upper() == "ROOT":
        raise ParseError(path, ln, "a second ROOT: one skeleton per BVH file is supported")
    if tok == "}":
        raise ParseError(path, ln, "unbalanced braces: '}' after the ROOT joint was closed")
    if tok.upper() != "MOTION":
        raise ParseError(path, ln, f"expected MOTION after the HIERARCHY, found {_quote(tok)}")
    tok, ln, _ = take("'Frames:'")
    if tok.lower() == "frames":  # "Frames :" written with a space
        tok2, _, _ = take("':'")
        tok = tok + tok2
    if not tok.lower().startswith("frames:"):
        raise ParseError(path, ln, f"expected 'Frames: N' after MOTION, found {_quote(tok)}")
    count = tok[len("frames:"):] or take("the frame count")[0]
    if not count.isdecimal() or len(count) > 9:
        raise ParseError(path, ln, f"Frames: needs a whole number of frames, found {_quote(count)}")
    frames, frames_line = int(count), ln
    if frames > MAX_FRAMES:
        raise ParseError(path, ln, f"Frames: {frames:,}: at most {MAX_FRAMES:,} frames per BVH file")
    tok, ln, _ = take("'Frame Time:'")
    if tok.lower() == "frame":
        tok, ln2, _ = take("'Time:'")
        if tok.lower() == "time":
            tok = tok + take("':'")[0]
        if not tok.lower().startswith("time:"):
            raise ParseError(path, ln2, f"expected 'Frame Time: seconds', found 'Frame {tok}'")
        tok = tok[len("time:"):]
    elif tok.lower().startswith("frametime:"):
        tok = tok[len("frametime:"):]
    else:
        raise ParseError(path, ln, f"expected 'Frame Time: seconds' after Frames:, found {_quote(tok)}")
    if not tok:
        tok = take("the frame time")[0]
    ft_line, body = last[0], last[1]
    try:
        ft = float(tok)
    except ValueError:
        raise ParseError(path, ft_line, "Frame Time: " + MSG_NUMBER.format(token=_quote(tok))) from None
    if not (math.isfinite(ft) and ft > 0):
        raise ParseError(path, ft_line, f"Frame Time: must be a positive number of seconds, found {_quote(tok)}")
    if not 1.0 / FPS_RANGE[1] <= ft <= 1.0 / FPS_RANGE[0]:
        raise ParseError(path, ft_line, f"Frame Time: {_quote(tok)} s is out of range: {1.0 / FPS_RANGE[1]:g} to "
                                        f"{1.0 / FPS_RANGE[0]:g} s ({FPS_RANGE[0]:g} to {FPS_RANGE[1]:g} frames/s)")
    rest = text[:body].rsplit(tok, 1)[-1].split()
    if rest:
        raise ParseError(path, ft_line, f"the frame values start on the line after Frame Time, found {_quote(rest[0])}")
    return _Header(joints, frames, frames_line, ft, tok, body, ft_line + 1)


def _require_offset(j: _Joint, path, line: int) -> None:
    if j.offset is None:
        raise ParseError(path, line, f"joint {j.name} from line {j.line} has no OFFSET")


# ----------------------------------------------------------------------------- skeleton
def _skeleton(head: _Header, path, metres_per_unit):
    """The Skeleton (with its BvhLayout) and the column map of the frame values.

    returns : skeleton, columns = (rot_col, rot_bone, rot_axis, root_col, root_axis,
        tr_col, tr_bone, tr_axis, tr_base) int/float arrays
    """
    joints = head.joints
    names, parents, vectors, dofs = [], [], [], []
    taken = {j.name for j in joints[1:]} | {"root"}
    bone_of = [-1] * len(joints)
    attach = [-1] * len(joints)  # the bone each joint's bone hangs from
    end_bone = [-1] * len(joints)
    pending = {}  # joint index -> (name, parent bone, vector) of its <child>.offset bone

    def add(name, parent, vec, d) -> int:
        names.append(name)
        parents.append(parent)
        vectors.append(vec)
        dofs.append(d)
        return len(names) - 1

    def fresh(name: str) -> str:
        out, k = name, 2
        while out in taken:
            out, k = f"{name}{k}", k + 1
        taken.add(out)
        return out

    zero = [0.0, 0.0, 0.0]
    for k, j in enumerate(joints):
        if k in pending:
            sname, sp, svec = pending.pop(k)
            attach[k] = add(sname, sp, svec, ())
        chans = j.channels or []
        tr = tuple("t" + "xyz"[CHANNELS[c.lower()][1]] for c in chans if CHANNELS[c.lower()][0] == "t")
        rot = tuple("r" + "xyz"[CHANNELS[c.lower()][1]] for c in reversed(chans) if CHANNELS[c.lower()][0] == "r")
        offsets = [joints[i].offset if kind == "joint" else j.end for kind, i in j.targets]
        common = k > 0 and bool(offsets) and all(o == offsets[0] for o in offsets)
        # the ROOT is the bone "root", as in ASF (its BVH name is kept for writing and
        # resolves to it); a non-root joint named "root" gets a fresh name
        name = "root" if k == 0 else (j.name if j.name != "root" else fresh("root"))
        b = add(name, attach[k] if k else -1, list(offsets[0]) if common else zero, tr + rot)
        bone_of[k] = b
        for (kind, i), o in zip(j.targets, offsets):
            direct = common or o == zero
            if kind == "joint":
                if direct:
                    attach[i] = b
                else:
                    pending[i] = (fresh(joints[i].name + OFFSET_SUFFIX), b, list(o))
            elif direct:
                end_bone[k] = b
            else:
                end_bone[k] = add(fresh(j.name + END_SUFFIX), b, list(o), ())
    vec = np.array(vectors, dtype=np.float64)
    length = np.sqrt(np.einsum("ij,ij->i", vec, vec))
    with np.errstate(invalid="ignore", divide="ignore"):
        direction = np.where(length[:, None] > 0, vec / np.where(length > 0, length, 1.0)[:, None], 0.0)
    J = len(names)
    root = joints[0]
    position = np.array(root.offset, dtype=np.float64)
    root_axes = [CHANNELS[c.lower()][1] for c in (root.channels or []) if CHANNELS[c.lower()][0] == "t"]
    position[root_axes] = 0.0  # the position channels replace the OFFSET on their axes

    # where each channel's values go
    rot_col, rot_bone, rot_axis, root_col, root_axis = [], [], [], [], []
    tr_col, tr_bone, tr_axis, tr_base = [], [], [], []
    col = 0
    for k, j in enumerate(joints):
        for c in j.channels or []:
            kind, a = CHANNELS[c.lower()]
            if kind == "r":
                rot_col.append(col), rot_bone.append(bone_of[k]), rot_axis.append(a)
            elif k == 0:
                root_col.append(col), root_axis.append(a)
            else:
                tr_col.append(col), tr_bone.append(bone_of[k]), tr_axis.append(a), tr_base.append(j.offset[a])
            col += 1
    columns = tuple(np.array(x, dtype=np.int64) for x in (rot_col, rot_bone, rot_axis, root_col, root_axis,
                                                          tr_col, tr_bone, tr_axis)) + (np.array(tr_base, float),)
    units = _units(vec, parents, metres_per_unit)
    layout = BvhLayout(tuple(j.name for j in joints), tuple(bone_of), tuple(tuple(j.channels or ()) for j in joints),
                       tuple(end_bone), vec, direction, length, np.array(root.offset, dtype=np.float64),
                       tuple(tuple(d) for d in dofs), units)
    sk = Skeleton(
        names=tuple(names), parents=np.array(parents, np.int64), direction=direction, length=length,
        axis_values=np.zeros((J, 3)), axis_order=("XYZ",) * J, dofs=tuple(dofs), dof_limits=((),) * J,
        position=position, units_length=units["units_length"], angle_unit="deg",
        name=Path(path).stem if path else "bvh", layout=layout,
    )
    return sk, columns


def rest_height(vectors: np.ndarray, parents) -> float:
    """[file units] the rest pose's height: the largest extent along x, y or z of every
    bone end (joints and End Sites) when all channels are 0.

    A standing figure's extent along its up axis; the arm span of a T-pose is about as
    long, so the rule does not depend on which axis is up.
    """
    J = len(parents)
    P = np.zeros((J, 3))
    for b in range(J):  # parents come first: every bone is added after the one it hangs from
        p = parents[b]
        P[b] = (P[p] if p >= 0 else 0.0) + vectors[b]
    return float((P.max(axis=0) - P.min(axis=0)).max()) if J else 0.0


def guess_units(height_units: float) -> tuple[str, float]:
    """The file unit that makes a rest pose ``height_units`` tall closest to a human.

    Of :data:`UNIT_CANDIDATES` (m, dm, the CMU 1/0.45 inch, inch, cm, mm) the one whose
    height in metres is nearest :data:`HUMAN_HEIGHT_M` by ratio (|log(h / 1.7 m)|).
    returns : (unit name, ASF ``:units length`` L; metres per unit = 0.0254 / L)
    """
    if not height_units > 0:
        return "m", 0.0254
    best = min(UNIT_CANDIDATES, key=lambda c: abs(math.log(height_units * INCHES_TO_METRES / c[1] / HUMAN_HEIGHT_M)))
    return best


UNITS_RULE = ("the unit of m, dm, CMU 1/0.45 inch, inch, cm, mm that puts the rest pose's height "
              f"(largest extent of its joints and End Sites) closest to {HUMAN_HEIGHT_M} m")


def _units(vectors, parents, metres_per_unit) -> dict:
    h = rest_height(vectors, parents)
    if metres_per_unit is not None:
        L = INCHES_TO_METRES / check_metres_per_unit(metres_per_unit)
        unit, guessed = "given", False
    else:
        unit, L = guess_units(h)
        guessed = True
    mpu = INCHES_TO_METRES / L
    return {"metres_per_unit": mpu, "units_length": L, "guessed": guessed, "unit": unit,
            "rest_height_units": h, "rest_height_m": h * mpu, "rule": UNITS_RULE if guessed else "given"}


def units_note(sk: Skeleton, name: str = "", override: str = "[input] bvh_metres_per_unit") -> str:
    """One line saying which unit a BVH skeleton's lengths were read in, and why.

    override : how the reader of the line sets the unit instead (a pipeline key, an option)
    """
    u = sk.layout.units
    who = f"{name}: " if name else ""
    if not u["guessed"]:
        return f"{who}BVH lengths at {u['metres_per_unit']:.6g} m per unit (given)"
    return (f"{who}BVH units guessed {u['unit']} ({u['metres_per_unit']:.6g} m per unit): rest height "
            f"{u['rest_height_units']:.4g} units = {u['rest_height_m']:.2f} m; set {override} to override")


# ----------------------------------------------------------------------------- values
@dataclass(frozen=True, eq=False)
class TokenSpans:
    """Where the frame values' texts are: token i ends at ``ends[i] - shift`` (counted from
    the body, the first frame line) and is ``lengths[i]`` bytes long; ``lengths`` None:
    the tokens are one separator apart, token i starts after the end of token i - 1.

    ends : (T * C,) int; lengths : (T * C,) int or None; shift : int (the reader's
    offsets are into its buffer of the whole text)
    """

    ends: np.ndarray
    lengths: np.ndarray | None
    shift: int

    def at(self, which: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(start, end) offsets from the body of the tokens ``which`` (N,) int."""
        end = self.ends[which].astype(np.int64) - self.shift
        if self.lengths is not None:
            return end - self.lengths[which], end
        after = self.ends[np.maximum(which - 1, 0)].astype(np.int64) + (1 - self.shift)
        return np.where(which > 0, after, 0), end


def _parse_values(text: str, head: _Header, path) -> tuple[np.ndarray, TokenSpans | None]:
    """(T, C) frame values and where their texts are (None when the body is not ASCII),
    checked: every frame line holds C numbers, there are exactly ``Frames:`` of them.

    Few arrays the size of the text are made: in a process that gave its freed memory
    back to the system, each new one costs its pages faulted in again (~5 us per 4 KiB
    page on the machine of docs/bvh.md, "Speed": more than the arithmetic on them).
    """
    C = sum(len(j.channels or ()) for j in head.joints)
    T = head.frames
    if T == 0:
        raise ParseError(path, head.frames_line, "Frames: 0: a clip needs at least one frame")
    if T * max(C, 1) > MAX_CELLS:
        raise ParseError(path, head.frames_line, f"{T:,} frames x {C} channels: at most {MAX_CELLS:,} values per file")
    ascii_text = text.isascii()  # (known to CPython without a pass)
    shift = head.body if ascii_text else len(text[: head.body].encode("utf-8"))  # the body's byte offset
    buf = np.frombuffer(text.encode("utf-8"), np.uint8)  # the whole text: no copy of the body
    arr = buf[shift:]
    ascii_body = ascii_text or not len(arr) or int(arr.max()) < 128  # byte offsets are character offsets
    if C == 0:  # nothing to read: T (empty) frames
        return np.zeros((T, 0)), TokenSpans(np.zeros(0, np.int64), None, shift) if ascii_body else None
    # Tokens are the runs between separators (space, tab, CR, LF and other control bytes):
    # found from the separators' offsets alone, one pass over the text.
    seps, newlines = _separators(arr, shift)
    if not _single_separated(buf, seps, newlines, T, C, shift):
        ends, lengths, tok_line = _spans(arr, seps - shift, T, C, head, path)
        ends += shift
        del seps
    else:
        ends, lengths, tok_line = seps, None, None
    values, plain = numtext.parse_decimals_ending(buf, ends, lengths, first=shift)
    spans = TokenSpans(ends, lengths, shift)

    def line(i: int) -> int:
        return head.body_line + int(tok_line[i] if tok_line is not None else i // C)

    def token(i: int) -> str:
        a, b = spans.at(np.array([i]))
        return arr[int(a[0]): int(b[0])].tobytes().decode("utf-8", "replace")

    if not plain.all():
        for i in np.flatnonzero(~plain).tolist():  # inf, nan, 1_0 ... : float() decides, the line is named
            tok = token(i)
            try:
                values[i] = float(tok) if "_" not in tok else float("x")
            except ValueError:
                raise ParseError(path, line(i), MSG_NUMBER.format(token=_quote(tok))) from None
    if not (values.max() <= MAX_VALUE and values.min() >= -MAX_VALUE):  # NaN fails too; no new array
        bad = np.flatnonzero(~np.isfinite(values))
        if bad.size:
            i = int(bad[0])
            raise ParseError(path, line(i), MSG_FINITE.format(token=_quote(token(i))))
        i = int(np.flatnonzero(np.abs(values) > MAX_VALUE)[0])  # beyond it FK could overflow
        raise ParseError(path, line(i), MSG_RANGE.format(what="", token=_quote(token(i)), limit=MAX_VALUE))
    return values.reshape(T, C), spans if ascii_body else None


_CHUNK = 1 << 18  # bytes of text per step of the separator scan


def _separators(arr: np.ndarray, shift: int) -> tuple[np.ndarray, int]:
    """(S,) offsets + ``shift`` of the bytes <= 32 of ``arr`` (int32 when they fit), found
    a chunk at a time (no mask or int64 array the size of the text), and how many of them
    are newlines."""
    dtype = np.int32 if len(arr) + shift < 2**31 else np.int64
    chunks = range(0, len(arr), _CHUNK)
    counts = [int(np.count_nonzero(arr[a: a + _CHUNK] <= 32)) for a in chunks]
    newlines = sum(int(np.count_nonzero(arr[a: a + _CHUNK] == 10)) for a in chunks)
    out = np.empty(sum(counts), dtype)
    k = 0
    for a, c in zip(chunks, counts):
        part = out[k: k + c]
        part[:] = np.flatnonzero(arr[a: a + _CHUNK] <= 32)
        part += a + shift
        k += c
    return out, newlines


def _single_separated(buf: np.ndarray, seps: np.ndarray, newlines: int, T: int, C: int, shift: int) -> bool:
    """Whether the body at ``buf[shift:]`` is written as most are -- tokens one separator
    apart, C on each of T lines, a newline after the last; then its token i ends at
    ``seps[i]`` and is on line i // C. (Else :func:`_spans` reads it and names what is wrong.)

    seps : (S,) int offsets into ``buf`` of the body's bytes <= 32, ``newlines`` of them "\\n"
    """
    if len(seps) != T * C or newlines != T or buf[shift] <= 32 or seps[-1] != len(buf) - 1:
        return False
    for a in range(0, len(seps), _CHUNK):  # no two separators in a row (CRLF, double spaces, blank lines)
        part = seps[max(a - 1, 0): a + _CHUNK]
        if not (np.diff(part) > 1).all():
            return False
    return bool((buf[seps[C - 1:: C]] == 10).all())  # the T newlines end the lines of C


def _spans(arr: np.ndarray, seps: np.ndarray, T: int, C: int, head: _Header, path) -> tuple:
    """(ends, lengths, line of each token from the body's first) of the tokens of any body,
    checked: T lines of C tokens (blank lines aside), else a ParseError naming the line."""
    bounds = np.concatenate([[-1], seps, [len(arr)]])
    gap = np.flatnonzero(np.diff(bounds) > 1)  # a token between bounds[g] and bounds[g + 1]
    starts, ends = bounds[gap] + 1, bounds[gap + 1]
    nl_before = np.concatenate([[0], np.cumsum(arr[seps] == 10)])  # newlines up to each bound
    tok_line = nl_before[gap]  # 0-based line of each token, from the body's first line
    newlines = nl_before[-1]
    per_line = np.bincount(tok_line, minlength=newlines + 1)
    rows = np.flatnonzero(per_line > 0)
    bad = np.flatnonzero(per_line[rows[:T]] != C)
    if bad.size:
        r = rows[bad[0]]
        raise ParseError(path, head.body_line + int(r), f"frame {int(bad[0])} has {int(per_line[r])} values; "
                                                        f"the HIERARCHY has {C} channels")
    if len(rows) < T:
        raise ParseError(path, head.body_line + (int(rows[-1]) if len(rows) else 0),
                         f"Frames: {T} but the file has {len(rows)} frame lines (truncated file?)")
    if len(rows) > T:
        raise ParseError(path, head.body_line + int(rows[T]),
                         f"more frame lines than Frames: {T} (frame {T} is one too many)")
    return ends, ends - starts, tok_line


def fps_from_frame_time(frame_time: float, text: str | None = None) -> float:
    """Frames per second from ``Frame Time`` [s]: the shortest decimal rate ``c`` (fewest
    significant digits) that gives this frame time, else ``1 / frame_time``.

    ``c`` gives it when ``1 / c`` is the frame time exactly, or -- for a time written
    with at least 5 decimals and ``c`` of at most 6 digits -- equals it at the digits it
    is written with: CMU's ``.0083333`` is 120 frames/s, ``0.0333667`` is 29.97. So a
    writer's ``repr(1 / fps)`` reads back as ``fps`` for every rate that is the shortest
    decimal of its class (24, 29.97, 120, 120.0005, ...).
    """
    inv = 1.0 / frame_time
    decimals = None
    if text is not None and "e" not in text.lower() and "." in text:
        decimals = len(text.split(".", 1)[1])
    for k in range(1, 18):
        c = float(f"{inv:.{k}g}")
        if not c > 0:
            continue
        if 1.0 / c == frame_time:
            return c
        if decimals is not None and decimals >= 5 and k <= 6 and round(1.0 / c, decimals) == round(frame_time, decimals):
            return c
    return inv


def _motion(sk: Skeleton, head: _Header, columns, values: np.ndarray) -> Motion:
    rot_col, rot_bone, rot_axis, root_col, root_axis, tr_col, tr_bone, tr_axis, tr_base = columns
    T, J = values.shape[0], sk.n_bones
    angles = np.zeros((T, J, 3))
    rad = values[:, rot_col]
    np.deg2rad(rad, out=rad)  # in place: one array the size of the values, not two
    angles.reshape(T, 3 * J)[:, 3 * rot_bone + rot_axis] = rad
    del rad
    root = np.zeros((T, 3))
    root[:, root_axis] = values[:, root_col]
    translation = None
    if len(tr_col):
        translation = np.zeros((T, J, 3))
        translation[:, tr_bone, tr_axis] = values[:, tr_col] - tr_base
    order = tuple(b for b in sk.layout.joints if sk.dofs[b])
    for a in (root, angles, translation):
        if a is not None:
            a.flags.writeable = False  # the Motion takes these new arrays as they are, no copy
    return Motion(root=root, angles=angles, fps=fps_from_frame_time(head.frame_time, head.frame_time_text),
                  translation=translation, first_frame=1, bone_order=order, angle_unit="deg")


def is_bvh(path) -> bool:
    """Whether a path names a BVH file (by its suffix)."""
    return Path(path).suffix.lower() == ".bvh"
