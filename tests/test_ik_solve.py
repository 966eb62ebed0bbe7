"""The batched IK solve on real CMU clips: convergence, limits, batching, multi-contact."""

import numpy as np
import pytest

from retarget.acclaim import read_amc
from retarget.errors import ConfigError, SkeletonError
from retarget.ik import ContactTargets, SolverConfig, allowed_range, build_problem, solve
from retarget.ik.limits import column_limits
from retarget.ik.reference import solve_frame_seed
from retarget.kinematics import forward_kinematics
from conftest import cmu_path


@pytest.fixture(scope="module")
def reach(sk02):
    return read_amc(cmu_path("02_06.amc"), sk02)


def end_m(sk, motion, bone, frames=None):
    m = motion if frames is None else motion.take(frames)
    return forward_kinematics(sk, m.root, m.angles).end[:, sk.bone(bone)] * sk.metres_per_unit


def reachable_targets(sk, motion, frames, start, effector, rng, scale=0.15):
    """Targets a few cm away made by moving the chain dofs inside the hold range."""
    pr = build_problem(sk, [(start, effector)])
    v = pr.variables
    m = motion.take(frames)
    q = m.angles[:, v[:, 0], v[:, 1]]
    lo, hi = allowed_range(column_limits(sk, v)[None], q, "hold")
    moved = np.clip(q + rng.uniform(-scale, scale, q.shape), lo, hi)
    angles = np.array(m.angles)
    angles[:, v[:, 0], v[:, 1]] = moved
    return forward_kinematics(sk, m.root, angles).end[:, sk.bone(effector)] * sk.metres_per_unit


@pytest.mark.parametrize("clip,start,effector", [("02_06.amc", "lclavicle", "lhand"), ("02_01.amc", "rfemur", "rtoes"), ("03_01.amc", "root", "lhand")])
@pytest.mark.parametrize("method", ["dls", "pinv"])
def test_reachable_targets_converge_below_epsilon(clip, start, effector, method, rng):
    from retarget.acclaim import read_asf

    sk = read_asf(cmu_path(clip[:2] + ".asf"))
    motion = read_amc(cmu_path(clip), sk)
    frames = np.arange(0, motion.n_frames, 3)
    tgt = reachable_targets(sk, motion, frames, start, effector, rng)
    moved = np.linalg.norm(tgt - end_m(sk, motion, effector, frames), axis=1)
    assert np.median(moved) > 0.02  # a few cm
    sol = solve(sk, motion, [ContactTargets(effector, start, frames, tgt)], SolverConfig(method=method))
    assert sol.converged[frames].all()
    assert sol.error_m[frames].max() <= 0.001
    got = end_m(sk, sol.motion, effector, frames)
    assert np.linalg.norm(got - tgt, axis=1).max() <= 0.001
    free = np.setdiff1d(np.arange(motion.n_frames), frames)
    assert np.array_equal(sol.motion.angles[free], motion.angles[free])
    assert not sol.active[free].any() and sol.active[frames].all()


def test_unreachable_targets_do_not_converge_and_are_results(sk02, reach):
    frames = np.arange(0, 200, 10)
    tgt = end_m(sk02, reach, "lhand", frames) + [0.0, 0.0, 2.0]  # 2 m: beyond arm length
    sol = solve(sk02, reach, [ContactTargets("lhand", "lclavicle", frames, tgt)], SolverConfig())
    assert not sol.converged[frames].any()
    assert (sol.error_m[frames] > 1.0).all()
    assert np.isfinite(sol.motion.angles).all()
    assert (sol.iterations[frames] <= 100).all()


@pytest.mark.parametrize("policy", ["hold", "clamp", "off"])
def test_limit_policies_bound_every_output(sk02, reach, policy, rng):
    # lwrist ry sits above its (-180, 0) range on every frame of 02_06.amc.
    w = sk02.bone("lwrist")
    assert (reach.angles[:, w, 1] > sk02.limits[w, 1, 1]).all()
    frames = np.arange(0, reach.n_frames, 7)
    tgt = end_m(sk02, reach, "lhand", frames) + rng.normal(scale=0.08, size=(len(frames), 3))
    sol = solve(sk02, reach, [ContactTargets("lhand", "lclavicle", frames, tgt)], SolverConfig(joint_limits=policy))
    v = build_problem(sk02, [("lclavicle", "lhand")]).variables
    q_in = reach.angles[frames][:, v[:, 0], v[:, 1]]
    q = sol.motion.angles[frames][:, v[:, 0], v[:, 1]]
    lo, hi = allowed_range(column_limits(sk02, v)[None], q_in, policy)
    assert ((q >= lo - 1e-12) & (q <= hi + 1e-12)).all()
    if policy == "hold":
        # never further outside than the input: lwrist ry may only come back toward its range
        k = int(np.flatnonzero((v[:, 0] == w) & (v[:, 1] == 1))[0])
        assert (q[:, k] <= q_in[:, k] + 1e-12).all()
    if policy == "clamp":
        lim = column_limits(sk02, v)
        assert ((q >= lim[:, 0] - 1e-12) & (q <= lim[:, 1] + 1e-12)).all()
    if policy != "clamp":
        assert sol.converged[frames].mean() > 0.6


