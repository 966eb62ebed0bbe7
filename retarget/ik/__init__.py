"""Per-frame inverse kinematics with contacts, joint limits and obstacles, batched over frames.

    from retarget.ik import SolverConfig, ContactTargets, solve
    sol = solve(sk, motion, [ContactTargets("lhand", "lclavicle", frames, target_m)], SolverConfig())

See docs/ik.md for the method, the joint-limit policies and the figures.
"""

from .activity import Activity
from .chains import Problem, build_problem
from .config import LIMIT_POLICIES, METHODS, ContactTargets, Solution, SolverConfig
from .jacobian import chain_fk, contact_jacobian, effector_jacobian, problem_jacobian
from .limits import allowed_range
from .solve import activity, active_clearance, contact_errors, per_contact_errors, solve

__all__ = [
    "LIMIT_POLICIES", "METHODS", "Activity", "ContactTargets", "Problem", "Solution", "SolverConfig",
    "active_clearance", "activity", "allowed_range", "build_problem", "chain_fk", "contact_errors",
    "contact_jacobian", "effector_jacobian", "per_contact_errors", "problem_jacobian", "solve",
]
