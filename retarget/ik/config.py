"""Records of the solve stage: its configuration, its inputs (contacts) and its result."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, ClassVar

import numpy as np

from ..settings import above, at_least, at_most, check_record, integer, one_of, real, setting
from ..skeleton import Motion

if TYPE_CHECKING:
    from .continuity import Steps

METHODS = ("pinv", "dls")
LIMIT_POLICIES = ("hold", "clamp", "off")
#: Ranges of the numeric ``[solver]`` keys (docs/pipeline.md). A step above 2
#: overshoots every iteration by more than the error it corrects, so the angles grow
#: without bound; a step or a non-zero damping below their minimum makes the solver's
#: ratios overflow. The upper bounds are far beyond any use and keep the arithmetic finite.
STEP_RANGE = (1e-3, 2.0)
MAX_EPSILON_M = 10.0
MAX_ITERATIONS = 10_000
DAMPING_RANGE_M = (1e-6, 10.0)  # or exactly 0 (no damping)


@dataclass(frozen=True)
class SolverConfig:
    """The ``[solver]`` table: how each frame's IK is iterated.

    method : "pinv" (SVD pseudo-inverse, step-scaled: the seed's method) or "dls"
        (damped least squares, damping grows near singularities)
    step : scale of every update (1.0 = full Gauss-Newton step), in STEP_RANGE
    epsilon : [m] a contact is reached when its effector is this close to the target,
        in (0, MAX_EPSILON_M]
    max_iterations : iterations per frame at most, 1..MAX_ITERATIONS
    joint_limits : "hold" (never further outside the ASF range than the input),
        "clamp" (plain clamp to the ASF range, the seed's) or "off"
    damping : [m] DLS base damping, 0 or in DAMPING_RANGE_M
    chunk_frames : frames solved together in one batch (bounds memory)
    """

    SECTION: ClassVar[str] = "solver"

    method: str = setting("dls", one_of(METHODS))
    step: float = setting(1.0, real(), above(0), at_least(STEP_RANGE[0], worded=True), at_most(STEP_RANGE[1]))
    epsilon: float = setting(0.001, real(), above(0), at_most(MAX_EPSILON_M, " [m]"))
    max_iterations: int = setting(100, integer(), above(0), at_most(MAX_ITERATIONS))
    joint_limits: str = setting("hold", one_of(LIMIT_POLICIES))
    damping: float = setting(0.05, real(), at_least(0), at_least(DAMPING_RANGE_M[0], " [m]", worded=True, or_zero=True),
                             at_most(DAMPING_RANGE_M[1], " [m]"))
    chunk_frames: int = setting(2048, integer(), above(0))

    def __post_init__(self):
        check_record(self)


@dataclass(frozen=True, eq=False)
class ContactTargets:
    """One resolved contact: where an effector must be, on which frames.

    effector : bone whose END must reach the target
    start : first bone of the chain (an ancestor of ``effector``, or "root")
    frames : (K,) int, sorted unique 0-based frame indices where the contact is active
    target : (K, 3) float [m] world position per active frame
    weight : (K,) float in [0, 1], blend from the input position toward the target
        (1 = on target; feet blend in and out); None means 1 everywhere
    name : label for reports, e.g. "lhand" or "foot:ltoes"
    """

    effector: str
    start: str
    frames: np.ndarray
    target: np.ndarray
    weight: np.ndarray | None = None
    name: str = ""

    def __post_init__(self):
        frames = np.asarray(self.frames)
        if frames.ndim != 1 or (frames.size and not np.issubdtype(frames.dtype, np.integer)):
            raise ValueError(f"contact {self.label}: frames must be a (K,) int array, got {frames.shape} {frames.dtype}")
        frames = frames.astype(np.int64)
        if frames.size and (frames[0] < 0 or np.any(np.diff(frames) <= 0)):
            raise ValueError(f"contact {self.label}: frames must be sorted, unique and >= 0")
        target = np.asarray(self.target, dtype=np.float64).reshape(-1, 3) if np.size(self.target) else np.zeros((0, 3))
        if target.shape != (len(frames), 3):
            raise ValueError(f"contact {self.label}: target must be ({len(frames)}, 3) [m], got {np.shape(self.target)}")
        object.__setattr__(self, "frames", _readonly(frames))
        object.__setattr__(self, "target", _readonly(target))
        if self.weight is not None:
            w = np.asarray(self.weight, dtype=np.float64)
            if w.shape != (len(frames),) or not np.all((w >= 0) & (w <= 1)):
                raise ValueError(f"contact {self.label}: weight must be ({len(frames)},) in [0, 1]")
            object.__setattr__(self, "weight", _readonly(w))

    @property
    def label(self) -> str:
        return self.name or self.effector

    def weights(self) -> np.ndarray:
        """(K,) float blend weights (ones when none were given)."""
        return np.ones(len(self.frames)) if self.weight is None else self.weight


@dataclass(frozen=True, eq=False)
class Solution:
    """What the solver produced for one clip (before the stability check).

    motion : the solved motion; frames with no active contact are the input pose exactly
    active : (T,) bool, any contact active on the frame
    error_m : (T,) float [m], max contact error over the active contacts (0 where free)
    iterations : (T,) int, iterations used (0 where free)
    converged : (T,) bool, every active contact within epsilon (True where free)
    min_clearance_m : (T,) float [m], smallest clearance between chain bones and
        obstacles, positive outside, negative = penetration (inf without obstacles)
    jitter : dict of summary figures (frame-to-frame joint acceleration of input and
        output over the active frames, [deg/frame^2]), for reports
    warm_started : (T,) bool, frames solved again from a neighbour's solution to stay on
        its IK branch (None: not recorded)
    steps : continuity.Steps of ``motion`` (the input's and the solution's bone ends and
        the excess of every transition), for the check to reuse (None: not computed)
    """

    motion: Motion
    active: np.ndarray
    error_m: np.ndarray
    iterations: np.ndarray
    converged: np.ndarray
    min_clearance_m: np.ndarray
    jitter: dict = field(default_factory=dict)
    warm_started: np.ndarray | None = None
    steps: Steps | None = None


def blended_goal(p_input_m: np.ndarray, weight: np.ndarray, target_m: np.ndarray) -> np.ndarray:
    """The goal of a contact: ``p_in + w (target - p_in)`` [m], blended from the input
    position of its effector by its weight (0 = the input, 1 = the target).

    p_input_m, target_m : (..., 3) [m]; weight : (...) in [0, 1]; returns (..., 3) [m]
    """
    return p_input_m + weight[..., None] * (target_m - p_input_m)


def _readonly(a: np.ndarray) -> np.ndarray:
    a = np.array(a)
    a.flags.writeable = False
    return a
