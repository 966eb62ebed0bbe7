"""Rotations: Acclaim Euler angles to matrices and back, vectorized over any leading shape.

Convention (design section 2): an order token lists axes in the order they are
*applied*, first listed first, with column vectors. ``XYZ`` with angles (a, b, c)
is ``R = Rz(c) @ Ry(b) @ Rx(a)``.

- composing: :func:`axis_rotation`, :func:`euler_matrix`, :func:`shortest_arc`, and a
  skeleton's per-bone :func:`local_rotations` (``L_b = C_b M_b C_b^T``);
- decomposing: :func:`euler_angles` (both exact solutions, robust at gimbal lock) and
  :func:`dof_angles` (into a bone's own dofs: exact with three, least squares with fewer);
- comparing: :func:`rotation_angle`.

The retargeting (``transfer.py``) and the BVH writer (``bvh.py``) decompose through here.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Sequence

import numpy as np

if TYPE_CHECKING:  # skeleton.py imports this module
    from .skeleton import Skeleton

AXES = "XYZ"
#: for each axis k, the other two (a, b) in cyclic order: a rotation about k mixes them
OTHER_AXES = {0: (1, 2), 1: (2, 0), 2: (0, 1)}
#: axis pairs (i, j) in cyclic order (x y, y z, z x): they fix the signs in :func:`euler_angles`
_CYCLIC = {(0, 1), (1, 2), (2, 0)}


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


def shortest_arc(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The smallest rotation taking direction ``a`` to direction ``b`` (3,) -> (3, 3).

    Exactly the identity when the unit vectors are equal; a half turn about an axis
    perpendicular to ``a`` when they are opposite.
    """
    a = np.asarray(a, dtype=np.float64) / np.linalg.norm(a)
    b = np.asarray(b, dtype=np.float64) / np.linalg.norm(b)
    if np.array_equal(a, b):
        return np.eye(3)
    v = np.cross(a, b)
    sin, cos = float(np.linalg.norm(v)), float(a @ b)
    angle = np.arctan2(sin, cos)
    if sin < 1e-15:
        if cos > 0:
            return np.eye(3)
        v = np.cross(a, np.eye(3)[int(np.argmin(np.abs(a)))])  # any axis perpendicular to a
    k = v / np.linalg.norm(v)
    K = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.eye(3) + np.sin(angle) * K + (1.0 - np.cos(angle)) * (K @ K)


def local_rotations(sk: Skeleton, angles: np.ndarray) -> np.ndarray:
    """Each bone's rotation relative to its parent, in the world-aligned rest frame.

    angles : (T, J, 3) float [rad], indexed by axis (values on axes without a dof are ignored)
    returns : (T, J, 3, 3) float; bone b: ``L_b = C_b M_b C_b^T``; root: ``W_root = C_root M_root``
    """
    angles = np.asanyarray(angles, dtype=np.float64) * sk.dof_mask  # axes without a dof are 0
    M = np.stack([euler_matrix(angles[:, j], sk.rot_order[j]) for j in range(sk.n_bones)], axis=1)
    C = np.asarray(sk.C)
    Ct = np.swapaxes(C, -1, -2).copy()
    Ct[0] = np.eye(3)
    return C @ M @ Ct


