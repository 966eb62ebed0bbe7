"""The batched IK solve: the active frames of a working pool iterated together.

Per frame the unknowns are the chain dofs ``q`` (n,), the residual is
``e = goal - p_effector`` stacked over the active contacts (3C,), and a step is

    pinv : dq = step * J^+ e                              (SVD pseudo-inverse)
    dls  : dq = step * J^T (J J^T + lambda^2 I)^-1 e,     lambda^2 = d^2 (1 - (s_min / 2d)^2)+

where ``s_min`` is the smallest singular value of ``J`` and ``d`` the base damping: far
from a singularity DLS is a Gauss-Newton step, near one it is damped smoothly. Both
come from the Gram matrix ``J J^T`` (3C x 3C): in closed form for one contact (3 x 3,
see :func:`gram_step`), else through one batched eigen-decomposition.
After the step every dof is clipped into the range its limit policy allows; a dof
sitting on a bound whose descent ``J^T e`` points outward is dropped from the next
Jacobian. Frames stop independently (all contacts within epsilon, and no bone inside a
``bone``-mode obstacle); only unconverged frames keep iterating. ``bone``-mode obstacles
add a secondary step in the exact (SVD) null space of the contact rows, over the dofs
off their bounds, shortened to stay within the limits (see :func:`_nullspace_step`).

Frames are grouped by the chains of their active contacts (the k-th and the (k+1)-th
plant of a foot are other contacts on the same bones: one group, whose frames differ only
in their goals); a group is solved through a pool of at most ``chunk_frames`` frames that
finished frames leave and new ones join. Each frame
starts from its input pose and is iterated on its own data only, so results do not
depend on the chunk size and windows blend in and out through ``ContactTargets.weight``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import replace
from typing import NamedTuple

import numpy as np

from ..kinematics import forward_kinematics
from ..skeleton import Motion, Skeleton
from . import continuity, tasks
from .activity import Activity
from .chains import Problem, build_problem
from .config import ContactTargets, Solution, SolverConfig
from .jacobian import Base, base_slots, chain_fk, check_supported, contact_jacobian, point_jacobian
from .limits import ON_BOUND_RAD, allowed_range, column_limits

#: [rad] largest change of any dof in one iteration (a trust region for far targets)
MAX_STEP_RAD = 0.5
#: relative cut-off of singular values in the pseudo-inverse
RCOND = 1e-8
#: a frame whose best error improved by less than STALL_FRACTION of its remaining
#: gap to epsilon within STALL_ITERATIONS iterations has stalled (an unreachable target
#: in practice): it stops, unconverged
STALL_FRACTION = 0.1
STALL_ITERATIONS = 8
#: a "dls" frame within epsilon stops at once only within this fraction of it (else after one more step)
POLISH = 0.1
#: [m] while a bone penetrates, a frame whose penetration shrinks by this much within
#: STALL_ITERATIONS iterations has not stalled
PEN_PROGRESS_M = 1e-4
#: one-contact steps: a frame whose two smallest squared singular values lie closer than
#: this fraction of their spread goes through the eigen-decomposition
GAP_FRACTION = 1e-4
#: one-contact pinv steps: a frame with s_min^2 <= DIRECT_RCOND s_max^2 goes through the
#: eigen-decomposition (where the cut-off RCOND may apply)
DIRECT_RCOND = 1e-6
#: "bone" obstacles: every iteration a frame's pose is clear (no penetration) while its
#: contacts are not yet reached, the secondary task's target clearance shrinks by this
#: factor (from the obstacle's threshold down to FADE_FLOOR of it), so a margin the
#: null space cannot reach stops trading contact error for clearance
FADE = 0.7
FADE_FLOOR = 0.2
FADE_AFTER = 4
#: "bone" obstacles: active-set passes of the secondary step (see :func:`_secondary_step`)
SECONDARY_PASSES = 3
#: frames join the working pool once this fraction of chunk_frames is free (or all the rest fit)
ADMIT_FRACTION = 0.25


def activity(contacts: Sequence[ContactTargets], T: int) -> Activity:
    """Which contact is active on which frame: the active (frame, contact) pairs, each with
    its row (index into the contact's arrays), stored sparsely (:class:`Activity`: O(T + N)
    for N pairs, not a (T, C) table: every foot plant is a contact of its own)."""
    return Activity.of(contacts, T)


def goals(contacts, rows: np.ndarray, p_input_m: np.ndarray) -> np.ndarray:
    """Blended goals ``p_in + w (target - p_in)`` [m].

    rows : (F, C) int indices into each contact's arrays (all active)
    p_input_m : (F, C, 3) [m] the input effector positions
    returns : (F, C, 3) [m]
    """
    tgt = np.stack([ct.target[rows[:, c]] for c, ct in enumerate(contacts)], axis=1)
    w = np.stack([ct.weights()[rows[:, c]] for c, ct in enumerate(contacts)], axis=1)
    return p_input_m + w[..., None] * (tgt - p_input_m)


def gram_step(J: np.ndarray, e: np.ndarray, method: str, damping: float, inverse: bool = False):
    """One least-squares step for every frame.

    J : (m, n, F) [file units / rad]; e : (m, F) [file units]; damping [file units]
    inverse : also return ``M`` (F, m, m) with ``J^+ = J^T M`` (damped for dls)
    returns : dq (n, F) [rad], M or None

    With one contact (m = 3) the 3x3 system is solved in closed form (the smallest
    eigenvalue of ``J J^T`` from the trigonometric formula, the step by cofactors); the
    frames where that is not accurate to rounding (two smallest eigenvalues nearly
    equal; for pinv also a nearly rank-deficient ``J``) take the eigen-decomposition,
    as do problems with more rows. Both give the same step up to rounding.
    """
    if J.shape[0] == 3:
        return _step3(J, e, method, damping, inverse)
    return _step_eigh(J, e, method, damping, inverse)


def _step_eigh(J, e, method, damping, inverse):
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
    dq = np.einsum("ivf,if->vf", J, y)
    return dq, (np.einsum("fik,fk,fjk->fij", U, f, U) if inverse else None)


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


def _step3(J, e, method, damping, inverse):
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
    M = None
    if inverse:
        M = np.ascontiguousarray((adj * r).transpose(2, 0, 1))
    if not direct.all():
        slow = np.flatnonzero(~direct)
        dq[:, slow], M_s = _step_eigh(J[..., slow], e[:, slow], method, damping, inverse)
        if inverse:
            M[slow] = M_s
    return dq, M


def _nullspace_step(J, Jo, eo, dq1, damping, movable=None):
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


def _secondary_step(J, Jo, eo, dq1, damping, free, q, lo, hi):
    """The obstacle step in the contacts' null space, with the dofs that would cross a
    bound taken out (an active set, at most SECONDARY_PASSES solves).

    A bound-crossing dof would otherwise cut the whole step short (the step is shortened
    to stay within the limits, never clipped, so that it stays in the null space): one
    elbow dof on its bound stopped a frame 3 cm inside an obstacle that the other dofs
    could clear. J, Jo, eo, dq1, damping : as :func:`_nullspace_step`; free : (n, F) bool,
    the dofs the contact step may move; q, lo, hi : (n, F) [rad] before the step
    returns : dq2 (n, F) [rad]
    """
    movable = free.copy()
    for _ in range(SECONDARY_PASSES):
        dq2 = _nullspace_step(J, Jo * movable[None], eo, dq1, damping, movable)
        q_new = q + dq1 + dq2
        cross = movable & (((q_new < lo) & (dq2 < 0)) | ((q_new > hi) & (dq2 > 0)))
        if not cross.any():
            break
        movable &= ~cross
    return dq2


class _Pool:
    """Per-frame state of the frames being iterated; frames on the last axis of every array.

    x : (6, n, F) float [rad], rows q, lo, hi, best_q, lo + ON_BOUND_RAD, hi - ON_BOUND_RAD
    s : (5, F) float, best score, error of the best iterate [m], stall reference score
        (the largest float until the first evaluation), fraction of each obstacle's
        threshold the "bone" secondary task aims for (1 at the start, see FADE),
        penetration reference [m] (inf until the first evaluation)
    i : (6, F) int, index into the frames being solved, iterations done, iteration of
        the best iterate, iteration of the stall reference, iteration of the
        penetration reference, first iteration within epsilon (-1: none yet)
    pts : (C + S, 3, F) float [file units], each contact's goal, then each base slot's start
    base_H : (S, 3, 3, F) float, the base slots' ``(W_parent C_b)^T``
    """

    FIELDS = ("x", "s", "i", "pts", "base_H")

    def __init__(self, x, s, i, pts, base_H):
        self.x, self.s, self.i, self.pts, self.base_H = x, s, i, pts, base_H

    @property
    def size(self) -> int:
        return self.i.shape[-1]

    def take(self, keep: np.ndarray) -> "_Pool":
        return _Pool(*(getattr(self, k)[..., keep] for k in self.FIELDS))

    def join(self, other: "_Pool") -> "_Pool":
        return _Pool(*(np.concatenate([getattr(self, k), getattr(other, k)], axis=-1) for k in self.FIELDS))


def _admit(sk, pr, pre, motion, frames, gid, contacts, rows, cfg, q0=None) -> _Pool:
    """Start state of ``frames``, from one chain FK along the root paths ``pre``.

    pre : the Problem of ``root -> effector`` for every contact (its FK set holds every
        ancestor of the chains); gid : (F,) int, the frames' indices into the solved set
    q0 : (n, F) [rad] where to start the chain dofs (None: the input pose); goals and
        the limits policy's ranges always come from the input pose
    """
    F = len(frames)
    mpu = sk.metres_per_unit
    v = pre.variables
    q_pre = np.ascontiguousarray(motion.angles[frames[:, None], v[:, 0], v[:, 1]].T)  # (n', F)
    root = Base(np.broadcast_to(sk.C[0].T[None, :, :, None], (1, 3, 3, F)), (sk.position + motion.root[frames]).T[None])
    fk = chain_fk(pre, root, q_pre)
    slot = {int(b): i for i, b in enumerate(pre.bones)}
    slots = base_slots(pr)
    C, S, n = pr.n_contacts, len(slots), pr.n
    pts = np.empty((C + S, 3, F))
    base_H = np.empty((S, 3, 3, F))
    for i, s in enumerate(slots):
        b = int(pr.bones[s])
        if b == 0:
            base_H[i], pts[C + i] = root.H[0], root.start[0]
        else:  # (W_p C_b)^T = (C_p^T C_b)^T (W_p C_p)^T
            ps = slot[int(sk.parents[b])]
            np.dot(pr.D[s].T, fk.H[ps].reshape(3, 3 * F), out=base_H[i].reshape(3, 3 * F))
            pts[C + i] = fk.end[ps]
    col = {(int(b), int(a)): i for i, (b, a) in enumerate(v)}
    var = pr.variables
    x = np.empty((6, n, F))
    q, lo, hi, best_q, lo_on, hi_on = x
    q[...] = q_pre[[col[(int(b), int(a))] for b, a in var]]
    lo[...], hi[...] = allowed_range(column_limits(sk, var)[:, None, :], q, cfg.joint_limits)
    p_in = fk.end[[slot[int(b)] for b in pr.bones[pr.effector_slot]]].transpose(2, 0, 1) * mpu  # (F, C, 3) [m]
    pts[:C] = (goals(contacts, rows, p_in) / mpu).transpose(1, 2, 0)  # [file units]
    if cfg.joint_limits == "clamp":
        np.clip(q, lo, hi, out=q)
    hold = ~pr.free
    if q0 is not None:
        q[...] = np.where(hold[:, None], q, np.clip(q0, lo, hi))
    lo[hold] = q[hold]
    hi[hold] = q[hold]
    best_q[...] = q
    np.add(lo, ON_BOUND_RAD, out=lo_on)
    np.subtract(hi, ON_BOUND_RAD, out=hi_on)
    s = np.empty((5, F))
    s[:2] = np.inf
    s[2] = np.finfo(np.float64).max
    s[3] = 1.0
    s[4] = np.inf
    i = np.zeros((6, F), dtype=np.int64)
    i[5] = -1
    i[0] = gid
    return _Pool(x, s, i, pts, base_H)


def _solve_frames(sk: Skeleton, pr: Problem, motion: Motion, frames, contacts, rows, cfg: SolverConfig, obstacles,
                 seed=None):
    """Solve ``frames`` (all with the same active contacts); per-frame results.

    A pool of at most ``cfg.chunk_frames`` frames iterates together; frames leave it when
    done and the next ones join once there is room, so the slow tail of one batch is
    iterated together with the next batch. Every frame's iterates depend on that frame only.
    rows : (N, C) int, each contact's row of every frame
    seed : (n, N) [rad] start of the chain dofs (None: the input pose)
    returns : q (n, N) [rad], error (N,) [m], iterations (N,), converged (N,) bool
    """
    mpu = sk.metres_per_unit
    N = len(frames)
    pre = build_problem(sk, [("root", ct.effector) for ct in contacts])
    bone_obs = [o for o in obstacles if getattr(o, "repulsion", "bone") == "bone"]
    seed_obs = [o for o in obstacles if getattr(o, "repulsion", "bone") == "seed"]
    chain_slots = tasks.chain_bones_with_length(sk, pr, pr.chain_bone_slots)
    contact_slots = [tasks.chain_bones_with_length(sk, pr, c) for c in pr.chain_slots]
    cutoff = tasks.search_cutoff(obstacles)
    polish = POLISH if cfg.method == "dls" else 1.0

    out_q = np.empty((pr.n, N))
    out_err = np.full(N, np.inf)
    out_it = np.zeros(N, dtype=np.int64)
    out_ok = np.zeros(N, dtype=bool)
    eps = cfg.epsilon
    damp_u = cfg.damping / mpu
    C = pr.n_contacts
    held = None if pr.free.all() else pr.free[:, None]
    admit_min = max(1, int(cfg.chunk_frames * ADMIT_FRACTION))
    st, nxt = None, 0
    while True:
        room = cfg.chunk_frames - (st.size if st is not None else 0)
        if nxt < N and room >= min(admit_min, N - nxt):
            sel = np.arange(nxt, min(N, nxt + room))
            new = _admit(sk, pr, pre, motion, frames[sel], sel, contacts, rows[sel], cfg,
                         None if seed is None else seed[:, sel])
            st = new if st is None or st.size == 0 else st.join(new)
            nxt = sel[-1] + 1
        if st is None or st.size == 0:
            break
        q, lo, hi, best_q, lo_on, hi_on = st.x
        best, best_err, ref, fade, pen_ref = st.s
        it, ref_it, pen_it = st.i[1], st.i[3], st.i[4]
        fk = chain_fk(pr, Base(st.base_H, st.pts[C:]), q)
        resid = st.pts[:C] - fk.end[pr.effector_slot]  # (C, 3, F)
        sq = np.einsum("cif,cif->cf", resid, resid)
        err = np.sqrt(sq[0] if C == 1 else sq.max(axis=0)) * mpu  # (F,) [m]
        aim, step_err = resid, err
        score = err
        pen = np.zeros_like(err)
        near = None  # the "bone" obstacles' closest approach per chain bone
        if obstacles:
            every = tasks.closest_per_bone(obstacles, fk.start[chain_slots], fk.end[chain_slots], mpu, cutoff)
            pen = np.maximum(-every.dist.min(axis=0, initial=np.inf), 0.0)
            score = err + pen
            if bone_obs:
                near = every if not seed_obs else tasks.closest_per_bone(
                    bone_obs, fk.start[chain_slots], fk.end[chain_slots], mpu, cutoff)
            if seed_obs:
                aim = resid.copy()
                for c in range(C):
                    if not bone_obs and np.array_equal(contact_slots[c], chain_slots):
                        cl = every  # the same bones against the same obstacles
                    else:
                        cl = tasks.closest_per_bone(seed_obs, fk.start[contact_slots[c]], fk.end[contact_slots[c]],
                                                    mpu, cutoff)
                    k = np.argmax(cl.violation, axis=0)
                    ff = np.arange(len(k))
                    v = np.maximum(cl.violation[k, ff], 0.0)
                    aim[c] += cl.normal[k, :, ff].T * (v / mpu)
                step_err = np.sqrt((aim**2).sum(axis=1)).max(axis=0) * mpu
        ok = step_err <= eps
        if bone_obs:
            bone_pen = np.maximum(-near.dist.min(axis=0, initial=np.inf), 0.0)
            ok &= bone_pen <= 0.0
            # clear but not there yet: aim for less margin from now on
            fading = (bone_pen <= 0.0) & ~ok & (it >= FADE_AFTER)
            np.copyto(fade, np.maximum(fade * FADE, FADE_FLOOR), where=fading)
        finite = np.isfinite(err) & np.isfinite(q).all(axis=0)
        ok &= finite
        score = np.where(finite, score, np.inf)
        better = score < best
        np.copyto(best, score, where=better)
        np.copyto(best_err, err, where=better)
        np.copyto(st.i[2], it, where=better)
        np.copyto(best_q, q, where=better)
        # stalled: no gain of STALL_FRACTION of the gap to epsilon in STALL_ITERATIONS
        gain = score < ref - STALL_FRACTION * np.maximum(ref - eps, 0.0)
        np.copyto(ref, score, where=gain)
        np.copyto(ref_it, it, where=gain)
        # ... and, while a bone penetrates, no gain of PEN_PROGRESS_M in clearance either
        # (once the contact has converged the null space clears slowly, but it clears)
        pen_gain = pen < pen_ref - PEN_PROGRESS_M
        np.copyto(pen_ref, pen, where=pen_gain)
        np.copyto(pen_it, it, where=pen_gain)
        stalled = (it - ref_it >= STALL_ITERATIONS) & ((pen <= 0.0) | (it - pen_it >= STALL_ITERATIONS))
        # A "dls" frame within epsilon takes one more step (unless already within POLISH
        # of it; "pinv" stops at epsilon, as the seed did): frames that stop anywhere inside epsilon make a held point wander by
        # up to epsilon from frame to frame; one Gauss-Newton step near the solution
        # shrinks that by an order of magnitude.
        first_ok = st.i[5]
        np.copyto(first_ok, it, where=ok & (first_ok < 0))
        settled = ok & ((step_err <= polish * eps) | ((first_ok >= 0) & (it > first_ok)))
        done = settled | ~finite | stalled | (it >= cfg.max_iterations)
        if np.count_nonzero(done):
            fin = np.flatnonzero(done)
            g = st.i[0, fin]
            out_q[:, g] = best_q[:, fin]
            out_err[g] = best_err[fin]
            out_it[g] = st.i[2, fin]
            out_ok[g] = ok[fin] & (err[fin] <= eps)
            keep = np.flatnonzero(~done)
            st = st.take(keep)
            if not len(keep):
                continue
            q, lo, hi, best_q, lo_on, hi_on = st.x
            fade = st.s[3]
            fk = fk._replace(H=None, start=fk.start[..., keep], end=fk.end[..., keep], axes=fk.axes[..., keep])
            aim = aim[..., keep]
            if near is not None:
                near = tasks.Closest(*(x[..., keep] for x in near))
        Jm = contact_jacobian(pr, fk)  # (3C, n, F)
        e = aim.reshape(3 * C, -1)
        at_lo = q <= lo_on
        at_hi = q >= hi_on
        descent = np.einsum("ivf,if->vf", Jm, e)
        free = ~((at_lo & (descent < 0)) | (at_hi & (descent > 0)))  # limits.locked
        if held is not None:
            free &= held
        Jm *= free[None]
        dq, _ = gram_step(Jm, e, cfg.method, damp_u)
        # A free dof on a bound that the step still pushes outward is dropped too, and
        # those frames' steps redone (one active-set pass).
        out = ((at_lo & (dq < 0)) | (at_hi & (dq > 0))) & free
        if out.any():
            redo = np.flatnonzero(out.any(axis=0))
            free[:, redo] &= ~out[:, redo]
            Jr = Jm[..., redo] * free[None, :, redo]
            dq_r, _ = gram_step(Jr, e[:, redo], cfg.method, damp_u)
            Jm[..., redo], dq[:, redo] = Jr, dq_r
        dq2 = sub = None
        if bone_obs:
            cl = near
            # the faded target clearance: violation = fade * threshold - dist
            viol = cl.violation - (1.0 - fade) * (cl.violation + cl.dist)
            sub = np.flatnonzero((viol > 0).any(axis=0))
            if len(sub):
                act = viol[:, sub] > 0
                fks = fk._replace(H=None, start=fk.start[..., sub], end=fk.end[..., sub], axes=fk.axes[..., sub])
                Jp = point_jacobian(pr, fks, chain_slots, cl.point[..., sub])  # (K, 3, n, F')
                Jo = np.einsum("kaf,kanf->knf", cl.normal[..., sub], Jp) * act[:, None]
                eo = np.where(act, viol[:, sub], 0.0) / mpu
                fs = free[:, sub] & ~(at_lo[:, sub] | at_hi[:, sub])  # dofs the secondary may move
                dq2 = _secondary_step(Jm[..., sub], Jo, eo, dq[:, sub], damp_u, fs,
                                      q[:, sub], lo[:, sub], hi[:, sub])
        if cfg.step != 1.0:
            dq *= cfg.step
            if dq2 is not None:
                dq2 *= cfg.step
        # trust region: no dof moves more than MAX_STEP_RAD
        if dq2 is None:
            big = np.abs(dq).max(axis=0)
        else:
            tot = dq.copy()
            tot[:, sub] += dq2
            big = np.abs(tot).max(axis=0)
        if big.max() > MAX_STEP_RAD:
            cut = np.minimum(MAX_STEP_RAD / np.maximum(big, 1e-300), 1.0)
            dq *= cut
            if dq2 is not None:
                dq2 *= cut[sub]
        q += dq
        np.maximum(q, lo, out=q)  # = np.clip(q + dq, lo, hi)
        np.minimum(q, hi, out=q)
        if dq2 is not None:
            # the secondary step is shortened (not clipped) to stay within the limits, so
            # it stays in the contacts' null space
            qs = q[:, sub]
            room = np.where(dq2 > 0, hi[:, sub] - qs, np.where(dq2 < 0, lo[:, sub] - qs, np.inf))
            with np.errstate(divide="ignore", invalid="ignore"):
                frac = np.where(dq2 != 0, room / np.where(dq2 != 0, dq2, 1.0), np.inf)
            qs += dq2 * np.clip(frac.min(axis=0), 0.0, 1.0)
            q[:, sub] = np.clip(qs, lo[:, sub], hi[:, sub])
        st.i[1] += 1
    # A frame ends at its best iterate; report its error and iteration count.
    out_ok &= out_err <= eps
    return out_q, out_err, out_it, out_ok


def _patterns(cid: np.ndarray):
    """Distinct rows of ``cid`` (K, M) int (the contacts active on each frame, padded with
    -1; see :meth:`Activity.table`), and each row's pattern index (K,)."""
    patterns, which = np.unique(cid, axis=0, return_inverse=True)
    return patterns, which.ravel()


