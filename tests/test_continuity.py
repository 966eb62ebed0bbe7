"""Continuity of the written motion (design section 4): warm-started second passes,
the continuous fallback, and the added-step metric, on real CMU clips."""

import sys

import numpy as np
import pytest

from retarget.acclaim import read_amc
from retarget.contacts import smoothstep_ramp
from retarget.ik import ContactTargets, SolverConfig, continuity, solve
from retarget.kinematics import forward_kinematics
from retarget.obstacles import Sphere
from retarget.obstacles.segments import bone_clearance
from retarget.stability import StabilityConfig, check, fill_offsets

from conftest import cmu_path


def ends_m(sk, motion):
    return forward_kinematics(sk, motion.root, motion.angles).end * sk.metres_per_unit


def window(effector, start, T, first, last, target, blend=5):
    """A fixed target on [first, last], eased in and out over ``blend`` frames outside."""
    frames = np.arange(max(0, first - blend), min(T, last + blend + 1))
    ramp = smoothstep_ramp(blend)
    w = np.ones(len(frames))
    for i, f in enumerate(frames):
        if f < first:
            w[i] = ramp[blend - (first - f)]
        elif f > last:
            w[i] = ramp[::-1][f - last - 1]
    return ContactTargets(effector, start, frames, np.broadcast_to(target, (len(frames), 3)), w)


def independent_excess(sk, original, final, contacts):
    """Per transition: max over bone ends of |dp_out - dp_in| minus the largest change of a
    goal offset w (target - p_in) -- computed here from scratch, not with the package's helper."""
    p_in, p_out = ends_m(sk, original), ends_m(sk, final)
    added = np.linalg.norm((p_out[1:] - p_out[:-1]) - (p_in[1:] - p_in[:-1]), axis=2).max(axis=1)
    allow = np.zeros(len(added))
    for c in contacts:
        off = np.zeros((original.n_frames, 3))
        for k, f in enumerate(c.frames):
            off[f] = c.weights()[k] * (c.target[k] - p_in[f, sk.bone(c.effector)])
        allow = np.maximum(allow, np.linalg.norm(off[1:] - off[:-1], axis=1))
    return added - allow


@pytest.fixture(scope="module")
def far_target_walk(sk02, walk):
    """A fixed left-hand target beside a walk: reachable on part of the window only."""
    p = ends_m(sk02, walk)
    target = p[135, sk02.bone("lhand")] + np.array([0.0, 0.15, 0.25])
    return [window("lhand", "lclavicle", walk.n_frames, 100, 170, target)]


def test_fill_offsets_interpolates_between_kept_frames():
    T = 6
    original = np.zeros((T, 2, 3))
    solved = np.zeros((T, 2, 3))
    solved[1, 0, 0], solved[4, 0, 0] = 1.0, 4.0
    keep = np.array([True, True, False, False, True, True])
    out = fill_offsets(solved, original, keep)
    assert np.allclose(out[:, 0, 0], [0.0, 1.0, 2.0, 3.0, 4.0, 0.0])
    # no kept frame before a gap: the first kept frame's offset holds
    out = fill_offsets(solved, original, np.array([False, True, True, True, True, True]))
    assert out[0, 0, 0] == 1.0


def test_window_partly_out_of_reach_is_continuous_by_default(sk02, walk, far_target_walk):
    ct = far_target_walk
    cfg = SolverConfig()
    sol = solve(sk02, walk, ct, cfg)
    out = check(sk02, walk, sol, ct, cfg, StabilityConfig())
    assert StabilityConfig().rollback == "continuous"
    rolled = out.status == "rolled_back"
    assert rolled.sum() >= 10 and (out.status == "ok").sum() >= 30  # partly out of reach, really
    assert (out.fallback == rolled).all()
    ex = independent_excess(sk02, walk, out.motion, ct)
    # The fallback interpolates between the stable neighbours: the hand drifts toward the
    # target it cannot reach instead of snapping; where the window eases out over its 5
    # blend frames (the goal moving ~9 cm a frame) the ramp is solved whole, so the thumb,
    # on a longer lever than the hand, stays within the 1 cm too.
    assert ex.max() <= continuity.TOLERANCE_M
    assert out.max_added_step_m == pytest.approx(max(ex.max(), 0.0), abs=1e-9)
    # the seed's snap is what continuity avoids: it steps decimetres beyond the goal
    snap = check(sk02, walk, sol, ct, cfg, StabilityConfig(rollback="original"))
    assert independent_excess(sk02, walk, snap.motion, ct).max() > 5 * ex.max()
    assert snap.max_added_step_m > 0.1 and not snap.fallback.any()


