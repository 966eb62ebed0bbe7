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