def solve(
    sk: Skeleton,
    motion: Motion,
    contacts: Sequence[ContactTargets],
    config: SolverConfig,
    obstacles: Sequence = (),
    bone_ends: np.ndarray | None = None,
) -> Solution:
    """Solve every frame with an active contact; frames without one keep the input pose.

    Every frame is first solved from its input pose, all frames batched. Then neighbours
    that took different IK branches (a transition stepping more than its goals ask,
    beyond :data:`continuity.TOLERANCE_M`) are solved again, the shorter side of each
    such jump warm-started from the other side's solution (its offsets from the input),
    so the motion stays on one branch (see :func:`_consistent_branches`).

    sk, motion : the clip; contacts : resolved contacts (targets [m]); config : SolverConfig
    obstacles : retarget.obstacles.Obstacle objects (``clearance(points_m, cutoff)``,
        ``threshold`` [m], ``repulsion`` "bone" | "seed")
    bone_ends : (T, J, 3) [m] ``continuity.bone_ends_m(sk, motion)`` when the caller has it
    returns : Solution (not converging is a result: ``converged`` False, ``error_m`` set)
    """
    contacts = list(contacts)
    obstacles = list(obstacles)
    T = motion.n_frames
    act = activity(contacts, T)
    angles = np.array(motion.angles)
    error = np.zeros(T)
    iters = np.zeros(T, dtype=np.int64)
    conv = np.ones(T, dtype=bool)
    any_act = act.active
    resolved = steps = None
    if contacts:
        for c in contacts:  # chains are checked before any frame is solved
            sk.chain(c.start, c.effector)
        state = (angles, error, iters, conv)
        _solve_set(sk, motion, contacts, config, obstacles, np.flatnonzero(any_act), act, into=state)
        resolved = np.zeros(T, dtype=bool)
        if any(getattr(o, "repulsion", "bone") == "bone" for o in obstacles) and config.joint_limits != "off":
            _restart_unlimited(sk, motion, contacts, config, obstacles, act, state, resolved)
        if T > 1:
            p_in = continuity.bone_ends_m(sk, motion) if bone_ends is None else bone_ends
            near = _similar_neighbours(sk, contacts, act, p_in)
            _finish_from_neighbours(sk, motion, contacts, config, obstacles, act, state, resolved, near)
            steps = continuity.Steps(sk, motion, contacts, angles, p_in)
            resolved |= _consistent_branches(sk, motion, contacts, config, obstacles, act, state, steps, near)
            _smooth_steps(sk, motion, contacts, config, obstacles, act, state, steps, resolved, near)
    out = motion.with_changes(angles=angles)
    clearance = np.full(T, np.inf)
    if obstacles and contacts:
        clearance = active_clearance(sk, out, contacts, obstacles, act)
    return Solution(
        motion=out, active=any_act, error_m=error, iterations=iters, converged=conv,
        min_clearance_m=clearance, jitter=jitter(motion, out, any_act, contacts, sk), warm_started=resolved,
        steps=steps,
    )


