"""Ramp polish: the frames of a blend ramp solved together for the smallest bone-end step.

A contact eased in or out over a few frames asks its effector to move by the change of
its blended goal; the other bone ends its chain moves (the elbow as the arm
straightens, the fingers as the hand turns) can move more. The frame-by-frame passes
(:mod:`.passes`) solve one frame at a time from its neighbours' offsets; on a fast ramp
(5 frames easing a 30 cm offset: the goal moves 10 cm a frame) that leaves steps a
centimetre or two beyond the goal's, where every frame of the ramp has to give way a
little. This module solves the K frames of one ramp (or of a step and the frames beside
it) at once, the frames around them fixed:

    minimise    t + REGULARISE |q - q_start|^2
    over        the chain dofs q_f of the K frames, and t  [m]
    subject to  p_c(q_f) = p_c(q_start_f)                 every active contact c, every frame f
                |d_j(s)| <= allow(s) + t,  t >= 0         every bone end j the chains move, every
                                                          transition s into, within and out of the frames
                |jump_v(s)| <= cap                        every chain dof v, every transition s
                lo_f <= q_f <= hi_f                       the limits policy's range

(the effectors stay where the start -- converged, within epsilon of the goals -- has
them), with ``d_j(s)`` the bone end's added step (output step - input step), ``allow(s)`` the
goals' own change (:mod:`.continuity`), ``jump_v(s)`` the dof's change beyond the
input's and ``cap`` the start's largest jump or JUMP_FLOOR_RAD (10 deg) if larger (so
the check's ``max_jump_deg`` rule, 30 deg by default, holds for the result where it held
for the start, for any setting of at least 10 deg): ``t`` is the largest excess of the ramp. With obstacles, no chain bone enters
one it was clear of, or goes deeper into one it was in (clearance and its gradient from
the engine the solver and the report use). SciPy's SLSQP solves it with exact gradients
(Jacobian columns ``a_v x (p_j - r_v)``); the result is used only when it lowers the
largest excess and meets every goal within epsilon and every constraint above (SLSQP
stops where it is after MAX_ITERATIONS).
"""

from __future__ import annotations

import numpy as np

from ..kinematics import dof_table, motion_fk
from .chains import build_problem
from .config import blended_goal
from .continuity import TOLERANCE_M
from .jacobian import chain_fk, root_base, shifts_bones
from .limits import allowed_range, column_limits
from .tasks import search_cutoff

#: [1/m] the constraints are posed in centimetres (and cm^2): SLSQP's tolerances are absolute
SCALE = 100.0
#: [cm / rad^2] pull toward the start (keeps the problem well posed where the largest step
#: does not decide a dof)
REGULARISE = 1e-3
#: SLSQP iterations at most per ramp (the results on the CMU cases settle within ~15)
MAX_ITERATIONS = 20
#: ... and per window of the stability check (``free`` frames: a fallback's filled start is
#: often far from the result, 20 iterations left its constraints broken)
CHECK_ITERATIONS = 60
#: [m] a result must lower the ramp's largest excess by this much to be used
GAIN_M = 1e-4
#: [rad] the dofs may always jump this much beyond the input's change (a third of the
#: check's default max_jump_deg, 30): the start's largest jump is often the one to trade
JUMP_FLOOR_RAD = float(np.radians(10.0))
#: [m] and [rad] SLSQP's rows keep a bone this much clear of an obstacle and a dof this
#: much within its jump cap: stopped at its iteration limit it can leave a constraint
#: broken by a few 1e-6, and a bone 1 nm inside an obstacle is inside for the check
CLEAR_MARGIN_M = 1e-5
JUMP_MARGIN_RAD = 1e-5
#: a ramp is polished only where every frame leaves its contacts at least this many
#: degrees of freedom (a planted heel and toe leave a leg one: nothing to trade)
MIN_FREEDOM = 1


