"""The working pool of the batched solve: the per-frame state of the frames iterated together.

Frames join the pool with :func:`admit` (their start pose, goals, limits policy's range
and the input pose of the bones the chain FK starts from) and leave it when they are
done (:meth:`Pool.take`). The state lives in a few stacked arrays, frames on the LAST
axis, so that leaving and joining cost one index or concatenation per array; every
row of them has a name (``pool.q``, ``pool.fade``, ``pool.iterations``, ...): a view,
so writing into it writes the pool.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from ..kinematics import motion_fk
from ..skeleton import Motion, Skeleton
from .chains import Problem
from .config import SolverConfig, blended_goal
from .jacobian import Base, base_from_pose, base_slots, input_base, shifts_bones
from .limits import ON_BOUND_RAD, allowed_range, column_limits


def goals(contacts: Sequence, rows: np.ndarray, p_input_m: np.ndarray) -> np.ndarray:
    """Blended goals ``p_in + w (target - p_in)`` [m] (:func:`config.blended_goal`) of F frames.

    contacts : C objects with ``target`` (K_c, 3) [m] and ``weights()`` (K_c,), e.g. ContactTargets
    rows : (F, C) int indices into each contact's arrays (all active)
    p_input_m : (F, C, 3) [m] the input effector positions
    returns : (F, C, 3) [m]
    """
    tgt = np.stack([ct.target[rows[:, c]] for c, ct in enumerate(contacts)], axis=1)
    w = np.stack([ct.weights()[rows[:, c]] for c, ct in enumerate(contacts)], axis=1)
    return blended_goal(p_input_m, w, tgt)


class _Row:
    """A named row of one of the pool's stacked arrays: ``pool.<name>`` is the view
    ``pool.<stack>[index]``, and assigning to it writes that row (broadcast)."""

    def __init__(self, stack: str, index: int):
        self.stack, self.index = stack, index

    def __get__(self, pool, owner=None):
        return self if pool is None else getattr(pool, self.stack)[self.index]

    def __set__(self, pool, value):
        getattr(pool, self.stack)[self.index] = value


class Pool:
    """Per-frame state of the frames being iterated; frames on the last axis of every array.

    dofs : (6, n, F) float [rad], the rows
        ``q`` the iterate, ``lo``, ``hi`` the limits policy's range (a held dof: its
        input value twice), ``best_q`` the best iterate, ``lo_on`` = lo + ON_BOUND_RAD,
        ``hi_on`` = hi - ON_BOUND_RAD (at or beyond them a dof sits on its bound)
    scores : (5, F) float, the rows
        ``best`` the best score (error + penetration [m]), ``best_err`` the error of the
        best iterate [m], ``ref`` the stall reference score (the largest float until the
        first evaluation), ``fade`` the fraction of each obstacle's threshold the "bone"
        secondary task aims for (1 at the start), ``pen_ref`` the penetration reference
        [m] (inf until the first evaluation)
    counts : (6, F) int, the rows
        ``frame`` the index into the frames being solved, ``iterations`` done,
        ``best_it`` the iteration of the best iterate, ``ref_it`` of the stall reference,
        ``pen_it`` of the penetration reference, ``first_ok`` the first iteration within
        epsilon (-1: none yet)
    points : (C + S, 3, F) float [file units], each contact's goal (``goal``), then each
        base slot's start
    base_H : (S, 3, 3, F) float, the base slots' ``(W_parent C_b)^T``
    """

    STACKS = ("dofs", "scores", "counts", "points", "base_H")

    q, lo, hi, best_q, lo_on, hi_on = (_Row("dofs", k) for k in range(6))
    best, best_err, ref, fade, pen_ref = (_Row("scores", k) for k in range(5))
    frame, iterations, best_it, ref_it, pen_it, first_ok = (_Row("counts", k) for k in range(6))

    def __init__(self, dofs, scores, counts, points, base_H):
        self.dofs, self.scores, self.counts, self.points, self.base_H = dofs, scores, counts, points, base_H

    @property
    def size(self) -> int:
        return self.counts.shape[-1]

    @property
    def goal(self) -> np.ndarray:
        """(C, 3, F) [file units] each contact's blended goal."""
        return self.points[:len(self.points) - len(self.base_H)]

    @property
    def base(self) -> Base:
        """The input pose the chain FK starts from (:class:`jacobian.Base`)."""
        return Base(self.base_H, self.points[len(self.points) - len(self.base_H):])

    def take(self, keep: np.ndarray) -> "Pool":
        """The pool of the frames ``keep`` ((K,) int positions)."""
        return Pool(*(getattr(self, k)[..., keep] for k in self.STACKS))

    def join(self, other: "Pool") -> "Pool":
        """This pool's frames, then ``other``'s."""
        return Pool(*(np.concatenate([getattr(self, k), getattr(other, k)], axis=-1) for k in self.STACKS))


