"""Jacobians of the IK against central finite differences of the full FK."""

import numpy as np
import pytest

from retarget.acclaim import read_amc
from retarget.ik import build_problem, effector_jacobian, problem_jacobian
from retarget.kinematics import forward_kinematics
from conftest import cmu_path

H = 1e-6


def fd_jacobian(sk, root, angles, variables, bones):
    """(T, 3*len(bones), n) central differences of bone ends [file units / rad]."""
    T, n = len(angles), len(variables)
    out = np.empty((T, 3 * len(bones), n))
    for k, (b, a) in enumerate(variables):
        plus, minus = angles.copy(), angles.copy()
        plus[:, b, a] += H
        minus[:, b, a] -= H
        ep = forward_kinematics(sk, root, plus).end[:, bones].reshape(T, -1)
        em = forward_kinematics(sk, root, minus).end[:, bones].reshape(T, -1)
        out[:, :, k] = (ep - em) / (2 * H)
    return out


@pytest.fixture(scope="module")
def reach(sk02):
    return read_amc(cmu_path("02_06.amc"), sk02)


# Chains covering every dof order on CMU skeletons (rx ry rz, rx, ry, rx rz, ry rz) and the root.
CHAINS = [("lclavicle", "lhand"), ("root", "rhand"), ("lfemur", "ltoes"), ("lowerback", "head"), ("rhumerus", "rthumb")]


@pytest.mark.parametrize("start,effector", CHAINS)
def test_chain_jacobian_matches_finite_differences_on_cmu(sk02, reach, start, effector):
    frames = np.arange(0, reach.n_frames, 150)
    root, angles = reach.root[frames], np.array(reach.angles[frames])
    J, variables, _ = problem_jacobian(sk02, root, angles, [(start, effector)])
    fd = fd_jacobian(sk02, root, angles, variables, [sk02.bone(effector)])
    assert np.abs(J - fd).max() < 1e-6
    J2, v2 = effector_jacobian(sk02, root, angles, start, effector)
    assert np.array_equal(v2, variables)
    assert np.abs(J2 - fd).max() < 1e-6


def test_dof_orders_are_covered(sk02):
    orders = set()
    for s, e in CHAINS:
        for b in sk02.chain(s, e):
            orders.add(tuple(d for d in sk02.dofs[b] if d.lower() in ("rx", "ry", "rz")))
    assert {("rx", "ry", "rz"), ("rx",), ("ry",), ("rx", "rz"), ("ry", "rz")} <= orders


def test_tiny_zxy_jacobian_matches_finite_differences(tiny, rng):
    T = 6
    angles = np.zeros((T, tiny.n_bones, 3))
    angles[:, tiny.dof_mask] = rng.uniform(-1.0, 1.0, size=(T, int(tiny.dof_mask.sum())))
    root = rng.normal(size=(T, 3))
    J, variables, _ = problem_jacobian(tiny, root, angles, [("root", "hand")])
    assert len(variables) == 3 + 3 + 2 + 1  # root rz rx ry, upper rz rx ry, lower ry rx, hand rz
    fd = fd_jacobian(tiny, root, angles, variables, [tiny.bone("hand")])
    assert np.abs(J - fd).max() < 1e-6


def test_stacked_contacts_share_variables_and_use_true_derivatives(sk02, walk):
    frames = np.arange(0, 343, 60)
    root, angles = walk.root[frames], np.array(walk.angles[frames])
    chains = [("lowerback", "lhand"), ("thorax", "rhand")]
    J, variables, pr = problem_jacobian(sk02, root, angles, chains)
    assert len({tuple(v) for v in variables}) == len(variables)  # shared bones: one set of columns
    fd = fd_jacobian(sk02, root, angles, variables, [sk02.bone("lhand"), sk02.bone("rhand")])
    assert np.abs(J - fd).max() < 1e-6


def test_linking_bones_are_held(sk02):
    pr = build_problem(sk02, [("lhumerus", "lhand"), ("thorax", "rhand")])
    held = {sk02.names[b] for (b, _), f in zip(pr.variables, pr.free) if not f}
    assert held == {"lclavicle"}
