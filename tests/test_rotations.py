"""Rotations: Euler matrices and their decompositions (exact, at gimbal lock, least squares), shortest arcs."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from scipy.optimize import minimize

from retarget.rotations import dof_angles, euler_angles, euler_matrix, local_rotations, rotation_angle, shortest_arc

ORDERS = list(itertools.permutations(range(3)))


def _order(axes):
    return "".join("XYZ"[a] for a in axes)


@pytest.mark.parametrize("axes", ORDERS, ids=_order)
def test_euler_round_trip_including_gimbal_lock(axes, rng):
    n = 2000
    A = rng.uniform(-np.pi, np.pi, (n, 3))
    A[:, axes[1]] = rng.uniform(-np.pi / 2, np.pi / 2, n)
    A[:50, axes[1]] = np.pi / 2  # exactly at gimbal lock
    A[50:100, axes[1]] = -np.pi / 2
    A[100:150, axes[1]] = np.pi / 2 - rng.uniform(0, 1e-7, 50)  # next to it
    R = euler_matrix(A, _order(axes))
    principal, other = euler_angles(R, axes)
    np.testing.assert_allclose(euler_matrix(principal, _order(axes)), R, atol=2e-15)
    np.testing.assert_allclose(euler_matrix(other, _order(axes)), R, atol=1e-14)
    assert np.all(np.abs(principal[:, axes[1]]) <= np.pi / 2 + 1e-15)
    # away from the lock the angles themselves come back
    d = np.angle(np.exp(1j * (principal - A)))[150:]
    assert np.abs(d).max() < 1e-12
    # with a reference the matching branch is chosen, even past +-90 deg in the middle angle
    B = A.copy()
    B[150:, axes[1]] = np.pi - B[150:, axes[1]]
    got, res = dof_angles(euler_matrix(B, _order(axes)), axes, reference=B)
    np.testing.assert_allclose(got[150:], B[150:], atol=1e-12)
    assert res.max() < 1e-14


def test_cmu_wrist_axis_at_y90_round_trips(sk02, walk):
    """lwrist's axis is (~0, 90, 90) XYZ: the matrix C is at gimbal lock for XYZ."""
    C = sk02.C[sk02.index["lwrist"]]
    p, _ = euler_angles(C[None], (0, 1, 2))
    np.testing.assert_allclose(euler_matrix(p, "XYZ")[0], C, atol=1e-15)
    L = local_rotations(sk02, walk.angles)[:, sk02.index["lwrist"]]
    got, res = dof_angles(L, (0, 1, 2))
    assert res.max() < 1e-14


@pytest.mark.slow  # ~35 s for the two-axis orders together
@pytest.mark.parametrize("axes", [(0,), (1,), (2,), (0, 1), (1, 0), (2, 0), (1, 2)], ids=_order)
def test_fewer_dofs_give_the_least_squares_rotation(axes, rng):
    R = euler_matrix(rng.uniform(-np.pi, np.pi, (12, 3)), "ZXY")
    got, res = dof_angles(R, axes)
    np.testing.assert_allclose(rotation_angle(euler_matrix(got, _order(axes)), R), res, atol=1e-14)
    for t in range(len(R)):
        def cost(x):
            a = np.zeros(3)
            a[list(axes)] = x
            return np.linalg.norm(euler_matrix(a, _order(axes)) - R[t]) ** 2
        best = min((minimize(cost, x0, method="Nelder-Mead", options={"xatol": 1e-10, "fatol": 1e-14})
                    for x0 in itertools.product(np.linspace(-3, 3, 5), repeat=len(axes))), key=lambda r: r.fun)
        assert cost(got[t, list(axes)]) <= best.fun + 1e-12
    # representable rotations come back exactly
    A = np.zeros((40, 3))
    A[:, list(axes)] = rng.uniform(-3, 3, (40, len(axes)))
    got, res = dof_angles(euler_matrix(A, _order(axes)), axes, reference=A)
    np.testing.assert_allclose(got, A, atol=1e-12)
    assert res.max() < 1e-14


def test_shortest_arc():
    rng = np.random.default_rng(3)
    for a, b in rng.normal(size=(20, 2, 3)):
        Q = shortest_arc(a, b)
        assert np.allclose(Q @ (a / np.linalg.norm(a)), b / np.linalg.norm(b), atol=1e-12)
        assert np.allclose(Q.T @ Q, np.eye(3), atol=1e-12) and np.linalg.det(Q) > 0
        # the smallest such rotation: its angle is the angle between a and b
        cos = a @ b / np.linalg.norm(a) / np.linalg.norm(b)
        assert np.isclose(np.arccos((np.trace(Q) - 1) / 2), np.arccos(cos), atol=1e-9)
    assert np.array_equal(shortest_arc([0.3, -0.9, 0.1], [0.6, -1.8, 0.2]), np.eye(3))  # same direction
    Q = shortest_arc([1.0, 0.0, 0.0], [-1.0, 0.0, 0.0])
    assert np.allclose(Q @ [1.0, 0.0, 0.0], [-1.0, 0.0, 0.0])
