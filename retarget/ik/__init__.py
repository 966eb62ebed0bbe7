"""Per-frame inverse kinematics with contacts, joint limits and obstacles, batched over frames.

    from retarget.ik import SolverConfig, ContactTargets, solve
    sol = solve(sk, motion, [ContactTargets("lhand", "lclavicle", frames, target_m)], SolverConfig())

See docs/ik.md for the method, the joint-limit policies and the figures.
"""

from .activity import Activity, activity
from .chains import Problem, build_problem
from .config import LIMIT_POLICIES, METHODS, ContactTargets, Solution, SolverConfig
from .jacobian import chain_fk, contact_jacobian, effector_jacobian, problem_jacobian
from .limits import allowed_range
from .metrics import ContactErrors, active_clearance, contact_errors
from .solve import solve

__all__ = [
    "LIMIT_POLICIES", "METHODS", "Activity", "ContactErrors", "ContactTargets", "Problem", "Solution",
    "SolverConfig", "active_clearance", "activity", "allowed_range", "build_problem", "chain_fk", "contact_errors",
    "contact_jacobian", "effector_jacobian", "problem_jacobian", "solve",
]
