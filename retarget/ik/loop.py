"""The batched iteration: the frames of a working pool stepped together until each is done.

Per iteration, for every frame of the pool at once: chain FK from the frame's fixed
base, the residual ``e = goal - p_effector`` stacked over the active contacts (3C,),
the Jacobian with the dofs on a bound whose descent points outward dropped, one step
(:func:`kernels.gram_step`; plus, against ``bone``-mode obstacles, the secondary step
in the contacts' null space, :func:`kernels.secondary_step`), the trust region, and
the limits policy's range. Frames stop independently (all contacts within epsilon,
and no bone inside a ``bone``-mode obstacle; or stalled; or out of iterations) and
leave the pool; the next frames join once there is room (:mod:`retarget.ik.pool`).

Frames are grouped by the chains of their active contacts (:func:`solve_set`: the k-th
and the (k+1)-th plant of a foot are other contacts on the same bones, one group whose
frames differ only in their goals). Each frame starts from its input pose (or a given
seed) and is iterated on its own data only, so results do not depend on the chunk size.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from ..skeleton import Motion, Skeleton
from . import tasks
from .activity import Activity
from .chains import Problem, build_problem
from .config import SolverConfig
from .jacobian import chain_fk, check_supported, contact_jacobian, point_jacobian
from .kernels import gram_step, secondary_step
from .limits import outward
from .pool import admit

#: [rad] largest change of any dof in one iteration (a trust region for far targets)
MAX_STEP_RAD = 0.5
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
#: "bone" obstacles: every iteration a frame's pose is clear (no penetration) while its
#: contacts are not yet reached, the secondary task's target clearance shrinks by this
#: factor (from the obstacle's threshold down to FADE_FLOOR of it), so a margin the
#: null space cannot reach stops trading contact error for clearance
FADE = 0.7
FADE_FLOOR = 0.2
FADE_AFTER = 4
#: frames join the working pool once this fraction of chunk_frames is free (or all the rest fit)
ADMIT_FRACTION = 0.25


def solve_frames(sk: Skeleton, pr: Problem, motion: Motion, frames, contacts, rows, cfg: SolverConfig, obstacles,
                 seed=None):
    """Solve ``frames`` (all with the same active contacts); per-frame results.

    A pool of at most ``cfg.chunk_frames`` frames iterates together; frames leave it when
    done and the next ones join once there is room, so the slow tail of one batch is
    iterated together with the next batch. Every frame's iterates depend on that frame only.
    contacts, rows : the goals (:func:`pool.goals`); rows (N, C) int, each contact's row of every frame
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
            new = admit(sk, pr, pre, motion, frames[sel], sel, contacts, rows[sel], cfg,
                        None if seed is None else seed[:, sel])
            st = new if st is None or st.size == 0 else st.join(new)
            nxt = sel[-1] + 1
        if st is None or st.size == 0:
            break
        q, lo, hi, best_q, lo_on, hi_on = st.q, st.lo, st.hi, st.best_q, st.lo_on, st.hi_on
        it = st.iterations
        fk = chain_fk(pr, st.base, q)
        resid = st.goal - fk.end[pr.effector_slot]  # (C, 3, F)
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
            np.copyto(st.fade, np.maximum(st.fade * FADE, FADE_FLOOR), where=fading)
        finite = np.isfinite(err) & np.isfinite(q).all(axis=0)
        ok &= finite
        score = np.where(finite, score, np.inf)
        better = score < st.best
        np.copyto(st.best, score, where=better)
        np.copyto(st.best_err, err, where=better)
        np.copyto(st.best_it, it, where=better)
        np.copyto(best_q, q, where=better)
        # stalled: no gain of STALL_FRACTION of the gap to epsilon in STALL_ITERATIONS
        ref = st.ref
        gain = score < ref - STALL_FRACTION * np.maximum(ref - eps, 0.0)
        np.copyto(ref, score, where=gain)
        np.copyto(st.ref_it, it, where=gain)
        # ... and, while a bone penetrates, no gain of PEN_PROGRESS_M in clearance either
        # (once the contact has converged the null space clears slowly, but it clears)
        pen_gain = pen < st.pen_ref - PEN_PROGRESS_M
        np.copyto(st.pen_ref, pen, where=pen_gain)
        np.copyto(st.pen_it, it, where=pen_gain)
        stalled = (it - st.ref_it >= STALL_ITERATIONS) & ((pen <= 0.0) | (it - st.pen_it >= STALL_ITERATIONS))
        # A "dls" frame within epsilon takes one more step (unless already within POLISH
        # of it; "pinv" stops at epsilon, as the seed did): frames that stop anywhere
        # inside epsilon make a held point wander by up to epsilon from frame to frame;
        # one Gauss-Newton step near the solution shrinks that by an order of magnitude.
        first_ok = st.first_ok
        np.copyto(first_ok, it, where=ok & (first_ok < 0))
        settled = ok & ((step_err <= polish * eps) | ((first_ok >= 0) & (it > first_ok)))
        done = settled | ~finite | stalled | (it >= cfg.max_iterations)
        if np.count_nonzero(done):
            fin = np.flatnonzero(done)
            g = st.frame[fin]
            out_q[:, g] = best_q[:, fin]
            out_err[g] = st.best_err[fin]
            out_it[g] = st.best_it[fin]
            out_ok[g] = ok[fin] & (err[fin] <= eps)
            keep = np.flatnonzero(~done)
            st = st.take(keep)
            if not len(keep):
                continue
            q, lo, hi, lo_on, hi_on = st.q, st.lo, st.hi, st.lo_on, st.hi_on
            fk = fk._replace(H=None, start=fk.start[..., keep], end=fk.end[..., keep], axes=fk.axes[..., keep])
            aim = aim[..., keep]
            if near is not None:
                near = tasks.Closest(*(x[..., keep] for x in near))
        Jm = contact_jacobian(pr, fk)  # (3C, n, F)
        e = aim.reshape(3 * C, -1)
        at_lo = q <= lo_on
        at_hi = q >= hi_on
        descent = np.einsum("ivf,if->vf", Jm, e)
        free = ~outward(at_lo, at_hi, descent)
        if held is not None:
            free &= held
        Jm *= free[None]
        dq = gram_step(Jm, e, cfg.method, damp_u)
        # A free dof on a bound that the step still pushes outward is dropped too, and
        # those frames' steps redone (one active-set pass).
        out = outward(at_lo, at_hi, dq) & free
        if out.any():
            redo = np.flatnonzero(out.any(axis=0))
            free[:, redo] &= ~out[:, redo]
            Jr = Jm[..., redo] * free[None, :, redo]
            dq_r = gram_step(Jr, e[:, redo], cfg.method, damp_u)
            Jm[..., redo], dq[:, redo] = Jr, dq_r
        dq2 = sub = None
        if bone_obs:
            cl = near
            # the faded target clearance: violation = fade * threshold - dist
            viol = cl.violation - (1.0 - st.fade) * (cl.violation + cl.dist)
            sub = np.flatnonzero((viol > 0).any(axis=0))
            if len(sub):
                act = viol[:, sub] > 0
                fks = fk._replace(H=None, start=fk.start[..., sub], end=fk.end[..., sub], axes=fk.axes[..., sub])
                Jp = point_jacobian(pr, fks, chain_slots, cl.point[..., sub])  # (K, 3, n, F')
                Jo = np.einsum("kaf,kanf->knf", cl.normal[..., sub], Jp) * act[:, None]
                eo = np.where(act, viol[:, sub], 0.0) / mpu
                fs = free[:, sub] & ~(at_lo[:, sub] | at_hi[:, sub])  # dofs the secondary may move
                dq2 = secondary_step(Jm[..., sub], Jo, eo, dq[:, sub], damp_u, fs,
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
        st.iterations[...] += 1
    # A frame ends at its best iterate; report its error and iteration count.
    out_ok &= out_err <= eps
    return out_q, out_err, out_it, out_ok


class Clip(NamedTuple):
    """One clip's solve: what every solve of some of its frames reads (the passes solve
    frames of the same clip again and again, with another ``config``).

    sk, motion : the skeleton and the input motion; contacts : list of ContactTargets;
    config : SolverConfig; obstacles : list of Obstacle; act : the contacts'
    :class:`Activity` on ``motion``'s frames
    """

    sk: Skeleton
    motion: Motion
    contacts: list
    config: SolverConfig
    obstacles: list
    act: Activity


class State(NamedTuple):
    """The solution of a whole clip so far, written in place by the first pass and the passes.

    angles : (T, J, 3) [rad]; error : (T,) [m]; iterations : (T,) int; converged : (T,) bool
    (frames without an active contact: the input pose, 0, 0, True)
    """

    angles: np.ndarray
    error: np.ndarray
    iterations: np.ndarray
    converged: np.ndarray


class Trial(NamedTuple):
    """Solutions of some frames of a clip (a pass's candidates; never a whole-clip copy),
    with :class:`State`'s fields for those frames only.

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
    def merge(trials) -> "Trial":
        """One trial of the frames of several (disjoint) ones."""
        order = np.argsort(np.concatenate([t.frames for t in trials]), kind="stable")
        return Trial(*(np.concatenate(parts)[order] for parts in zip(*trials)))


def _patterns(cid: np.ndarray):
    """Distinct rows of ``cid`` (K, M) int (the contacts active on each frame, padded with
    -1; see :meth:`Activity.table`), and each row's pattern index (K,)."""
    patterns, which = np.unique(cid, axis=0, return_inverse=True)
    return patterns, which.ravel()


def solve_set(clip: Clip, frames, seeds=None, into: State | None = None) -> Trial | None:
    """Solve ``frames`` of ``clip`` (sorted; each has an active contact), grouped by active contacts.

    seeds : (F, J, 3) [rad] where each frame's chain dofs start (None: the input)
    into : the :class:`State` to write the results into (the first pass), or None: they
        are returned as a :class:`Trial` (dofs off the frame's chains keep the input's
        values, as everywhere)
    """
    sk, motion, contacts, config, obstacles, act = clip
    frames = np.asarray(frames)
    F = len(frames)
    trial = None
    if into is None:
        trial = Trial(frames, np.array(motion.angles[frames]), np.zeros(F), np.zeros(F, np.int64), np.ones(F, bool))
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
        q, err, it, ok = solve_frames(sk, pr, motion, fr, goals_of, own, config, obstacles, seed)
        angles[at[:, None], vb, va] = q.T
        error[at], iters[at], conv[at] = err, it, ok
    return trial


class _Goal(NamedTuple):
    """One chain slot's goals over a set of frames (row i = the i-th frame), in the shape
    :func:`pool.goals` reads a ContactTargets: ``effector``, ``target`` (F, 3) [m], ``weights()``."""

    effector: str
    target: np.ndarray
    weight: np.ndarray

    def weights(self) -> np.ndarray:
        return self.weight
