"""The stability check: which solved frames to keep, which to roll back, and why (design section 4)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from .ik import continuity
from .settings import check_record, one_of, positive, setting
from .skeleton import Motion

ROLLBACKS = ("continuous", "original", "previous")
#: rounds of the continuous fallback at most (each round adds the frames whose fallback
#: or kept solution still jumps, then fills again)
FALLBACK_ROUNDS = 12
#: [m] a fallback may step this much more beyond its goals than the raw solution did
RAW_SLACK_M = 0.002
#: frames either side of a step beyond its goals solved with it; frames at most
#: in one window; rounds at most (:func:`_smooth_steps`)
SMOOTH_RADIUS = 5
SMOOTH_FRAMES = 30
SMOOTH_ROUNDS = 3
#: windows solved per round at most, the worst steps first (SciPy's SLSQP takes ~0.1-1 s a window)
SMOOTH_WINDOWS = 24


@dataclass(frozen=True)
class StabilityConfig:
    """The ``[stability]`` table.

    rollback : "continuous" (default: an unstable frame gets the stable neighbours'
        offsets from the input, interpolated, so the motion has no snap), "original"
        (it gets the input pose, as in the seed) or "previous" (the last stable output frame)
    max_jump_deg : [deg] largest allowed change of any dof from the previous output frame
    """

    SECTION: ClassVar[str] = "stability"

    rollback: str = setting("continuous", one_of(ROLLBACKS))
    max_jump_deg: float = setting(30.0, positive())

    def __post_init__(self):
        check_record(self)


@dataclass(frozen=True, eq=False)
class Checked:
    """The final output of a clip after the stability check.

    motion : final output motion, never NaN
    status : (T,) str, "ok" | "rolled_back" | "free"
    reason : (T,) str, "" when ok/free, else why the frame was rolled back
    error_m : (T,) float [m], contact error of the FINAL motion (0 where free)
    iterations : (T,) int
    min_clearance_m : (T,) float [m] of the FINAL motion (inf without obstacles)
    limit_violations : dof-frames of the final motion outside the range the limits policy allows
    fallback : (T,) bool, rolled-back frames that got the continuous fallback pose
    max_added_step_m : [m] largest step of the final motion beyond what its goals ask
        (:func:`retarget.ik.continuity.max_added_step`)
    max_added_step_frame : the frame f of that step (f -> f + 1), -1 when no step goes beyond
    contact_errors_m : [(K_c,) [m] per contact] the final motion's error on each of the
        contact's frames (``ik.contact_errors(...).per_contact``, measured with ``error_m``), or None
    """

    motion: Motion
    status: np.ndarray
    reason: np.ndarray
    error_m: np.ndarray
    iterations: np.ndarray
    min_clearance_m: np.ndarray
    limit_violations: int
    fallback: np.ndarray | None = None
    max_added_step_m: float = 0.0
    contact_errors_m: list | None = None
    max_added_step_frame: int = -1


def _fmt(x: float) -> str:
    return f"{x:.3g}"


def check(sk, original: Motion, solution, contacts, solver, stability: StabilityConfig, obstacles=()) -> Checked:
    """Keep stable solved frames, roll back the others, and say why (design section 4).

    A frame with an active contact is stable when every active contact is within
    ``solver.epsilon``, all values are finite, every chain dof is within the range the
    limits policy allows, no chain bone penetrates an obstacle, and no dof moved more
    than ``max_jump_deg`` from the previous output frame beyond what the input itself
    moved between the same two frames (so wrap-arounds in the data are not jumps). Unstable frames get the input
    pose (``original``) or the last output frame (``previous``). Frames without an
    active contact are the input (status "free").
    """
    from .ik.activity import activity
    from .ik.limits import allowed_range, column_limits, violations
    from .ik.metrics import active_clearance, contact_errors

    contacts, obstacles = list(contacts), list(obstacles)
    T = original.n_frames
    act = activity(contacts, T)  # sparse: one pair per active (frame, contact)
    active = act.active
    solved = solution.motion.angles  # read-only: shared, not copied (a long clip's angles are large)
    finite = np.isfinite(solved).all(axis=(1, 2)) & np.isfinite(solution.motion.root).all(axis=1)
    safe = solved if finite.all() else np.where(finite[:, None, None], solved, original.angles)
    cand = solution.motion if finite.all() else solution.motion.with_changes(angles=safe)
    reasons = [[] for _ in range(T)]

    def flag(mask, text):
        for t in np.flatnonzero(mask & active):
            reasons[t].append(text(t))

    flag(~finite, lambda t: "non-finite values")
    err, per_contact = contact_errors(sk, original, cand, contacts)
    err_bad = ~(err <= solver.epsilon)
    flag(err_bad, lambda t: f"error {_fmt(err[t])} m > epsilon {_fmt(solver.epsilon)} m")
    # Limits: the chain dofs of the contacts active on each frame.
    bones = sorted({b for c in contacts for b in sk.chain(c.start, c.effector)})
    var = np.array([(b, a) for b in bones for a in range(3) if sk.dof_mask[b, a]], dtype=np.int64).reshape(-1, 2)
    lim_bad = np.zeros((T, len(var)), bool)
    if len(var):
        chains = [set(sk.chain(c.start, c.effector)) for c in contacts]
        member = np.array([[vb in ch for vb in var[:, 0].tolist()] for ch in chains], bool)
        use = act.member_any(member)  # (T, n)
        q_in = original.angles[:, var[:, 0], var[:, 1]]
        lo, hi = allowed_range(column_limits(sk, var)[None], q_in, solver.joint_limits)

        def limit_mask(angles):
            return violations(angles[:, var[:, 0], var[:, 1]], lo, hi) & use

        lim_bad = limit_mask(safe)
        names = [f"{sk.names[b]} r{'xyz'[a]}" for b, a in var]
        flag(lim_bad.any(axis=1), lambda t: f"{names[int(np.argmax(lim_bad[t]))]} outside its allowed range")
    clr = np.full(T, np.inf)
    if obstacles and contacts:
        clr = active_clearance(sk, cand, contacts, obstacles, act)
        flag(clr < 0, lambda t: f"bone penetrates an obstacle by {_fmt(-clr[t])} m")
    static_ok = active & ~np.array([bool(r) for r in reasons])

    max_jump = np.radians(stability.max_jump_deg)
    vb, va = (var[:, 0], var[:, 1]) if len(var) else (np.zeros(0, int), np.zeros(0, int))
    moved = np.zeros((T, len(vb)))
    moved[1:] = np.abs(np.diff(original.angles[:, vb, va], axis=0))
    if stability.rollback == "continuous":
        bounds = (lo, hi) if len(var) else None
        def clearance_at(angles, frames):
            return active_clearance(sk, original.take(frames).with_changes(angles=angles[frames]), contacts,
                                    obstacles, act.take(frames))

        clear_at = clearance_at if obstacles and contacts else None
        from .ik.loop import Clip

        clip = Clip(sk, original, contacts, solver, obstacles, act)
        steps = solution.steps if finite.all() else None
        if steps is None or steps.original is not original:
            steps = continuity.Steps(sk, original, contacts, safe)
        out, ok, added = _continuous(steps, safe, static_ok, active, (vb, va), moved, max_jump,
                                     bounds, reasons, stability.max_jump_deg, clear_at, clip)
    else:
        out, ok = _snap(original, safe, static_ok, active, (vb, va), moved, max_jump, reasons, stability)
        added = continuity.worst_step(continuity.excess_steps(sk, original, original.with_changes(angles=out),
                                                              contacts))
    if out.flags.writeable and out.flags.owndata:
        out.flags.writeable = False  # the final motion takes it as it is (no copy)
    final = original.with_changes(angles=out)
    status = np.where(~active, "free", np.where(ok, "ok", "rolled_back")).astype(object)
    reason = np.array(["; ".join(r) if not k and a else "" for r, k, a in zip(reasons, ok, active)], dtype=object)
    if _same_pose(final, cand):  # nothing rolled back: the candidate's figures are the final motion's
        err_final, clr_final = err, clr
    else:
        err_final, per_contact = contact_errors(sk, original, final, contacts)
        clr_final = active_clearance(sk, final, contacts, obstacles, act) if obstacles and contacts else np.full(T, np.inf)
    n_viol = int(limit_mask(out).sum()) if len(var) else 0
    iterations = np.asarray(solution.iterations).copy()
    fallback = active & ~ok if stability.rollback == "continuous" else np.zeros(T, dtype=bool)
    return Checked(
        motion=final, status=status.astype(str), reason=reason.astype(str), error_m=err_final,
        iterations=iterations, min_clearance_m=clr_final, limit_violations=n_viol, fallback=fallback,
        max_added_step_m=added[0], max_added_step_frame=added[1], contact_errors_m=per_contact,
    )


def _same_pose(a: Motion, b: Motion) -> bool:
    """Whether two motions pose every frame alike (same dofs, bit for bit)."""
    def same(x, y):
        return (x is None and y is None) or (x is not None and y is not None and np.array_equal(x, y))
    return all(same(getattr(a, k), getattr(b, k)) for k in ("angles", "root", "translation", "stretch"))


def _snap(original, safe, static_ok, active, dofs, moved, max_jump, reasons, stability):
    """The seed's rollbacks: unstable frames get the input pose ("original") or the last
    stable output frame ("previous"); the jump rule runs frame by frame from the first
    violation, since each rollback changes the next frame's "previous".

    returns : angles (T, J, 3) [rad], ok (T,) bool
    """
    vb, va = dofs
    T = len(safe)
    out = np.where(static_ok[:, None, None], safe, original.angles)
    ok = static_ok.copy()
    if stability.rollback == "previous":
        out = _hold_previous(out, ok | ~active)
    jumps = np.zeros(T)
    if T > 1 and len(vb):
        jumps[1:] = (np.abs(np.diff(out[:, vb, va], axis=0)) - moved[1:]).max(axis=1)
    bad = ok & (jumps > max_jump)
    if bad.any():
        for t in range(int(np.argmax(bad)), T):
            if not ok[t]:
                if stability.rollback == "previous" and active[t] and t > 0:
                    out[t] = out[t - 1]
                continue
            if t > 0 and len(vb):
                j = (np.abs(out[t, vb, va] - out[t - 1, vb, va]) - moved[t]).max()
                if j > max_jump:
                    ok[t] = False
                    reasons[t].append(f"jump {np.degrees(j):.1f} deg > max_jump_deg {stability.max_jump_deg:g}")
                    out[t] = out[t - 1] if stability.rollback == "previous" else original.angles[t]
    return out, ok


def fill_offsets(solved: np.ndarray, original: np.ndarray, keep: np.ndarray) -> np.ndarray:
    """Frames not kept get the kept neighbours' offsets from the input, interpolated.

    solved, original : (T, J, 3) [rad]; keep : (T,) bool, frames whose ``solved`` pose stays
    returns : (T, J, 3) [rad]; frame f between kept frames L < f < R gets
        ``original[f] + (1 - t) (solved - original)[L] + t (solved - original)[R]``,
        t = (f - L) / (R - L); before the first or after the last kept frame, that
        frame's offset; the input where no frame is kept
    """
    T = len(keep)
    if keep.all():
        return np.array(solved)
    if not keep.any():
        return np.array(original)
    idx = np.arange(T)
    left = np.maximum.accumulate(np.where(keep, idx, -1))
    right = np.minimum.accumulate(np.where(keep, idx, T)[::-1])[::-1]
    gap = np.flatnonzero(~keep)
    L, R = left[gap], right[gap]
    L_ok, R_ok = L >= 0, R < T
    Lc, Rc = np.where(L_ok, L, R), np.where(R_ok, R, L)
    t = np.where(L_ok & R_ok, (gap - Lc) / np.maximum(Rc - Lc, 1), 0.0)
    out = np.array(solved)
    out[gap] = (original[gap] + (1.0 - t)[:, None, None] * (solved[Lc] - original[Lc])
                + t[:, None, None] * (solved[Rc] - original[Rc]))
    return out


def _run_sizes(ok: np.ndarray, linked: np.ndarray) -> np.ndarray:
    """(T,) int, the number of frames in each frame's run of kept frames joined by ``linked`` transitions."""
    label = continuity.run_labels(ok[:-1] & ok[1:] & linked)
    return np.bincount(label)[label]


