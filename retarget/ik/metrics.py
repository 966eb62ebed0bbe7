"""Figures of a solved motion: contact errors, clearance of the active chains, jitter.

These measure a motion after the fact (the solution, the check's candidate, the
written file), each from one FK of the motion in chunks of frames; the solver's loop
measures its own iterates on the chain FK instead.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

import numpy as np

from ..kinematics import motion_fk
from ..skeleton import Motion, Skeleton
from . import tasks
from .activity import Activity, activity
from .config import ContactTargets, blended_goal


class ContactErrors(NamedTuple):
    """Distances [m] of each active effector from its blended goal (:func:`contact_errors`).

    per_frame : (T,) [m] per frame the largest over the frame's active contacts (0 where free)
    per_contact : [(K_c,) [m] per contact], on each of the contact's ``frames`` (aligned
        with them): stored per contact (O(T + N) for N active pairs), not as a (T, C)
        table, since every foot plant is a contact of its own
    """

    per_frame: np.ndarray
    per_contact: list


def contact_errors(sk: Skeleton, original: Motion, final: Motion, contacts: Sequence[ContactTargets],
                   chunk: int = 4096, act: Activity | None = None) -> ContactErrors:
    """The distance of every active effector in ``final`` from its blended goal, per frame and per contact.

    The goal ``p_in + w (target - p_in)`` is blended from the effector's position in
    ``original`` (the solver's goal, :func:`pool.goals`; on full-weight frames the target,
    to rounding). One FK of each motion per ``chunk`` frames that have active pairs, of every
    bone, reading the effectors only.
    act : the contacts' :class:`Activity` on the motions' frames (None: built here; e.g.
        ``Activity.take(frames)`` with ``original.take(frames)``: the errors of some frames)
    """
    act, err = _pair_errors(sk, original, final, contacts, chunk, act)
    per_frame = np.zeros(final.n_frames)
    np.maximum.at(per_frame, act.frame, err)
    order = np.argsort(act.contact, kind="stable")  # per contact, in frame (= row) order
    counts = np.bincount(act.contact, minlength=len(contacts))  # (every row's, for a whole clip)
    per_contact = np.split(err[order], np.cumsum(counts)[:-1]) if contacts else []
    return ContactErrors(per_frame, per_contact)


def _pair_errors(sk: Skeleton, original: Motion, final: Motion, contacts, chunk: int,
                 act: Activity | None = None) -> tuple[Activity, np.ndarray]:
    """(Activity, (N,) [m]): every active pair's distance of its effector in ``final`` from
    its blended goal (blended from the effector in ``original``, see :func:`pool.goals`); one
    FK of each motion per ``chunk`` frames that have pairs."""
    T = final.n_frames
    act = activity(contacts, T) if act is None else act
    err = np.zeros(len(act.frame))
    if not contacts:
        return act, err
    mpu = sk.metres_per_unit
    eff, slot = np.unique([sk.bone(c.effector) for c in contacts], return_inverse=True)
    slot = slot.ravel()
    start = np.concatenate([[0], np.cumsum([len(c.frames) for c in contacts])])
    target = np.concatenate([c.target for c in contacts])
    weight = np.concatenate([c.weights() for c in contacts])
    for a in range(0, T, chunk):
        b = min(T, a + chunk)
        lo, hi = act.offsets[a], act.offsets[b]
        if lo == hi:
            continue
        sl = slice(a, b)
        a_in = motion_fk(sk, original, frames=sl).end[:, eff] * mpu
        a_out = motion_fk(sk, final, frames=sl).end[:, eff] * mpu
        f, k = act.frame[lo:hi] - a, slot[act.contact[lo:hi]]
        e = start[act.contact[lo:hi]] + act.row[lo:hi]
        p = a_in[f, k]
        g = blended_goal(p, weight[e], target[e])
        err[lo:hi] = np.linalg.norm(a_out[f, k] - g, axis=1)
    return act, err


def active_clearance(sk, motion, contacts, obstacles, act=None) -> np.ndarray:
    """(T,) [m] min clearance over the chain bones of the contacts active on each frame.

    Frames with no active contact use every contact's chain bones.
    act : the contacts' :class:`Activity` on ``motion``'s frames (None: built here)
    """
    T = motion.n_frames
    if act is None:
        act = activity(contacts, T)
    chains = [set(sk.chain(c.start, c.effector)) for c in contacts]
    bones = np.array(sorted(set().union(*chains)), dtype=np.int64)
    per_bone = tasks.bone_clearances(sk, motion, bones, obstacles)  # (T, K)
    member = np.array([[b in ch for b in bones.tolist()] for ch in chains], dtype=bool).reshape(len(chains), -1)
    use = act.member_any(member)  # (T, K)
    use[~act.active] = True
    return np.where(use, per_bone, np.inf).min(axis=1) if len(bones) else np.full(T, np.inf)


def jitter(original: Motion, final: Motion, active: np.ndarray, contacts, sk: Skeleton) -> dict:
    """Frame-to-frame joint acceleration of the chain dofs, input vs output [deg/frame^2].

    Taken at frames t with t-1, t, t+1 in the clip where t is active (RMS and max).
    """
    T = final.n_frames
    if T < 3 or not contacts or not active[1:-1].any():
        return {}
    bones = sorted({b for c in contacts for b in sk.chain(c.start, c.effector)})
    mask = sk.dof_mask[bones]
    t = np.flatnonzero(active[1:-1]) + 1

    whole = len(t) == T - 2  # every inner frame active: slices instead of gathers
    near = None if whole else np.concatenate([t - 1, t, t + 1])

    def acc(m):
        if whole:
            a = m.angles[:, bones][:, mask]  # (T, K)
            d2 = a[2:] - 2 * a[1:-1] + a[:-2]
        else:
            a = m.angles[near][:, bones][:, mask].reshape(3, len(t), -1)  # frames t-1, t, t+1
            d2 = a[2] - 2 * a[1] + a[0]
        return np.degrees(np.abs(d2))

    ai, ao = acc(original), acc(final)
    return {
        "input_rms_acc_deg": float(np.sqrt(np.mean(ai**2))), "output_rms_acc_deg": float(np.sqrt(np.mean(ao**2))),
        "input_max_acc_deg": float(ai.max()), "output_max_acc_deg": float(ao.max()),
    }
