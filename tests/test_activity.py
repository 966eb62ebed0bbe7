"""The sparse per-(frame, contact) activity and the per-contact errors, against dense tables built here."""

from __future__ import annotations

import numpy as np
import pytest

from retarget.errors import RetargetError
from retarget.ik import ContactTargets, activity, contact_errors
from retarget.kinematics import motion_fk


def _contacts(rng, T, C):
    """C contacts on random windows (some overlapping, one empty) of a T-frame clip."""
    out = []
    for c in range(C):
        if c == 3:
            frames = np.zeros(0, np.int64)
        else:
            a = int(rng.integers(0, T - 1))
            frames = np.arange(a, min(T, a + int(rng.integers(1, 40))))
            if c % 4 == 1:
                frames = frames[::3]  # gaps inside a contact
        w = rng.uniform(0.0, 1.0, len(frames)) if c % 2 else None
        target = rng.normal(size=(len(frames), 3))
        if c % 5 == 0:  # a pin: goals that move little from frame to frame
            target = np.tile(target[:1], (len(frames), 1)) if len(frames) else target
        out.append(ContactTargets("ltoes" if c % 3 else "rhand", "lfemur" if c % 3 else "rclavicle", frames,
                                  target, w, f"c{c}"))
    return out


def _dense(contacts, T):
    """(T, C) int: each contact's row on each frame, -1 where inactive."""
    row = np.full((T, len(contacts)), -1)
    for c, ct in enumerate(contacts):
        row[ct.frames, c] = np.arange(len(ct.frames))
    return row


def test_pairs_offsets_and_tables_match_a_dense_table():
    rng = np.random.default_rng(4)
    T = 300
    cts = _contacts(rng, T, 40)
    act, row = activity(cts, T), _dense(cts, T)
    assert len(act.frame) == sum(len(c.frames) for c in cts)  # one pair per active (frame, contact)
    np.testing.assert_array_equal(act.active, (row >= 0).any(axis=1))
    np.testing.assert_array_equal(act.count, (row >= 0).sum(axis=1))
    frames = np.array([0, 5, 17, 150, 151, 299])
    cid, rows = act.table(frames)
    for i, f in enumerate(frames):
        on = np.flatnonzero(row[f] >= 0)  # in contact order
        np.testing.assert_array_equal(cid[i, :len(on)], on)
        np.testing.assert_array_equal(rows[i, :len(on)], row[f, on])
        assert (cid[i, len(on):] == -1).all() and (rows[i, len(on):] == -1).all()
    sub = act.take(frames)
    np.testing.assert_array_equal(sub.table(np.arange(len(frames)))[0], cid)
    np.testing.assert_array_equal(sub.table(np.arange(len(frames)))[1], rows)
    same = np.all((row[:-1] >= 0) == (row[1:] >= 0), axis=1)
    np.testing.assert_array_equal(act.same_contacts(), same)
    member = rng.random((len(cts), 5)) < 0.4
    want = ((row >= 0).astype(int) @ member.astype(int)) > 0
    np.testing.assert_array_equal(act.member_any(member), want)


def test_a_frame_past_the_clip_names_the_contact():
    ct = ContactTargets("lhand", "lclavicle", np.array([3, 10]), np.zeros((2, 3)), name="reach")
    with pytest.raises(RetargetError, match="contact reach: frame 10 is beyond the clip's 8 frames"):
        activity([ct], 8)


