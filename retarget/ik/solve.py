"""The batched IK solve: every active frame of a chunk iterated together.

Per frame the unknowns are the chain dofs ``q`` (n,), the residual is
``e = goal - p_effector`` stacked over the active contacts (3C,), and a step is

    pinv : dq = step * J^+ e                              (SVD pseudo-inverse)
    dls  : dq = step * J^T (J J^T + lambda^2 I)^-1 e,     lambda^2 = d^2 (1 - (s_min / 2d)^2)+

where ``s_min`` is the smallest singular value of ``J`` and ``d`` the base damping: far
from a singularity DLS is a Gauss-Newton step, near one it is damped smoothly. Both
come from one batched eigen-decomposition of the Gram matrix ``J J^T`` (3C x 3C).
After the step every dof is clipped into the range its limit policy allows; a dof
sitting on a bound whose descent ``J^T e`` points outward is dropped from the next
Jacobian. Frames stop independently (all contacts within epsilon, and no bone inside a
``bone``-mode obstacle); only unconverged frames keep iterating.

Frames are grouped by which contacts are active and solved in chunks of
``chunk_frames``; each frame starts from its input pose, so results do not depend on
the chunk size and windows blend in and out through ``ContactTargets.weight``.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from ..errors import RetargetError
from ..kinematics import forward_kinematics
from ..skeleton import Motion, Skeleton
from . import tasks
from .chains import Problem, build_problem
from .config import ContactTargets, Solution, SolverConfig
from .jacobian import base_from_pose, chain_fk, check_supported, contact_jacobian, point_jacobian
from .limits import allowed_range, column_limits, locked

#: [rad] largest change of any dof in one iteration (a trust region for far targets)
MAX_STEP_RAD = 0.5
#: relative cut-off of singular values in the pseudo-inverse
RCOND = 1e-8
#: a frame whose best error improved by less than STALL_FRACTION of its remaining
#: gap to epsilon within STALL_ITERATIONS iterations has stalled (an unreachable target
#: in practice): it stops, unconverged
STALL_FRACTION = 0.1
STALL_ITERATIONS = 8


def activity(contacts: Sequence[ContactTargets], T: int) -> tuple[np.ndarray, np.ndarray]:
    """Which contact is active on which frame.

    returns : active (T, C) bool, row (T, C) int = index into the contact's arrays (-1: inactive)
    """
    C = len(contacts)
    row = np.full((T, C), -1, dtype=np.int64)
    for c, ct in enumerate(contacts):
        if len(ct.frames) and ct.frames[-1] >= T:
            raise RetargetError(
                f"contact {ct.label}: frame {int(ct.frames[-1])} is beyond the clip's {T} frames"
            )
        row[ct.frames, c] = np.arange(len(ct.frames))
    return row >= 0, row


def goals(contacts, rows: np.ndarray, p_input_m: np.ndarray) -> np.ndarray:
    """Blended goals ``p_in + w (target - p_in)`` [m].

    rows : (F, C) int indices into each contact's arrays (all active)
    p_input_m : (F, C, 3) [m] the input effector positions
    returns : (F, C, 3) [m]
    """
    tgt = np.stack([ct.target[rows[:, c]] for c, ct in enumerate(contacts)], axis=1)
    w = np.stack([ct.weights()[rows[:, c]] for c, ct in enumerate(contacts)], axis=1)
    return p_input_m + w[..., None] * (tgt - p_input_m)


def gram_step(J: np.ndarray, e: np.ndarray, method: str, damping: float):
    """One least-squares step for every frame.

    J : (m, n, F) [file units / rad]; e : (m, F) [file units]; damping [file units]
    returns : dq (n, F) [rad], and (U (F, m, m), f (F, m)) with ``J^+ = J^T U diag(f) U^T``
    """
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
    return dq, (U, f)


def _nullspace_step(J, U, f, Jo, eo, dq1, damping):
    """Secondary task in the contacts' null space (task priority, damped).

    J : (m, n, F); Jo : (K, n, F) obstacle rows; eo : (K, F) [file units]; dq1 : (n, F)
    returns : dq2 (n, F)
    """
    Jf = J.transpose(2, 0, 1)  # (F, m, n)
    P = np.einsum("fmi,fik,fjk->fmj", Jf.transpose(0, 2, 1), U, U * f[:, None, :])  # (F, n, m) J^+
    n = Jf.shape[2]
    N = np.eye(n)[None] - P @ Jf  # (F, n, n)
    Jof = Jo.transpose(2, 0, 1)  # (F, K, n)
    Jt = Jof @ N
    r = eo.T - np.einsum("fkn,nf->fk", Jof, dq1)
    A = Jt @ Jt.transpose(0, 2, 1) + (damping**2 + 1e-12) * np.eye(Jt.shape[1])[None]
    z = np.linalg.solve(A, r[..., None])[..., 0]
    return np.einsum("fkn,fk->nf", Jt, z)


class _Chunk:
    """Per-frame state of the frames still iterating (frames last)."""

    def __init__(self, **arrays):
        self.__dict__.update(arrays)

    def take(self, keep):
        out = {}
        for k, v in self.__dict__.items():
            out[k] = v.take(keep) if hasattr(v, "take") and not isinstance(v, np.ndarray) else v[..., keep]
        return _Chunk(**out)


def _solve_chunk(sk: Skeleton, pr: Problem, motion: Motion, idx, contacts, rows, cfg: SolverConfig, obstacles):
    """Solve frames ``idx`` (all with the same active contacts). Returns per-frame arrays."""
    mpu = sk.metres_per_unit
    F = len(idx)
    pose = forward_kinematics(sk, motion.root[idx], motion.angles[idx])
    base = base_from_pose(sk, pr, pose)
    var = pr.variables
    q_in = motion.angles[idx][:, var[:, 0], var[:, 1]].T.copy()  # (n, F)
    lo, hi = allowed_range(column_limits(sk, var)[:, None, :], q_in, cfg.joint_limits)
    eff_bones = pr.bones[pr.effector_slot]
    p_in = pose.end[:, eff_bones] * mpu  # (F, C, 3) [m]
    goal = (goals(contacts, rows, p_in) / mpu).transpose(1, 2, 0)  # (C, 3, F) [file units]
    q = np.clip(q_in, lo, hi) if cfg.joint_limits == "clamp" else q_in.copy()
    hold = ~pr.free[:, None]
    lo = np.where(hold, q, lo)
    hi = np.where(hold, q, hi)

    bone_obs = [o for o in obstacles if getattr(o, "repulsion", "bone") == "bone"]
    seed_obs = [o for o in obstacles if getattr(o, "repulsion", "bone") == "seed"]
    chain_slots = tasks.chain_bones_with_length(sk, pr, pr.chain_bone_slots)
    contact_slots = [tasks.chain_bones_with_length(sk, pr, c) for c in pr.chain_slots]

    out_q = q.copy()
    out_err = np.full(F, np.inf)
    out_it = np.zeros(F, dtype=np.int64)
    out_ok = np.zeros(F, dtype=bool)
    best_score = np.full(F, np.inf)
    ref_score = np.full(F, np.inf)
    ref_it = np.zeros(F, dtype=np.int64)
    st = _Chunk(live=np.arange(F), q=q, lo=lo, hi=hi, goal=goal, base=base)
    eps_u = cfg.epsilon / mpu
    damp_u = cfg.damping / mpu
    C = pr.n_contacts
    it = 0
    while True:
        fk = chain_fk(pr, st.base, st.q)
        p = fk.end[pr.effector_slot]  # (C, 3, F)
        resid = st.goal - p
        err = np.sqrt((resid**2).sum(axis=1)).max(axis=0) * mpu  # (F,) [m]
        aim = resid
        pen = np.zeros_like(err)
        if obstacles:
            clr = tasks.min_clearance(obstacles, fk.start[chain_slots], fk.end[chain_slots], mpu)
            pen = np.maximum(-clr, 0.0)
            if seed_obs:
                aim = resid.copy()
                for c in range(C):
                    cl = tasks.closest_per_bone(seed_obs, fk.start[contact_slots[c]], fk.end[contact_slots[c]], mpu)
                    k = np.argmax(cl.violation, axis=0)
                    ff = np.arange(len(k))
                    v = np.maximum(cl.violation[k, ff], 0.0)
                    aim[c] += cl.normal[k, :, ff].T * (v / mpu)
        step_err = np.sqrt((aim**2).sum(axis=1)).max(axis=0) * mpu
        bone_pen = 0.0
        if bone_obs:
            bone_pen = np.maximum(-tasks.min_clearance(bone_obs, fk.start[chain_slots], fk.end[chain_slots], mpu), 0.0)
        finite = np.isfinite(err) & np.isfinite(st.q).all(axis=0)
        score = np.where(finite, err + pen, np.inf)
        live = st.live
        better = score < best_score[live]
        bl = live[better]
        best_score[bl] = score[better]
        out_q[:, bl] = st.q[:, better]
        out_err[bl] = err[better]
        out_it[bl] = it
        ok = finite & (step_err <= cfg.epsilon) & (np.asarray(bone_pen) <= 0.0)
        out_ok[live[ok]] = err[ok] <= cfg.epsilon
        ref = ref_score[live]
        gap = np.where(np.isfinite(ref), np.maximum(ref - cfg.epsilon, 0.0), 0.0)
        gain = np.isinf(ref) | (score < ref - STALL_FRACTION * gap)
        ref_score[live[gain]] = score[gain]
        ref_it[live[gain]] = it
        stalled = it - ref_it[live] >= STALL_ITERATIONS
        done = ok | ~finite | stalled | (it >= cfg.max_iterations)
        if done.all():
            break
        if done.any():
            keep = np.flatnonzero(~done)
            st = st.take(keep)
            fk = fk._replace(H=None, start=fk.start[..., keep], end=fk.end[..., keep], axes=fk.axes[..., keep])
            aim = aim[..., keep]
        Jm = contact_jacobian(pr, fk)  # (3C, n, F)
        e = aim.reshape(3 * C, -1)
        descent = np.einsum("ivf,if->vf", Jm, e)
        free = ~locked(st.q, st.lo, st.hi, descent)
        free &= pr.free[:, None]
        Jm *= free[None]
        dq, (U, f) = gram_step(Jm, e, cfg.method, damp_u)
        # A free dof on a bound that the step still pushes outward is dropped too, and
        # those frames' steps redone (one active-set pass).
        out = locked(st.q, st.lo, st.hi, dq) & free
        redo = np.flatnonzero(out.any(axis=0))
        if len(redo):
            free[:, redo] &= ~out[:, redo]
            Jr = Jm[..., redo] * free[None, :, redo]
            dq_r, (U_r, f_r) = gram_step(Jr, e[:, redo], cfg.method, damp_u)
            Jm[..., redo], dq[:, redo], U[redo], f[redo] = Jr, dq_r, U_r, f_r
        if bone_obs:
            cl = tasks.closest_per_bone(bone_obs, fk.start[chain_slots], fk.end[chain_slots], mpu)
            act = cl.violation > 0
            if act.any():
                Jp = point_jacobian(pr, fk, chain_slots, cl.point)  # (K, 3, n, F)
                Jo = np.einsum("kaf,kanf->knf", cl.normal, Jp) * (act[:, None] & free[None])
                eo = np.where(act, cl.violation, 0.0) / mpu
                dq = dq + _nullspace_step(Jm, U, f, Jo, eo, dq, damp_u)
        dq *= cfg.step
        big = np.abs(dq).max(axis=0)
        dq *= np.where(big > MAX_STEP_RAD, MAX_STEP_RAD / np.maximum(big, 1e-300), 1.0)
        st.q = np.clip(st.q + dq, st.lo, st.hi)
        it += 1
    # A frame ends at its best iterate; report its error and iteration count.
    out_ok &= out_err <= cfg.epsilon
    return out_q, out_err, out_it, out_ok


def solve(
    sk: Skeleton,
    motion: Motion,
    contacts: Sequence[ContactTargets],
    config: SolverConfig,
    obstacles: Sequence = (),
) -> Solution:
    """Solve every frame with an active contact; frames without one keep the input pose.

    sk, motion : the clip; contacts : resolved contacts (targets [m]); config : SolverConfig
    obstacles : objects with ``clearance(points_m) -> (dist, normal)``, ``threshold`` [m],
        ``repulsion`` ("bone" | "seed")
    returns : Solution (not converging is a result: ``converged`` False, ``error_m`` set)
    """
    contacts = list(contacts)
    obstacles = list(obstacles)
    T = motion.n_frames
    act, row = activity(contacts, T)
    angles = np.array(motion.angles)
    error = np.zeros(T)
    iters = np.zeros(T, dtype=np.int64)
    conv = np.ones(T, dtype=bool)
    any_act = act.any(axis=1)
    if contacts:
        for c in contacts:  # chains are checked before any frame is solved
            sk.chain(c.start, c.effector)
        patterns, which = np.unique(act[any_act], axis=0, return_inverse=True)
        frames_act = np.flatnonzero(any_act)
        for k, pat in enumerate(patterns):
            cs = [c for c, a in zip(contacts, pat) if a]
            ci = np.flatnonzero(pat)
            pr = build_problem(sk, [(c.start, c.effector) for c in cs])
            check_supported(sk, pr, motion)
            frames = frames_act[which.ravel() == k]
            for a in range(0, len(frames), config.chunk_frames):
                idx = frames[a : a + config.chunk_frames]
                q, err, it, ok = _solve_chunk(sk, pr, motion, idx, cs, row[idx][:, ci], config, obstacles)
                sub = angles[idx]
                sub[:, pr.variables[:, 0], pr.variables[:, 1]] = q.T
                angles[idx] = sub
                error[idx], iters[idx], conv[idx] = err, it, ok
    out = motion.with_changes(angles=angles)
    clearance = np.full(T, np.inf)
    if obstacles and contacts:
        clearance = active_clearance(sk, out, contacts, obstacles, act)
    return Solution(
        motion=out, active=any_act, error_m=error, iterations=iters, converged=conv,
        min_clearance_m=clearance, jitter=jitter(motion, out, any_act, contacts, sk),
    )


def active_clearance(sk, motion, contacts, obstacles, act=None) -> np.ndarray:
    """(T,) [m] min clearance over the chain bones of the contacts active on each frame.

    Frames with no active contact use every contact's chain bones.
    """
    T = motion.n_frames
    if act is None:
        act, _ = activity(contacts, T)
    chains = [sk.chain(c.start, c.effector) for c in contacts]
    bones = np.array(sorted({b for ch in chains for b in ch}), dtype=np.int64)
    per_bone = tasks.bone_clearances(sk, motion, bones, obstacles)  # (T, K)
    member = np.array([[b in set(ch) for b in bones] for ch in chains], dtype=bool)  # (C, K)
    use = (act.astype(np.int64) @ member.astype(np.int64)) > 0  # (T, K)
    use[~act.any(axis=1)] = True
    return np.where(use, per_bone, np.inf).min(axis=1) if len(bones) else np.full(T, np.inf)


def contact_errors(sk: Skeleton, original: Motion, final: Motion, contacts, chunk: int = 4096) -> np.ndarray:
    """(T,) [m] max distance of each active effector from its blended goal (0 where free)."""
    T = final.n_frames
    act, row = activity(contacts, T)
    out = np.zeros(T)
    if not contacts:
        return out
    mpu = sk.metres_per_unit
    eff = np.array([sk.bone(c.effector) for c in contacts])
    for a in range(0, T, chunk):
        sl = slice(a, min(T, a + chunk))
        a_in = forward_kinematics(sk, original.root[sl], original.angles[sl]).end[:, eff] * mpu
        a_out = forward_kinematics(sk, final.root[sl], final.angles[sl]).end[:, eff] * mpu
        for c, ct in enumerate(contacts):
            on = np.flatnonzero(act[sl, c])
            if not len(on):
                continue
            r = row[sl][on, c]
            g = a_in[on, c] + ct.weights()[r, None] * (ct.target[r] - a_in[on, c])
            d = np.linalg.norm(a_out[on, c] - g, axis=1)
            out[a + on] = np.maximum(out[a + on], d)
    return out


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

    def acc(m):
        a = m.angles[:, bones]
        d2 = (a[t + 1] - 2 * a[t] + a[t - 1])[:, mask]
        return np.degrees(np.abs(d2))

    ai, ao = acc(original), acc(final)
    return {
        "input_rms_acc_deg": float(np.sqrt(np.mean(ai**2))), "output_rms_acc_deg": float(np.sqrt(np.mean(ao**2))),
        "input_max_acc_deg": float(ai.max()), "output_max_acc_deg": float(ao.max()),
    }