def test_fallback_frames_are_rechecked_within_the_limits(sk02, walk, far_target_walk):
    ct = far_target_walk
    cfg = SolverConfig(joint_limits="clamp")
    out = check(sk02, walk, solve(sk02, walk, ct, cfg), ct, cfg, StabilityConfig())
    assert out.fallback.any() and out.limit_violations == 0
    assert np.isfinite(out.motion.angles).all()
    # a fallback frame is reported with the reason its solution failed
    assert all(out.reason[f] for f in np.flatnonzero(out.fallback))


def test_a_branch_flip_is_solved_again_from_the_neighbour(sk02):
    """Punch clip: independent per-frame solves take two elbow branches inside one window;
    the second pass puts the shorter side on the other's branch."""
    m = read_amc(cmu_path("02_05.amc"), sk02)
    p = ends_m(sk02, m)
    target = p[930, sk02.bone("rhand")] + np.array([0.1, 0.2, 0.1])
    ct = [window("rhand", "rclavicle", m.n_frames, 900, 960, target)]
    cfg = SolverConfig()
    sol = solve(sk02, m, ct, cfg)
    assert sol.warm_started is not None and sol.warm_started.any()
    assert sol.converged[ct[0].frames].all()
    ex = independent_excess(sk02, m, sol.motion, ct)
    # the first pass alone (every frame from its input pose) jumps inside the window
    first = solve_first_pass(sk02, m, ct, cfg)
    ex_first = independent_excess(sk02, m, first.motion, ct)
    inside = slice(930, 962)
    assert ex_first[inside].max() > ex[inside].max() + 0.005


def solve_first_pass(sk, motion, contacts, cfg, obstacles=()):
    """The solve without its warm-started second passes (every frame from its input pose)."""
    mod = sys.modules["retarget.ik.passes"]
    saved = mod.FINISH_ROUNDS, mod.BRANCH_ROUNDS, mod.SMOOTH_ROUNDS, mod.POLISH_STEPS
    mod.FINISH_ROUNDS = mod.BRANCH_ROUNDS = mod.SMOOTH_ROUNDS = mod.POLISH_STEPS = 0
    try:
        return solve(sk, motion, contacts, cfg, obstacles)
    finally:
        mod.FINISH_ROUNDS, mod.BRANCH_ROUNDS, mod.SMOOTH_ROUNDS, mod.POLISH_STEPS = saved


def test_obstacle_frames_finish_from_a_converged_neighbour(sk02, walk):
    """A ball on the upper arm while the hand stays on its own path: frames that stall
    from their input pose converge from the neighbouring solution."""
    fk = forward_kinematics(sk02, walk.root, walk.angles)
    mpu = sk02.metres_per_unit
    h = sk02.bone("lhumerus")
    centre = (fk.start[160, h] + fk.end[160, h]) / 2 * mpu
    frames = np.arange(153, 168)
    ct = [ContactTargets("lhand", "lclavicle", frames, fk.end[frames, sk02.bone("lhand")] * mpu)]
    ball = Sphere(center=centre, radius=0.04, threshold=0.05)
    cfg = SolverConfig(max_iterations=200)
    first = solve_first_pass(sk02, walk, ct, cfg, [ball])
    sol = solve(sk02, walk, ct, cfg, [ball])
    assert sol.converged[frames].sum() > first.converged[frames].sum()
    kept = sol.warm_started & sol.converged
    assert kept.any()
    # what converged is clear of the ball, measured on the written pose
    assert (sol.min_clearance_m[frames][sol.converged[frames]] >= 0).all()


