"""The solver's linear algebra: one least-squares step and the obstacles' null-space step, for F frames at once.

Every array keeps frames on its LAST axis, ``(..., F)`` (the layout of
:mod:`retarget.ik.jacobian`). Per frame, with ``J`` the stacked contact Jacobian (m, n)
and ``e`` the residual (m,), a step is

    pinv : dq = J^+ e                                   (SVD pseudo-inverse)
    dls  : dq = J^T (J J^T + lambda^2 I)^-1 e,          lambda^2 = d^2 (1 - (s_min / 2d)^2)+

where ``s_min`` is the smallest singular value of ``J`` and ``d`` the base damping: far
from a singularity DLS is a Gauss-Newton step, near one it is damped smoothly. Both
come from the Gram matrix ``J J^T`` (m x m): in closed form for one contact (3 x 3,
:func:`gram_step`), else through one batched eigen-decomposition. The ``bone``-mode
obstacle task is a second step in the exact (SVD) null space of the contact rows
(:func:`nullspace_step`), over the dofs off their bounds (:func:`secondary_step`).
Nothing here knows about skeletons, limits policies or iterations.
"""

from __future__ import annotations

import numpy as np

#: relative cut-off of singular values in the pseudo-inverse (and of the null space)
RCOND = 1e-8
#: one-contact steps: a frame whose two smallest squared singular values lie closer than
#: this fraction of their spread goes through the eigen-decomposition
GAP_FRACTION = 1e-4
#: one-contact pinv steps: a frame with s_min^2 <= DIRECT_RCOND s_max^2 goes through the
#: eigen-decomposition (where the cut-off RCOND may apply)
DIRECT_RCOND = 1e-6
#: "bone" obstacles: active-set passes of the secondary step (see :func:`secondary_step`)
SECONDARY_PASSES = 3


def gram_step(J: np.ndarray, e: np.ndarray, method: str, damping: float) -> np.ndarray:
    """One least-squares step for every frame (unscaled: the caller applies ``step``).

    J : (m, n, F) [file units / rad]; e : (m, F) [file units]; method : "pinv" | "dls";
    damping : [file units] (dls only; 0: none)
    returns : dq (n, F) [rad]

    With one contact (m = 3) the 3x3 system is solved in closed form (the smallest
    eigenvalue of ``J J^T`` from the trigonometric formula, the step by cofactors); the
    frames where that is not accurate to rounding (two smallest eigenvalues nearly
    equal; for pinv also a nearly rank-deficient ``J``) take the eigen-decomposition,
    as do problems with more rows. Both give the same step up to rounding.
    """
    if J.shape[0] == 3:
        return _step3(J, e, method, damping)
    return _step_eigh(J, e, method, damping)


def _step_eigh(J, e, method, damping):
    """:func:`gram_step` through one batched eigen-decomposition of ``J J^T``."""
    G = np.einsum("ivf,jvf->fij", J, J)
    s, U = np.linalg.eigh(G)  # s = singular values squared, ascending
    smax = np.maximum(s[:, -1:], 0.0)
    tiny = (RCOND**2) * smax + 1e-300
    if method == "pinv":
        f = np.where(s > tiny, 1.0 / np.where(s > tiny, s, 1.0), 0.0)
    else:
        smin = np.sqrt(np.maximum(s[:, :1], 0.0))
        width = 2.0 * damping
        lam2 = damping**2 * np.clip(1.0 - (smin / width) ** 2, 0.0, 1.0) if damping > 0 else 0.0
        den = s + lam2
        f = np.where(den > tiny, 1.0 / np.where(den > tiny, den, 1.0), 0.0)
    Ue = np.einsum("fij,if->fj", U, e)
    y = np.einsum("fij,fj->if", U, f * Ue)
    return np.einsum("ivf,if->vf", J, y)