def _warm_config(config: SolverConfig) -> SolverConfig:
    """The configuration of a warm-started second pass: at most WARM_ITERATIONS iterations."""
    return replace(config, max_iterations=min(config.max_iterations, WARM_ITERATIONS))


class _Trial(NamedTuple):
    """Solutions of some frames of a clip (a pass's candidates; never a whole-clip copy).

    frames : (F,) sorted; angles : (F, J, 3) [rad]; error : (F,) [m]; iterations : (F,);
    converged : (F,) bool
    """

    frames: np.ndarray
    angles: np.ndarray
    error: np.ndarray
    iterations: np.ndarray
    converged: np.ndarray

    def at(self, frames) -> np.ndarray:
        """(K,) positions of ``frames`` (each one of :attr:`frames`) in the arrays."""
        return np.searchsorted(self.frames, frames)

    @staticmethod
    def merge(trials) -> "_Trial":
        """One trial of the frames of several (disjoint) ones."""
        order = np.argsort(np.concatenate([t.frames for t in trials]), kind="stable")
        return _Trial(*(np.concatenate(parts)[order] for parts in zip(*trials)))


def _solve_set(sk, motion, contacts, config, obstacles, frames, act, seeds=None, into=None) -> "_Trial | None":
    """Solve ``frames`` (sorted; each has an active contact), grouped by active contacts.

    seeds : (F, J, 3) [rad] where each frame's chain dofs start (None: the input)
    into : (angles (T, J, 3), error (T,), iterations (T,), converged (T,)) to write the
        results into (the first pass), or None: they are returned as a :class:`_Trial`
        (dofs off the frame's chains keep the input's values, as everywhere)
    """
    frames = np.asarray(frames)
    F = len(frames)
    trial = None
    if into is None:
        trial = _Trial(frames, np.array(motion.angles[frames]), np.zeros(F), np.zeros(F, np.int64), np.ones(F, bool))
        dst, pos = trial[1:], np.arange(F)
    else:
        dst, pos = into, frames
    angles, error, iters, conv = dst
    cid, rows = act.table(frames)
    patterns, which = _patterns(cid)
    order = np.argsort(which, kind="stable")  # each pattern's frames, in frame order
    bounds = np.searchsorted(which[order], np.arange(len(patterns) + 1))
    # Patterns with the same chains (the k-th plant of a foot and its (k+1)-th: other
    # contacts, the same bones) are one problem, solved in one pool: their frames differ
    # only in their goals.
    groups = {}  # ((start, effector), ...) -> the patterns with those chains
    for k, pat in enumerate(patterns):
        groups.setdefault(tuple((contacts[c].start, contacts[c].effector) for c in pat if c >= 0), []).append(k)
    for chains, ks in groups.items():
        pr = build_problem(sk, list(chains))
        check_supported(sk, pr, motion)
        sel = np.sort(np.concatenate([order[bounds[k]:bounds[k + 1]] for k in ks]))  # in frame order
        C = len(chains)
        target, weight = np.empty((len(sel), C, 3)), np.empty((len(sel), C))
        for k in ks:
            mine = which[sel] == k
            for slot, c in enumerate(c for c in patterns[k] if c >= 0):
                r = rows[sel[mine], slot]
                target[mine, slot] = contacts[c].target[r]
                weight[mine, slot] = contacts[c].weights()[r]
        goals_of = [_Goal(eff, target[:, slot], weight[:, slot]) for slot, (_, eff) in enumerate(chains)]
        fr, at = frames[sel], pos[sel]
        vb, va = pr.variables[:, 0], pr.variables[:, 1]
        seed = None if seeds is None else seeds[sel[:, None], vb, va].T
        own = np.broadcast_to(np.arange(len(sel))[:, None], (len(sel), C))
        q, err, it, ok = _solve_frames(sk, pr, motion, fr, goals_of, own, config, obstacles, seed)
        angles[at[:, None], vb, va] = q.T
        error[at], iters[at], conv[at] = err, it, ok
    return trial


