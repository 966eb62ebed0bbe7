"""Forward kinematics over the bone tree, vectorized over frames.

``W_b = W_parent @ C_b @ M_b @ C_b^T``; a bone starts at its parent's end and ends at
``start + (length_b + l) * W_b @ direction_b`` (design section 2). ``tx ty tz`` dofs
shift a bone's start, expressed in the bone's axis frame ``W_parent @ C_b``. The root
is ``W_root = C_root @ M_root`` at ``position + translation``.

How it is computed: the loop runs over bones (31 for CMU), never over frames. Each
bone carries ``G_b = W_b C_b`` (root: ``G = W``), so a child needs
``G_c = G_p (C_p^T C_c) M_c``: one constant 3x3 product done as one BLAS call over all
frames, then the dof rotations applied as column rotations. Arrays are bone-major
inside, ``(J, T, ...)``, so every per-bone slice is contiguous.

The same pass yields the exact world axis of every rotational dof (the intermediate
Euler axis): right after a dof's rotation is applied, column ``k`` of the running
matrix is that dof's world axis. :func:`dof_table` says which dof is which.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from .rotations import OTHER_AXES
from .skeleton import ROTATION_DOFS, Motion, Skeleton



class Pose(NamedTuple):
    """World pose of every bone on every frame.

    rotation : (T, J, 3, 3) float, ``W_b``
    start : (T, J, 3) float [file units], the parent's end (root: its position)
    end : (T, J, 3) float [file units]
    axes : (T, D, 3) float or None, world axis of each rotational dof in
        :func:`dof_table` order (only when asked for)
    """

    rotation: np.ndarray
    start: np.ndarray
    end: np.ndarray
    axes: np.ndarray | None = None


class _Plan(NamedTuple):
    order: tuple  # bones in topological order (root first)
    D: np.ndarray  # (J, 3, 3): C_p^T C_b (children of root: C_b)
    Ct: np.ndarray  # (J, 3, 3): C_b^T (root: I)
    u: np.ndarray  # (J, 3): length_b C_b^T direction_b
    steps: tuple  # per bone: ((axis, column in dof table), ...) in right-multiplication order


def dof_table(sk: Skeleton) -> tuple:
    """Rotational dofs as ``(bone, axis)`` pairs, bones in index order, dofs in listed order.

    This is the column order of ``Pose.axes`` and of IK Jacobians.
    """
    cached = sk.__dict__.get("_dof_table")
    if cached is None:
        cached = tuple(
            (j, ROTATION_DOFS.index(d.lower()))
            for j, dofs in enumerate(sk.dofs)
            for d in dofs
            if d.lower() in ROTATION_DOFS
        )
        object.__setattr__(sk, "_dof_table", cached)
    return cached


def fk_plan(sk: Skeleton) -> _Plan:
    """The skeleton's constant FK terms (cached on it): one plan serves this module's FK
    and every IK problem's chain FK (``ik.chains.build_problem`` takes its rows)."""
    cached = sk.__dict__.get("_fk_plan")
    if cached is not None:
        return cached
    J = sk.n_bones
    order = tuple(int(j) for j in np.argsort(sk.depth, kind="stable"))
    Ct = np.swapaxes(sk.C, -1, -2).copy()
    Ct[0] = np.eye(3)
    D = np.empty((J, 3, 3))
    D[0] = sk.C[0]
    for j in range(1, J):
        D[j] = Ct[sk.parents[j]] @ sk.C[j]
    u = sk.length[:, None] * np.einsum("bij,bj->bi", Ct, sk.direction)
    table = {bd: i for i, bd in enumerate(dof_table(sk))}
    steps = []
    for j in range(J):
        rot = [ROTATION_DOFS.index(d.lower()) for d in sk.dofs[j] if d.lower() in ROTATION_DOFS]
        # M = R_last ... R_first, so right-multiply by the last-listed dof first.
        steps.append(tuple((k, table[(j, k)]) for k in reversed(rot)))
    plan = _Plan(order, D, Ct, u, tuple(steps))
    object.__setattr__(sk, "_fk_plan", plan)
    return plan


def apply_dof_rotations(h: np.ndarray, steps, cos: np.ndarray, sin: np.ndarray, axes=None, scratch=None) -> None:
    """Right-multiply one bone's running ``G`` by its dof rotations, in place.

    h : (3, 3, F) float, ``G^T`` with frames last (row a = column a of G)
    steps : ((axis, dof column), ...) in right-multiplication order (last-listed dof first)
    cos, sin : (D, F) float of every dof's angle
    axes : (D, 3, F) float or None; when given, each dof's world axis (column ``axis`` of
        the running matrix right after its rotation) is stored at its column
    scratch : two (3, F) float buffers to reuse (a hot loop passes them), or None
    """
    ta, tb = scratch if scratch is not None else (np.empty(h.shape[1:]), np.empty(h.shape[1:]))
    for k, col in steps:
        # rows (a, b) <- (c a + s b, c b - s a): the rotation of dof ``col`` about axis k
        a, b = OTHER_AXES[k]
        c, s = cos[col], sin[col]
        ra, rb = h[a], h[b]
        np.multiply(ra, s, out=ta)
        np.multiply(rb, s, out=tb)
        ra *= c
        ra += tb
        rb *= c
        rb -= ta
        if axes is not None:
            axes[col] = h[k]