def test_hold_keeps_the_input_when_the_goal_is_the_input(sk02, reach):
    frames = np.arange(50)
    tgt = end_m(sk02, reach, "lhand", frames) + 0.1
    sol = solve(sk02, reach, [ContactTargets("lhand", "lclavicle", frames, tgt, weight=np.zeros(50))], SolverConfig())
    assert np.array_equal(sol.motion.angles, reach.angles)
    assert sol.converged.all() and (sol.iterations == 0).all()


def test_weights_blend_window_edges(sk02, reach):
    frames = np.arange(100, 140)
    w = np.clip(np.minimum(frames - 99, 140 - frames) / 10.0, 0, 1)
    tgt = np.tile(end_m(sk02, reach, "lhand", [100]) + [0.05, 0.0, 0.0], (40, 1))
    sol = solve(sk02, reach, [ContactTargets("lhand", "lclavicle", frames, tgt, weight=w)], SolverConfig())
    p_in, p_out = end_m(sk02, reach, "lhand", frames), end_m(sk02, sol.motion, "lhand", frames)
    goal = p_in + w[:, None] * (tgt - p_in)
    assert np.linalg.norm(p_out - goal, axis=1).max() <= 0.001
    # the first frame moves at most a tenth of the way: no pop where the window begins
    assert np.linalg.norm(p_out[0] - p_in[0]) < 0.011
    assert sol.jitter["output_max_acc_deg"] < 10 * max(sol.jitter["input_max_acc_deg"], 1.0)


def test_two_hands_solved_together_with_a_shared_spine(sk02, walk, rng):
    frames = np.arange(0, walk.n_frames, 2)
    tl = end_m(sk02, walk, "lhand", frames) + [0.0, 0.04, 0.03]
    tr = end_m(sk02, walk, "rhand", frames) + [0.0, 0.04, -0.03]
    cts = [ContactTargets("lhand", "lowerback", frames, tl), ContactTargets("rhand", "lowerback", frames, tr)]
    sol = solve(sk02, walk, cts, SolverConfig())
    assert sol.converged[frames].all()
    assert np.linalg.norm(end_m(sk02, sol.motion, "lhand", frames) - tl, axis=1).max() <= 0.001
    assert np.linalg.norm(end_m(sk02, sol.motion, "rhand", frames) - tr, axis=1).max() <= 0.001
    # the spine moved (shared variables), and the legs did not
    lb = sk02.bone("lowerback")
    assert np.abs(sol.motion.angles[frames, lb] - walk.angles[frames, lb]).max() > 1e-4
    lf = sk02.bone("lfemur")
    assert np.array_equal(sol.motion.angles[:, lf], walk.angles[:, lf])


def test_overlapping_windows_mix_one_and_two_contacts(sk02, walk, rng):
    fl, fr = np.arange(0, 100), np.arange(50, 150)
    cts = [ContactTargets("lhand", "lclavicle", fl, reachable_targets(sk02, walk, fl, "lclavicle", "lhand", rng)),
           ContactTargets("rhand", "rclavicle", fr, reachable_targets(sk02, walk, fr, "rclavicle", "rhand", rng))]
    sol = solve(sk02, walk, cts, SolverConfig())
    assert sol.converged.all()
    assert sol.active[:150].all() and not sol.active[150:].any()


def test_results_do_not_depend_on_chunk_size(sk02, reach, rng):
    frames = np.arange(0, reach.n_frames, 5)
    tgt = end_m(sk02, reach, "lhand", frames) + rng.normal(scale=0.1, size=(len(frames), 3))
    ct = [ContactTargets("lhand", "lclavicle", frames, tgt)]
    a = solve(sk02, reach, ct, SolverConfig(chunk_frames=2048))
    b = solve(sk02, reach, ct, SolverConfig(chunk_frames=37))
    assert np.abs(a.motion.angles - b.motion.angles).max() < 1e-9
    assert np.array_equal(a.iterations, b.iterations) and np.array_equal(a.converged, b.converged)