class _Goal(NamedTuple):
    """One chain slot's goals over a set of frames (row i = the i-th frame), in the shape
    :func:`goals` reads a ContactTargets: ``effector``, ``target`` (F, 3) [m], ``weights()``."""

    effector: str
    target: np.ndarray
    weight: np.ndarray

    def weights(self) -> np.ndarray:
        return self.weight


#: rounds of :func:`_consistent_branches` at most, and the frames it may solve again in
#: all, as a fraction of the active frames (independent per-frame targets jump everywhere)
BRANCH_ROUNDS = 6
BRANCH_BUDGET = 0.5
#: iterations at most of a warm-started solve (a good start converges in a few)
WARM_ITERATIONS = 30


def _adopt(state, trial: _Trial, frames, warm) -> None:
    """Copy ``frames`` of a warm-started ``trial`` into ``state`` (angles, error,
    iterations, converged) and mark them in ``warm``."""
    i = trial.at(frames)
    for new, old in zip(trial[1:], state):
        old[frames] = new[i]
    warm[frames] = True


def _restart_unlimited(sk, motion, contacts, config, obstacles, act, state, warm) -> None:
    """Unconverged frames that penetrate again, started from their solution without joint limits.

    Against an obstacle, the limits policy's range can hold a frame in a local minimum
    (the null space that would clear the bone runs into a bound); the solution without
    limits is often a pose from which the limited solve, clipped into range, converges.
    state, warm : as :func:`_finish_from_neighbours`
    """
    angles, error, iters, conv = state
    todo = np.flatnonzero(act.active & ~conv)
    if len(todo):  # only the frames held inside an obstacle (a far target stays far)
        stuck = motion.take(todo).with_changes(angles=angles[todo])
        todo = todo[active_clearance(sk, stuck, contacts, obstacles, act.take(todo)) < 0]
    if not len(todo):
        return
    config = _warm_config(config)
    loose = _solve_set(sk, motion, contacts, replace(config, joint_limits="off"), obstacles, todo, act)
    trial = _solve_set(sk, motion, contacts, config, obstacles, todo, act, loose.angles)
    _adopt(state, trial, todo[trial.converged], warm)


