"""Per-frame inverse kinematics with contacts, joint limits and obstacles, batched over frames.

    from retarget.ik import SolverConfig, ContactTargets, solve
    sol = solve(sk, motion, [ContactTargets("lhand", "lclavicle", frames, target_m)], SolverConfig())

See docs/ik.md for the method, the joint-limit policies and the figures.
"""

from .config import LIMIT_POLICIES, METHODS, ContactTargets, Solution, SolverConfig

__all__ = ["LIMIT_POLICIES", "METHODS", "ContactTargets", "Solution", "SolverConfig"]