def test_a_fallback_that_reaches_the_last_frame(sk02, walk):
    """Unreachable targets up to the clip's last frame: the fallback holds the last stable
    offsets there (no neighbour after it), every value finite, each frame with a reason."""
    T = walk.n_frames
    frames = np.arange(T - 30, T)
    p = ends_m(sk02, walk)[frames, sk02.bone("lhand")]
    target = p + np.where((frames >= T - 12)[:, None], [0.0, 0.0, 0.8], [0.0, 0.02, 0.0])
    ct = [ContactTargets("lhand", "lclavicle", frames, target)]
    cfg = SolverConfig()
    out = check(sk02, walk, solve(sk02, walk, ct, cfg), ct, cfg, StabilityConfig())
    assert out.fallback[T - 1] and out.status[T - 1] == "rolled_back" and out.reason[T - 1]
    assert (out.status[frames[:10]] == "ok").all()
    assert np.isfinite(out.motion.angles).all()


def test_an_ease_out_leaves_the_window_branch_gradually(sk02, walk, far_target_walk, monkeypatch):
    """Without the smoothing pass the ease-out's independent solves turn from the window's
    IK branch to the input's within a few frames (~2 cm beyond the goals a step); solved
    one after the other from the previous frame's offsets scaled by the weight ratio,
    the ramp steps within ~1 cm of its goals (the polish after it is off here: it has
    its own test)."""
    ct = far_target_walk
    cfg = SolverConfig()
    mod = sys.modules["retarget.ik.passes"]
    monkeypatch.setattr(mod, "POLISH_STEPS", 0)
    saved = mod.SMOOTH_ROUNDS
    mod.SMOOTH_ROUNDS = 0
    try:
        rough = solve(sk02, walk, ct, cfg)
    finally:
        mod.SMOOTH_ROUNDS = saved
    smooth = solve(sk02, walk, ct, cfg)
    ramp = slice(170, 176)  # the transitions out of the window's last frame 170 and over its ramp
    before = independent_excess(sk02, walk, rough.motion, ct)[ramp]
    after = independent_excess(sk02, walk, smooth.motion, ct)[ramp]
    assert before.max() > 0.018 and (before > 0.015).sum() >= 3  # ~2 cm beyond on three steps
    assert after.max() < 0.013 and after.max() < before.max() / 1.5
    assert smooth.converged[171:176].all() and smooth.warm_started[171:176].any()


def test_steps_follow_frame_changes_exactly(sk02, walk, far_target_walk):
    """continuity.Steps, updated frame by frame, equals the excess of a whole-clip FK."""
    ct = far_target_walk
    rng = np.random.default_rng(0)
    a = np.array(walk.angles)
    a[100:150] += rng.normal(0.0, 0.05, a[100:150].shape)
    steps = continuity.Steps(sk02, walk, ct, a)
    assert np.allclose(steps.excess, independent_excess(sk02, walk, walk.with_changes(angles=a), ct), atol=1e-12)
    b = np.array(a)
    frames = np.array([0, 5, 120, 121, 300, walk.n_frames - 1])
    b[frames] += 0.1
    ends = steps.ends(b, frames)
    whole = independent_excess(sk02, walk, walk.with_changes(angles=b), ct)
    assert np.allclose(steps.excess_with(frames, ends), whole, atol=1e-12)
    assert not np.allclose(steps.excess, whole)  # excess_with does not change the tracker
    a[frames] = b[frames]  # the motion's angles hold the new pose (the solver's working array)
    steps.update(frames, ends)
    assert np.allclose(steps.excess, whole, atol=1e-12)
    assert steps.max_added() == pytest.approx(max(whole.max(), 0.0), abs=1e-12)