def _fk_of(sk, motion, idx: np.ndarray, bones: np.ndarray, var: np.ndarray):
    """A function of the angles (L, J, 3) [rad] of frames ``idx``: the ends and the starts
    of ``bones`` ((M,) int) (L, M, 3) each [m], the world axes of the columns ``var``
    ((n, 2) bone, axis) (L, n, 3) and the starts of their bones (L, n, 3) [m].

    It poses only the bones on the root paths of ``bones`` (a chain FK from the root),
    unless the motion shifts or stretches one of them (then the skeleton's full FK).
    """
    mpu = sk.metres_per_unit
    pr = build_problem(sk, [("root", sk.names[int(b)]) for b in bones])
    if shifts_bones(sk, pr, motion):
        column = {d: i for i, d in enumerate(dof_table(sk))}
        cols = np.array([column[(int(b), int(a))] for b, a in var], dtype=np.int64)

        def full(angles):
            p = motion_fk(sk, motion, with_axes=True, frames=idx, angles=angles)
            return p.end[:, bones] * mpu, p.start[:, bones] * mpu, p.axes[:, cols], p.start[:, var[:, 0]] * mpu

        return full
    slot = {int(b): i for i, b in enumerate(pr.bones)}
    column = {(int(b), int(a)): i for i, (b, a) in enumerate(pr.variables)}
    ends = np.array([slot[int(b)] for b in bones], dtype=np.int64)
    cols = np.array([column[(int(b), int(a))] for b, a in var], dtype=np.int64)
    starts = np.array([slot[int(b)] for b in var[:, 0]], dtype=np.int64)
    base = root_base(sk, motion.root[idx])
    pb, pa = pr.variables[:, 0], pr.variables[:, 1]

    def chain(angles):
        p = chain_fk(pr, base, np.ascontiguousarray(angles[:, pb, pa].T))
        return (p.end[ends].transpose(2, 0, 1) * mpu, p.start[ends].transpose(2, 0, 1) * mpu,
                p.axes[cols].transpose(2, 0, 1), p.start[starts].transpose(2, 0, 1) * mpu)

    return chain


