"""Chain forward kinematics and Jacobians, batched over frames (frames-last arrays).

Inside the solver every per-frame array keeps frames on the LAST axis, ``(..., F)``,
so each scalar operation runs over contiguous frames (the layout of
:mod:`retarget.kinematics`). A bone's frame is carried as ``H_b = (W_b C_b)^T``; the
world axis of a rotational dof is row ``k`` of ``H`` right after that dof's rotation
is applied (the intermediate Euler axis), so the Jacobian column of a dof is

    J[:, v] = axis_v x (p - joint_v)          [file units / rad]

for a point ``p`` moved by the dof (``joint_v`` = start of the dof's bone), 0 otherwise.

The chain FK starts from a fixed :class:`Base`: the input pose of the bones whose parent
lies outside the problem's FK set. One builder makes it (:func:`input_base`, from a
chain FK along the root paths), for the solver's pool and for :func:`problem_jacobian`.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from ..errors import RetargetError
from ..kinematics import apply_dof_rotations, dof_table, forward_kinematics
from ..skeleton import Skeleton
from .chains import Problem, build_problem


class ChainPose(NamedTuple):
    """Pose of the FK-set bones on F frames (frames last, file units).

    H : (B, 3, 3, F) float, ``(W_b C_b)^T``
    start, end : (B, 3, F) float [file units]
    axes : (n, 3, F) float, world axis of every column's dof
    """

    H: np.ndarray
    start: np.ndarray
    end: np.ndarray
    axes: np.ndarray


class Base(NamedTuple):
    """Input-pose data the chain FK starts from, for slots whose parent is outside the set.

    H : (S, 3, 3, F) float, ``(W_parent C_b)^T`` per base slot (the root: ``C_root^T``)
    start : (S, 3, F) float [file units]
    """

    H: np.ndarray
    start: np.ndarray


def base_slots(pr: Problem) -> np.ndarray:
    """(S,) int, the slots whose parent lies outside the FK set (each gets a :class:`Base` entry)."""
    return np.flatnonzero(pr.parent_slot < 0)


def root_base(sk: Skeleton, root: np.ndarray) -> Base:
    """The :class:`Base` of the root alone (slot 0 of a problem rooted at the root), for F frames.

    root : (F, 3) [file units] the motion's root translation on those frames
    """
    F = len(root)
    return Base(np.broadcast_to(sk.C[0].T[None, :, :, None], (1, 3, 3, F)), (sk.position + root).T[None])


def input_base(sk: Skeleton, pr: Problem, pre: Problem, root: np.ndarray, q_pre: np.ndarray,
               H: np.ndarray | None = None, start: np.ndarray | None = None) -> tuple[Base, ChainPose]:
    """The :class:`Base` of ``pr`` on F frames of the input pose, from one chain FK of ``pre``.

    pre : the Problem of ``root -> effector`` for every chain of ``pr`` (its FK set holds
        every ancestor of the chains, so every base slot's parent)
    root : (F, 3) [file units] the root translation; q_pre : (n', F) [rad] ``pre``'s columns
    H, start : (S, 3, 3, F) and (S, 3, F) arrays to write the base into (None: new ones)
    returns : the Base, and the chain pose of ``pre`` it was taken from
    """
    rb = root_base(sk, root)
    fk = chain_fk(pre, rb, q_pre)
    slot = {int(b): i for i, b in enumerate(pre.bones)}
    slots = base_slots(pr)
    F = q_pre.shape[-1]
    H = np.empty((len(slots), 3, 3, F)) if H is None else H
    start = np.empty((len(slots), 3, F)) if start is None else start
    for i, s in enumerate(slots):
        b = int(pr.bones[s])
        if b == 0:
            H[i], start[i] = rb.H[0], rb.start[0]
        else:  # (W_p C_b)^T = (C_p^T C_b)^T (W_p C_p)^T
            ps = slot[int(sk.parents[b])]
            np.dot(pr.D[s].T, fk.H[ps].reshape(3, 3 * F), out=H[i].reshape(3, 3 * F))
            start[i] = fk.end[ps]
    return Base(H, start), fk


def _offset_bones(sk: Skeleton, pr: Problem) -> list[int]:
    """The bones of ``pr``'s FK set (other than the root) with ``tx ty tz l`` dofs: the chain FK leaves those out."""
    return [int(b) for b in pr.bones if b != 0 and any(d.lower() in ("tx", "ty", "tz", "l") for d in sk.dofs[b])]


def shifts_bones(sk: Skeleton, pr: Problem, motion) -> bool:
    """Whether a bone of ``pr``'s FK set (other than the root) has ``tx ty tz l`` dofs that
    ``motion`` moves: the chain FK leaves them out, so bases taken along such a set must
    come from the full FK (:func:`base_from_pose`)."""
    if motion.translation is None and motion.stretch is None:
        return False
    return bool(_offset_bones(sk, pr))


def base_from_pose(sk: Skeleton, pr: Problem, rotation: np.ndarray, end: np.ndarray, H: np.ndarray,
                   start: np.ndarray) -> None:
    """Write ``pr``'s :class:`Base` of F frames from a full FK of them (``kinematics.Pose``).

    rotation : (F, J, 3, 3) the bones' world rotations ``W``; end : (F, J, 3) [file units];
    H, start : (S, 3, 3, F) and (S, 3, F), written (``(W_parent C_b)^T`` and the parent's
    end per base slot; the root slot's entry is left as it is)
    """
    for i, s in enumerate(base_slots(pr)):
        b = int(pr.bones[s])
        if b == 0:
            continue
        p = int(sk.parents[b])
        H[i] = np.einsum("fij,jk->kif", rotation[:, p], sk.C[b])  # (W_p C_b)^T, frames last
        start[i] = end[:, p].T


def check_supported(sk: Skeleton, pr: Problem, motion) -> None:
    """Chain bones with ``tx ty tz l`` dofs are not handled by the chain FK: say so."""
    bad = [sk.names[b] for b in _offset_bones(sk, pr)]
    if bad:
        raise RetargetError(f"IK chains through bones with translation/length dofs are not supported: {', '.join(bad)}")


def chain_fk(pr: Problem, base: Base, q: np.ndarray) -> ChainPose:
    """Recompute the FK-set bones from the base for column values ``q`` (n, F) [rad]."""
    B, n, F = len(pr.bones), pr.n, q.shape[-1]
    H = np.empty((B, 3, 3, F))
    start = np.empty((B, 3, F))
    end = np.empty((B, 3, F))
    axes = np.empty((n, 3, F))
    cos, sin = np.cos(q), np.sin(q)
    scratch = np.empty((3, F)), np.empty((3, F))
    nb = 0
    for i in range(B):
        h = H[i]
        p = pr.parent_slot[i]
        if p < 0:
            h[...] = base.H[nb]
            start[i] = base.start[nb]
            nb += 1
        else:
            np.dot(pr.D[i].T, H[p].reshape(3, 3 * F), out=h.reshape(3, 3 * F))
            start[i] = end[p]
        apply_dof_rotations(h, pr.steps[i], cos, sin, axes, scratch)
        np.dot(pr.u[i], h.reshape(3, 3 * F), out=end[i].reshape(3 * F))
        end[i] += start[i]
    return ChainPose(H, start, end, axes)


def _cross_rows(a: np.ndarray, d: np.ndarray) -> np.ndarray:
    """``a x d`` for (..., 3, F) arrays, returned as (3, ..., F)."""
    ax, ay, az = a[..., 0, :], a[..., 1, :], a[..., 2, :]
    dx, dy, dz = d[..., 0, :], d[..., 1, :], d[..., 2, :]
    return np.stack([ay * dz - az * dy, az * dx - ax * dz, ax * dy - ay * dx])


def contact_jacobian(pr: Problem, fk: ChainPose) -> np.ndarray:
    """Stacked effector Jacobians, (3C, n, F) [file units / rad], rows contact-major."""
    C, n, F = len(pr.effector_slot), pr.n, fk.axes.shape[-1]
    J = np.empty((C, 3, n, F))
    joints = fk.start[pr.var_slot]  # (n, 3, F)
    ax, ay, az = fk.axes[:, 0], fk.axes[:, 1], fk.axes[:, 2]
    tmp = np.empty((n, F))
    for c, e in enumerate(pr.effector_slot):
        d = fk.end[e][None] - joints  # (n, 3, F)
        dx, dy, dz = d[:, 0], d[:, 1], d[:, 2]
        for row, (u, v, w, z) in enumerate(((ay, dz, az, dy), (az, dx, ax, dz), (ax, dy, ay, dx))):
            np.multiply(u, v, out=J[c, row])
            np.multiply(w, z, out=tmp)
            J[c, row] -= tmp
        if not pr.affects[:, e].all():
            J[c] *= pr.affects[:, e][None, :, None]
    return J.reshape(3 * C, n, F)


def point_jacobian(pr: Problem, fk: ChainPose, slots: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Jacobians of points carried by bones, (P, 3, n, F) [file units / rad].

    slots : (P,) int, FK slot of the bone carrying each point
    points : (P, 3, F) float [file units]
    """
    joints = fk.start[pr.var_slot]  # (n, 3, F)
    d = points[:, None] - joints[None]  # (P, n, 3, F)
    Jp = _cross_rows(np.broadcast_to(fk.axes[None], d.shape), d)  # (3, P, n, F)
    Jp *= pr.affects[:, slots].T[None, :, :, None]
    return Jp.transpose(1, 0, 2, 3)


def effector_jacobian(sk: Skeleton, root, angles, start: str, effector: str):
    """Jacobian of an effector's end w.r.t. its chain dofs, straight from full FK.

    Uses the exact world axes of :func:`retarget.kinematics.forward_kinematics`.
    root : (T, 3) [file units]; angles : (T, J, 3) [rad]
    returns : (J (T, 3, n) [file units / rad], columns (n, 2) int of (bone, axis))
    """
    chain = set(sk.chain(start, effector))
    e = sk.bone(effector)
    pose = forward_kinematics(sk, root, angles, with_axes=True)
    table = dof_table(sk)
    cols = [i for i, (b, _) in enumerate(table) if b in chain]
    bones = np.array([table[i][0] for i in cols], dtype=np.int64)
    axes = pose.axes[:, cols]  # (T, n, 3)
    d = pose.end[:, e][:, None] - pose.start[:, bones]
    J = np.cross(axes, d).transpose(0, 2, 1)
    return J, np.array([table[i] for i in cols], dtype=np.int64).reshape(-1, 2)


def problem_jacobian(sk: Skeleton, root, angles, chains):
    """Stacked contact Jacobian for ``chains = [(start, effector), ...]`` via the chain FK.

    returns : (J (T, 3C, n) [file units / rad], columns (n, 2) of (bone, axis), Problem)
    Columns of linking bones (not on any chain) are included; the solver holds them.
    """
    pr = build_problem(sk, chains)
    pre = build_problem(sk, [("root", effector) for _, effector in chains])
    angles = np.asanyarray(angles, dtype=np.float64)
    q_pre = np.ascontiguousarray(angles[:, pre.variables[:, 0], pre.variables[:, 1]].T)
    base, _ = input_base(sk, pr, pre, np.asanyarray(root, dtype=np.float64), q_pre)
    q = angles[:, pr.variables[:, 0], pr.variables[:, 1]].T.copy()
    fk = chain_fk(pr, base, q)
    return contact_jacobian(pr, fk).transpose(2, 0, 1), pr.variables, pr