def test_activity_of_thousands_of_plants_stays_linear():
    # 50,000 frames and 2,000 contacts of 30 frames, each overlapping the next by 5 (like
    # a foot's plants): a dense (T, C) int table would be 800 MB
    T, C, K = 50_000, 2_000, 30
    starts = np.arange(C) * 25
    cts = [ContactTargets("ltoes", "lfemur", np.arange(a, a + K), np.zeros((K, 3))) for a in starts[:-1]]
    cts.append(ContactTargets("ltoes", "lfemur", np.arange(starts[-1], T), np.zeros((T - starts[-1], 3))))
    act = activity(cts, T)
    pairs = sum(len(c.frames) for c in cts)
    assert act.frame.nbytes + act.contact.nbytes + act.row.nbytes + act.offsets.nbytes == 8 * (3 * pairs + T + 1)
    overlap = (np.arange(T) % 25 < 5) & (np.arange(T) >= 25)
    np.testing.assert_array_equal(act.count, 1 + overlap)
    cid, _ = act.table(np.array([25, 30]))
    np.testing.assert_array_equal(cid, [[0, 1], [1, -1]])


def test_contact_errors_match_an_independent_fk(sk02, walk):
    rng = np.random.default_rng(7)
    T = walk.n_frames
    cts = _contacts(rng, T, 12)
    moved = walk.with_changes(angles=walk.angles + rng.normal(scale=0.02, size=walk.angles.shape))
    mpu = sk02.metres_per_unit
    p_in, p_out = motion_fk(sk02, walk).end * mpu, motion_fk(sk02, moved).end * mpu
    errs = contact_errors(sk02, walk, moved, cts, chunk=64)
    assert len(errs.per_contact) == len(cts)
    worst = np.zeros(T)
    for ct, e in zip(cts, errs.per_contact):
        b = sk02.bone(ct.effector)
        g = p_in[ct.frames, b] + ct.weights()[:, None] * (ct.target - p_in[ct.frames, b])
        np.testing.assert_allclose(e, np.linalg.norm(p_out[ct.frames, b] - g, axis=1), atol=1e-12)
        worst[ct.frames] = np.maximum(worst[ct.frames], e)
    np.testing.assert_array_equal(errs.per_frame, worst)
    # the chunk size only decides which frames share an FK call
    whole = contact_errors(sk02, walk, moved, cts)
    np.testing.assert_array_equal(whole.per_frame, errs.per_frame)


def test_weight_change_and_similar_neighbours_match_dense_tables(sk02, walk):
    from retarget.ik import continuity
    from retarget.ik.passes import SIMILAR_GOAL_M, weight_change, similar_neighbours

    rng = np.random.default_rng(11)
    T = walk.n_frames
    cts = _contacts(rng, T, 30)
    row = _dense(cts, T)
    w = np.zeros((T, len(cts)))
    for c, ct in enumerate(cts):
        w[ct.frames, c] = ct.weights()
    bad = np.unique(rng.integers(0, T - 1, 120))
    changed, w0, w1 = weight_change(cts, activity(cts, T), bad)
    for k, f in enumerate(bad):  # the largest change, the lowest contact on a tie, -1 for none
        d = np.abs(w[f + 1] - w[f])
        c = int(np.argmax(d))
        assert changed[k] == (c if w[f + 1, c] != w[f, c] else -1)
        if changed[k] >= 0:
            assert (w0[k], w1[k]) == (w[f, c], w[f + 1, c])
    p_in = continuity.bone_ends_m(sk02, walk)
    near = np.all((row[:-1] >= 0) == (row[1:] >= 0), axis=1) & (row[1:] >= 0).any(axis=1)
    for c, ct in enumerate(cts):
        eff = p_in[:, sk02.bone(ct.effector)]
        for f in np.flatnonzero((row[:-1, c] >= 0) & (row[1:, c] >= 0)):
            g0 = eff[f] + w[f, c] * (ct.target[row[f, c]] - eff[f])
            g1 = eff[f + 1] + w[f + 1, c] * (ct.target[row[f + 1, c]] - eff[f + 1])
            near[f] &= np.linalg.norm(g1 - g0) <= SIMILAR_GOAL_M
    assert near.sum() >= 10 and (~near).sum() >= 10  # both kinds of transition are tested
    np.testing.assert_array_equal(similar_neighbours(sk02, cts, activity(cts, T), p_in), near)