def admit(sk: Skeleton, pr: Problem, pre: Problem, motion: Motion, frames, gid, contacts, rows, cfg: SolverConfig,
          q0=None) -> Pool:
    """Start state of ``frames``, from one chain FK along the root paths ``pre``.

    pre : the Problem of ``root -> effector`` for every contact (its FK set holds every
        ancestor of the chains); gid : (F,) int, the frames' indices into the solved set
    contacts, rows : the goals, as :func:`goals` reads them
    q0 : (n, F) [rad] where to start the chain dofs (None: the input pose); goals and
        the limits policy's ranges always come from the input pose
    """
    F = len(frames)
    mpu = sk.metres_per_unit
    v = pre.variables
    q_pre = np.ascontiguousarray(motion.angles[frames[:, None], v[:, 0], v[:, 1]].T)  # (n', F)
    C, S, n = pr.n_contacts, len(base_slots(pr)), pr.n
    pool = Pool(np.empty((6, n, F)), np.empty((5, F)), np.zeros((6, F), dtype=np.int64), np.empty((C + S, 3, F)),
                np.empty((S, 3, 3, F)))
    _, fk = input_base(sk, pr, pre, motion.root[frames], q_pre, H=pool.base_H, start=pool.points[C:])
    if shifts_bones(sk, pre, motion):  # a bone above the chains is shifted or stretched: the full FK says where
        pose = motion_fk(sk, motion, frames=frames)
        base_from_pose(sk, pr, pose.rotation, pose.end, pool.base_H, pool.points[C:])
        p_in = pose.end[:, pr.bones[pr.effector_slot]] * mpu  # (F, C, 3) [m]
    else:
        slot = {int(b): i for i, b in enumerate(pre.bones)}
        p_in = fk.end[[slot[int(b)] for b in pr.bones[pr.effector_slot]]].transpose(2, 0, 1) * mpu
    col = {(int(b), int(a)): i for i, (b, a) in enumerate(v)}
    var = pr.variables
    q, lo, hi = pool.q, pool.lo, pool.hi
    q[...] = q_pre[[col[(int(b), int(a))] for b, a in var]]
    lo[...], hi[...] = allowed_range(column_limits(sk, var)[:, None, :], q, cfg.joint_limits)
    pool.goal[...] = (goals(contacts, rows, p_in) / mpu).transpose(1, 2, 0)  # [file units]
    if cfg.joint_limits == "clamp":
        np.clip(q, lo, hi, out=q)
    hold = ~pr.free
    if q0 is not None:
        q[...] = np.where(hold[:, None], q, np.clip(q0, lo, hi))
    lo[hold] = q[hold]
    hi[hold] = q[hold]
    pool.best_q = q
    np.add(lo, ON_BOUND_RAD, out=pool.lo_on)
    np.subtract(hi, ON_BOUND_RAD, out=pool.hi_on)
    pool.best = pool.best_err = np.inf
    pool.ref = np.finfo(np.float64).max
    pool.fade = 1.0
    pool.pen_ref = np.inf
    pool.first_ok = -1
    pool.frame = gid
    return pool