def forward_kinematics(
    sk: Skeleton,
    root: np.ndarray,
    angles: np.ndarray,
    translation: np.ndarray | None = None,
    stretch: np.ndarray | None = None,
    with_axes: bool = False,
) -> Pose:
    """World rotation, start and end of every bone on every frame.

    root : (T, 3) float [file units]
    angles : (T, J, 3) float [rad], indexed by axis
    translation : (T, J, 3) float [file units] or None
    stretch : (T, J) float [file units] or None
    with_axes : also return the world axis of every rotational dof
    returns : Pose with (T, J, ...) arrays in file units; they are strided views of
        frames-last storage (``np.ascontiguousarray`` them if a C layout matters)
    """
    root = np.asanyarray(root, dtype=np.float64)
    angles = np.asanyarray(angles, dtype=np.float64)
    J = sk.n_bones
    if angles.ndim != 3 or angles.shape[1:] != (J, 3) or root.shape != (angles.shape[0], 3):
        raise ValueError(f"expected root (T, 3) and angles (T, {J}, 3); got {root.shape} and {angles.shape}")
    T = angles.shape[0]
    plan = fk_plan(sk)
    table = dof_table(sk)
    if table:
        bj, ax = np.array(table).T
        theta = angles[:, bj, ax].T  # (D, T), contiguous per dof
    else:
        theta = np.zeros((0, T))
    cos, sin = np.cos(theta), np.sin(theta)
    # H_b = G_b^T with frames last: row a of H is column a of G, contiguous over T.
    H = np.empty((J, 3, 3, T))
    WT = np.empty((J, 3, 3, T))
    end = np.empty((J, 3, T))
    start = np.empty((J, 3, T))
    axes = np.empty((len(table), 3, T)) if with_axes else None
    for j in plan.order:
        h = H[j]
        p = int(sk.parents[j])
        if p < 0:
            h[:] = plan.D[0].T[:, :, None]
            start[j] = (sk.position + root).T
        else:
            np.dot(plan.D[j].T, H[p].reshape(3, 3 * T), out=h.reshape(3, 3 * T))
            start[j] = end[p]
            if translation is not None:
                start[j] += np.einsum("jit,tj->it", h, translation[:, j])
        apply_dof_rotations(h, plan.steps[j], cos, sin, axes)
        np.dot(sk.C[j] if p >= 0 else np.eye(3), h.reshape(3, 3 * T), out=WT[j].reshape(3, 3 * T))
        if p < 0:
            end[j] = start[j]
        elif stretch is None:
            end[j] = start[j] + np.dot(plan.u[j], h.reshape(3, 3 * T)).reshape(3, T)
        else:
            unit = plan.Ct[j] @ sk.direction[j]
            lens = sk.length[j] + stretch[:, j]
            end[j] = start[j] + lens * np.dot(unit, h.reshape(3, 3 * T)).reshape(3, T)
    # Views, not copies: a transposing copy would cost as much as the FK itself.
    return Pose(
        WT.transpose(3, 0, 2, 1),
        start.transpose(2, 0, 1),
        end.transpose(2, 0, 1),
        None if axes is None else axes.transpose(2, 0, 1),
    )


def motion_fk(sk: Skeleton, motion: Motion, with_axes: bool = False, frames=None, angles=None) -> Pose:
    """:func:`forward_kinematics` of a Motion, or of some of its frames.

    frames : a slice or (F,) indices of the frames to pose (None: all)
    angles : the dofs to pose them with instead of the motion's ((F, J, 3) [rad], the
        frames' own order), e.g. a candidate solution's
    """
    if frames is None:
        frames = slice(None)
    pick = lambda a: None if a is None else a[frames]  # noqa: E731
    return forward_kinematics(sk, motion.root[frames], motion.angles[frames] if angles is None else angles,
                              pick(motion.translation), pick(motion.stretch), with_axes)


def fk_reference(sk: Skeleton, root, angles, translation=None, stretch=None) -> Pose:
    """A plain per-frame, per-bone FK straight from the design's formulas.

    Slow on purpose: it is the baseline in ``bench/`` and a cross-check in tests.
    """
    from .rotations import euler_matrix

    f = np.pi / 180 if sk.angle_unit == "deg" else 1.0
    T, J = len(root), sk.n_bones
    W = np.zeros((T, J, 3, 3))
    start = np.zeros((T, J, 3))
    end = np.zeros((T, J, 3))
    order = np.argsort(sk.depth, kind="stable")
    for t in range(T):
        for j in order:
            C = euler_matrix(sk.axis_values[j] * f, sk.axis_order[j])
            rot = "".join(d[1].upper() for d in sk.dofs[j] if d.lower() in ROTATION_DOFS)
            M = euler_matrix(angles[t, j], rot)
            p = sk.parents[j]
            if p < 0:
                W[t, j] = C @ M
                start[t, j] = end[t, j] = sk.position + root[t]
                continue
            W[t, j] = W[t, p] @ C @ M @ C.T
            start[t, j] = end[t, p]
            if translation is not None:
                start[t, j] = start[t, j] + W[t, p] @ C @ translation[t, j]
            length = sk.length[j] + (0.0 if stretch is None else stretch[t, j])
            end[t, j] = start[t, j] + length * (W[t, j] @ sk.direction[j])
    return Pose(W, start, end)
