"""Which contact is active on which frame, stored per (frame, contact) pair.

A clip of T frames with C contacts has far fewer active pairs than T x C cells: every
foot plant is its own contact and spans a few dozen frames, so C grows with T and a dense
(T, C) table grows with T^2 (250,000 frames of a walk: 4,374 contacts, 8 GiB as int64).
:class:`Activity` keeps only the pairs, N of them (the sum of the contacts' frame counts),
sorted by frame and then contact, with per-frame offsets: everything here is O(T + N).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ..errors import RetargetError


@dataclass(frozen=True, eq=False)
class Activity:
    """The active (frame, contact) pairs of a clip.

    n_frames : T; n_contacts : C
    frame, contact, row : (N,) int, each pair's frame, contact index and row (index into
        that contact's ``frames``, ``target`` and ``weights()``), sorted by (frame, contact)
    offsets : (T + 1,) int, the pairs of frame t are ``offsets[t]:offsets[t + 1]``
    """

    n_frames: int
    n_contacts: int
    frame: np.ndarray
    contact: np.ndarray
    row: np.ndarray
    offsets: np.ndarray

    @classmethod
    def of(cls, contacts: Sequence, T: int) -> "Activity":
        """The pairs of ``contacts`` (ContactTargets) on a clip of ``T`` frames; a frame past
        the clip is a RetargetError naming the contact."""
        for ct in contacts:
            if len(ct.frames) and ct.frames[-1] >= T:
                raise RetargetError(f"contact {ct.label}: frame {int(ct.frames[-1])} is beyond the clip's {T} frames")
        sizes = [len(ct.frames) for ct in contacts]
        frame = np.concatenate([np.asarray(ct.frames, np.int64) for ct in contacts] + [np.zeros(0, np.int64)])
        contact = np.repeat(np.arange(len(contacts), dtype=np.int64), sizes)
        row = np.concatenate([np.arange(k, dtype=np.int64) for k in sizes] + [np.zeros(0, np.int64)])
        order = np.argsort(frame, kind="stable")  # contacts stay in index order within a frame
        offsets = np.zeros(T + 1, np.int64)
        np.cumsum(np.bincount(frame, minlength=T), out=offsets[1:])
        return cls(T, len(contacts), frame[order], contact[order], row[order], offsets)

    @property
    def count(self) -> np.ndarray:
        """(T,) int, how many contacts are active on each frame."""
        return np.diff(self.offsets)

    @property
    def active(self) -> np.ndarray:
        """(T,) bool, some contact is active on the frame."""
        return self.offsets[1:] > self.offsets[:-1]

    def take(self, frames: np.ndarray) -> "Activity":
        """The pairs of ``frames`` (sorted, unique), renumbered 0 .. len(frames) - 1."""
        frames = np.asarray(frames, np.int64)
        lo, hi = self.offsets[frames], self.offsets[frames + 1]
        n = hi - lo
        pick = np.repeat(lo - np.cumsum(n) + n, n) + np.arange(int(n.sum()))
        offsets = np.zeros(len(frames) + 1, np.int64)
        np.cumsum(n, out=offsets[1:])
        return Activity(len(frames), self.n_contacts, np.repeat(np.arange(len(frames), dtype=np.int64), n),
                        self.contact[pick], self.row[pick], offsets)

    def table(self, frames: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(contact, row), each (F, K) int: the contacts active on each of ``frames`` in
        index order and their rows, padded with -1; K is the most contacts any of the
        frames has active."""
        frames = np.asarray(frames, np.int64)
        lo = self.offsets[frames]
        n = self.offsets[frames + 1] - lo
        K = int(n.max(initial=0))
        cid = np.full((len(frames), K), -1, np.int64)
        row = np.full((len(frames), K), -1, np.int64)
        k = np.arange(K)
        on = k[None, :] < n[:, None]
        pick = (lo[:, None] + k[None, :])[on]
        cid[on], row[on] = self.contact[pick], self.row[pick]
        return cid, row

    def same_contacts(self) -> np.ndarray:
        """(T-1,) bool: frames t and t+1 have exactly the same active contacts."""
        T = self.n_frames
        if T < 2:
            return np.zeros(0, bool)
        n = self.count
        same = n[:-1] == n[1:]
        # compare pair k of frame t with pair k of frame t+1 wherever the counts agree
        t = self.frame[self.frame < T - 1]
        i = np.flatnonzero(self.frame < T - 1)
        i, t = i[same[t]], t[same[t]]
        j = i - self.offsets[t] + self.offsets[t + 1]
        differ = np.bincount(t[self.contact[i] != self.contact[j]], minlength=T - 1) > 0
        return same & ~differ

    def member_any(self, member: np.ndarray) -> np.ndarray:
        """(T, K) bool: ``member[c]`` (C, K) bool OR-ed over the contacts active on each frame
        (e.g. the chain bones in use), False where none is active."""
        out = np.zeros((self.n_frames, member.shape[1]), bool)
        if not len(self.frame):
            return out
        # contacts with the same member row (one chain: every plant of a foot) scatter together
        rows, kind = np.unique(np.asarray(member, bool), axis=0, return_inverse=True)
        kind = kind.ravel()[self.contact]
        for k, m in enumerate(rows):  # O(N x distinct rows)
            out[self.frame[kind == k]] |= m
        return out


def activity(contacts: Sequence, T: int) -> Activity:
    """Which contact is active on which frame: the active (frame, contact) pairs, each with
    its row (index into the contact's arrays), stored sparsely (:class:`Activity`: O(T + N)
    for N pairs, not a (T, C) table: every foot plant is a contact of its own)."""
    return Activity.of(contacts, T)