class _Ramp:
    """One ramp's problem: its fixed data and the functions SLSQP reads (of x = (q.ravel(), t))."""

    def __init__(self, clip, angles, p_in, allow, frames, members, start, free=None, jump_cap=None):
        sk, motion, contacts, config, _, act = clip
        T, K = motion.n_frames, len(frames)
        free = np.zeros(K, bool) if free is None else np.asarray(free, bool)
        cid, rows = act.table(frames)
        cid = np.where(np.isin(cid, list(members)), cid, -1)  # the group's contacts only
        self.n_active = (cid >= 0).sum(axis=1)  # (K,) contacts on each frame
        chains = sorted({(contacts[c].start, contacts[c].effector) for c in cid.ravel().tolist() if c >= 0})
        pr = build_problem(sk, chains)
        var = pr.variables[pr.free]
        self.vb, self.va = var[:, 0], var[:, 1]
        self.K, self.n = K, len(var)
        # a variable moves bone end j when its bone is j or one of j's ancestors
        moves = np.array([[int(b) in sk.ancestors(j) for j in range(sk.n_bones)] for b in self.vb],
                         dtype=bool).reshape(self.n, sk.n_bones)
        moved = np.flatnonzero(moves.any(axis=0))
        self.moves = moves[:, moved]  # (n, M)
        lead = 1 if frames[0] > 0 else 0
        idx = np.arange(frames[0] - lead, min(int(frames[-1]) + 2, T))  # the frames and fixed neighbours
        self.here = np.arange(lead, lead + K)  # the frames' rows in idx
        self.work = np.array(angles[idx])
        if start is not None:
            self.work[self.here] = start
        self.fk = _fk_of(sk, motion, idx, moved, var)
        # obstacles: the chains' bones (of some length, moved by the dofs) kept out of them
        self.obstacles = list(clip.obstacles)
        on_chain = {b for ch in chains for b in sk.chain(*ch)}
        self.segs = np.array([i for i, b in enumerate(moved.tolist()) if b in on_chain and sk.length[b] > 0],
                             dtype=np.int64)  # indices into ``moved``
        self.cutoff = search_cutoff(self.obstacles) if self.obstacles else None
        q_in = motion.angles[idx][:, self.vb, self.va]  # (L, n) [rad]
        self.lo, self.hi = allowed_range(column_limits(sk, var)[None], q_in[self.here], config.joint_limits)
        self.q0 = np.clip(self.work[self.here][:, self.vb, self.va], self.lo, self.hi)  # (K, n)
        # on each frame only the chains of the contacts active there move (as in the solve:
        # dofs off a frame's chains keep their values)
        self.freedom = np.zeros(K, np.int64)  # (K,) free dofs beyond the contacts' 3 rows each
        for k in range(K):
            bones = {b for c in cid[k].tolist() if c >= 0 for b in sk.chain(contacts[c].start, contacts[c].effector)}
            held = np.array([int(b) not in bones for b in self.vb], dtype=bool)
            self.lo[k, held] = self.hi[k, held] = self.q0[k, held]
            held_rows = 0 if free[k] else 3 * self.n_active[k]
            self.freedom[k] = np.count_nonzero(~held) - held_rows if self.n_active[k] else MIN_FREEDOM
        # jump_v(s) = (offset on row s+1) - (offset on row s), offsets from the input: a
        # constant on the fixed rows, q - q_in on the variable rows; jumps @ x + jump0
        off = self.work[:, self.vb, self.va] - q_in
        self.cap = max(float(np.abs(np.diff(off, axis=0)).max()) if len(off) > 1 else 0.0,
                       JUMP_FLOOR_RAD if jump_cap is None else jump_cap)
        off[self.here] = -q_in[self.here]
        self.jump0 = np.diff(off, axis=0).ravel()
        L, n = len(idx), self.n
        jumps = np.zeros((L - 1, n, K * n + 1))
        v = np.arange(n)
        for k, row in enumerate(self.here.tolist()):
            if row >= 1:
                jumps[row - 1, v, k * n + v] += 1.0
            if row < L - 1:
                jumps[row, v, k * n + v] -= 1.0
        self.jumps = jumps.reshape(-1, K * n + 1)
        # contact rows: (frame row k, index of the effector in ``moved``, goal [m])
        slot = {int(b): i for i, b in enumerate(moved)}
        eq = [(k, slot[sk.bone(contacts[c].effector)],
               blended_goal(p_in[f, sk.bone(contacts[c].effector)], contacts[c].weights()[r], contacts[c].target[r]))
              for k, f in enumerate(frames.tolist()) if not free[k]
              for c, r in zip(cid[k].tolist(), rows[k].tolist()) if c >= 0]
        self.eq_k = np.array([k for k, _, _ in eq], dtype=np.int64)
        self.eq_m = np.array([m for _, m, _ in eq], dtype=np.int64)
        self.goal = np.array([g for _, _, g in eq]).reshape(-1, 3)
        self.hold = self.goal  # where the equality rows hold the effectors (minimax_ramp: the start's)
        self.p_in = p_in[idx][:, moved]  # (L, M, 3) [m]
        self.allow = allow[idx[:-1]]  # (L-1,) the transitions idx[s] -> idx[s] + 1
        self._memo = (None, None)

    def pose(self, x: np.ndarray):
        """Bone ends (L, M, 3) [m] and Jacobians (K, M, 3, n) [m / rad] at ``x``."""
        key = x.tobytes()
        if self._memo[0] != key:  # SLSQP asks for values and gradients at the same x
            K, n, here = self.K, self.n, self.here
            self.work[here[:, None], self.vb, self.va] = x[:-1].reshape(K, n)
            end, start, axes, joints = self.fk(self.work)
            jac = np.cross(axes[here][:, None], end[here][:, :, None] - joints[here][:, None])  # (K, M, n, 3)
            jac *= self.moves.T[None, :, :, None]
            self._memo = key, (end, jac.transpose(0, 1, 3, 2), self._clearance(start, end, axes, joints))
        return self._memo[1][:2]

    def _clearance(self, start, end, axes, joints):
        """The chain bones' clearance (K, S) [m] and its gradient (K, S, n) [m / rad] (None without obstacles)."""
        if not self.obstacles or not len(self.segs):
            return None
        from ..obstacles.segments import bone_clearance  # (loaded by the obstacles already)

        here, segs = self.here, self.segs
        r = bone_clearance(start[here][:, segs], end[here][:, segs], self.obstacles, cutoff=self.cutoff)
        # d dist / d q_v = normal . (a_v x (point - r_v)) for the dofs that move the bone
        arm = r.point[:, :, None] - joints[here][:, None]  # (K, S, n, 3)
        grad = np.einsum("ksi,ksni->ksn", r.normal, np.cross(axes[here][:, None], arm))
        grad *= self.moves.T[segs][None]
        return r.clearance, grad

    def clearance(self, x: np.ndarray):
        """:meth:`_clearance` at ``x``."""
        self.pose(x)
        return self._memo[1][2]

    def steps(self, x: np.ndarray) -> np.ndarray:
        """(L-1, M, 3) [m] the bone ends' added steps at ``x``."""
        off = self.pose(x)[0] - self.p_in
        return off[1:] - off[:-1]

    def excess(self, x: np.ndarray) -> float:
        """[m] the largest excess at ``x`` (t not read)."""
        return float((np.linalg.norm(self.steps(x), axis=2) - self.allow[:, None]).max())

    def contact_error(self, x: np.ndarray) -> float:
        """[m] the largest distance of an effector from its goal at ``x``."""
        if not len(self.eq_k):
            return 0.0
        end = self.pose(x)[0]
        return float(np.linalg.norm(end[self.here[self.eq_k], self.eq_m] - self.goal, axis=1).max())

    def eq(self, x):
        end = self.pose(x)[0]
        return ((end[self.here[self.eq_k], self.eq_m] - self.hold) * SCALE).ravel()

    def eq_jac(self, x):
        jac = self.pose(x)[1]
        K, n = self.K, self.n
        out = np.zeros((len(self.eq_k), 3, K * n + 1))
        for i, (k, m) in enumerate(zip(self.eq_k.tolist(), self.eq_m.tolist())):
            out[i, :, k * n:(k + 1) * n] = jac[k, m] * SCALE
        return out.reshape(-1, K * n + 1)

    def ineq(self, x):
        d = self.steps(x)
        return (((self.allow + x[-1]) ** 2)[:, None] - (d * d).sum(axis=2)).ravel() * SCALE**2

    def ineq_jac(self, x):
        d = self.steps(x)
        jac = self.pose(x)[1]
        K, n = self.K, self.n
        out = np.zeros((d.shape[0], d.shape[1], K * n + 1))
        for k, row in enumerate(self.here.tolist()):
            cols = slice(k * n, (k + 1) * n)
            if row >= 1:  # frame k ends transition row - 1 ...
                out[row - 1, :, cols] -= 2.0 * np.einsum("mi,min->mn", d[row - 1], jac[k])
            if row < d.shape[0]:  # ... and starts transition row
                out[row, :, cols] += 2.0 * np.einsum("mi,min->mn", d[row], jac[k])
        out[:, :, -1] = 2.0 * (self.allow + x[-1])[:, None]
        return out.reshape(-1, K * n + 1) * SCALE**2

    def largest_jump(self, x) -> float:
        """[rad] the largest jump of a chain dof beyond the input's change at ``x``."""
        return float(np.abs(self.jumps @ x + self.jump0).max()) if len(self.jump0) else 0.0

    def clear(self, x):
        """The clearance rows: no chain bone deeper in an obstacle than ``floor`` [cm]."""
        dist, _ = self.clearance(x)
        return ((dist - self.floor) * SCALE).ravel()

    def clear_jac(self, x):
        _, grad = self.clearance(x)
        K, n = self.K, self.n
        out = np.zeros((K, grad.shape[1], K * n + 1))
        for k in range(K):
            out[k, :, k * n:(k + 1) * n] = grad[k] * SCALE
        return out.reshape(-1, K * n + 1)

    def jump(self, x):
        dj = self.jumps @ x + self.jump0
        cap = self.cap - JUMP_MARGIN_RAD
        return np.concatenate([cap - dj, cap + dj])

    def jump_jac(self, x):
        return np.concatenate([-self.jumps, self.jumps])


