"""The warm-started passes after the first pass: keep neighbours on one IK branch.

The first pass solves every active frame from its input pose, all frames batched
(:func:`loop.solve_set`). The passes here solve some frames again, each from its input
pose plus the offsets (output - input) of neighbouring solutions, and keep a candidate
only where it converges (and, for the last three, steps less beyond its goals):

1. :func:`restart_unlimited` -- unconverged frames held inside an obstacle, started
   again from their solution without joint limits;
2. :func:`finish_from_neighbours` -- unconverged frames from a converged neighbour;
3. :func:`consistent_branches` -- at a jump between converged neighbours (another IK
   branch), the shorter run from the other run's frame at the jump;
4. :func:`smooth_steps` -- on blend ramps and between frames posing nearly the same
   problem, what still steps beyond its goals.
5. :func:`polish_steps` -- what still steps beyond its goals (a blend ramp, or a step
   and its neighbours), the frames solved at once for the smallest largest step
   (:mod:`.ramps`).

Every pass reads the clip's :class:`loop.Clip` (skeleton, input motion, contacts,
configuration, obstacles, activity), changes its :class:`loop.State` (the clip's
angles, errors, iterations and converged flags) in place and marks the frames it kept
in ``warm`` (T,) bool; candidates are :class:`loop.Trial` records of the frames solved
again only. Steps are
measured with :class:`continuity.Steps` (see docs/ik.md, "Continuity").
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from . import continuity, ramps
from .config import ContactTargets, blended_goal
from .loop import Clip, State, Trial, solve_set
from .metrics import active_clearance, contact_errors


#: iterations at most of a warm-started solve (a good start converges in a few)
WARM_ITERATIONS = 30


def _warm(clip: Clip) -> Clip:
    """The clip solved by a warm-started pass: at most WARM_ITERATIONS iterations a frame."""
    return clip._replace(config=replace(clip.config, max_iterations=min(clip.config.max_iterations, WARM_ITERATIONS)))


def _adopt(state: State, trial: Trial, frames, warm) -> None:
    """Copy ``frames`` of a warm-started ``trial`` into ``state`` and mark them in ``warm``."""
    i = trial.at(frames)
    for name in State._fields:
        getattr(state, name)[frames] = getattr(trial, name)[i]
    warm[frames] = True


def restart_unlimited(clip: Clip, state: State, warm: np.ndarray) -> None:
    """Unconverged frames that penetrate again, started from their solution without joint limits.

    Against an obstacle, the limits policy's range can hold a frame in a local minimum
    (the null space that would clear the bone runs into a bound); the solution without
    limits is often a pose from which the limited solve, clipped into range, converges.
    state, warm : as :func:`finish_from_neighbours`
    """
    act = clip.act
    todo = np.flatnonzero(act.active & ~state.converged)
    if len(todo):  # only the frames held inside an obstacle (a far target stays far)
        stuck = clip.motion.take(todo).with_changes(angles=state.angles[todo])
        todo = todo[active_clearance(clip.sk, stuck, clip.contacts, clip.obstacles, act.take(todo)) < 0]
    if not len(todo):
        return
    clip = _warm(clip)
    loose = solve_set(clip._replace(config=replace(clip.config, joint_limits="off")), todo)
    trial = solve_set(clip, todo, loose.angles)
    _adopt(state, trial, todo[trial.converged], warm)


#: [m] consecutive frames pose "nearly the same problem" when they have the same active
#: contacts and no goal moves more than this between them (warm starts pay there)
SIMILAR_GOAL_M = 0.03


def similar_neighbours(sk, contacts, act, p_in) -> np.ndarray:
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
        g0 = blended_goal(eff[f], w[k], ct.target[k])
        g1 = blended_goal(eff[f + 1], w[k + 1], ct.target[k + 1])
        near[f] &= np.linalg.norm(g1 - g0, axis=1) <= SIMILAR_GOAL_M
    return near


#: rounds of :func:`finish_from_neighbours` at most, and how far [frames] from its
#: anchor a frame may be to be tried in a round (the front moves that far per round)
FINISH_ROUNDS = 4
FINISH_REACH = 3


def finish_from_neighbours(clip: Clip, state: State, warm: np.ndarray, near: np.ndarray) -> None:
    """Solve unconverged frames again, warm-started from a converged neighbour's solution.

    A frame that did not converge from its input pose (a local minimum against an
    obstacle or a limit, a far target) often converges from the solution of a frame next
    to it: the pose it needs is close to its neighbour's. Each round, every unconverged
    active frame starts from its input pose plus the offsets (output - input) of the
    nearest converged frame in the same stretch of active frames, at most FINISH_REACH
    frames away (the other side's, once that one was tried); the frames that converge
    are kept and serve as anchors in the next round (at most FINISH_ROUNDS), so the
    converged region grows from both ends of a stretch the first pass left unfinished.

    state : changed in place; warm : (T,) bool, set where a kept solution came from a
        warm start; near : (T-1,) bool, see :func:`similar_neighbours` (frames f, f+1
        pose nearly the same problem); an anchor serves a frame only across a stretch
        of such transitions
    """
    angles, conv, motion = state.angles, state.converged, clip.motion
    T = motion.n_frames
    clip = _warm(clip)
    active = clip.act.active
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
        trial = solve_set(clip, frames, seeds)
        done = frames[trial.converged]
        _adopt(state, trial, done, warm)
        if not len(done):
            return  # no new anchor: the next round would try the same starts again


#: rounds of :func:`consistent_branches` at most, and the frames it may solve again in
#: all, as a fraction of the active frames (independent per-frame targets jump everywhere)
BRANCH_ROUNDS = 6
BRANCH_BUDGET = 0.5


def _span(frames: np.ndarray, T: int) -> slice:
    """The transitions (indices into a (T-1,) array) into, within and out of a run of frames."""
    return slice(max(int(frames[0]) - 1, 0), min(int(frames[-1]) + 1, T - 1))


def _beyond(excess: np.ndarray, frames: np.ndarray, T: int) -> float:
    """[m] :func:`continuity.beyond` of the transitions into, within and out of a run of frames."""
    return continuity.beyond(excess[_span(frames, T)])


def consistent_branches(clip: Clip, state: State, steps: continuity.Steps, near: np.ndarray) -> np.ndarray:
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
    :func:`similar_neighbours`) are solved again: between independent targets a
    different branch is no flip.

    state : the first pass's, changed in place
    steps : continuity.Steps of the motion in ``state``, kept up to date; near : (T-1,) bool
    returns : (T,) bool, the frames whose kept solution came from a warm start
    """
    angles, motion = state.angles, clip.motion
    T = motion.n_frames
    warm = np.zeros(T, dtype=bool)
    if T < 2:
        return warm
    good = state.converged & clip.act.active
    if not (near & good[:-1] & good[1:]).any():
        return warm  # no two converged neighbours pose the same problem: nothing to compare
    tried = set()
    budget = int(BRANCH_BUDGET * np.count_nonzero(good))
    clip = _warm(clip)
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
        trial = solve_set(clip, frames, seeds)
        if not _keep_better(steps, state, trial, spans, warm):
            break  # nothing got better this round: the jumps left are the solution's own
    return warm


#: rounds of the neighbour-mean starts in :func:`smooth_steps` at most (0: no smoothing
#: pass at all), and the frames it may solve again in all, as a fraction of the active frames
SMOOTH_ROUNDS = 2
SMOOTH_BUDGET = 0.5
#: [m] the neighbour-mean rounds go on while a round cuts the clip's summed excess by more than this
SMOOTH_GAIN_M = 0.001


def _row_at(ct: ContactTargets, f: int) -> int:
    """The row of contact ``ct`` on frame ``f`` (index into its arrays), -1 where inactive."""
    r = int(np.searchsorted(ct.frames, f))
    return r if r < len(ct.frames) and ct.frames[r] == f else -1


def weight_change(contacts, act, bad) -> tuple:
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


def smooth_steps(clip: Clip, state: State, steps: continuity.Steps, warm: np.ndarray, near: np.ndarray) -> None:
    """Solve again, from their neighbours' solutions, converged frames that still step
    beyond their goals (by more than continuity.TOLERANCE_M).

    Two kinds of start, each a frame's input pose plus offsets (output - input) of
    neighbours, each kept only where it converges and steps less beyond the goals:

    - On a blend ramp (a contact's weight falls from frame to frame), the frames from
      the step to the ramp's end, solved one after the other, each from the previous
      one's offsets scaled by the weight ratio: the solution leaves the window's IK branch
      gradually instead of jumping to the branch the input pose leads to.
    - On ramps and between frames that pose nearly the same problem (``near``, see
      :func:`similar_neighbours`; e.g. the swivel of a nearly straight limb turns fast
      while the body moves under a fixed target), the two frames of the step from the
      mean of their neighbours' offsets, even and odd frames in turn, at most
      SMOOTH_ROUNDS rounds.

    Steps between independent targets (every frame its own goal, at full weight) are
    left alone.

    state : changed in place; steps : its continuity.Steps, kept up to date; warm : (T,)
        bool, set where a solution is kept; near : (T-1,) bool
    """
    angles, motion, contacts, act = state.angles, clip.motion, clip.contacts, clip.act
    T = motion.n_frames
    good = state.converged & act.active
    bad = _steps_over(steps, good)
    if not len(bad) or SMOOTH_ROUNDS <= 0:
        return
    clip = _warm(clip)
    budget = int(SMOOTH_BUDGET * np.count_nonzero(good))
    # Ramps: a chain per (contact, direction), starting at the step nearest the window.
    changed, w0, w1 = weight_change(contacts, act, bad)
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
            trial = solve_set(clip, frames, seeds)
            solved.update(zip(frames.tolist(), trial.angles))
            trials.append(trial)
        _keep_better(steps, state, Trial.merge(trials), [np.sort(fr) for _, _, fr in chains], warm)
    # On ramps and between near frames: neighbour means, even and odd frames in turn.
    for _ in range(SMOOTH_ROUNDS):
        bad = _steps_over(steps, good)
        bad = bad[near[bad] | (weight_change(contacts, act, bad)[0] >= 0)]  # some weight changes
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
            trial = solve_set(clip, cand, seeds)
            _keep_better(steps, state, trial, [np.array([f]) for f in cand], warm)
        if steps.beyond() > before - SMOOTH_GAIN_M:
            return  # the rounds have stopped paying


#: steps solved again whole at most per clip and round (:func:`polish_steps`), frames at
#: most in one, and per round how many converged frames beside the ramp or step join it
POLISH_STEPS = 64
POLISH_FRAMES = 30
POLISH_REACH = (2, 0)
#: a step off the ramps is taken only inside a stretch of at least this many transitions
#: that pose nearly the same problem (a held target, a plant; not independent targets
#: that happen to lie close)
POLISH_STRETCH = 5


def _ramp_run(ct: ContactTargets, f: int) -> np.ndarray | None:
    """The frames of contact ``ct``'s blend ramp (consecutive frames with weight strictly
    between 0 and 1) that holds frame ``f`` or ``f + 1``; None when neither is on a ramp."""
    w = ct.weights()
    on = np.asarray(ct.frames)[(w > 0.0) & (w < 1.0)]
    if not len(on):
        return None
    runs = np.split(on, np.flatnonzero(np.diff(on) != 1) + 1)
    for run in runs:
        if run[0] <= f + 1 and f <= run[-1]:
            return run
    return None


def steady_stretches(near: np.ndarray) -> np.ndarray:
    """(T-1,) bool: the transitions of ``near`` (:func:`similar_neighbours`) in runs of at
    least POLISH_STRETCH in a row, frames posing nearly the same problem (a held target,
    a plant): where a step beyond the goals is not the goals' own."""
    label = continuity.run_labels(near)  # frames joined by such transitions share a label
    return near & (np.bincount(label)[label[:-1]] - 1 >= POLISH_STRETCH)


def polish_steps(clip: Clip, state: State, steps: continuity.Steps, warm: np.ndarray, near: np.ndarray) -> None:
    """Steps still beyond their goals, the frames around each solved all at once.

    For each transition between converged frames that steps beyond its goals by more
    than the tolerance, worst first: its frames -- the whole blend ramp when it lies on
    one (a contact's frames with weight strictly between 0 and 1), else the two frames
    of the step -- and up to POLISH_REACH converged frames beside them get the chain dofs
    that minimise their largest excess step with every contact met
    (:func:`ramps.minimax_ramp`, one group of contacts that move each other at a time).
    The result is taken as it is: a frame converged when every contact is within epsilon
    of its goal and no bone is inside a "bone" obstacle, as in the solver (whose own
    next step would move a bone by the obstacle's margin and undo the gain). A set of
    frames is kept where every frame converges, its transitions step less beyond their
    goals than now (:func:`_keep_better`) and no frame goes deeper into an obstacle than
    it is now. A second round, with no frames beside,
    takes what the first left (a smaller set is kept more often next to an obstacle).
    Only steps on a ramp or inside a steady stretch (POLISH_STRETCH transitions in a row
    between frames that pose nearly the same problem) are taken: between independent
    targets a step is the goals' own.

    state : changed in place; steps : its continuity.Steps, kept up to date; warm : (T,)
        bool, set where a solution is kept; near : (T-1,) bool, see :func:`similar_neighbours`
    """
    act, contacts = clip.act, clip.contacts
    T = act.n_frames
    good = state.converged & act.active
    steady = steady_stretches(near)
    tried = set()
    for reach in POLISH_REACH:
        bad = _steps_over(steps, good)
        changed = weight_change(contacts, act, bad)[0]
        keep = steady[bad] | (changed >= 0)
        bad, changed = bad[keep], changed[keep]
        if not len(bad) or POLISH_STEPS <= 0:
            return
        claimed = np.zeros(T, dtype=bool)
        runs = []
        order = np.argsort(-steps.excess[bad], kind="stable")  # the worst steps first
        for f, c in zip(bad[order].tolist(), changed[order].tolist()):
            ramp = _ramp_run(contacts[c], f) if c >= 0 else None
            a0, b0 = (f, f + 1) if ramp is None else (int(ramp[0]), int(ramp[-1]))
            a, b = a0, b0
            while a > max(a0 - reach, 0) and good[a - 1]:
                a -= 1
            while b < min(b0 + reach, T - 1) and good[b + 1]:
                b += 1
            run = np.arange(a, b + 1)
            if (a, b) in tried or len(run) > POLISH_FRAMES or claimed[run].any() or not good[run].all():
                continue
            tried.add((a, b))
            claimed[run] = True
            runs.append(run)
            if len(runs) >= POLISH_STEPS:
                break
        _polish(clip, state, steps, warm, runs)


def _polish(clip: Clip, state: State, steps: continuity.Steps, warm: np.ndarray, runs: list) -> None:
    """:func:`polish_steps` on the disjoint sets of frames ``runs`` ((K,) consecutive each)."""
    act, contacts = clip.act, clip.contacts
    seeds = {}
    for run in runs:
        polished = ramps.minimax_groups(clip, state.angles, steps.p_in, steps.allow, run)
        if polished is not None:
            seeds.update(zip(run.tolist(), polished))
    runs = [run for run in runs if int(run[0]) in seeds]
    if not runs:
        return
    frames = np.sort(np.concatenate(runs))
    angles = np.array([seeds[f] for f in frames.tolist()])
    # taken as it is (see the docstring); the iteration counts stay the solve's
    sub, sub_act = clip.motion.take(frames), act.take(frames)
    error = contact_errors(clip.sk, sub, sub.with_changes(angles=angles), contacts, act=sub_act).per_frame
    converged = error <= clip.config.epsilon
    if clip.obstacles:
        now = active_clearance(clip.sk, sub.with_changes(angles=state.angles[frames]), contacts, clip.obstacles,
                               sub_act)
        new = active_clearance(clip.sk, sub.with_changes(angles=angles), contacts, clip.obstacles, sub_act)
        deeper = np.minimum(new, 0.0) < np.minimum(now, 0.0)
        runs = [run for run in runs if not deeper[np.searchsorted(frames, run)].any()]
        if not runs:
            return
        if any(getattr(o, "repulsion", "bone") == "bone" for o in clip.obstacles):
            converged &= new >= 0.0
    trial = Trial(frames, angles, error, np.array(state.iterations[frames]), converged)
    _keep_better(steps, state, trial, runs, warm)


def _neighbour_mean(good, angles, original, frames) -> np.ndarray:
    """(F, J, 3) [rad] the mean of the ``good`` neighbours' offsets (``angles - original``,
    both (T, J, 3)) of ``frames`` (each has at least one)."""
    before, after = good[frames - 1], good[frames + 1]
    off_b, off_a = angles[frames - 1] - original[frames - 1], angles[frames + 1] - original[frames + 1]
    total = before[:, None, None] * off_b + after[:, None, None] * off_a
    return total / (before.astype(float) + after)[:, None, None]


def _keep_better(steps: continuity.Steps, state: State, trial: Trial, groups, warm: np.ndarray) -> int:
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
