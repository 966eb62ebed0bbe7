"""Joint-limit policies: the range each dof may take on each frame.

Real CMU clips break their own ASF limits (``lwrist ry`` on every frame of 02_06.amc),
so the default policy, ``hold``, never snaps the input: per frame and dof the allowed
range is ``[min(lo, input), max(hi, input)]`` -- a dof may move back toward its range
but never further outside than the input already is. ``clamp`` is the seed's plain
clamp to ``[lo, hi]`` and ``off`` allows anything.
"""

from __future__ import annotations

import numpy as np

from ..skeleton import Skeleton

#: [rad] a dof this close to a bound counts as sitting on it
ON_BOUND_RAD = 1e-12


def allowed_range(limits: np.ndarray, q_input: np.ndarray, policy: str) -> tuple[np.ndarray, np.ndarray]:
    """Per-frame bounds under a policy.

    limits : (..., 2) float [rad], ASF ``(lo, hi)`` broadcastable against q_input
    q_input : (...) float [rad], the input value of each dof
    returns : lo, hi with q_input's shape [rad] (``-inf``/``inf`` where unbounded)
    """
    q_input = np.asanyarray(q_input, dtype=np.float64)
    lo = np.broadcast_to(limits[..., 0], q_input.shape)
    hi = np.broadcast_to(limits[..., 1], q_input.shape)
    if policy == "off":
        return np.full(q_input.shape, -np.inf), np.full(q_input.shape, np.inf)
    if policy == "clamp":
        return lo.copy(), hi.copy()
    if policy == "hold":
        return np.minimum(lo, q_input), np.maximum(hi, q_input)
    raise ValueError(f"unknown joint-limit policy {policy!r}")


def column_limits(sk: Skeleton, variables: np.ndarray) -> np.ndarray:
    """ASF limits of solver columns, (n, 2) float [rad] (root rotations: unbounded)."""
    lim = sk.limits[variables[:, 0], variables[:, 1]].copy()
    lim[variables[:, 0] == 0] = (-np.inf, np.inf)
    return lim


def outward(at_lo: np.ndarray, at_hi: np.ndarray, direction: np.ndarray) -> np.ndarray:
    """Dofs on a bound that ``direction`` would push further out, (n, F) bool.

    at_lo, at_hi : (n, F) bool, the dof sits on its lower / upper bound (within
    ON_BOUND_RAD); direction : (n, F), a step or the error-reducing direction ``J^T e``.
    The solver drops such dofs from the next step's Jacobian, so they do not keep
    fighting it; a dof whose descent points back inside is released again.
    """
    return (at_lo & (direction < 0)) | (at_hi & (direction > 0))


def violations(angles: np.ndarray, lo: np.ndarray, hi: np.ndarray, tol: float = 1e-9) -> np.ndarray:
    """Where angles leave ``[lo, hi]`` (by more than ``tol`` [rad]); bool, angles' shape."""
    return (angles < lo - tol) | (angles > hi + tol)