def groups(sk, contacts, members) -> list[set]:
    """The contacts ``members`` (indices) in groups that move each other's effectors (a
    chain holds a bone on another's effector's root path, e.g. a foot's heel and toe):
    each group is polished on its own, the others' dofs held."""
    path = {c: set(sk.ancestors(sk.bone(contacts[c].effector))) for c in members}
    chain = {c: set(sk.chain(contacts[c].start, contacts[c].effector)) for c in members}
    out = []
    for c in sorted(members):
        linked = [g for g in out if any(chain[c] & path[d] or chain[d] & path[c] for d in g)]
        merged = {c}.union(*linked)
        out = [g for g in out if g not in linked] + [merged]
    return out


def minimax_groups(clip, angles: np.ndarray, p_in: np.ndarray, allow: np.ndarray, frames: np.ndarray,
                   free: np.ndarray | None = None, jump_cap: float | None = None) -> np.ndarray | None:
    """:func:`minimax_ramp` for each :func:`groups` of the contacts active on ``frames`` in
    turn, each group from the result of the one before: (K, J, 3) [rad] the frames'
    angles, or None when no group's result is used (arguments as :func:`minimax_ramp`)."""
    cid = clip.act.table(frames)[0]
    start = None
    for members in groups(clip.sk, clip.contacts, set(cid[cid >= 0].tolist())):
        solved = minimax_ramp(clip, angles, p_in, allow, frames, members, start, free, jump_cap)
        start = solved if solved is not None else start
    return start