#: [m] consecutive frames pose "nearly the same problem" when they have the same active
#: contacts and no goal moves more than this between them (warm starts pay there)
SIMILAR_GOAL_M = 0.03


def _similar_neighbours(sk, contacts, act, p_in) -> np.ndarray:
    """(T-1,) bool: frames f and f+1 have the same active contacts and every goal moves
    less than SIMILAR_GOAL_M between them.

    p_in : (T, J, 3) [m] the input's bone ends (goals are blended from the input)
    """
    T = act.n_frames
    if T < 2:
        return np.zeros(0, bool)
    near = act.same_contacts() & act.active[1:]
    for ct in contacts:
        k = np.flatnonzero(np.diff(ct.frames) == 1)  # rows k, k+1 on frames f, f+1
        if not len(k):
            continue
        f = ct.frames[k]
        eff = p_in[:, sk.bone(ct.effector)]
        w = ct.weights()
        g0 = eff[f] + w[k, None] * (ct.target[k] - eff[f])
        g1 = eff[f + 1] + w[k + 1, None] * (ct.target[k + 1] - eff[f + 1])
        near[f] &= np.linalg.norm(g1 - g0, axis=1) <= SIMILAR_GOAL_M
    return near


#: rounds of :func:`_finish_from_neighbours` at most, and how far [frames] from its
#: anchor a frame may be to be tried in a round (the front moves that far per round)
FINISH_ROUNDS = 4
FINISH_REACH = 3


