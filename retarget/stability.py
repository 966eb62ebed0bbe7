"""The stability check: which solved frames to keep, which to roll back, and why (design section 4)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .errors import ConfigError
from .skeleton import Motion

ROLLBACKS = ("original", "previous")


@dataclass(frozen=True)
class StabilityConfig:
    """The ``[stability]`` table.

    rollback : "original" (an unstable frame gets the input pose, as in the seed) or
        "previous" (it gets the last stable output frame)
    max_jump_deg : [deg] largest allowed change of any dof from the previous output frame
    """

    rollback: str = "original"
    max_jump_deg: float = 30.0

    def __post_init__(self):
        if self.rollback not in ROLLBACKS:
            raise ConfigError(
                "stability.rollback", f"unknown value {self.rollback!r}; choices: {', '.join(ROLLBACKS)}",
                value=self.rollback, choices=ROLLBACKS,
            )
        v = self.max_jump_deg
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not np.isfinite(v) or v <= 0:
            raise ConfigError("stability.max_jump_deg", f"must be a number > 0, got {v!r}", value=v)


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
    """

    motion: Motion
    status: np.ndarray
    reason: np.ndarray
    error_m: np.ndarray
    iterations: np.ndarray
    min_clearance_m: np.ndarray
    limit_violations: int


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
    from .ik.limits import allowed_range, column_limits, violations
    from .ik.solve import activity, active_clearance, contact_errors

    contacts, obstacles = list(contacts), list(obstacles)
    T = original.n_frames
    act, _ = activity(contacts, T)
    active = act.any(axis=1)
    solved = np.array(solution.motion.angles)
    finite = np.isfinite(solved).all(axis=(1, 2)) & np.isfinite(solution.motion.root).all(axis=1)
    safe = np.where(finite[:, None, None], solved, original.angles)
    cand = solution.motion.with_changes(angles=safe)
    reasons = [[] for _ in range(T)]

    def flag(mask, text):
        for t in np.flatnonzero(mask & active):
            reasons[t].append(text(t))

    flag(~finite, lambda t: "non-finite values")
    err = contact_errors(sk, original, cand, contacts)
    err_bad = ~(err <= solver.epsilon)
    flag(err_bad, lambda t: f"error {_fmt(err[t])} m > epsilon {_fmt(solver.epsilon)} m")
    # Limits: the chain dofs of the contacts active on each frame.
    bones = sorted({b for c in contacts for b in sk.chain(c.start, c.effector)})
    var = np.array([(b, a) for b in bones for a in range(3) if sk.dof_mask[b, a]], dtype=np.int64).reshape(-1, 2)
    lim_bad = np.zeros((T, len(var)), bool)
    if len(var):
        member = np.array([[vb in set(sk.chain(c.start, c.effector)) for vb in var[:, 0]] for c in contacts])
        use = (act.astype(np.int64) @ member.astype(np.int64)) > 0  # (T, n)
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

    out = np.where(static_ok[:, None, None], safe, original.angles)
    ok = static_ok.copy()
    if stability.rollback == "previous":
        out = _hold_previous(out, ok | ~active)
    max_jump = np.radians(stability.max_jump_deg)
    vb, va = (var[:, 0], var[:, 1]) if len(var) else (np.zeros(0, int), np.zeros(0, int))
    moved = np.zeros((T, len(vb)))
    moved[1:] = np.abs(np.diff(original.angles[:, vb, va], axis=0))
    jumps = np.zeros(T)
    if T > 1 and len(vb):
        jumps[1:] = (np.abs(np.diff(out[:, vb, va], axis=0)) - moved[1:]).max(axis=1)
    bad = ok & (jumps > max_jump)
    if bad.any():
        # Sequential from the first violation: each rollback changes the next frame's "previous".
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
    final = original.with_changes(angles=out)
    status = np.where(~active, "free", np.where(ok, "ok", "rolled_back")).astype(object)
    reason = np.array(["; ".join(r) if not k and a else "" for r, k, a in zip(reasons, ok, active)], dtype=object)
    err_final = contact_errors(sk, original, final, contacts)
    clr_final = active_clearance(sk, final, contacts, obstacles, act) if obstacles and contacts else np.full(T, np.inf)
    n_viol = int(limit_mask(out).sum()) if len(var) else 0
    iterations = np.asarray(solution.iterations).copy()
    return Checked(
        motion=final, status=status.astype(str), reason=reason.astype(str), error_m=err_final,
        iterations=iterations, min_clearance_m=clr_final, limit_violations=n_viol,
    )


def _hold_previous(out: np.ndarray, keep: np.ndarray) -> np.ndarray:
    """Replace frames not kept by the last kept frame before them (frame 0 keeps its own)."""
    idx = np.where(keep, np.arange(len(keep)), 0)
    np.maximum.accumulate(idx, out=idx)
    return out[idx]