def test_a_fallback_never_enters_an_obstacle_the_input_kept_clear_of(sk02, walk, far_target_walk):
    """A ball where a fallback frame's interpolated arm would be, but not its input arm:
    the fallback keeps only the share of its offset that stays clear."""
    ct = far_target_walk
    cfg = SolverConfig()
    sol = solve(sk02, walk, ct, cfg)
    plain = check(sk02, walk, sol, ct, cfg, StabilityConfig())
    fb = np.flatnonzero(plain.fallback)
    h = sk02.bone("lradius")

    def forearm_middle(m):
        pose = forward_kinematics(sk02, m.root, m.angles)
        return (pose.start[:, h] + pose.end[:, h]) / 2 * sk02.metres_per_unit

    moved = np.linalg.norm(forearm_middle(plain.motion)[fb] - forearm_middle(walk)[fb], axis=1)
    at = fb[np.argmax(moved)]  # the fallback frame furthest from its input
    ball = Sphere(center=forearm_middle(plain.motion)[at], radius=0.02, threshold=0.0)
    pose = forward_kinematics(sk02, walk.root[at:at + 1], walk.angles[at:at + 1])
    mpu = sk02.metres_per_unit
    assert bone_clearance(pose.start * mpu, pose.end * mpu, [ball]).clearance.min() > 0  # every input bone is clear
    out = check(sk02, walk, sol, ct, cfg, StabilityConfig(), [ball])
    assert out.fallback[at] and out.min_clearance_m[at] >= 0
    assert "stay clear of an obstacle" in out.reason[at]
    # it still moved toward its neighbours: not the input pose
    assert not np.allclose(out.motion.angles[at], walk.angles[at])


@pytest.fixture(scope="module")
def punch(sk02):
    return read_amc(cmu_path("02_05.amc"), sk02)


def punch_window(sk02, punch):
    """The right hand held 25 cm off its own path on frames 900-960 of the punch, eased
    in and out over 5 frames at 120 frames/s (the goal moves up to 10 cm a frame)."""
    target = ends_m(sk02, punch)[930, sk02.bone("rhand")] + np.array([0.1, 0.2, 0.1])
    return [window("rhand", "rclavicle", punch.n_frames, 900, 960, target)]


def test_a_fast_ramp_is_solved_whole_within_the_bound(sk02, punch, monkeypatch):
    """Frame by frame the elbow, on a straightening arm, steps ~2 cm beyond the hand's
    goal on the punch's 5-frame ramps; the ramps solved whole keep every bone end within
    1 cm of the goals' own change, every frame converged and kept by the check."""
    ct = punch_window(sk02, punch)
    cfg = SolverConfig()
    mod = sys.modules["retarget.ik.passes"]
    with monkeypatch.context() as m:
        m.setattr(mod, "POLISH_STEPS", 0)
        rough = solve(sk02, punch, ct, cfg)
    sol = solve(sk02, punch, ct, cfg)
    ramps = np.r_[894:900, 960:966]  # the transitions into, over and out of both ramps
    assert independent_excess(sk02, punch, rough.motion, ct)[ramps].max() > 0.015
    out = check(sk02, punch, sol, ct, cfg, StabilityConfig())
    ex = independent_excess(sk02, punch, out.motion, ct)
    assert ex.max() <= continuity.TOLERANCE_M
    frames = ct[0].frames
    assert (out.status[frames] == "ok").all() and not out.fallback.any()
    assert sol.warm_started[961:966].all() and sol.converged[frames].all()
    # every goal met on the written pose (an FK of its own here)
    p = ends_m(sk02, out.motion)[frames, sk02.bone("rhand")]
    p_in = ends_m(sk02, punch)[frames, sk02.bone("rhand")]
    goal = p_in + ct[0].weights()[:, None] * (ct[0].target - p_in)
    assert np.linalg.norm(p - goal, axis=1).max() <= cfg.epsilon