def _finish_from_neighbours(sk, motion, contacts, config, obstacles, act, state, warm, near) -> None:
    """Solve unconverged frames again, warm-started from a converged neighbour's solution.

    A frame that did not converge from its input pose (a local minimum against an
    obstacle or a limit, a far target) often converges from the solution of a frame next
    to it: the pose it needs is close to its neighbour's. Each round, every unconverged
    active frame starts from its input pose plus the offsets (output - input) of the
    nearest converged frame in the same stretch of active frames, at most FINISH_REACH
    frames away (the other side's, once that one was tried); the frames that converge
    are kept and serve as anchors in the next round (at most FINISH_ROUNDS), so the
    converged region grows from both ends of a stretch the first pass left unfinished.

    state : (angles, error, iterations, converged), changed in place; warm : (T,) bool,
        set where a kept solution came from a warm start; near : (T-1,) bool, see
        :func:`_similar_neighbours` (frames f, f+1 pose nearly the same problem); an
        anchor serves a frame only across a stretch of such transitions
    """
    angles, error, iters, conv = state
    T = motion.n_frames
    config = _warm_config(config)
    active = act.active
    stretch = np.concatenate([[0], np.cumsum(~near)])
    idx = np.arange(T)
    tried = set()
    for _ in range(FINISH_ROUNDS):
        good = active & conv
        todo = np.flatnonzero(active & ~conv)
        if not len(todo) or not good.any():
            return
        left = np.maximum.accumulate(np.where(good, idx, -1))[todo]
        right = np.minimum.accumulate(np.where(good, idx, T)[::-1])[::-1][todo]
        frames, anchors = [], []
        for f, a, b in zip(todo.tolist(), left.tolist(), right.tolist()):
            sides = [g for g in (a, b) if 0 <= g < T and stretch[g] == stretch[f] and (f, g) not in tried
                     and abs(g - f) <= FINISH_REACH]
            if sides:
                g = min(sides, key=lambda g: abs(g - f))
                tried.add((f, g))
                frames.append(f)
                anchors.append(g)
        if not frames:
            return
        frames, anchors = np.array(frames), np.array(anchors)
        seeds = motion.angles[frames] + (angles[anchors] - motion.angles[anchors])
        trial = _solve_set(sk, motion, contacts, config, obstacles, frames, act, seeds)
        done = frames[trial.converged]
        _adopt(state, trial, done, warm)
        if not len(done):
            return  # no new anchor: the next round would try the same starts again


def _span(frames: np.ndarray, T: int) -> slice:
    """The transitions (indices into a (T-1,) array) into, within and out of a run of frames."""
    return slice(max(int(frames[0]) - 1, 0), min(int(frames[-1]) + 1, T - 1))


def _beyond(excess: np.ndarray, frames: np.ndarray, T: int) -> float:
    """[m] how far, summed, the transitions into, within and out of a run of frames step
    beyond their goals by more than continuity.TOLERANCE_M."""
    return float(np.maximum(excess[_span(frames, T)] - continuity.TOLERANCE_M, 0.0).sum())


def _consistent_branches(sk, motion, contacts, config, obstacles, act, state, steps, near) -> np.ndarray:
    """Solve again, warm-started across the jump, the frames that took another IK branch.

    A *jump* is a transition between two converged frames that steps more than its goals
    ask (:func:`continuity.excess_steps` > TOLERANCE_M). Converged frames joined by
    transitions without a jump form *runs*; at each jump the shorter run is solved again,
    every frame of it starting from its input pose plus the offsets (output - input) of
    the other run's frame at the jump. A run's new solution is kept when it converges
    and its transitions step less beyond their goals (summed excess over the tolerance)
    than the old one's did; rounds repeat (at most
    BRANCH_ROUNDS) while any jump is left that has not been tried from the same side.

    Only jumps between frames that pose nearly the same problem (``near``, see
    :func:`_similar_neighbours`) are solved again: between independent targets a
    different branch is no flip.

    state : (angles, error, iterations, converged) of the first pass, changed in place
    steps : continuity.Steps of the motion in ``state``, kept up to date; near : (T-1,) bool
    returns : (T,) bool, the frames whose kept solution came from a warm start
    """
    angles, error, iters, conv = state
    T = motion.n_frames
    warm = np.zeros(T, dtype=bool)
    if T < 2:
        return warm
    good = conv & act.active
    if not (near & good[:-1] & good[1:]).any():
        return warm  # no two converged neighbours pose the same problem: nothing to compare
    tried = set()
    budget = int(BRANCH_BUDGET * np.count_nonzero(good))
    config = _warm_config(config)
    for _ in range(BRANCH_ROUNDS):
        ex = steps.excess
        both = good[:-1] & good[1:]
        over = both & (ex > continuity.TOLERANCE_M)
        jump = over & near
        if not jump.any():
            break
        label = continuity.run_labels(both & ~over)
        size = np.bincount(label)
        redo = {}  # run label -> anchor frame (across the jump, in the longer run)
        for f in np.flatnonzero(jump):
            left, right = label[f], label[f + 1]
            run, anchor, other = (right, f, left) if size[left] >= size[right] else (left, f + 1, right)
            key = (int(np.searchsorted(label, run)), int(anchor))  # (first frame of the run, anchor)
            if key in tried or (run in redo and size[label[redo[run]]] >= size[other]):
                continue
            redo[run] = anchor
        if not redo:
            break
        spans, anchors = [], []
        for r, a in redo.items():
            fr = np.flatnonzero(label == r)
            if len(fr) > budget:
                continue
            budget -= len(fr)
            tried.add((int(fr[0]), int(a)))
            spans.append(fr)
            anchors.append(np.full(len(fr), a))
        if not spans:
            break
        frames, anchor = np.concatenate(spans), np.concatenate(anchors)
        order = np.argsort(frames)
        frames, anchor = frames[order], anchor[order]
        seeds = motion.angles[frames] + (angles[anchor] - motion.angles[anchor])
        trial = _solve_set(sk, motion, contacts, config, obstacles, frames, act, seeds)
        if not _keep_better(steps, state, trial, spans, warm):
            break  # nothing got better this round: the jumps left are the solution's own
    return warm


#: rounds of the neighbour-mean starts in :func:`_smooth_steps` at most (0: no smoothing
#: pass at all), and the frames it may solve again in all, as a fraction of the active frames
SMOOTH_ROUNDS = 2
SMOOTH_BUDGET = 0.5
#: [m] the neighbour-mean rounds go on while a round cuts the clip's summed excess by more than this
SMOOTH_GAIN_M = 0.001


def _row_at(ct: ContactTargets, f: int) -> int:
    """The row of contact ``ct`` on frame ``f`` (index into its arrays), -1 where inactive."""
    r = int(np.searchsorted(ct.frames, f))
    return r if r < len(ct.frames) and ct.frames[r] == f else -1