# ----------------------------------------------------------------- decompositions
def rotation_angle(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """Angle of ``A^T B`` [rad], accurate for small angles too. A, B : (..., 3, 3)."""
    d = np.linalg.norm(A - B, axis=(-2, -1))
    return 2.0 * np.arcsin(np.clip(d / (2.0 * np.sqrt(2.0)), 0.0, 1.0))


def _wrap_near(a: np.ndarray, ref: np.ndarray) -> np.ndarray:
    """``a + 2 pi k`` closest to ``ref``."""
    return ref + np.remainder(a - ref + np.pi, 2 * np.pi) - np.pi


def euler_angles(R: np.ndarray, axes: Sequence[int]) -> tuple[np.ndarray, np.ndarray]:
    """Both exact decompositions of rotations into three axis angles, first axis applied first.

    ``R = R_k(c) R_j(b) R_i(a)`` for ``axes = (i, j, k)``, a permutation of (0, 1, 2).
    Robust at gimbal lock (``b = +-90 deg``): the last angle comes from one column, the
    other two from the matrix with it removed, so the round trip is exact everywhere
    (there the split between ``a`` and ``c`` is arbitrary, their combination is not).

    R : (..., 3, 3) float
    returns : two (..., 3) float [rad] arrays indexed by axis (x, y, z): the principal
        solution (``|b| <= 90 deg``) and the other one ``(a + pi, pi - b, c + pi)``
    """
    R = np.asanyarray(R, dtype=np.float64)
    i, j, k = axes
    e = 1.0 if (i, j) in _CYCLIC else -1.0
    c = np.arctan2(e * R[..., j, i], R[..., i, i])
    N = np.swapaxes(axis_rotation(k, c), -1, -2) @ R
    b = np.arctan2(-e * N[..., k, i], N[..., i, i])
    a = np.arctan2(-e * N[..., j, k], N[..., j, j])
    out = np.empty(R.shape[:-2] + (3,))
    out[..., i], out[..., j], out[..., k] = a, b, c
    alt = np.empty_like(out)
    alt[..., i] = _wrap_near(a + np.pi, 0.0)
    alt[..., j] = _wrap_near(np.pi - b, 0.0)
    alt[..., k] = _wrap_near(c + np.pi, 0.0)
    return out, alt


def _fit_one(N: np.ndarray, axis: int) -> np.ndarray:
    """Angle of the rotation about ``axis`` closest to N (max trace of R^T N). N : (..., 3, 3)."""
    p, q = OTHER_AXES[axis]
    return np.arctan2(N[..., q, p] - N[..., p, q], N[..., p, p] + N[..., q, q])


def dof_angles(R: np.ndarray, axes: Sequence[int], reference: np.ndarray | None = None,
               tol: float = 1e-14, max_iterations: int = 200) -> tuple[np.ndarray, np.ndarray]:
    """Angles of a bone's dofs that best reproduce a rotation.

    R : (T, 3, 3) float, the wanted ``M`` in the bone's axis frame
    axes : the dof axes in the order they apply (0..3 distinct of 0, 1, 2)
    reference : (T, 3) float [rad] or None; among equivalent solutions (other Euler
        branch, +-2 pi) the one closest to it is returned (e.g. the source angles);
        None: the principal branch, unwrapped over frames
    returns : angles (T, 3) float [rad] indexed by axis (0 on absent axes) and the
        residual (T,) float [rad], the angle between the result and R (0 when R is
        representable). Three dofs: exact Euler decomposition. Fewer: the rotation
        of the dofs' form nearest to R (Frobenius norm, i.e. smallest residual angle),
        closed form for one dof, a global search plus Newton steps for two.
    """
    R = np.asanyarray(R, dtype=np.float64)
    T = R.shape[0]
    axes = tuple(axes)
    out = np.zeros((T, 3))
    if len(axes) == 3:
        cands = list(euler_angles(R, axes))
    elif len(axes) == 1:
        (a,) = axes
        out[:, a] = _fit_one(R, a)
        cands = [out]
    elif len(axes) == 2:
        cands = [_fit_two(R, axes, tol, max_iterations)]
    elif len(axes) == 0:
        cands = [out]
    else:
        raise ValueError(f"a bone has at most 3 rotational dofs, got axes {axes}")
    if reference is not None:
        ref = np.asanyarray(reference, dtype=np.float64)
        wrapped = [np.where(np.isin(np.arange(3), axes), _wrap_near(c, ref), 0.0) for c in cands]
        best = wrapped[0]
        if len(wrapped) > 1:
            d0 = np.sum((wrapped[0] - ref) ** 2, axis=-1)
            d1 = np.sum((wrapped[1] - ref) ** 2, axis=-1)
            best = np.where((d1 < d0)[:, None], wrapped[1], wrapped[0])
        ang = best
    else:
        ang = np.unwrap(cands[0], axis=0) if T > 1 else cands[0]
    order = "".join("XYZ"[a] for a in axes)
    residual = rotation_angle(euler_matrix(ang, order), R)
    return ang, residual


def _skew(axis: int) -> np.ndarray:
    """The generator of rotations about ``axis``: ``d/dt axis_rotation(axis, t) = K @ axis_rotation(axis, t)``."""
    K = np.zeros((3, 3))
    p, q = OTHER_AXES[axis]
    K[q, p], K[p, q] = 1.0, -1.0
    return K


def _fit_two(R: np.ndarray, axes: tuple, tol: float, max_iterations: int, samples: int = 72) -> np.ndarray:
    """Least-squares ``R ~ R_j(b) R_i(a)``: global search over ``a``, then Newton.

    For a fixed ``a`` the best ``b`` is closed form, so ``a`` is sampled on a grid (and
    the two Euler truncations are tried, which are exact for representable R); the best
    start is refined by Newton steps on ``f(a, b) = tr(M^T R_j(b) R_i(a))``, each step
    kept only when it raises f (a coordinate-ascent step otherwise).
    """
    i, j = axes
    k = 3 - i - j
    T = R.shape[0]
    e1, _ = euler_angles(R, (i, j, k))
    e2, _ = euler_angles(R, (k, i, j))
    starts = [e1[:, i], e2[:, i]] + [np.full(T, v) for v in np.linspace(-np.pi, np.pi, samples, endpoint=False)]
    A = np.stack(starts, axis=1)  # (T, S)
    N = R[:, None] @ np.swapaxes(axis_rotation(i, A), -1, -2)  # (T, S, 3, 3)
    B = _fit_one(N, j)
    F = _trace_two(R[:, None], A, B, i, j)
    best = np.argmax(F, axis=1)
    a = A[np.arange(T), best]
    b = B[np.arange(T), best]
    f = F[np.arange(T), best]
    Ki, Kj = _skew(i), _skew(j)
    Mt = np.swapaxes(R, -1, -2)
    for _ in range(max_iterations):
        Ri, Rj = axis_rotation(i, a), axis_rotation(j, b)
        tr = lambda X: np.trace(Mt @ X, axis1=-2, axis2=-1)  # noqa: E731
        ga, gb = tr(Rj @ Ki @ Ri), tr(Kj @ Rj @ Ri)
        haa, hbb, hab = tr(Rj @ Ki @ Ki @ Ri), tr(Kj @ Kj @ Rj @ Ri), tr(Kj @ Rj @ Ki @ Ri)
        det = haa * hbb - hab * hab
        ok = (haa < 0) & (det > 1e-300)
        safe = np.where(ok, det, 1.0)
        da = np.where(ok, -(hbb * ga - hab * gb) / safe, 0.0)
        db = np.where(ok, -(haa * gb - hab * ga) / safe, 0.0)
        a_n, b_n = a + da, b + db
        f_n = _trace_two(R, a_n, b_n, i, j)
        take = ok & (f_n >= f)
        # Where Newton does not apply or does not help, one exact coordinate step.
        a_c = _fit_one(np.swapaxes(Rj, -1, -2) @ R, i)
        b_c = _fit_one(R @ np.swapaxes(axis_rotation(i, a_c), -1, -2), j)
        f_c = _trace_two(R, a_c, b_c, i, j)
        a_new = np.where(take, a_n, np.where(f_c >= f, a_c, a))
        b_new = np.where(take, b_n, np.where(f_c >= f, b_c, b))
        step = np.maximum(np.abs(a_new - a), np.abs(b_new - b))
        a, b = a_new, b_new
        f = np.maximum(f, np.where(take, f_n, f_c))
        if step.max() <= tol:
            break
    out = np.zeros((T, 3))
    out[:, i], out[:, j] = _wrap_near(a, 0.0), _wrap_near(b, 0.0)
    return out


def _trace_two(R, a, b, i, j):
    """``tr(R^T R_j(b) R_i(a))`` (3 - it is half the squared Frobenius misfit)."""
    X = axis_rotation(j, b) @ axis_rotation(i, a)
    return np.einsum("...kl,...kl->...", R, X)