def test_pinv_matches_the_per_frame_seed_loop(sk02, reach, rng):
    frames = np.arange(0, reach.n_frames, 300)
    tgt = end_m(sk02, reach, "lhand", frames) + rng.normal(scale=0.03, size=(len(frames), 3))
    cfg = SolverConfig(method="pinv", step=0.5, joint_limits="off")
    sol = solve(sk02, reach, [ContactTargets("lhand", "lclavicle", frames, tgt)], cfg)
    for k, t in enumerate(frames):
        a, err, it, ok = solve_frame_seed(sk02, reach.root[t], reach.angles[t], "lclavicle", "lhand", tgt[k],
                                          step=0.5, clamp=False)
        assert ok and sol.iterations[t] == it
        assert np.abs(sol.motion.angles[t] - a).max() < 1e-9


def test_bad_chain_and_config_errors(sk02, walk):
    with pytest.raises(SkeletonError) as e:
        solve(sk02, walk, [ContactTargets("lhand", "rfemur", np.arange(3), np.zeros((3, 3)))], SolverConfig())
    assert "lclavicle" in str(e.value) and "rfemur" in str(e.value)
    with pytest.raises(ConfigError) as e:
        SolverConfig(method="newton")
    assert e.value.key == "solver.method" and e.value.choices == ("pinv", "dls")
    for kw, key in [({"joint_limits": "soft"}, "solver.joint_limits"), ({"epsilon": 0}, "solver.epsilon"),
                    ({"max_iterations": 2.5}, "solver.max_iterations"), ({"chunk_frames": 0}, "solver.chunk_frames"),
                    ({"damping": -1.0}, "solver.damping")]:
        with pytest.raises(ConfigError) as e:
            SolverConfig(**kw)
        assert e.value.key == key


@pytest.mark.parametrize("method,damping", [("dls", 2.0), ("dls", 0.0), ("pinv", 2.0)])
def test_closed_form_three_row_step_matches_the_eigen_decomposition(method, damping, rng, monkeypatch):
    import importlib

    S = importlib.import_module("retarget.ik.kernels")
    F, n = 600, 9
    J = rng.normal(size=(3, n, F)) * 5.0
    u, v = rng.normal(size=(3, F)), rng.normal(size=(n, F))
    J[:, :, :100] = 10.0 * u[:, None, :100] * v[None, :, :100]  # rank 1
    J[2, :, 100:200] = J[0, :, 100:200] - 2.0 * J[1, :, 100:200]  # rank 2
    J[:, :, 200:250] = 0.0  # every column locked
    J[2, :, 250:350] = J[0, :, 250:350] + 1e-3 * rng.normal(size=(n, 100))  # near-singular
    J[:, :, 350:450] *= 0.2  # s_min near the damping band
    J[:, 4:, 450:500] = 0.0  # few columns left free
    e = rng.normal(size=(3, F))
    eigen_frames = []
    eigh = S._step_eigh
    monkeypatch.setattr(S, "_step_eigh", lambda J_, *a: (eigen_frames.append(J_.shape[-1]), eigh(J_, *a))[1])
    S.gram_step(J[..., 500:], e[:, 500:], method, damping)
    assert not eigen_frames  # well-conditioned frames take the closed form
    dq = S.gram_step(J, e, method, damping)
    assert 0 < sum(eigen_frames) < F  # rank-deficient ones (pinv) or repeated s_min go through eigh
    dq_ref = eigh(J, e, method, damping)
    # Undamped, an exactly rank-deficient J has a zero eigenvalue known only to rounding
    # (cut off or not by chance): compare where the pseudo-inverse is well defined.
    s = np.linalg.eigvalsh(np.einsum("ivf,jvf->fij", J, J))
    cmp = np.ones(F, bool) if method == "dls" and damping > 0 else s[:, 0] > 1e-10 * s[:, -1]
    assert cmp[250:].all()
    # either is accurate to about cond(J J^T) * rounding (undamped near-singular frames: 1e9)
    tol = 1e-9 + (1e-14 * s[:, -1] / np.maximum(s[:, 0], 1e-300) if not (method == "dls" and damping > 0) else 0.0)
    tol = np.broadcast_to(tol, (F,))[cmp]
    rel = np.abs(dq - dq_ref).max(axis=0)[cmp] / (np.abs(dq_ref).max(axis=0)[cmp] + 1e-12)
    assert (rel <= tol).all()