def _eig3(a, b, c, d, g, h):
    """Eigenvalues of symmetric 3x3 matrices [[a d g] [d b h] [g h c]] (each (F,)), trigonometric form.

    returns : smallest, middle, largest (F,) each; accurate to rounding of the largest
        except where the two smallest nearly coincide (callers check the gap)
    """
    q = (a + b + c) / 3.0
    a, b, c = a - q, b - q, c - q
    p = np.sqrt((a * a + b * b + c * c + 2.0 * (d * d + g * g + h * h)) / 6.0)
    det = a * (b * c - h * h) - d * (d * c - h * g) + g * (d * h - b * g)
    ps = np.where(p > 0.0, p, 1.0)
    phi = np.arccos(np.minimum(np.maximum(det / (2.0 * ps * ps * ps), -1.0), 1.0)) / 3.0
    big = q + 2.0 * p * np.cos(phi)
    small = q + 2.0 * p * np.cos(phi + _TWO_THIRDS_PI)
    return small, 3.0 * q - big - small, big


_TWO_THIRDS_PI = 2.0 * np.pi / 3.0
# cofactor (i, j) of a 3x3 matrix flattened row-major: m[_CA] * m[_CB] - m[_CC] * m[_CD]
_CA = np.array([4, 5, 3, 7, 8, 6, 1, 2, 0])
_CB = np.array([8, 6, 7, 2, 0, 1, 5, 3, 4])
_CC = np.array([5, 3, 4, 8, 6, 7, 2, 0, 1])
_CD = np.array([7, 8, 6, 1, 2, 0, 4, 5, 3])


def _step3(J, e, method, damping):
    """:func:`gram_step` for m = 3 rows in closed form (eigen path for the frames that need it)."""
    F = J.shape[-1]
    G = np.einsum("ivf,jvf->ijf", J, J)
    g00, g11, g22, g01, g02, g12 = G[0, 0], G[1, 1], G[2, 2], G[0, 1], G[0, 2], G[1, 2]
    direct = np.ones(F, dtype=bool)
    damped = method == "dls" and damping > 0
    if damped:
        # lambda > 0 only where s_min < 2 d, i.e. where J J^T - 4 d^2 I is not positive
        # definite (leading minors); only those frames need s_min.
        w = 4.0 * damping**2
        a0, a1, a2 = g00 - w, g11 - w, g22 - w
        m2 = a0 * a1 - g01 * g01
        m3 = a0 * (a1 * a2 - g12 * g12) - g01 * (g01 * a2 - g12 * g02) + g02 * (g01 * g12 - a1 * g02)
        need = ~((a0 > 0.0) & (m2 > 0.0) & (m3 > 0.0))
    else:
        # no eigenvalue is cut off where s_min^2 > DIRECT_RCOND s_max^2, which
        # det > DIRECT_RCOND tr^3 proves (s_min^2 = det / (s_mid^2 s_max^2) >= det / tr^2
        # and s_max^2 <= tr); the other frames are checked with the closed-form eigenvalues
        tr = g00 + g11 + g22
        d3 = g00 * (g11 * g22 - g12 * g12) - g01 * (g01 * g22 - g12 * g02) + g02 * (g01 * g12 - g11 * g02)
        need = ~(d3 > DIRECT_RCOND * tr * tr * tr)
    Mf = G.reshape(9, F)
    sub = np.flatnonzero(need)
    if len(sub):
        if len(sub) == F:
            sub = slice(None)
        smin2, smid2, smax2 = _eig3(g00[sub], g11[sub], g22[sub], g01[sub], g02[sub], g12[sub])
        # the closed-form s_min is exact to rounding unless the two smallest nearly coincide
        ok = (smid2 - smin2) >= GAP_FRACTION * (smax2 - smin2)
        if damped:
            smin = np.sqrt(np.maximum(smin2, 0.0))
            lam2 = damping**2 * np.minimum(np.maximum(1.0 - (smin / (2.0 * damping)) ** 2, 0.0), 1.0)
            Mf = Mf.copy()
            Mf[0:9:4, sub] += lam2  # J J^T + lambda^2 I
        else:
            ok &= smin2 > DIRECT_RCOND * smax2
        direct[sub] = ok
    # (J J^T + lambda^2 I)^-1 = adj / det (symmetric): y = adj e / det, dq = J^T y
    adj = Mf[_CA] * Mf[_CB]
    adj -= Mf[_CC] * Mf[_CD]
    adj = adj.reshape(3, 3, F)
    det = np.einsum("jf,jf->f", Mf[:3], adj[:, 0])
    r = 1.0 / np.where(direct, det, 1.0)
    y = np.einsum("ijf,jf->if", adj, e)
    y *= r
    dq = np.einsum("ivf,if->vf", J, y)
    if not direct.all():
        slow = np.flatnonzero(~direct)
        dq[:, slow] = _step_eigh(J[..., slow], e[:, slow], method, damping)
    return dq


