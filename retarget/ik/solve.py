"""The solve stage's entry: every frame with an active contact, the first pass and the warm-started passes.

Where each part lives (docs/ik.md gives the method):

- :mod:`.loop` -- the first pass: frames grouped by the chains of their active
  contacts, each group iterated in a working pool (:mod:`.pool`) with the steps of
  :mod:`.kernels`; every frame from its input pose;
- :mod:`.passes` -- the warm-started passes that keep neighbours on one IK branch;
- :mod:`.metrics` -- the figures of the result (clearance, jitter; contact errors for
  the check and the report).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from ..skeleton import Motion, Skeleton
from . import continuity, passes
from .activity import activity
from .config import ContactTargets, Solution, SolverConfig
from .loop import Clip, State, solve_set
from .metrics import active_clearance, jitter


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
    so the motion stays on one branch (see :mod:`.passes`).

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
        clip = Clip(sk, motion, contacts, config, obstacles, act)
        state = State(angles, error, iters, conv)
        solve_set(clip, np.flatnonzero(any_act), into=state)
        resolved = np.zeros(T, dtype=bool)
        if any(getattr(o, "repulsion", "bone") == "bone" for o in obstacles) and config.joint_limits != "off":
            passes.restart_unlimited(clip, state, resolved)
        if T > 1:
            p_in = continuity.bone_ends_m(sk, motion) if bone_ends is None else bone_ends
            near = passes.similar_neighbours(sk, contacts, act, p_in)
            passes.finish_from_neighbours(clip, state, resolved, near)
            steps = continuity.Steps(sk, motion, contacts, angles, p_in)
            resolved |= passes.consistent_branches(clip, state, steps, near)
            passes.smooth_steps(clip, state, steps, resolved, near)
            passes.polish_steps(clip, state, steps, resolved, near)
    out = motion.with_changes(angles=angles)
    clearance = np.full(T, np.inf)
    if obstacles and contacts:
        clearance = active_clearance(sk, out, contacts, obstacles, act)
    return Solution(
        motion=out, active=any_act, error_m=error, iterations=iters, converged=conv,
        min_clearance_m=clearance, jitter=jitter(motion, out, any_act, contacts, sk), warm_started=resolved,
        steps=steps,
    )