def test_a_fallback_stretch_is_solved_whole_round_an_obstacle(sk02, punch, monkeypatch):
    """A ball beside the forearm on the punch's ease-out: frame 964 has no pose that meets
    its goal clear of the ball (the SLSQP reference of bench/obstacles_ik.py finds none in
    12 starts), so it and 963 are rolled back. Their filled offsets swung the arm 5 cm
    beyond the goals' change; the stretch solved whole with its kept neighbours keeps every
    step within the bound, every chain bone out of the ball and the kept frames on their goals."""
    ct = punch_window(sk02, punch)
    ball = Sphere(center=ends_m(sk02, punch)[930, sk02.bone("rradius")] + [0.05, 0.0, 0.0], radius=0.03,
                  threshold=0.03)
    cfg = SolverConfig()
    sol = solve(sk02, punch, ct, cfg, [ball])
    with monkeypatch.context() as m:
        m.setattr(sys.modules["retarget.stability"], "SMOOTH_ROUNDS", 0)
        filled = check(sk02, punch, sol, ct, cfg, StabilityConfig(), [ball])
    out = check(sk02, punch, sol, ct, cfg, StabilityConfig(), [ball])
    assert out.fallback[964] and (out.fallback == filled.fallback).all()
    assert independent_excess(sk02, punch, filled.motion, ct).max() > 0.03
    assert independent_excess(sk02, punch, out.motion, ct).max() <= continuity.TOLERANCE_M
    frames = ct[0].frames
    pose = forward_kinematics(sk02, out.motion.root[frames], out.motion.angles[frames])
    mpu = sk02.metres_per_unit
    arm = [b for b in sk02.chain("rclavicle", "rhand") if sk02.length[b] > 0]
    clear = bone_clearance(pose.start[:, arm] * mpu, pose.end[:, arm] * mpu, [ball]).clearance
    assert clear.min() >= 0 and (out.min_clearance_m[frames] >= 0).all()
    kept = out.status[frames] == "ok"
    assert kept.sum() == len(frames) - out.fallback.sum()
    p_in = ends_m(sk02, punch)[frames, sk02.bone("rhand")]
    goal = p_in + ct[0].weights()[:, None] * (ct[0].target - p_in)
    hand = pose.end[:, sk02.bone("rhand")] * mpu
    assert np.linalg.norm(hand - goal, axis=1)[kept].max() <= cfg.epsilon


def test_a_fallback_across_an_out_of_reach_hold_returns_on_the_ramp(sk02, punch, monkeypatch):
    """A left-hand target 40 cm off the punch's path, out of reach for most of 840-898:
    filled offsets spread the arm's way back to the input over the whole fallback
    stretch, ~3 cm a frame beyond goals that hold still; solved a few frames at a time
    (the effectors of the fallback frames free) the arm stays out while the goal does and
    comes back on the ease-out, within the bound, the kept frames on their goals."""
    target = ends_m(sk02, punch)[869, sk02.bone("lhand")] + np.array([-0.13, -0.24, -0.30])
    ct = [window("lhand", "lclavicle", punch.n_frames, 840, 898, target)]
    cfg = SolverConfig()
    sol = solve(sk02, punch, ct, cfg)
    with monkeypatch.context() as m:
        m.setattr(sys.modules["retarget.stability"], "SMOOTH_ROUNDS", 0)
        filled = check(sk02, punch, sol, ct, cfg, StabilityConfig())
    out = check(sk02, punch, sol, ct, cfg, StabilityConfig())
    assert out.fallback.sum() >= 30 and (out.fallback == filled.fallback).all()
    assert independent_excess(sk02, punch, filled.motion, ct).max() > 0.02
    ex = independent_excess(sk02, punch, out.motion, ct)
    assert ex.max() <= continuity.TOLERANCE_M
    assert out.max_added_step_m == pytest.approx(max(ex.max(), 0.0), abs=1e-9)
    frames = ct[0].frames
    kept = out.status[frames] == "ok"
    p = ends_m(sk02, out.motion)[frames, sk02.bone("lhand")]
    p_in = ends_m(sk02, punch)[frames, sk02.bone("lhand")]
    goal = p_in + ct[0].weights()[:, None] * (ct[0].target - p_in)
    assert kept.sum() >= 20 and np.linalg.norm(p - goal, axis=1)[kept].max() <= cfg.epsilon


