"""BVH (Biovision hierarchy) files: reading (:mod:`retarget.bvh_read`) and writing.

Reading maps a BVH file onto the same Skeleton / Motion records as ASF/AMC (see
:mod:`retarget.bvh_read` for how joints become bones). Writing is its inverse, for two
kinds of skeleton:

- **A skeleton read from BVH** (it carries a ``BvhLayout``): written back as that file's
  joints, channel lists (any order, 0 or 6 channels) and End Sites; the channel values
  are the dof values themselves (no Euler decomposition), so ``read(write(x)) == x`` bit
  for bit. A motion still holding its file's text (``BvhSource``) gets that text back for
  every frame line no stage changed, and the whole header when the skeleton is as read.
- **An Acclaim skeleton** (``retarget export``, ``[output] format = "bvh"``): every ASF bone
  becomes a BVH joint placed at the bone's start (where it rotates), named after the
  bone; ``root`` is the ROOT. A joint's OFFSET is its parent bone's vector in the world
  rest frame (``length_p * direction_p``; children of the root: 0), and every leaf bone
  closes with an ``End Site`` at its own bone vector. BVH rotates a joint about its
  parent-aligned axes, Acclaim about the bone's axis frame C, so the channels hold
  ``L = C M C^T`` (``W_b = W_parent L_b``) as Euler angles [deg] in the bone's own dof
  order: Acclaim ``rx ry rz`` (x applied first) is ``R = Rz Ry Rx``, which BVH writes
  outermost first as ``Zrotation Yrotation Xrotation``. Bones without dofs get three
  rotation channels that stay 0 (BVH readers disagree on ``CHANNELS 0``). The ROOT has
  ``Xposition Yposition Zposition`` (the absolute root position, ``position +
  translation``; its OFFSET is 0) and its world rotation ``W_root = C_root M_root`` in the
  ASF root order. ``tx ty tz`` dofs of other bones become their joint's position
  channels (``OFFSET + C_b t``); ``l`` dofs cannot be written.

Units: file units by default, or metres (``units="m"``: lengths times
``metres_per_unit``). Numbers are written as the shortest text that reads back as the
same float64, so a reader's FK matches ours to round-off.
"""

from __future__ import annotations

import numpy as np

from . import numtext
from .atomic import atomic_write_bytes
from .bvh_read import (BvhLayout, BvhSource, fps_from_frame_time, guess_units, is_bvh, parse_bvh, read_bvh,
                       read_bvh_skeleton, units_note)
from .rotations import dof_angles, local_rotations
from .skeleton import Motion, Skeleton

__all__ = ["UNITS", "BvhLayout", "BvhSource", "bvh_channels", "format_bvh", "bvh_bytes", "write_bvh", "read_bvh",
           "read_bvh_skeleton", "parse_bvh", "joint_order", "guess_units", "units_note", "is_bvh"]

UNITS = ("file", "m")
_CHANNEL = {0: "Xrotation", 1: "Yrotation", 2: "Zrotation"}
_POSITION = ("Xposition", "Yposition", "Zposition")


# ----------------------------------------------------------------------------- the joints
def joint_order(sk: Skeleton) -> list[int]:
    """Bones depth first from the root, children in bone-index order (the BVH joint order
    of an Acclaim skeleton)."""
    kids: dict[int, list] = {}
    for j in range(1, sk.n_bones):
        kids.setdefault(int(sk.parents[j]), []).append(j)
    out, stack = [], [0]
    while stack:
        j = stack.pop()
        out.append(j)
        stack.extend(reversed(kids.get(j, ())))
    return out


def _layout(sk: Skeleton) -> BvhLayout | None:
    """The skeleton's BVH layout when it still describes it (bones, dofs, C = I)."""
    lay = getattr(sk, "layout", None)
    if isinstance(lay, BvhLayout) and lay.fits(sk) and not np.any(sk.axis_values):
        return lay
    return None


def _vectors(sk: Skeleton, lay: BvhLayout | None) -> np.ndarray:
    """(J, 3) [file units] bone vectors in the rest frame; a BVH skeleton's bones that are
    as read give the file's numbers exactly."""
    vec = np.asarray(sk.direction) * np.asarray(sk.length)[:, None]
    if lay is not None:
        same = np.all(sk.direction == lay.direction, axis=1) & (sk.length == lay.length)
        vec[same] = lay.vectors[same]
    vec[0] = 0.0  # the root has no vector: its children start at its position
    return vec


