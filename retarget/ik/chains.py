"""Which bones and dofs an IK problem involves, built once per set of contacts.

A contact frees the rotational dofs of the bones on the path ``start .. effector``
(both included; ``start = "root"`` adds the root rotations, never its translation).
Several contacts solved together share one set of variables: a bone on two chains is
one set of columns. The forward-kinematics set adds, for every chain bone, the bones
between it and the nearest chain ancestor (their dofs stay at the input value), so the
chain poses can be recomputed from a fixed *base* (the input pose of the parents
outside the set) without running the whole skeleton.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from ..kinematics import dof_table, fk_plan
from ..skeleton import Skeleton


class Problem(NamedTuple):
    """The structure of one IK problem (no per-frame data).

    bones : (B,) int, skeleton bones recomputed by the chain FK, parents before children
    parent_slot : (B,) int, slot (index into ``bones``) of each bone's parent, -1 when
        the parent lies outside the set (its world frame comes from the input pose)
    D : (B, 3, 3) float, ``C_parent^T C_b`` (``C_root`` taken as I; the root itself: ``C_root``)
    u : (B, 3) float [file units], ``length_b C_b^T direction_b``
    steps : per slot, ``((axis, column), ...)`` in right-multiplication order (last
        listed dof first), as in :mod:`retarget.kinematics`
    variables : (n, 2) int, ``(bone, axis)`` of each column, in ``dof_table`` order
    var_slot : (n,) int, slot of each column's bone
    free : (n,) bool, column belongs to a chain (False: dof of a linking bone, held)
    effector_slot : (C,) int, slot of each contact's effector
    chain_slots : per contact, the slots of its chain bones, start first
    affects : (n, B) bool, column's bone is the slot's bone or one of its ancestors
    """

    bones: np.ndarray
    parent_slot: np.ndarray
    D: np.ndarray
    u: np.ndarray
    steps: tuple
    variables: np.ndarray
    var_slot: np.ndarray
    free: np.ndarray
    effector_slot: np.ndarray
    chain_slots: tuple
    affects: np.ndarray

    @property
    def n(self) -> int:
        return len(self.variables)

    @property
    def n_contacts(self) -> int:
        return len(self.effector_slot)

    @property
    def chain_bone_slots(self) -> np.ndarray:
        """(K,) int, sorted slots of every bone on some chain."""
        return np.unique(np.concatenate([np.asarray(c) for c in self.chain_slots]))


def build_problem(sk: Skeleton, chains) -> Problem:
    """The problem for contacts given as ``[(start, effector), ...]`` solved together."""
    paths = [sk.chain(s, e) for s, e in chains]  # a start that is not an ancestor: SkeletonError
    on_chain = sorted({b for p in paths for b in p})
    fk = set(on_chain)
    for b in on_chain:
        walked, p = [], int(sk.parents[b])
        while p >= 0 and p not in set(on_chain):
            walked.append(p)
            p = int(sk.parents[p])
        if p >= 0:
            fk.update(walked)
    bones = np.array(sorted(fk, key=lambda j: (int(sk.depth[j]), j)), dtype=np.int64)
    slot = {int(b): i for i, b in enumerate(bones)}
    parent_slot = np.array([slot.get(int(sk.parents[b]), -1) for b in bones], dtype=np.int64)
    plan = fk_plan(sk)  # the skeleton FK's constant terms, restricted to these bones
    D, u = plan.D[bones], plan.u[bones]
    full = dof_table(sk)
    table = [(j, a) for j, a in full if j in slot]
    col = {c: i for i, c in enumerate(c for c, (j, _) in enumerate(full) if j in slot)}  # full -> problem column
    steps = [tuple((k, col[c]) for k, c in plan.steps[b]) for b in bones]
    variables = np.array(table, dtype=np.int64).reshape(-1, 2)
    var_slot = np.array([slot[j] for j, _ in table], dtype=np.int64)
    chain_set = set(on_chain)
    free = np.array([j in chain_set for j, _ in table], dtype=bool)
    # affects[v, s]: the column's bone is on the path root..bone(s).
    B = len(bones)
    anc = np.zeros((B, B), bool)  # anc[a, s]: slot a is slot s or an ancestor of it
    for s in range(B):
        a = s
        while a >= 0:
            anc[a, s] = True
            a = int(parent_slot[a])
    affects = anc[var_slot] if len(table) else np.zeros((0, B), bool)
    return Problem(
        bones=bones, parent_slot=parent_slot, D=D, u=u, steps=tuple(steps), variables=variables,
        var_slot=var_slot, free=free,
        effector_slot=np.array([slot[p[-1]] for p in paths], dtype=np.int64),
        chain_slots=tuple(tuple(slot[b] for b in p) for p in paths), affects=affects,
    )