def _weight_change(contacts, act, bad) -> tuple:
    """Per transition f -> f+1 of ``bad`` ((K,) sorted unique frames), the contact whose
    blend weight changes most (the lowest index on a tie) and its weight on f and f+1 (0
    where inactive); from the active pairs of those frames only.

    returns : c (K,) int (-1 where no weight changes), w0, w1 (K,)
    """
    K, C = len(bad), len(contacts)
    c_out, w0, w1 = np.full(K, -1), np.zeros(K), np.zeros(K)
    if not K:
        return c_out, w0, w1
    flat = np.concatenate([ct.weights() for ct in contacts])
    start = np.concatenate([[0], np.cumsum([len(ct.frames) for ct in contacts])])
    a, b = act.take(bad), act.take(bad + 1)
    key, inv = np.unique(np.concatenate([a.frame * C + a.contact, b.frame * C + b.contact]), return_inverse=True)
    inv = inv.ravel()
    W0, W1 = np.zeros(len(key)), np.zeros(len(key))
    W0[inv[:len(a.frame)]] = flat[start[a.contact] + a.row]
    W1[inv[len(a.frame):]] = flat[start[b.contact] + b.row]
    k, c = key // C, key % C
    diff = np.abs(W1 - W0)
    order = np.lexsort((c, -diff, k))  # per transition: the largest change, then the lowest index
    first = order[np.concatenate([[True], k[order][1:] != k[order][:-1]])]
    first = first[W1[first] != W0[first]]
    c_out[k[first]], w0[k[first]], w1[k[first]] = c[first], W0[first], W1[first]
    return c_out, w0, w1


def _steps_over(steps, good) -> np.ndarray:
    """(K,) transitions between two ``good`` frames that step beyond their goals by more than the tolerance."""
    return np.flatnonzero(good[:-1] & good[1:] & (steps.excess > continuity.TOLERANCE_M))


def _smooth_steps(sk, motion, contacts, config, obstacles, act, state, steps, warm, near) -> None:
    """Solve again, from their neighbours' solutions, converged frames that still step
    beyond their goals (by more than continuity.TOLERANCE_M).

    Two kinds of start, each a frame's input pose plus offsets (output - input) of
    neighbours, each kept only where it converges and steps less beyond the goals:

    - On a blend ramp (a contact's weight falls from frame to frame), the frames from
      the step to the ramp's end, solved one after the other, each from the previous
      one's offsets scaled by the weight ratio: the solution leaves the window's IK branch
      gradually instead of jumping to the branch the input pose leads to.
    - On ramps and between frames that pose nearly the same problem (``near``, see
      :func:`_similar_neighbours`; e.g. the swivel of a nearly straight limb turns fast
      while the body moves under a fixed target), the two frames of the step from the
      mean of their neighbours' offsets, even and odd frames in turn, at most
      SMOOTH_ROUNDS rounds.

    Steps between independent targets (every frame its own goal, at full weight) are
    left alone.

    state : (angles, error, iterations, converged), changed in place; steps : its
        continuity.Steps, kept up to date; warm : (T,) bool, set where a solution is kept;
        near : (T-1,) bool
    """
    angles, error, iters, conv = state
    T = motion.n_frames
    good = conv & act.active
    bad = _steps_over(steps, good)
    if not len(bad) or SMOOTH_ROUNDS <= 0:
        return
    config = _warm_config(config)
    budget = int(SMOOTH_BUDGET * np.count_nonzero(good))
    # Ramps: a chain per (contact, direction), starting at the step nearest the window.
    changed, w0, w1 = _weight_change(contacts, act, bad)
    chains, claimed = [], np.zeros(T, dtype=bool)
    direction = np.where(w1 < w0, 1, -1)  # +1: the weight falls forward in time (ease-out)
    for k in np.argsort(bad * direction, kind="stable"):  # ease-outs forward, ease-ins backward
        f = int(bad[k])
        c = int(changed[k])
        if c < 0:
            continue
        d = int(direction[k])
        fr = [f + 1 if d == 1 else f]
        ct = contacts[c]
        wc = ct.weights()
        while 0 <= fr[-1] + d < T and _row_at(ct, fr[-1] + d) >= 0 and good[fr[-1] + d] \
                and wc[_row_at(ct, fr[-1] + d)] < wc[_row_at(ct, fr[-1])]:
            fr.append(fr[-1] + d)
        if claimed[fr].any() or len(fr) > budget:
            continue
        budget -= len(fr)
        claimed[fr] = True
        chains.append((c, d, fr))
    if chains:
        solved = {}  # frame -> its new angles (J, 3), from the depth before
        trials = []
        for depth in range(max(len(fr) for _, _, fr in chains)):
            now = sorted(((fr[depth], c, d) for c, d, fr in chains if depth < len(fr)))
            frames = np.array([f for f, _, _ in now])
            seeds = np.array(motion.angles[frames])
            for k, (f, c, d) in enumerate(now):
                a = f - d
                wc = contacts[c].weights()
                ratio = wc[_row_at(contacts[c], f)] / wc[_row_at(contacts[c], a)]
                seeds[k] += ratio * (solved.get(a, angles[a]) - motion.angles[a])
            trial = _solve_set(sk, motion, contacts, config, obstacles, frames, act, seeds)
            solved.update(zip(frames.tolist(), trial.angles))
            trials.append(trial)
        _keep_better(steps, state, _Trial.merge(trials), [np.sort(fr) for _, _, fr in chains], warm)
    # On ramps and between near frames: neighbour means, even and odd frames in turn.
    for _ in range(SMOOTH_ROUNDS):
        bad = _steps_over(steps, good)
        bad = bad[near[bad] | (_weight_change(contacts, act, bad)[0] >= 0)]  # some weight changes
        if not len(bad) or budget <= 0:
            return
        before = steps.beyond()
        for parity in (0, 1):
            cand = np.unique(np.concatenate([bad, bad + 1]))
            cand = cand[(cand % 2 == parity) & (cand > 0) & (cand < T - 1)]
            cand = cand[good[cand - 1] | good[cand + 1]][:budget]
            if not len(cand):
                continue
            budget -= len(cand)
            seeds = motion.angles[cand] + _neighbour_mean(good, angles, motion.angles, cand)
            trial = _solve_set(sk, motion, contacts, config, obstacles, cand, act, seeds)
            _keep_better(steps, state, trial, [np.array([f]) for f in cand], warm)
        if steps.beyond() > before - SMOOTH_GAIN_M:
            return  # the rounds have stopped paying


def _neighbour_mean(good, angles, original, frames) -> np.ndarray:
    """(F, J, 3) [rad] the mean of the ``good`` neighbours' offsets (``angles - original``,
    both (T, J, 3)) of ``frames`` (each has at least one)."""
    before, after = good[frames - 1], good[frames + 1]
    off_b, off_a = angles[frames - 1] - original[frames - 1], angles[frames + 1] - original[frames + 1]
    total = before[:, None, None] * off_b + after[:, None, None] * off_a
    return total / (before.astype(float) + after)[:, None, None]