class _Plan:
    """The BVH joints of a skeleton: per joint its bone, parent joint, channels, OFFSET
    and End Site, in file order; values are computed by :func:`bvh_channels`."""

    def __init__(self, sk: Skeleton):
        lay = _layout(sk)
        self.layout = lay
        vec = _vectors(sk, lay)
        if lay is not None:
            bones, channels, ends = list(lay.joints), [list(c) for c in lay.channels], list(lay.end_sites)
        else:
            bones = joint_order(sk)
            channels = [_acclaim_channels(sk, b) for b in bones]
            leaf = np.ones(sk.n_bones, bool)
            leaf[sk.parents[1:]] = False
            ends = [b if leaf[b] and b else -1 for b in bones]
            if sk.n_bones == 1:
                ends = [-1]
        joint_of = {b: k for k, b in enumerate(bones)}
        parents = sk.parents
        self.bones, self.channels = bones, channels
        self.names = list(lay.names) if lay is not None else [sk.names[b] for b in bones]
        self.parent, self.offset, self.end = [], [], []
        for k, b in enumerate(bones):
            # OFFSET: the vectors from the parent joint's bone down to this bone's parent
            acc = np.zeros(3)
            p = int(parents[b])
            path = []
            while p >= 0 and p not in joint_of:
                path.append(p)
                p = int(parents[p])
            if p >= 0:
                path.append(p)
            for q in reversed(path):
                acc = acc + vec[q]
            self.parent.append(joint_of[p] if p >= 0 else -1)
            self.offset.append(acc if b else (lay.root_offset.copy() if lay is not None else np.zeros(3)))
            e = ends[k]
            if e < 0:
                self.end.append(None)
            else:
                site, q = np.zeros(3), e
                chain = []
                while q != b:
                    chain.append(q)
                    q = int(parents[q])
                chain.append(b)
                for q in reversed(chain):
                    site = site + vec[q]
                self.end.append(site)
        if lay is not None and not np.array_equal(np.where(self._root_axes(), 0.0, lay.root_offset), sk.position):
            self.offset[0] = np.asarray(sk.position, float).copy()  # the root moved: its OFFSET says where

    def _root_axes(self) -> np.ndarray:
        axes = np.zeros(3, bool)
        for c in self.channels[0]:
            if c.lower().endswith("position"):
                axes["xyz".index(c[0].lower())] = True
        return axes


def _acclaim_channels(sk: Skeleton, b: int) -> list:
    """Channels of an Acclaim bone: position channels for the root (and for bones with
    ``tx ty tz`` dofs), then its rotation in the dof order, outermost first."""
    axes = tuple("XYZ".index(c) for c in sk.rot_order[b])
    rot = [_CHANNEL[a] for a in reversed(axes)]
    tr = any(d.lower() in ("tx", "ty", "tz") for d in sk.dofs[b])
    return (list(_POSITION) if b == 0 or tr else []) + rot


def _check_writable(sk: Skeleton, motion: Motion) -> None:
    for j in range(1, sk.n_bones):
        if "l" in (d.lower() for d in sk.dofs[j]):
            raise ValueError(f"BVH cannot hold 'l' (length) dofs; bone {sk.names[j]!r} has one")
    if motion.angles.shape[1] != sk.n_bones:
        raise ValueError(f"motion has {motion.angles.shape[1]} bones, skeleton {sk.n_bones}")
    arrays = [motion.angles, motion.root] + ([motion.translation] if motion.translation is not None else [])
    if not all(np.isfinite(a).all() for a in arrays):
        raise ValueError("motion holds NaN or inf; refusing to write it")


# ----------------------------------------------------------------------------- values
def _exact_degrees(x: np.ndarray) -> np.ndarray:
    """Degrees ``d`` with ``np.deg2rad(d) == x`` where one exists (else the nearest)."""
    from .acclaim import _exact_degrees as exact

    return exact(np.asarray(x, np.float64))