def test_minimax_ramp_keeps_goals_limits_and_joint_jumps(sk02, punch, monkeypatch):
    """The ramp solve on its own: it lowers the ramp's largest excess below the bound
    with every goal within epsilon, every dof in the limits policy's range and no dof
    jumping further from frame to frame than the start's largest jump."""
    from retarget.ik import ramps
    from retarget.ik.activity import activity
    from retarget.ik.limits import allowed_range, column_limits
    from retarget.ik.loop import Clip

    ct = punch_window(sk02, punch)
    cfg = SolverConfig()
    monkeypatch.setattr(sys.modules["retarget.ik.passes"], "POLISH_STEPS", 0)
    start = solve(sk02, punch, ct, cfg).motion.angles
    steps = continuity.Steps(sk02, punch, ct, start)
    frames = np.arange(961, 966)
    clip = Clip(sk02, punch, ct, cfg, [], activity(ct, punch.n_frames))
    got = ramps.minimax_ramp(clip, start, steps.p_in, steps.allow, frames, {0})
    assert got is not None
    angles = np.array(start)
    angles[frames] = got
    span = np.arange(960, 966)  # the transitions into, over and out of the frames
    before = independent_excess(sk02, punch, punch.with_changes(angles=start), ct)[span].max()
    after = independent_excess(sk02, punch, punch.with_changes(angles=angles), ct)[span].max()
    assert before > 0.015 and after < continuity.TOLERANCE_M
    p = ends_m(sk02, punch.with_changes(angles=angles))[frames, sk02.bone("rhand")]
    rows = np.searchsorted(ct[0].frames, frames)
    p_in = ends_m(sk02, punch)[frames, sk02.bone("rhand")]
    goal = p_in + ct[0].weights()[rows][:, None] * (ct[0].target[rows] - p_in)
    assert np.linalg.norm(p - goal, axis=1).max() <= cfg.epsilon
    chain = sk02.chain("rclavicle", "rhand")
    var = np.array([(b, a) for b in chain for a in range(3) if sk02.dof_mask[b][a]])
    lo, hi = allowed_range(column_limits(sk02, var)[None], punch.angles[frames][:, var[:, 0], var[:, 1]], "hold")
    q = angles[frames][:, var[:, 0], var[:, 1]]
    assert (q >= lo - 1e-12).all() and (q <= hi + 1e-12).all()
    off = lambda a: a[959:967][:, var[:, 0], var[:, 1]] - punch.angles[959:967][:, var[:, 0], var[:, 1]]  # noqa: E731
    assert np.abs(np.diff(off(angles), axis=0)).max() <= np.abs(np.diff(off(start), axis=0)).max() + 1e-9
    # dofs off the chain are untouched
    other = np.ones(sk02.n_bones, bool)
    other[chain] = False
    assert np.array_equal(angles[frames][:, other], start[frames][:, other])


def test_solving_steps_whole_never_goes_deeper_into_an_obstacle(sk02, walk, monkeypatch):
    """A ball across the walk's forearm under a hand window: the steps the obstacle term
    leaves inside the window are solved again whole, and no frame ends up deeper in the
    ball (or newly in it) than without that pass; the largest step gets smaller."""
    target = np.array([0.76, 0.95, -0.40])
    ct = [window("lhand", "lclavicle", walk.n_frames, 100, 170, target)]
    ball = Sphere(center=[0.78, 1.00, -0.47], radius=0.04, threshold=0.03)
    cfg = SolverConfig(epsilon=0.001, max_iterations=100)
    with monkeypatch.context() as m:
        m.setattr(sys.modules["retarget.ik.passes"], "POLISH_STEPS", 0)
        rough = solve(sk02, walk, ct, cfg, [ball])
    sol = solve(sk02, walk, ct, cfg, [ball])
    assert (np.minimum(sol.min_clearance_m, 0.0) >= np.minimum(rough.min_clearance_m, 0.0)).all()
    good = sol.converged & rough.converged
    ex_rough = independent_excess(sk02, walk, rough.motion, ct)[good[:-1] & good[1:]]
    ex = independent_excess(sk02, walk, sol.motion, ct)[good[:-1] & good[1:]]
    assert ex_rough.max() > 0.015 and ex.max() < ex_rough.max() - 0.005
    # and the checked motion (the frames out of reach on the continuous fallback) stays
    # within the 1 cm everywhere, measured with an FK of its own
    out = check(sk02, walk, sol, ct, cfg, StabilityConfig(), [ball])
    assert out.fallback.sum() >= 20
    assert independent_excess(sk02, walk, out.motion, ct).max() <= continuity.TOLERANCE_M


