"""The solver's working pool: the start state of joining frames, named rows, leaving and joining."""

import numpy as np

from retarget.ik import ContactTargets, SolverConfig, build_problem
from retarget.ik.jacobian import chain_fk
from retarget.ik.pool import Pool, admit
from retarget.kinematics import forward_kinematics

CHAINS = [("lclavicle", "lhand"), ("rclavicle", "rhand")]


def _admitted(sk, motion, frames, cfg, weights):
    pr = build_problem(sk, CHAINS)
    pre = build_problem(sk, [("root", e) for _, e in CHAINS])
    ends = forward_kinematics(sk, motion.root, motion.angles).end * sk.metres_per_unit
    targets = [ends[frames, sk.bone(e)] + [0.05, 0.1, -0.02] for _, e in CHAINS]
    contacts = [ContactTargets(e, s, frames, t, w) for (s, e), t, w in zip(CHAINS, targets, weights)]
    rows = np.broadcast_to(np.arange(len(frames))[:, None], (len(frames), len(CHAINS)))
    pool = admit(sk, pr, pre, motion, frames, np.arange(len(frames)) + 100, contacts, rows, cfg)
    return pr, pool, ends, targets


def test_admitted_frames_start_from_their_input_pose(sk02, walk):
    frames = np.array([3, 40, 41, 200])
    w = [np.array([0.0, 0.5, 1.0, 0.25]), np.ones(4)]
    pr, pool, ends, targets = _admitted(sk02, walk, frames, SolverConfig(), w)
    v = pr.variables
    np.testing.assert_array_equal(pool.q, walk.angles[frames][:, v[:, 0], v[:, 1]].T)
    assert (pool.lo <= pool.q).all() and (pool.q <= pool.hi).all()
    held = ~pr.free  # dofs of linking bones: their input value, twice
    np.testing.assert_array_equal(pool.lo[held], pool.q[held])
    np.testing.assert_array_equal(pool.hi[held], pool.q[held])
    # the base reproduces the full FK of the input pose at every chain bone
    fk = chain_fk(pr, pool.base, pool.q)
    np.testing.assert_allclose(fk.end.transpose(2, 0, 1) * sk02.metres_per_unit, ends[frames][:, pr.bones], atol=1e-9)
    # goals blended from the input effector positions by each contact's weight [file units]
    for c, (_, e) in enumerate(CHAINS):
        p = ends[frames, sk02.bone(e)]
        want = p + w[c][:, None] * (targets[c] - p)
        np.testing.assert_allclose(pool.goal[c].T * sk02.metres_per_unit, want, atol=1e-12)
    np.testing.assert_array_equal(pool.frame, np.arange(4) + 100)
    assert (pool.iterations == 0).all() and (pool.first_ok == -1).all() and (pool.fade == 1.0).all()
    assert np.isinf(pool.best).all() and np.isinf(pool.pen_ref).all()


def test_named_rows_are_views_and_survive_take_and_join(sk02, walk):
    frames = np.arange(10, 16)
    pr, pool, _, _ = _admitted(sk02, walk, frames, SolverConfig(joint_limits="clamp"), [None, None])
    pool.iterations[...] += 3  # writing a row writes the pool
    pool.fade = 0.5
    assert (pool.counts[1] == 3).all() and (pool.scores[3] == 0.5).all()
    q_before = pool.q.copy()
    part = pool.take(np.array([4, 1]))
    assert part.size == 2
    np.testing.assert_array_equal(part.q, q_before[:, [4, 1]])
    np.testing.assert_array_equal(part.frame, [104, 101])
    both = part.join(pool.take(np.array([0])))
    assert isinstance(both, Pool) and both.size == 3
    np.testing.assert_array_equal(both.frame, [104, 101, 100])
    np.testing.assert_array_equal(both.goal, pool.goal[..., [4, 1, 0]])
    np.testing.assert_array_equal(both.base.H, pool.base_H[..., [4, 1, 0]])
    assert (both.iterations == 3).all()