def _exact_sum(base: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Values ``c`` with ``c - base == t`` in float64 where one exists (else ``base + t``):
    the channel values a reader turns back into exactly these translations."""
    return numtext.preimage(np.subtract, t, base + t, args=(base,))


def bvh_channels(sk: Skeleton, motion: Motion, units: str = "file") -> tuple[list, np.ndarray]:
    """The BVH channel layout and per-frame values.

    returns : channels, a list of (bone, [channel names]) in BVH joint order, and values
        (T, C) float, positions in ``units`` and rotations [deg], columns in that order
    """
    if units not in UNITS:
        raise ValueError(f"units must be one of {', '.join(UNITS)}, got {units!r}")
    _check_writable(sk, motion)
    plan = _Plan(sk)
    return [(b, list(c)) for b, c in zip(plan.bones, plan.channels)], _values(sk, motion, plan, units)


def _layout_columns(plan: _Plan) -> tuple:
    """Where each channel of a BVH-read skeleton comes from: kind (0 rotation, 1 root
    position, 2 joint position), bone, axis and base (the joint's OFFSET on that axis)."""
    kind, bone, axis, base = [], [], [], []
    for k, (b, chans) in enumerate(zip(plan.bones, plan.channels)):
        for c in chans:
            a = "xyz".index(c[0].lower())
            kind.append(0 if c.lower().endswith("rotation") else 1 if b == 0 else 2)
            bone.append(b)
            axis.append(a)
            base.append(plan.offset[k][a])
    return (np.array(kind, np.int64), np.array(bone, np.int64), np.array(axis, np.int64),
            np.array(base, np.float64))


_DEG_PER_RAD = 180.0 / np.pi


def _layout_degrees(angles: np.ndarray, source: np.ndarray) -> np.ndarray:
    """(T, C) [deg] :func:`_exact_degrees` of the angles behind each channel, ``angles[t,
    j, a]`` for column ``source = 3 j + a``, made a block of frames at a time: the output
    is the only array the size of the values (a fresh one costs its page faults, ~5 us a
    4 KiB page here, more than the arithmetic).

    angles : (T, J, 3) [rad]; source : (C,) int
    """
    T = angles.shape[0]
    flat = angles.reshape(T, -1)
    out = np.empty((T, len(source)))
    rows = max(1, (1 << 13) // max(len(source), 1))
    miss, want = [], []
    for t in range(0, T, rows):
        rad = np.take(flat[t: t + rows], source, axis=1)
        deg = out[t: t + rows]
        # the guess, right for most values: the product np.rad2deg computes (bit for bit)
        # at a fifth of its cost here
        np.multiply(rad, _DEG_PER_RAD, out=deg)
        m = np.flatnonzero(np.deg2rad(deg) != rad)
        miss.append(m + t * len(source))
        want.append(rad.reshape(-1)[m])
    if miss:
        numtext.search_preimage(np.deg2rad, out.reshape(-1), np.concatenate(miss), np.concatenate(want))
    return out


def _values(sk: Skeleton, motion: Motion, plan: _Plan, units: str) -> np.ndarray:
    scale = sk.metres_per_unit if units == "m" else 1.0
    T = motion.n_frames
    if plan.layout is not None:
        # C = I: the channels are the dofs themselves
        cols = _layout_columns(plan)
        kind, bone, axis, base = cols
        # (position columns get the degrees of angle 0 first, then their own values)
        out = _layout_degrees(motion.angles, np.where(kind == 0, 3 * bone + axis, 0))
        p, t = kind == 1, kind == 2
        out[:, p] = np.asarray(sk.position)[axis[p]] + motion.root[:, axis[p]]
        if t.any():
            cells = (motion.translation[:, bone[t], axis[t]] if motion.translation is not None
                     else np.zeros((T, int(t.sum()))))
            out[:, t] = _exact_sum(np.broadcast_to(base[t], cells.shape).copy(), cells)
        if scale != 1.0:
            out *= scale
        return out
    cols = []
    L = local_rotations(sk, motion.angles)  # (T, J, 3, 3); root: its world rotation
    Cm = np.asarray(sk.C)
    for k, (b, chans) in enumerate(zip(plan.bones, plan.channels)):
        axes = tuple("XYZ".index(c) for c in sk.rot_order[b])
        deg = np.rad2deg(dof_angles(L[:, b], axes)[0])
        for c in chans:
            a = "xyz".index(c[0].lower())
            if c.lower().endswith("rotation"):
                cols.append(deg[:, a])
            elif b == 0:
                cols.append((sk.position[a] + motion.root[:, a]) * scale)
            else:
                t = motion.translation[:, b] if motion.translation is not None else np.zeros((T, 3))
                cols.append((plan.offset[k][a] + t @ Cm[b][a]) * scale)
    return np.stack(cols, axis=1) if cols else np.zeros((T, 0))


# ----------------------------------------------------------------------------- text
def _num(v: float) -> str:
    """Shortest text that reads back as the same float64 (``repr``: ``1.0``, ``-0.0``).

    Not the ASF writer's ``acclaim._fmt``, which writes whole numbers without ``.0`` and
    any zero as ``0``, as ASF files do: the two texts differ, and each file keeps its own.
    """
    return repr(float(v))


def _frame_time_text(fps: float) -> str:
    """Text of ``1 / fps`` that reads back as ``fps`` (:func:`fps_from_frame_time`) where
    one of the nearest float64 times does."""
    ft = 1.0 / fps
    cands = [ft]
    lo = hi = ft
    for _ in range(4):
        lo, hi = np.nextafter(lo, 0.0), np.nextafter(hi, 1.0)
        cands += [lo, hi]
    for cand in cands:
        text = repr(float(cand))
        if fps_from_frame_time(float(text), text) == fps:
            return text
    return repr(ft)


def _header(sk: Skeleton, plan: _Plan, T: int, fps: float, scale: float, nl: str) -> str:
    """HIERARCHY (joints, OFFSETs, CHANNELS, End Sites, tab-indented) and the MOTION lines."""
    lines = ["HIERARCHY"]
    kids: dict[int, list] = {}
    for k, p in enumerate(plan.parent):
        kids.setdefault(p, []).append(k)
    vec = lambda v: " ".join(_num(x * scale) for x in v)  # noqa: E731
    # depth first without recursion: ("open", k) emits a joint, ("close", depth) its brace
    stack = [("open", 0, 0)]
    while stack:
        what, k, depth = stack.pop()
        pad = "\t" * depth
        if what == "close":
            lines.append(f"{pad}}}")
            continue
        name = plan.names[k]
        lines += [f"{pad}{'ROOT' if k == 0 else 'JOINT'} {name}", f"{pad}{{",
                  f"{pad}\tOFFSET {vec(plan.offset[k])}",
                  f"{pad}\tCHANNELS {len(plan.channels[k])}" + "".join(" " + c for c in plan.channels[k])]
        tail = [("close", k, depth)]
        if plan.end[k] is not None:
            lines += [f"{pad}\tEnd Site", f"{pad}\t{{", f"{pad}\t\tOFFSET {vec(plan.end[k])}", f"{pad}\t}}"]
        stack += tail + [("open", c, depth + 1) for c in reversed(kids.get(k, ()))]
    lines += ["MOTION", f"Frames: {T}", f"Frame Time: {_frame_time_text(fps)}"]
    return nl.join(lines) + nl


def _rows(values: np.ndarray, nl: str, head: bytes = b"") -> bytes:
    """``head``, then the frame lines: the shortest text of every value, one space apart,
    ``nl`` after each row."""
    T, C = values.shape
    if C == 0:
        return head + nl.encode() * T
    return numtext.shortest_lines(values, nl, head)


def bvh_bytes(sk: Skeleton, motion: Motion, units: str = "file") -> bytes:
    """:func:`format_bvh` as UTF-8 bytes (what :func:`write_bvh` writes)."""
    if units not in UNITS:
        raise ValueError(f"units must be one of {', '.join(UNITS)}, got {units!r}")
    _check_writable(sk, motion)
    plan = _Plan(sk)
    scale = sk.metres_per_unit if units == "m" else 1.0
    src = motion.source
    if isinstance(src, BvhSource) and units == "file" and plan.layout is not None and src.fits(motion, sk):
        return _edited(sk, motion, plan, src)
    nl = src.newline if isinstance(src, BvhSource) else "\n"
    values = _values(sk, motion, plan, units)
    return _rows(values, nl, _header(sk, plan, motion.n_frames, motion.fps, scale, nl).encode("utf-8"))


def _same_skeleton(sk: Skeleton, lay: BvhLayout) -> bool:
    return (np.array_equal(sk.direction, lay.direction) and np.array_equal(sk.length, lay.length)
            and np.array_equal(np.where(np.isin(np.arange(3), _root_position_axes(lay)), 0.0, lay.root_offset),
                               sk.position))


def _root_position_axes(lay: BvhLayout) -> list:
    return ["xyz".index(c[0].lower()) for c in lay.channels[0] if c.lower().endswith("position")]


def _edited(sk: Skeleton, motion: Motion, plan: _Plan, src: BvhSource) -> bytes:
    """The source file with each changed value's text replaced by its shortest text; every
    other byte (unchanged numbers, spacing, line endings) as it was. One gather."""
    text = src.text
    same_head = _same_skeleton(sk, src.layout) and motion.fps == src.fps
    # a cell whose motion value is still the one read keeps the file's own number and text
    cols = _layout_columns(plan)
    changed = _changed_cells(motion, src, cols)
    if not same_head:
        changed |= (cols[0] != 0)[None, :]  # positions depend on the skeleton
    if same_head and not changed.any():
        return text.encode("utf-8")
    C = changed.shape[1]
    which = np.flatnonzero(changed.ravel())
    del changed
    data = text.encode("utf-8")
    at = src.body if text.isascii() else len(text[: src.body].encode("utf-8"))  # the body's byte offset
    head = memoryview(data)[:at] if same_head else _header(sk, plan, motion.n_frames, motion.fps, 1.0,
                                                           src.newline).encode("utf-8")
    start, end = src.tokens.at(which)
    col = which % C
    cells = _motion_cells(motion, cols, which // C, col)
    pieces = numtext.shortest_pieces(_cell_values(sk, cols, cells, col))
    body = numtext.splice(np.frombuffer(data, np.uint8, offset=at), start, end, pieces)
    return b"".join([head, memoryview(body)])


def _changed_cells(motion: Motion, src: BvhSource, cols) -> np.ndarray:
    """(T, C) bool: the cells whose motion value differs (bit for bit) from the one read;
    an array the motion still shares with the source is not compared at all."""
    kind, bone, axis, _ = cols
    T = motion.n_frames
    changed = np.zeros((T, len(kind)), bool)
    for k, now, was in ((0, motion.angles, src.angles), (1, motion.root, src.root),
                        (2, motion.translation, src.translation)):
        c = np.flatnonzero(kind == k)
        if not c.size or now is was:
            continue
        if now is None or was is None:  # no translation array: the cells are 0
            a = now[:, bone[c], axis[c]] if now is not None else np.zeros((T, c.size))
            b = was[:, bone[c], axis[c]] if was is not None else np.zeros((T, c.size))
            changed[:, c] = a.view(np.int64) != b.view(np.int64)
        elif k == 1:
            changed[:, c] = (now.view(np.int64) != was.view(np.int64))[:, axis[c]]
        else:
            changed[:, c] = (now.view(np.int64) != was.view(np.int64))[:, bone[c], axis[c]]
    return changed


def _motion_cells(motion: Motion, cols, t: np.ndarray, col: np.ndarray) -> np.ndarray:
    """(N,) the motion values behind the cells (frame ``t``, channel ``col``): [rad] for
    rotations, the root position or a joint's translation for positions."""
    kind, bone, axis, _ = cols
    k = kind[col]
    out = np.zeros(len(t))
    J3 = 3 * motion.angles.shape[1]
    flat = 3 * bone[col] + axis[col]  # (one flat index each: faster than three)
    r, p, tr = k == 0, k == 1, k == 2
    out[r] = motion.angles.reshape(-1)[t[r] * J3 + flat[r]]
    out[p] = motion.root.reshape(-1)[t[p] * 3 + axis[col[p]]]
    if motion.translation is not None:
        out[tr] = motion.translation.reshape(-1)[t[tr] * J3 + flat[tr]]
    return out


def _cell_values(sk: Skeleton, cols, cells: np.ndarray, col: np.ndarray) -> np.ndarray:
    """The file numbers of some cells of a BVH-read skeleton's channels, as :func:`_values`
    gives them in file units (elementwise, so only the cells asked for are converted).

    cells : (N,) the motion values behind them; col : (N,) their channel columns
    """
    kind, _, axis, base = cols
    k = kind[col]
    out = cells.copy()
    r, p, t = k == 0, k == 1, k == 2
    out[r] = _exact_degrees(cells[r])
    out[p] = np.asarray(sk.position)[axis[col[p]]] + cells[p]
    out[t] = _exact_sum(base[col[t]], cells[t])
    return out


def format_bvh(sk: Skeleton, motion: Motion, units: str = "file") -> str:
    """BVH text of a motion: HIERARCHY (joints, offsets, channels, End Sites), then MOTION."""
    return bvh_bytes(sk, motion, units).decode("utf-8")


def write_bvh(sk: Skeleton, motion: Motion, path, units: str = "file") -> None:
    """Write a BVH file atomically (see :func:`format_bvh`)."""
    atomic_write_bytes(path, bvh_bytes(sk, motion, units))