def _feet_pinned(clip: str, asf: str):
    """A CMU clip with its feet pinned: a function giving (targets, checked result)."""
    import tomllib

    from retarget.pipeline import stages
    from retarget.pipeline.config import config_from_dict

    body = '[input]\nclips = "."\n[feet]\nenabled = true\nfeet = ["ltoes", "rtoes"]\nstart = ["lfemur", "rfemur"]\n'
    cfg = config_from_dict(tomllib.loads(body), cmu_path(clip + ".amc").parent)
    task = stages.ClipTask(clip, str(cmu_path(clip + ".amc")), str(cmu_path(asf)))

    def written():
        tg = stages.targets(stages.load(task, cfg), cfg)
        return tg, stages.check(stages.solve(tg, cfg), cfg)
    return written


def _assert_within_the_bound(tg, res):
    sk, motion, plants = tg.loaded.skeleton, tg.loaded.motion, list(tg.all_contacts)
    ex = independent_excess(sk, motion, res.motion, plants)
    assert ex.max() <= continuity.TOLERANCE_M
    assert res.checked.max_added_step_m == pytest.approx(max(ex.max(), 0.0), abs=1e-9)


def test_a_foot_plant_steps_within_the_bound_on_a_real_clip(monkeypatch):
    """CMU 03_01 with its feet pinned: where a heel lifts while the toe stays down, the
    knee of a nearly straight leg stepped ~1.2 cm beyond the goals' change; the steps
    solved again whole bring every transition within the 1 cm (an FK of its own here)."""
    written = _feet_pinned("03_01", "03.asf")
    with monkeypatch.context() as m:  # neither the solve nor the check solves steps whole
        m.setattr(sys.modules["retarget.ik.passes"], "POLISH_STEPS", 0)
        m.setattr(sys.modules["retarget.stability"], "SMOOTH_ROUNDS", 0)
        tg, rough = written()
    tg, res = written()
    assert independent_excess(tg.loaded.skeleton, tg.loaded.motion, rough.motion, list(tg.all_contacts)).max() > 0.011
    _assert_within_the_bound(tg, res)
    assert (res.checked.status[res.checked.status != "free"] == "ok").all()


def test_feet_easing_off_a_straight_leg_step_within_the_bound():
    """CMU 01_01 with its feet pinned: heel and toe eased out together at toe-off, the
    knee of the straight leg stepped 10.2 mm beyond the goals' change while the goals
    blended toward the pins the input foot was leaving; with the edge's correction fading
    every transition is within the bound."""
    tg, res = _feet_pinned("01_01", "01.asf")()
    _assert_within_the_bound(tg, res)


def test_a_polished_frame_moves_only_the_chains_active_on_it(sk02, punch):
    """A set of frames solved at once where one group's contact ends inside it: on the
    frames after its end that contact's chain dofs are held (bounds lo = hi = their
    value), as the solve leaves dofs off a frame's active chains alone."""
    from retarget.ik import ramps
    from retarget.ik.activity import activity
    from retarget.ik.loop import Clip

    p = ends_m(sk02, punch)
    left = window("lhand", "lclavicle", punch.n_frames, 880, 905, p[890, sk02.bone("lhand")] + [0, 0.05, 0], blend=0)
    ct = punch_window(sk02, punch) + [left]
    cfg = SolverConfig()
    angles = solve(sk02, punch, ct, cfg).motion.angles
    steps = continuity.Steps(sk02, punch, ct, angles)
    frames = np.arange(903, 909)  # the left hand's contact ends at 905
    clip = Clip(sk02, punch, ct, cfg, [], activity(ct, punch.n_frames))
    rp = ramps._Ramp(clip, angles, steps.p_in, steps.allow, frames, {1}, None)
    after = frames > 905
    assert (rp.lo[after] == rp.hi[after]).all() and (rp.hi[after] == rp.q0[after]).all()
    assert (rp.lo[~after] < rp.hi[~after]).any(axis=1).all()
    assert (rp.freedom[~after] >= ramps.MIN_FREEDOM).all()