def _keep_better(steps, state, trial: _Trial, groups, warm) -> int:
    """Adopt the groups of frames (each (K,) sorted, frames of ``trial``) that converged
    and step less beyond their goals (summed excess over the tolerance, :func:`_beyond`)
    than ``state`` does. Groups judged together can lean on each other's new solutions,
    so they are judged again without the ones left out until the kept set holds on its own.

    returns : how many groups were kept
    """
    frames = np.sort(np.concatenate(groups))
    ends = steps.ends_of(frames, trial.angles[trial.at(frames)])
    T = len(steps.p_in)
    keep = [g for g in groups if trial.converged[trial.at(g)].all()]
    while keep:
        kf = np.sort(np.concatenate(keep))
        new = steps.excess_with(kf, ends[np.searchsorted(frames, kf)])
        worse = [i for i, g in enumerate(keep) if _beyond(new, g, T) >= _beyond(steps.excess, g, T)]
        if not worse:
            break
        keep = [g for i, g in enumerate(keep) if i not in worse]
    if keep:
        _adopt(state, trial, kf, warm)
        steps.update(kf, ends[np.searchsorted(frames, kf)])
    return len(keep)


def active_clearance(sk, motion, contacts, obstacles, act=None) -> np.ndarray:
    """(T,) [m] min clearance over the chain bones of the contacts active on each frame.

    Frames with no active contact use every contact's chain bones.
    act : the contacts' :class:`Activity` on ``motion``'s frames (None: built here)
    """
    T = motion.n_frames
    if act is None:
        act = activity(contacts, T)
    chains = [set(sk.chain(c.start, c.effector)) for c in contacts]
    bones = np.array(sorted(set().union(*chains)), dtype=np.int64)
    per_bone = tasks.bone_clearances(sk, motion, bones, obstacles)  # (T, K)
    member = np.array([[b in ch for b in bones.tolist()] for ch in chains], dtype=bool).reshape(len(chains), -1)
    use = act.member_any(member)  # (T, K)
    use[~act.active] = True
    return np.where(use, per_bone, np.inf).min(axis=1) if len(bones) else np.full(T, np.inf)


def _pair_errors(sk: Skeleton, original: Motion, final: Motion, contacts, chunk: int) -> tuple:
    """(Activity, (N,) [m]): every active pair's distance of its effector in ``final`` from
    its blended goal (blended from the effector in ``original``, see :func:`goals`); one
    FK of each motion per ``chunk`` frames that have pairs."""
    T = final.n_frames
    act = activity(contacts, T)
    err = np.zeros(len(act.frame))
    if not contacts:
        return act, err
    mpu = sk.metres_per_unit
    eff, slot = np.unique([sk.bone(c.effector) for c in contacts], return_inverse=True)
    slot = slot.ravel()
    start = np.concatenate([[0], np.cumsum([len(c.frames) for c in contacts])])
    target = np.concatenate([c.target for c in contacts])
    weight = np.concatenate([c.weights() for c in contacts])
    for a in range(0, T, chunk):
        b = min(T, a + chunk)
        lo, hi = act.offsets[a], act.offsets[b]
        if lo == hi:
            continue
        sl = slice(a, b)
        a_in = forward_kinematics(sk, original.root[sl], original.angles[sl]).end[:, eff] * mpu
        a_out = forward_kinematics(sk, final.root[sl], final.angles[sl]).end[:, eff] * mpu
        f, k = act.frame[lo:hi] - a, slot[act.contact[lo:hi]]
        e = start[act.contact[lo:hi]] + act.row[lo:hi]
        p = a_in[f, k]
        g = p + weight[e, None] * (target[e] - p)
        err[lo:hi] = np.linalg.norm(a_out[f, k] - g, axis=1)
    return act, err


def contact_errors(sk: Skeleton, original: Motion, final: Motion, contacts, chunk: int = 4096) -> np.ndarray:
    """(T,) [m] max distance of each active effector from its blended goal (0 where free):
    per frame the largest of :func:`per_contact_errors`."""
    act, err = _pair_errors(sk, original, final, contacts, chunk)
    out = np.zeros(final.n_frames)
    np.maximum.at(out, act.frame, err)
    return out


def per_contact_errors(sk: Skeleton, original: Motion, final: Motion, contacts, chunk: int = 4096) -> list:
    """[(K_c,) [m] per contact]: the distance of each contact's effector in ``final`` from its
    blended goal on each of the contact's ``frames`` (aligned with them).

    The goal is blended from the effector's position in ``original`` (see :func:`goals`).
    Stored per contact (O(T + N) for N active pairs), not as a (T, C) table: every foot
    plant is a contact of its own.
    """
    act, err = _pair_errors(sk, original, final, contacts, chunk)
    order = np.argsort(act.contact, kind="stable")  # per contact, in frame (= row) order
    return np.split(err[order], np.cumsum([len(c.frames) for c in contacts])[:-1]) if contacts else []


def contact_error_parts(sk: Skeleton, original: Motion, final: Motion, contacts, chunk: int = 4096) -> tuple:
    """(:func:`contact_errors`, :func:`per_contact_errors`) of ``final`` from one pass (one
    FK of each motion): ((T,) [m] per frame, [(K_c,) [m] per contact])."""
    act, err = _pair_errors(sk, original, final, contacts, chunk)
    per_frame = np.zeros(final.n_frames)
    np.maximum.at(per_frame, act.frame, err)
    order = np.argsort(act.contact, kind="stable")
    per_contact = np.split(err[order], np.cumsum([len(c.frames) for c in contacts])[:-1]) if contacts else []
    return per_frame, per_contact


def jitter(original: Motion, final: Motion, active: np.ndarray, contacts, sk: Skeleton) -> dict:
    """Frame-to-frame joint acceleration of the chain dofs, input vs output [deg/frame^2].

    Taken at frames t with t-1, t, t+1 in the clip where t is active (RMS and max).
    """
    T = final.n_frames
    if T < 3 or not contacts or not active[1:-1].any():
        return {}
    bones = sorted({b for c in contacts for b in sk.chain(c.start, c.effector)})
    mask = sk.dof_mask[bones]
    t = np.flatnonzero(active[1:-1]) + 1

    whole = len(t) == T - 2  # every inner frame active: slices instead of gathers
    near = None if whole else np.concatenate([t - 1, t, t + 1])

    def acc(m):
        if whole:
            a = m.angles[:, bones][:, mask]  # (T, K)
            d2 = a[2:] - 2 * a[1:-1] + a[:-2]
        else:
            a = m.angles[near][:, bones][:, mask].reshape(3, len(t), -1)  # frames t-1, t, t+1
            d2 = a[2] - 2 * a[1] + a[0]
        return np.degrees(np.abs(d2))

    ai, ao = acc(original), acc(final)
    return {
        "input_rms_acc_deg": float(np.sqrt(np.mean(ai**2))), "output_rms_acc_deg": float(np.sqrt(np.mean(ao**2))),
        "input_max_acc_deg": float(ai.max()), "output_max_acc_deg": float(ao.max()),
    }
