"""Continuity of a solved motion: how far it steps beyond what its goals ask (design section 4).

For two consecutive frames f, f+1 and every bone end j, the *added step* is

    |dp_out_j(f) - dp_in_j(f)|,        dp(f) = p(f+1) - p(f)      [m]

(what the output moves between the frames beyond what the input moves). The goals
themselves ask for some of that: contact c moves its effector by the change of its
offset ``o_c(f) = w_c(f) (target_c(f) - p_in_c(f))`` (0 where inactive), the target
eased in and out over the window's blend. The *excess* of a transition is the largest
added step over bone ends minus the largest goal change ``max_c |o_c(f+1) - o_c(f)|``;
continuous motion keeps it within :data:`TOLERANCE_M`. A snap to the input pose, or a
frame that took another IK branch than its neighbours, shows as an excess of
centimetres to decimetres.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from ..kinematics import motion_fk
from ..skeleton import Motion, Skeleton

#: [m] how far a transition may step beyond its goals' own change (design section 4: 1 cm)
TOLERANCE_M = 0.01


def run_labels(linked: np.ndarray) -> np.ndarray:
    """(T,) int run label of every frame; frames f and f+1 share a label where ``linked[f]`` ((T-1,) bool)."""
    return np.concatenate([[0], np.cumsum(~np.asarray(linked, bool))])


def goal_change(sk: Skeleton, p_in_m: np.ndarray, contacts: Sequence) -> np.ndarray:
    """(T-1,) [m] largest change of any contact's goal offset between consecutive frames.

    p_in_m : (T, J, 3) [m] bone ends of the input motion
    """
    T = len(p_in_m)
    change = np.zeros(max(T - 1, 0))
    for c in contacts:
        f = np.asarray(c.frames)
        if not len(f):
            continue
        # the offset is 0 off the contact's frames: only the transitions from the frame
        # before its first to the frame after its last can change (O(K), not O(T), per contact)
        a, b = max(int(f[0]) - 1, 0), min(int(f[-1]) + 1, T - 1)
        off = np.zeros((b - a + 1, 3))
        off[f - a] = c.weights()[:, None] * (np.asarray(c.target) - p_in_m[f, sk.bone(c.effector)])
        np.maximum(change[a:b], np.linalg.norm(np.diff(off, axis=0), axis=1), out=change[a:b])
    return change


#: frames per FK call (FK's rotations are (T, J, 3, 3): chunks keep memory bounded)
CHUNK_FRAMES = 8192


def bone_ends_m(sk: Skeleton, motion: Motion) -> np.ndarray:
    """(T, J, 3) [m] bone ends of ``motion``."""
    T = motion.n_frames
    out = np.empty((T, sk.n_bones, 3))
    for a in range(0, T, CHUNK_FRAMES):
        sl = slice(a, min(T, a + CHUNK_FRAMES))
        out[sl] = motion_fk(sk, motion, frames=sl).end
    out *= sk.metres_per_unit
    return out


def excess_steps(sk: Skeleton, original: Motion, final: Motion, contacts: Sequence,
                 p_in_m: np.ndarray | None = None, p_out_m: np.ndarray | None = None) -> np.ndarray:
    """(T-1,) [m] per transition f -> f+1: largest added step over bone ends minus the
    goals' own change (negative where the motion steps less than its goals allow).

    p_in_m, p_out_m : the input's and ``final``'s :func:`bone_ends_m` when the caller has them
    """
    if original.n_frames < 2:
        return np.zeros(0)
    p_in = bone_ends_m(sk, original) if p_in_m is None else p_in_m
    p_out = bone_ends_m(sk, final) if p_out_m is None else p_out_m
    added = np.linalg.norm(np.diff(p_out, axis=0) - np.diff(p_in, axis=0), axis=2).max(axis=1)
    return added - goal_change(sk, p_in, contacts)


class Steps:
    """The excess (:func:`excess_steps`) of a motion that changes frame by frame.

    The input's bone ends are kept; the motion's are not (a long clip's (T, J, 3) array is
    large): they are posed again, by FK of only the frames a question needs (those the
    motion moved from the input; the input's own bone ends elsewhere). So the passes that
    solve a few frames again compare candidates without an FK of the whole clip.

    sk, original : the skeleton and the input motion; contacts : as :func:`goal_change`
    angles : (T, J, 3) [rad] the motion's dofs, read when needed (the solver's working
        array, changed in place as frames are kept; None: the input's)
    p_in : the input's :func:`bone_ends_m` when the caller has it

    Attributes: ``p_in`` (T, J, 3) [m] bone ends of the input; ``allow`` (T-1,) [m] the
    goals' own change; ``excess`` (T-1,) [m].
    """

    def __init__(self, sk: Skeleton, original: Motion, contacts: Sequence, angles: np.ndarray | None = None,
                 p_in: np.ndarray | None = None):
        self.sk, self.original = sk, original
        self.p_in = bone_ends_m(sk, original) if p_in is None else p_in
        self.allow = goal_change(sk, self.p_in, contacts)
        self.angles = original.angles if angles is None else angles
        T = original.n_frames
        self.excess = np.empty(max(T - 1, 0))
        for a in range(0, T - 1, CHUNK_FRAMES):  # in chunks: no whole-clip temporaries
            b = min(T - 1, a + CHUNK_FRAMES)
            p = self._ends_now(np.arange(a, b + 1))
            self.excess[a:b] = self._excess_at(np.arange(a, b), p[:-1], p[1:])

    def ends(self, angles: np.ndarray, frames: np.ndarray) -> np.ndarray:
        """(F, J, 3) [m] bone ends of ``frames`` posed with ``angles`` ((T, J, 3) [rad])."""
        frames = np.asarray(frames)
        return self.ends_of(frames, np.asarray(angles)[frames])

    def ends_of(self, frames: np.ndarray, angles_f: np.ndarray) -> np.ndarray:
        """(F, J, 3) [m] bone ends of ``frames`` posed with ``angles_f`` ((F, J, 3) [rad])."""
        frames = np.asarray(frames)
        o, sk = self.original, self.sk
        out = np.empty((len(frames), sk.n_bones, 3))
        for a in range(0, len(frames), CHUNK_FRAMES):
            idx = frames[a:a + CHUNK_FRAMES]
            out[a:a + len(idx)] = motion_fk(sk, o, frames=idx, angles=angles_f[a:a + len(idx)]).end
        out *= sk.metres_per_unit
        return out

    def _ends_now(self, frames: np.ndarray) -> np.ndarray:
        """(F, J, 3) [m] bone ends of ``frames`` in the motion now (the input's where it did not move)."""
        out = self.p_in[frames]
        moved = (self.angles[frames] != self.original.angles[frames]).any(axis=(1, 2))
        if moved.any():
            f = frames[moved]
            out[moved] = self.ends_of(f, self.angles[f])
        return out

    def _excess_at(self, tr: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """Excess of transitions ``tr`` whose frames' bone ends are ``a`` (from) and ``b`` (to)."""
        if not len(tr):
            return np.zeros(0)
        d_in = self.p_in[tr + 1] - self.p_in[tr]
        return np.linalg.norm((b - a) - d_in, axis=2).max(axis=1) - self.allow[tr]

    def _touching(self, frames: np.ndarray) -> np.ndarray:
        T = len(self.p_in)
        tr = np.concatenate([np.asarray(frames) - 1, np.asarray(frames)])
        return np.unique(tr[(tr >= 0) & (tr < T - 1)])

    def excess_with(self, frames: np.ndarray, ends: np.ndarray) -> np.ndarray:
        """(T-1,) [m] the excess if ``frames`` ((F,) sorted unique) had bone ends ``ends``
        ((F, J, 3) [m]) and every other frame its pose now."""
        out = np.array(self.excess)
        frames = np.asarray(frames)
        tr = self._touching(frames)
        if len(tr):
            need = np.union1d(tr, tr + 1)
            p = np.empty((len(need), self.sk.n_bones, 3))
            given = np.isin(need, frames)
            p[given] = ends[np.searchsorted(frames, need[given])]
            if (~given).any():
                p[~given] = self._ends_now(need[~given])
            out[tr] = self._excess_at(tr, p[np.searchsorted(need, tr)], p[np.searchsorted(need, tr + 1)])
        return out

    def update(self, frames: np.ndarray, ends: np.ndarray) -> None:
        """The motion's ``frames`` ((F,) sorted unique) now have bone ends ``ends`` [m]
        (and its angles array holds their new pose)."""
        if len(frames):
            self.excess = self.excess_with(frames, ends)

    def beyond(self) -> float:
        """[m] the excess over TOLERANCE_M, summed over the clip's transitions."""
        return beyond(self.excess)

    def max_added(self) -> float:
        """[m] the largest step beyond the goals (0 when none exceeds them)."""
        return float(max(self.excess.max(), 0.0)) if len(self.excess) else 0.0


def max_added_step(sk: Skeleton, original: Motion, final: Motion, contacts: Sequence,
                   p_in_m: np.ndarray | None = None, p_out_m: np.ndarray | None = None) -> float:
    """[m] the largest step of ``final`` beyond what its goals ask (0 when none exceeds
    them); ``p_in_m``, ``p_out_m`` as :func:`excess_steps`."""
    return worst_step(excess_steps(sk, original, final, contacts, p_in_m, p_out_m))[0]


def worst_step(excess: np.ndarray) -> tuple[float, int]:
    """The largest of the steps ``excess`` ((T-1,) [m], :func:`excess_steps`) beyond the
    goals [m] (0 when none exceeds them) and the frame f of its transition f -> f + 1 (-1
    when none exceeds them)."""
    if not len(excess) or excess.max() <= 0.0:
        return 0.0, -1
    f = int(np.argmax(excess))
    return float(excess[f]), f


def beyond(excess: np.ndarray) -> float:
    """[m] how far, summed, transitions step beyond their goals by more than TOLERANCE_M.

    excess : (n,) [m] added steps (:func:`excess_steps`, or a run of them)
    """
    return float(np.maximum(excess - TOLERANCE_M, 0.0).sum())