def _continuous(steps, safe, static_ok, active, dofs, moved, max_jump, bounds, reasons, max_jump_deg,
                clear_at=None, clip=None):
    """The continuous fallback (design section 4): unstable frames get :func:`fill_offsets`
    from their stable neighbours (clipped into the limits policy's range), and frames whose
    kept solution or fallback still steps too far are added to the fallback, round after round.

    A transition steps too far when a chain dof jumps more than ``max_jump`` beyond the
    input's own change, or, next to a fallback frame, the motion steps more than
    continuity.TOLERANCE_M beyond its goals' change and more (by RAW_SLACK_M) than the
    solver's own solution did there. A step the solution itself takes is not the
    fallback's doing: a forearm swings further than the hand it places, a bone moving
    round an obstacle moves faster than the input; jumps between IK branches are the
    solver's to avoid (retarget.ik.passes). Of two kept frames the one in the shorter run of kept frames goes;
    next to a fallback frame the kept one goes (the fallback then spans more frames);
    between two fallback frames, the kept frames bounding that fallback stretch go.

    steps : continuity.Steps of the motion posed with ``safe`` (the solution, finite)
    clear_at : (angles (T, J, 3), frames (K,)) -> (K,) clearance [m] of those frames, or
        None without obstacles: a stable frame is not dropped for the continuity rule
        where its fallback would penetrate
    clip : the solve's :class:`ik.loop.Clip`: steps still beyond their goals are then
        solved a few frames at a time (:func:`_smooth_steps`)
    returns : angles (T, J, 3) [rad], ok (T,) bool (False: rolled back to the fallback),
        the largest step of the returned motion beyond its goals [m] and its frame
        (:func:`continuity.worst_step`)
    """
    vb, va = dofs
    T = len(safe)
    original = steps.original
    ok = static_ok.copy()
    raw = steps.excess
    idx = np.arange(T)
    excess = np.zeros(0)
    for rnd in range(FALLBACK_ROUNDS + 1):
        out = fill_offsets(safe, original.angles, ok | ~active)
        fb = np.flatnonzero(active & ~ok)
        if bounds is not None and len(fb):
            lo, hi = bounds
            out[fb[:, None], vb, va] = np.clip(out[fb[:, None], vb, va], lo[fb], hi[fb])
        if T < 2:
            break
        jump = np.zeros(T - 1)
        if len(vb):
            jump = (np.abs(np.diff(out[:, vb, va], axis=0)) - moved[1:]).max(axis=1)
        excess = steps.excess_with(fb, steps.ends(out, fb))
        near_fallback = (active & ~ok)[:-1] | (active & ~ok)[1:]
        steps_more = (excess > continuity.TOLERANCE_M) & (excess > raw + RAW_SLACK_M)
        bad = (jump > max_jump) & (active[:-1] | active[1:]) | steps_more & near_fallback
        if not bad.any() or rnd == FALLBACK_ROUNDS:
            break  # (the last round only measures the motion the drops before it made)
        size = _run_sizes(ok, ~bad)
        left = np.maximum.accumulate(np.where(ok | ~active, idx, -1))
        right = np.minimum.accumulate(np.where(ok | ~active, idx, T)[::-1])[::-1]
        drop = set()
        for f in np.flatnonzero(bad):
            a, b = ok[f], ok[f + 1]
            if a and b:
                drop.add(f + 1 if size[f + 1] <= size[f] else f)
            elif a or b:
                drop.add(f if a else f + 1)
            else:
                drop.update(int(g) for g in (left[f], right[f + 1]) if 0 <= g < T and ok[g])
        drop = [g for g in sorted(drop) if ok[g]]
        if drop and clear_at is not None:
            # A stable frame is not given up for smoothness alone where the fallback
            # would put a bone inside an obstacle: clear beats smooth.
            smooth_only = [g for g in drop if (k := _bad_step(g, bad)) is None or not jump[k] > max_jump]
            if smooth_only:
                trial = ok.copy()
                trial[drop] = False
                filled = fill_offsets(safe, original.angles, trial | ~active)
                inside = set(np.array(smooth_only)[clear_at(filled, np.array(smooth_only)) < 0].tolist())
                drop = [g for g in drop if g not in inside]
        if not drop:
            break
        for g in drop:
            k = _bad_step(g, bad)
            if k is None:  # it bounds a fallback stretch whose inside steps too far
                reasons[g].append("next to a fallback that steps beyond its goals (continuity)")
            elif jump[k] > max_jump:
                reasons[g].append(f"jump {np.degrees(jump[k]):.1f} deg > max_jump_deg {max_jump_deg:g}")
            else:
                reasons[g].append(f"steps {excess[k]:.3g} m beyond its goals next to frame "
                                  f"{k + 1 if k == g else k} (continuity)")
            ok[g] = False
    if clear_at is not None:
        fb = np.flatnonzero(active & ~ok)
        out, shares = _clear_fallback(out, original.angles, fb, clear_at)
        for f, share in zip(fb.tolist(), shares.tolist()):
            if share < 1.0:
                reasons[f].append(f"fallback keeps {share:.0%} of its offset to stay clear of an obstacle")
        if len(fb) and T > 1 and (shares < 1.0).any():
            excess = steps.excess_with(fb, steps.ends(out, fb))
    if clip is not None and T > 1 and (excess > continuity.TOLERANCE_M).any():
        out, excess = _smooth_steps(clip, steps, out, ok, active, excess, max_jump)
    return out, ok, continuity.worst_step(excess)


