"""Skeleton and Motion: frozen records of read-only arrays.

Bones are indexed ``root`` first, then in ASF ``:bonedata`` order. Lengths are in
file units (``Skeleton.metres_per_unit`` converts), angles inside are [rad].
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from .errors import SkeletonError, unknown_bone
from .rotations import euler_matrix, full_order

ROTATION_DOFS = ("rx", "ry", "rz")
TRANSLATION_DOFS = ("tx", "ty", "tz")
ALL_DOFS = ROTATION_DOFS + TRANSLATION_DOFS + ("l",)
INCHES_TO_METRES = 0.0254
#: The world's axes by the names a pipeline file uses (``[feet] up_axis = "y"``).
AXES = ("x", "y", "z")
#: The world's up axis (index into AXES): the ASF/AMC world is Y up (CMU), the floor is
#: the plane y = ground. Every module that needs "up" takes it from here.
UP_AXIS = 1


def _frozen(a, dtype=np.float64) -> np.ndarray:
    """A read-only array of ``a``: ``a`` itself when it is one already (it owns its data,
    so nothing else can write it), else a copy. Records made with ``with_changes`` then
    share the arrays they do not change instead of copying the whole clip."""
    if isinstance(a, np.ndarray) and a.dtype == dtype and a.flags.owndata and not a.flags.writeable:
        return a
    a = np.array(a, dtype=dtype)
    a.flags.writeable = False
    return a


@dataclass(frozen=True, eq=False)
class Skeleton:
    """An Acclaim skeleton as arrays in bone-index order (root = 0).

    names : (J,) bone names
    parents : (J,) int, parent index, -1 for the root
    direction : (J, 3) float, bone direction as written (root: zeros)
    length : (J,) float [file units] (root: 0)
    axis_values : (J, 3) float, ``axis`` angles in the ASF angle unit (root: orientation)
    axis_order : (J,) order token of each ``axis`` line (root: ``axis``)
    dofs : per bone, the dof tokens in the order the ``dof`` line lists them
        (lower case; root: the ``order`` line's tokens, lower-cased)
    dof_limits : per bone, ``(lo, hi)`` per dof in the ASF units, or () when no limits
    position : (3,) float, root ``position`` [file units]
    units_length : ASF ``:units length`` (L); metres per unit is 0.0254 / L
    angle_unit : "deg" or "rad", the ASF ``:units angle``
    layout : for a skeleton read from BVH, its ``retarget.bvh_read.BvhLayout`` (joints,
        channels, End Sites as written), so it can be written back as that BVH; else None
    """

    names: tuple
    parents: np.ndarray
    direction: np.ndarray
    length: np.ndarray
    axis_values: np.ndarray
    axis_order: tuple
    dofs: tuple
    dof_limits: tuple
    position: np.ndarray
    units_length: float = 1.0
    units_mass: float = 1.0
    angle_unit: str = "deg"
    name: str = "VICON"
    version: str = "1.10"
    documentation: tuple = ()
    ids: tuple = ()
    bodymass: tuple = ()
    cofmass: tuple = ()
    hierarchy: tuple = ()
    layout: object = field(default=None, repr=False)
    index: dict = field(init=False, repr=False)

    def __post_init__(self):
        J = len(self.names)
        object.__setattr__(self, "names", tuple(self.names))
        object.__setattr__(self, "parents", _frozen(self.parents, np.int64))
        object.__setattr__(self, "direction", _frozen(self.direction))
        object.__setattr__(self, "length", _frozen(self.length))
        object.__setattr__(self, "axis_values", _frozen(self.axis_values))
        object.__setattr__(self, "position", _frozen(self.position))
        object.__setattr__(self, "axis_order", tuple(self.axis_order))
        object.__setattr__(self, "dofs", tuple(tuple(d) for d in self.dofs))
        object.__setattr__(
            self, "dof_limits", tuple(tuple(tuple(p) for p in lim) for lim in self.dof_limits)
        )
        for attr in ("ids", "bodymass", "cofmass"):
            v = getattr(self, attr)
            object.__setattr__(self, attr, tuple(v) if v else (None,) * J)
        if not self.hierarchy:
            object.__setattr__(self, "hierarchy", _hierarchy_from_parents(self.names, self.parents))
        object.__setattr__(self, "index", {n: i for i, n in enumerate(self.names)})
        if self.parents.shape != (J,) or self.direction.shape != (J, 3):
            raise ValueError(f"skeleton arrays disagree on the bone count {J}")
        # Derived arrays, computed once.
        f = np.pi / 180.0 if self.angle_unit == "deg" else 1.0
        C = np.empty((J, 3, 3))
        for order in set(self.axis_order):  # one batched call per order token (same bits as per bone)
            same = [j for j in range(J) if self.axis_order[j] == order]
            C[same] = euler_matrix(self.axis_values[same] * f, order)
        object.__setattr__(self, "C", _frozen(C))
        mask = np.zeros((J, 3), bool)
        limits = np.empty((J, 3, 2))
        limits[..., 0], limits[..., 1] = -np.inf, np.inf
        orders, order_of = [], {}
        rows, axes, bounds = [], [], []  # filled into the arrays at once: linear in bones, no per-dof numpy
        for j, dofs in enumerate(self.dofs):
            rot = "".join(d[1].upper() for d in (d.lower() for d in dofs) if d in ROTATION_DOFS)
            for k, d in enumerate(dofs):
                d = d.lower()
                if d in ROTATION_DOFS:
                    rows.append(j)
                    axes.append(ROTATION_DOFS.index(d))
                    lo_hi = self.dof_limits[j][k] if self.dof_limits[j] else (-np.inf / f, np.inf / f)
                    bounds.append((lo_hi[0] * f, lo_hi[1] * f))
            if rot not in order_of:
                order_of[rot] = full_order(rot)
            orders.append(order_of[rot])
        if rows:
            mask[rows, axes] = True
            limits[rows, axes] = np.array(bounds, dtype=np.float64)
        object.__setattr__(self, "dof_mask", _frozen(mask, bool))
        object.__setattr__(self, "limits", _frozen(limits))
        object.__setattr__(self, "rot_order", tuple(orders))
        object.__setattr__(self, "depth", _frozen(_depths(self.parents), np.int64))

    # -- lookups -------------------------------------------------------------
    @property
    def n_bones(self) -> int:
        return len(self.names)

    @property
    def metres_per_unit(self) -> float:
        """Metres per file length unit: 0.0254 / L (design section 2)."""
        return INCHES_TO_METRES / self.units_length

    def bone(self, name: str) -> int:
        """Index of a bone by name; an unknown name lists the valid ones."""
        try:
            return self.index[name]
        except KeyError:
            raise unknown_bone(name, self.names) from None

    def ancestors(self, bone: int) -> list[int]:
        """Indices from ``bone`` up to the root, ``bone`` first."""
        out = [bone]
        while self.parents[out[-1]] >= 0:
            out.append(int(self.parents[out[-1]]))
        return out

    def chain(self, start: str, effector: str) -> list[int]:
        """Bone indices on the path from ``start`` down to ``effector``, both included.

        A start that is not an ancestor of the effector raises a SkeletonError that
        names the valid starts.
        """
        s, e = self.bone(start), self.bone(effector)
        up = self.ancestors(e)
        if s not in up:
            valid = [self.names[i] for i in up]
            raise SkeletonError(
                f"start {start!r} is not an ancestor of effector {effector!r}; "
                f"valid starts: {', '.join(valid)}",
                bone=start,
                choices=valid,
            )
        return up[: up.index(s) + 1][::-1]

    def children(self, bone: int) -> list[int]:
        return [int(i) for i in np.flatnonzero(self.parents == bone)]

    def with_changes(self, **kw) -> "Skeleton":
        """A copy with some fields replaced (derived arrays are recomputed)."""
        return replace(self, **kw)

    def same_as(self, other: "Skeleton") -> bool:
        """Whether ``other`` describes the same skeleton: every field FK, limits and the
        AMC layout read (bones, hierarchy, dofs, axes, directions, lengths, units)."""
        if self is other:
            return True
        same = (self.names == other.names and self.dofs == other.dofs and self.axis_order == other.axis_order
                and self.dof_limits == other.dof_limits and self.angle_unit == other.angle_unit
                and self.units_length == other.units_length)
        return same and all(np.array_equal(getattr(self, a), getattr(other, a))
                            for a in ("parents", "direction", "length", "axis_values", "position"))


def _depths(parents) -> np.ndarray:
    """Depth of every bone (root 0), in time linear in the bone count.

    Each chain is walked up only to the first bone whose depth is known, so a skeleton
    thousands of bones deep costs no more than a wide one.
    """
    parents = [int(p) for p in parents]
    J = len(parents)
    depth = [-1] * J
    for j in range(J):
        path = []
        p = j
        while p >= 0 and depth[p] < 0:
            path.append(p)
            if len(path) > J:
                raise ValueError("the parent links form a cycle")
            p = parents[p]
        d = depth[p] if p >= 0 else -1
        for b in reversed(path):
            d += 1
            depth[b] = d
    return np.array(depth, np.int64)


def _hierarchy_from_parents(names, parents) -> tuple:
    kids: dict[int, list] = {}
    for i, p in enumerate(parents):
        if p >= 0:
            kids.setdefault(int(p), []).append(names[i])
    return tuple((names[j], tuple(kids[j])) for j in range(len(names)) if j in kids)


@dataclass(frozen=True, eq=False)
class Motion:
    """A clip: per-frame root translation and bone angles, in bone-index order.

    root : (T, 3) float [file units], AMC root translation
    angles : (T, J, 3) float [rad], rotation dofs indexed by axis (x, y, z); 0 where absent
    translation : (T, J, 3) float [file units] or None, ``tx ty tz`` dofs of non-root bones
    stretch : (T, J) float [file units] or None, ``l`` dofs
    fps : frames per second (not stored in AMC; CMU is 120)
    first_frame : the AMC frame number of frame 0 (CMU files start at 1)
    bone_order : bone indices in the order each AMC frame lists them (for writing)
    header : comment lines before ``:FULLY-SPECIFIED`` (kept for writing)
    angle_unit : "deg" or "rad", the AMC's ``:DEGREES``/``:RADIANS``
    source : for a motion read from a file, the file's text and the values as read
        (``retarget.acclaim.AmcSource``): the writer keeps the text of every value no
        stage changed, the header and the line endings. Not compared, not in ``repr``.
    """

    root: np.ndarray
    angles: np.ndarray
    fps: float = 120.0
    translation: np.ndarray | None = None
    stretch: np.ndarray | None = None
    first_frame: int = 1
    bone_order: tuple = ()
    header: tuple = ()
    angle_unit: str = "deg"
    source: object = field(default=None, repr=False, compare=False)

    def __post_init__(self):
        object.__setattr__(self, "root", _frozen(self.root))
        object.__setattr__(self, "angles", _frozen(self.angles))
        T = self.angles.shape[0]
        if self.angles.ndim != 3 or self.angles.shape[2] != 3 or self.root.shape != (T, 3):
            raise ValueError(
                f"motion expects root (T, 3) and angles (T, J, 3); got {self.root.shape} and {self.angles.shape}"
            )
        if self.translation is not None:
            object.__setattr__(self, "translation", _frozen(self.translation))
        if self.stretch is not None:
            object.__setattr__(self, "stretch", _frozen(self.stretch))
        object.__setattr__(self, "bone_order", tuple(int(b) for b in self.bone_order))
        object.__setattr__(self, "header", tuple(self.header))
        if not self.fps > 0:
            raise ValueError(f"fps must be positive, got {self.fps}")

    @property
    def n_frames(self) -> int:
        return self.angles.shape[0]

    @property
    def duration(self) -> float:
        """Clip length [s]."""
        return self.n_frames / self.fps

    def with_changes(self, **kw) -> "Motion":
        return replace(self, **kw)

    def take(self, frames) -> "Motion":
        """The motion restricted to some frames (0-based positions)."""
        frames = np.asarray(frames)
        sl = lambda a: None if a is None else a[frames]  # noqa: E731
        return replace(
            self, root=self.root[frames], angles=self.angles[frames],
            translation=sl(self.translation), stretch=sl(self.stretch),
            source=None if self.source is None else self.source.without_frames(),
        )


def zero_motion(skeleton: Skeleton, frames: int = 1, fps: float = 120.0) -> Motion:
    """A motion at the rest pose (all dofs zero)."""
    J = skeleton.n_bones
    order = [j for j in range(J) if skeleton.dofs[j]]
    return Motion(np.zeros((frames, 3)), np.zeros((frames, J, 3)), fps=fps, bone_order=order)