def nullspace_step(J, Jo, eo, dq1, damping, movable=None):
    """Secondary task in the exact null space of the contacts (task priority, damped).

    J : (m, n, F) the contact rows (columns of dropped dofs zeroed); Jo : (K, n, F)
    obstacle rows; eo : (K, F) [file units]; dq1 : (n, F) the contact step;
    damping [file units]; movable : (n, F) bool, the dofs the secondary step may use
        (None: all); the others get exactly 0
    returns : dq2 (n, F) [rad], with ``J dq2 = 0`` to rounding

    The projector ``N = I - V V^T`` comes from the SVD of ``J`` (singular values below
    RCOND of the largest are null directions), not from the damped DLS inverse: with
    ``J^+ = J^T (J J^T + l^2 I)^-1`` the product ``J N = l^2 (J J^T + l^2 I)^-1 J`` is
    far from zero along the weak direction of a nearly stretched chain, and the
    "secondary" step then moved the effector by up to a centimetre per iteration.
    """
    Jf = J.transpose(2, 0, 1)  # (F, m, n)
    n = Jf.shape[2]
    D = np.broadcast_to(np.eye(n)[None], (Jf.shape[0], n, n))
    if movable is not None:
        mv = movable.T[:, None, :]  # (F, 1, n)
        Jf = Jf * mv
        D = D * mv
    # null space of J restricted to the movable columns: N = D - V^T V
    _, sv, Vh = np.linalg.svd(Jf, full_matrices=False)  # sv (F, k) descending, Vh (F, k, n)
    keep = sv > RCOND * np.maximum(sv[:, :1], 1e-300)
    V = Vh * keep[..., None]
    N = D - V.transpose(0, 2, 1) @ V  # (F, n, n)
    Jof = Jo.transpose(2, 0, 1)  # (F, K, n)
    Jt = Jof @ N
    r = eo.T - np.einsum("fkn,nf->fk", Jof, dq1)
    A = Jt @ Jt.transpose(0, 2, 1) + (damping**2 + 1e-12) * np.eye(Jt.shape[1])[None]
    z = np.linalg.solve(A, r[..., None])[..., 0]
    return np.einsum("fkn,fk->nf", Jt, z)


def secondary_step(J, Jo, eo, dq1, damping, free, q, lo, hi):
    """The obstacle step in the contacts' null space, with the dofs that would cross a
    bound taken out (an active set, at most SECONDARY_PASSES solves).

    A bound-crossing dof would otherwise cut the whole step short (the step is shortened
    to stay within the limits, never clipped, so that it stays in the null space): one
    elbow dof on its bound stopped a frame 3 cm inside an obstacle that the other dofs
    could clear. J, Jo, eo, dq1, damping : as :func:`nullspace_step`; free : (n, F) bool,
    the dofs the contact step may move; q, lo, hi : (n, F) [rad] before the step
    returns : dq2 (n, F) [rad]
    """
    movable = free.copy()
    for _ in range(SECONDARY_PASSES):
        dq2 = nullspace_step(J, Jo * movable[None], eo, dq1, damping, movable)
        q_new = q + dq1 + dq2
        cross = movable & (((q_new < lo) & (dq2 < 0)) | ((q_new > hi) & (dq2 > 0)))
        if not cross.any():
            break
        movable &= ~cross
    return dq2
