"""Rotation matrices from Acclaim Euler angles, vectorized over any leading shape.

Convention (design section 2): an order token lists axes in the order they are
*applied*, first listed first, with column vectors. ``XYZ`` with angles (a, b, c)
is ``R = Rz(c) @ Ry(b) @ Rx(a)``.
"""

from __future__ import annotations

import numpy as np

AXES = "XYZ"
#: for each axis k, the other two (a, b) in cyclic order: a rotation about k mixes them
OTHER_AXES = {0: (1, 2), 1: (2, 0), 2: (0, 1)}


def axis_rotation(axis: int, angle) -> np.ndarray:
    """Rotation about a coordinate axis.

    axis : 0, 1 or 2 (x, y, z)
    angle : (...) float [rad]
    returns : (..., 3, 3) float
    """
    angle = np.asanyarray(angle, dtype=np.float64)
    c, s = np.cos(angle), np.sin(angle)
    out = np.zeros(angle.shape + (3, 3))
    i, j = OTHER_AXES[axis]
    out[..., axis, axis] = 1.0
    out[..., i, i] = c
    out[..., j, j] = c
    out[..., i, j] = -s
    out[..., j, i] = s
    return out


def euler_matrix(angles_xyz, order: str = "XYZ") -> np.ndarray:
    """Compose axis rotations in ``order``, first letter applied first.

    angles_xyz : (..., 3) float [rad], indexed by axis (x, y, z), not by order
    order : a permutation of some of ``XYZ``; axes not named contribute nothing
    returns : (..., 3, 3) float
    """
    angles_xyz = np.asanyarray(angles_xyz, dtype=np.float64)
    out = np.broadcast_to(np.eye(3), angles_xyz.shape[:-1] + (3, 3)).copy()
    for letter in order.upper():
        k = AXES.index(letter)
        out = axis_rotation(k, angles_xyz[..., k]) @ out
    return out


def full_order(order: str) -> str:
    """Extend a partial order (``ZX``) to all three axes, missing ones appended.

    Missing axes have zero angle, so where they go does not change the matrix; a
    full order lets bones with different dof sets share one vectorized kernel.
    """
    order = order.upper()
    return order + "".join(a for a in AXES if a not in order)