def _smooth_steps(clip, steps, out, ok, active, excess, max_jump):
    """Steps of the checked motion still beyond their goals, the frames around each solved
    at once (:func:`ik.ramps.minimax_ramp`): the largest excess step over a window of the
    active frames within SMOOTH_RADIUS of the step (windows that meet are one, up to
    SMOOTH_FRAMES frames) is minimised with the fallback frames' effectors free (they are
    rolled back: no goal to keep) and the kept frames' held where they are (within
    epsilon of their goals), within the limits policy's range, no dof's offset from the
    input changing by more than ``max_jump`` [rad] between two frames (or the motion's
    largest change there, if larger), no chain bone entering an obstacle it is clear of.
    Interpolated offsets cannot go round an obstacle, and between two different arm poses
    they can swing a bone further than either; a ramp with frames the solver could not
    finish is not the solve's to polish (its pass 4 takes converged frames only). Only
    steps next to a fallback frame, on a blend ramp or in a steady stretch are taken
    (between independent targets a step is the goals' own), at most SMOOTH_WINDOWS a
    round, the worst first.
    Up to SMOOTH_ROUNDS rounds, each on the steps the last one left; a window's result
    is used where it lowers its largest excess.

    out : (T, J, 3) [rad] the filled motion (changed in place); excess : (T-1,) [m] its
    steps beyond the goals
    returns : out, the excess of the returned motion
    """
    from .ik import ramps
    from .ik.passes import similar_neighbours, steady_stretches, weight_change

    T = len(out)
    fb = active & ~ok
    changed = np.flatnonzero(fb)
    steady = steady_stretches(similar_neighbours(clip.sk, clip.contacts, clip.act, steps.p_in))
    for rnd in range(SMOOTH_ROUNDS):
        # a step a window could not bring within the bound gets a wider one
        radius = min(SMOOTH_RADIUS << rnd, (SMOOTH_FRAMES - 2) // 2)
        bad = np.flatnonzero((excess > continuity.TOLERANCE_M) & (active[:-1] | active[1:]))
        # next to a fallback frame, on a blend ramp or in a steady stretch: between
        # independent targets a step is the goals' own (as in the solve's pass 4)
        bad = bad[fb[bad] | fb[bad + 1] | steady[bad] | (weight_change(clip.contacts, clip.act, bad)[0] >= 0)]
        bad = np.sort(bad[np.argsort(-excess[bad], kind="stable")[:SMOOTH_WINDOWS]])  # the worst
        windows = []
        for f in bad.tolist():
            a, b = f, f + 1
            a, b = (a, b) if active[a] and active[b] else (b, b) if active[b] else (a, a)
            while a > max(f - radius, 0) and active[a - 1]:
                a -= 1
            while b < min(f + 1 + radius, T - 1) and active[b + 1]:
                b += 1
            if windows and windows[-1][1] + 1 >= a:  # windows that meet are one ...
                if b - windows[-1][0] + 1 <= SMOOTH_FRAMES:
                    windows[-1] = (windows[-1][0], b)
                    continue
                a = windows[-1][1] + 2  # ... or keep a frame between them (each holds it fixed)
            if a <= b:
                windows.append((a, b))
        moved = []
        for a, b in windows:
            run = np.arange(a, b + 1)
            solved = ramps.minimax_groups(clip, out, steps.p_in, steps.allow, run, free=fb[run], jump_cap=max_jump)
            if solved is not None:
                out[run] = solved
                moved.extend(run.tolist())
        if not windows:
            break
        if moved:
            changed = np.union1d(changed, moved)
            excess = steps.excess_with(changed, steps.ends(out, changed))
    return out, excess


#: bisection steps for the share of a fallback's offset that keeps a frame clear
CLEAR_STEPS = 8


def _clear_fallback(out, original, fb, clear_at):
    """Fallback frames that penetrate an obstacle where their input pose is clear keep
    the largest share of their offset (``out - original``) that is clear, found by
    bisection (CLEAR_STEPS): a rolled-back frame never puts a bone into an obstacle the
    input kept clear of (clear beats smooth), yet it moves toward its neighbours as far
    as it can instead of snapping to the input pose.

    out, original : (T, J, 3) [rad]; fb : (K,) the fallback frames
    returns : angles (T, J, 3), share (K,) in [0, 1] of each fallback frame's offset kept
    """
    share = np.ones(len(fb))
    if not len(fb):
        return out, share
    pen = np.flatnonzero(clear_at(out, fb) < 0)
    if len(pen):
        pen = pen[clear_at(original, fb[pen]) >= 0]
    if not len(pen):
        return out, share
    frames = fb[pen]
    off = out[frames] - original[frames]
    lo, hi = np.zeros(len(frames)), np.ones(len(frames))
    trial = np.array(out)
    for _ in range(CLEAR_STEPS):
        mid = 0.5 * (lo + hi)
        trial[frames] = original[frames] + mid[:, None, None] * off
        clear = clear_at(trial, frames) >= 0
        lo, hi = np.where(clear, mid, lo), np.where(clear, hi, mid)
    trial[frames] = original[frames] + lo[:, None, None] * off
    share[pen] = lo
    return trial, share


def _bad_step(g: int, bad: np.ndarray) -> int | None:
    """The flagged transition into (preferred) or out of frame g, or None."""
    if g > 0 and bad[g - 1]:
        return g - 1
    if g < len(bad) and bad[g]:
        return g
    return None


def _hold_previous(out: np.ndarray, keep: np.ndarray) -> np.ndarray:
    """Replace frames not kept by the last kept frame before them (frame 0 keeps its own)."""
    idx = np.where(keep, np.arange(len(keep)), 0)
    np.maximum.accumulate(idx, out=idx)
    return out[idx]