def minimax_ramp(clip, angles: np.ndarray, p_in: np.ndarray, allow: np.ndarray, frames: np.ndarray,
                 members, start: np.ndarray | None = None, free: np.ndarray | None = None,
                 jump_cap: float | None = None) -> np.ndarray | None:
    """Chain dofs of ``frames`` that minimise their largest excess step (see the module docstring).

    clip : the :class:`loop.Clip`; angles : (T, J, 3) [rad] the motion now (the frames'
    start and their fixed neighbours); p_in : (T, J, 3) [m] the input's bone ends;
    allow : (T-1,) [m] the goals' own change per transition; frames : (K,) consecutive,
    each with an active contact of ``members``, one of :func:`groups` (the dofs of its
    chains are solved; every other dof keeps its value in ``angles``); start : (K, J, 3)
    [rad] the frames' angles to start from instead of ``angles[frames]`` (another group's result);
    free : (K,) bool, frames whose effectors are not held (rolled-back frames of the
    stability check's fallback: no goal to keep, only the limits, jumps and obstacles);
    jump_cap : [rad] the jump cap instead of JUMP_FLOOR_RAD (the check's own max_jump_deg,
    known there; the start's largest jump where that is larger)
    returns : (K, J, 3) [rad] the frames' angles, or None: the group's bone ends step no
        more than TOLERANCE_M beyond their goals, a frame leaves fewer than MIN_FREEDOM
        dofs free of its contacts, or the result lowers the largest excess by less than
        GAIN_M or misses a goal by more than epsilon
    """
    frames = np.asarray(frames)
    rp = _Ramp(clip, angles, p_in, allow, frames, members, start, free, jump_cap)
    K, n = rp.K, rp.n
    if not n or rp.freedom.min() < MIN_FREEDOM:
        return None
    x0 = np.concatenate([rp.q0.ravel(), [0.0]])
    first = rp.excess(x0)
    # the effectors are held where the start has them (within epsilon of their goals):
    # the start is feasible, and SLSQP spends no iterations closing the last of epsilon
    rp.hold = rp.pose(x0)[0][rp.here[rp.eq_k], rp.eq_m]
    constraints = [{"type": "ineq", "fun": rp.ineq, "jac": rp.ineq_jac},
                   {"type": "ineq", "fun": rp.jump, "jac": rp.jump_jac}]
    if len(rp.eq_k):
        constraints.append({"type": "eq", "fun": rp.eq, "jac": rp.eq_jac})
    clear0 = rp.clearance(x0)
    if clear0 is not None:  # a bone clear of the obstacles stays clear, one inside goes no deeper
        allowed = np.minimum(clear0[0], 0.0)
        rp.floor = np.minimum(clear0[0], CLEAR_MARGIN_M)
        constraints.append({"type": "ineq", "fun": rp.clear, "jac": rp.clear_jac})
    if first <= TOLERANCE_M:
        return None
    from scipy.optimize import minimize  # only clips with such a ramp pay for the import (~1 s)
    from threadpoolctl import threadpool_limits

    x0[-1] = max(first, 0.0)  # the start is feasible in t

    def objective(x):
        dq = x[:-1] - x0[:-1]
        return SCALE * x[-1] + REGULARISE * float(dq @ dq)

    def objective_grad(x):
        g = np.empty_like(x)
        g[:-1] = 2.0 * REGULARISE * (x[:-1] - x0[:-1])
        g[-1] = SCALE
        return g

    bounds = [(float(a) if np.isfinite(a) else None, float(b) if np.isfinite(b) else None)
              for a, b in zip(rp.lo.ravel(), rp.hi.ravel())] + [(0.0, None)]
    # SLSQP's linear algebra rounds differently on 1 and on 2 BLAS threads: one thread, so
    # a clip's result does not depend on where it runs (a worker, this process, Dask)
    with threadpool_limits(1):
        res = minimize(objective, x0, jac=objective_grad, bounds=bounds, method="SLSQP", constraints=constraints,
                       options={"maxiter": MAX_ITERATIONS if free is None else CHECK_ITERATIONS, "ftol": 1e-9})
    q = np.clip(res.x[:-1].reshape(K, n), rp.lo, rp.hi)
    x = np.concatenate([q.ravel(), [0.0]])
    # SLSQP stops where it is when out of iterations (it is not monotone): judged here
    if (not np.isfinite(q).all() or rp.excess(x) > first - GAIN_M or rp.contact_error(x) > clip.config.epsilon
            or rp.largest_jump(x) > rp.cap + 1e-9
            or (clear0 is not None and (rp.clearance(x)[0] < allowed).any())):
        return None
    out = np.array(rp.work[rp.here])
    out[:, rp.vb, rp.va] = q
    return out

