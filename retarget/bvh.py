"""BVH export of an Acclaim motion (Biovision hierarchy, as Blender and BVH readers take it).

Every ASF bone becomes a BVH joint placed at the bone's start (where it rotates), named
after the bone; ``root`` is the ROOT. A joint's OFFSET is its parent bone's vector in
the world rest frame (``length_p * direction_p``; children of the root: 0), and every
leaf bone closes with an ``End Site`` at its own bone vector.

BVH rotates a joint about its parent-aligned axes, Acclaim about the bone's axis frame
C, so the channels hold ``L = C M C^T`` (the rotation relative to the parent in the
world rest frame; ``W_b = W_parent L_b``) as Euler angles [deg]. The Euler order is
the bone's own dof order: Acclaim ``rx ry rz`` (x applied first) is
``R = Rz Ry Rx``, which BVH writes outermost first as ``Zrotation Yrotation Xrotation``.
Bones without dofs get three rotation channels that stay 0 (L = I): BVH readers
disagree on ``CHANNELS 0``. The ROOT has ``Xposition Yposition Zposition`` (the
absolute root position, ``position + translation``; its OFFSET is 0) and its world
rotation ``W_root = C_root M_root`` in the ASF root order.

Units: file units by default, or metres (``units="m"``: lengths times
``metres_per_unit``). Numbers are written with ``repr`` digits (shortest text that
reads back as the same float64), so a reader's FK matches ours to round-off.
"""

from __future__ import annotations

import numpy as np

from .acclaim import atomic_write_text
from .skeleton import Motion, Skeleton
from .transfer import dof_angles, local_rotations

UNITS = ("file", "m")
_CHANNEL = {0: "Xrotation", 1: "Yrotation", 2: "Zrotation"}


def _order_axes(sk: Skeleton, bone: int) -> tuple:
    """Euler axes (first applied first) used for a bone's BVH channels: its dof order."""
    return tuple("XYZ".index(c) for c in sk.rot_order[bone])


def _check_exportable(sk: Skeleton, motion: Motion) -> None:
    for j in range(1, sk.n_bones):
        extra = [d for d in sk.dofs[j] if d.lower() in ("tx", "ty", "tz", "l")]
        if extra:
            raise ValueError(f"BVH export supports rotation dofs only; bone {sk.names[j]!r} has {' '.join(extra)}")
    if motion.angles.shape[1] != sk.n_bones:
        raise ValueError(f"motion has {motion.angles.shape[1]} bones, skeleton {sk.n_bones}")
    if not (np.isfinite(motion.angles).all() and np.isfinite(motion.root).all()):
        raise ValueError("motion holds NaN or inf; refusing to write it")


def bvh_channels(sk: Skeleton, motion: Motion, units: str = "file") -> tuple[list, np.ndarray]:
    """The BVH channel layout and per-frame values.

    returns : channels, a list of (bone, [channel names]) in BVH joint order (depth
        first, children in index order), and values (T, C) float, positions in
        ``units`` and rotations [deg], columns in the same order
    """
    if units not in UNITS:
        raise ValueError(f"units must be one of {', '.join(UNITS)}, got {units!r}")
    _check_exportable(sk, motion)
    scale = sk.metres_per_unit if units == "m" else 1.0
    L = local_rotations(sk, motion.angles)  # (T, J, 3, 3); root: its world rotation
    layout, cols = [], []
    for j in joint_order(sk):
        axes = _order_axes(sk, j)
        names = [_CHANNEL[a] for a in reversed(axes)]  # BVH lists the outermost rotation first
        deg = np.rad2deg(dof_angles(L[:, j], axes)[0])
        rot = [deg[:, a] for a in reversed(axes)]
        if j == 0:
            names = ["Xposition", "Yposition", "Zposition"] + names
            pos = (sk.position + motion.root) * scale
            rot = [pos[:, 0], pos[:, 1], pos[:, 2]] + rot
        layout.append((j, names))
        cols += rot
    return layout, np.stack(cols, axis=1)


def joint_order(sk: Skeleton) -> list[int]:
    """Bones depth first from the root, children in bone-index order (the BVH joint order)."""
    out, stack = [], [0]
    while stack:
        j = stack.pop()
        out.append(j)
        stack.extend(reversed(sk.children(j)))
    return out


def _num(v: float) -> str:
    if v == 0:
        return "0"
    r = repr(float(v))
    return r[:-2] if r.endswith(".0") else r


def format_bvh(sk: Skeleton, motion: Motion, units: str = "file") -> str:
    """BVH text of a motion: HIERARCHY (joints, offsets, channels, End Sites), then MOTION."""
    layout, values = bvh_channels(sk, motion, units)
    scale = sk.metres_per_unit if units == "m" else 1.0
    vec = np.asarray(sk.direction) * np.asarray(sk.length)[:, None] * scale  # bone vectors, rest frame
    names = dict(layout)
    lines = ["HIERARCHY"]

    def emit(j: int, depth: int) -> None:
        pad = "  " * depth
        p = int(sk.parents[j])
        offset = np.zeros(3) if p < 0 else vec[p]
        lines.append(f"{pad}{'ROOT' if p < 0 else 'JOINT'} {sk.names[j]}")
        lines.append(f"{pad}{{")
        lines.append(f"{pad}  OFFSET {' '.join(_num(v) for v in offset)}")
        lines.append(f"{pad}  CHANNELS {len(names[j])} {' '.join(names[j])}")
        kids = sk.children(j)
        for c in kids:
            emit(c, depth + 1)
        if not kids:
            lines.extend([f"{pad}  End Site", f"{pad}  {{",
                          f"{pad}    OFFSET {' '.join(_num(v) for v in vec[j])}", f"{pad}  }}"])
        lines.append(f"{pad}}}")

    emit(0, 0)
    lines += ["MOTION", f"Frames: {motion.n_frames}", f"Frame Time: {_num(1.0 / motion.fps)}"]
    lines += [" ".join(map(_num, row)) for row in values.tolist()]
    lines.append("")
    return "\n".join(lines)


def write_bvh(sk: Skeleton, motion: Motion, path, units: str = "file") -> None:
    """Write a BVH file atomically (see :func:`format_bvh`)."""
    atomic_write_text(path, format_bvh(sk, motion, units))
