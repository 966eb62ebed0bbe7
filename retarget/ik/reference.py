"""The seed's method as a plain per-frame loop: the baseline for bench/ and a cross-check.

Slow on purpose: one frame at a time, full-skeleton FK every iteration, ``np.linalg.pinv``,
a fixed step, a plain clamp to the ASF limits.
"""

from __future__ import annotations

import numpy as np

from ..kinematics import dof_table, forward_kinematics
from ..skeleton import Skeleton
from .limits import column_limits


def solve_frame_seed(sk: Skeleton, root, angles, start: str, effector: str, target_m, *, step=0.5,
                     epsilon=0.001, max_iterations=100, clamp=True):
    """Solve one frame with the seed method.

    root : (3,) [file units]; angles : (J, 3) [rad]; target_m : (3,) [m]
    returns : (angles (J, 3), error [m], iterations, converged)
    """
    chain = set(sk.chain(start, effector))
    e = sk.bone(effector)
    table = dof_table(sk)
    cols = [i for i, (b, _) in enumerate(table) if b in chain]
    var = np.array([table[i] for i in cols])
    lim = column_limits(sk, var)
    mpu = sk.metres_per_unit
    a = np.array(angles, dtype=np.float64)
    goal = np.asarray(target_m) / mpu
    it = 0
    while True:
        pose = forward_kinematics(sk, root[None], a[None], with_axes=True)
        p = pose.end[0, e]
        r = goal - p
        err = float(np.linalg.norm(r)) * mpu
        if err <= epsilon or it >= max_iterations:
            return a, err, it, err <= epsilon
        J = np.cross(pose.axes[0, cols], p[None] - pose.start[0, var[:, 0]]).T
        dq = step * (np.linalg.pinv(J, rtol=1e-8) @ r)
        q = a[var[:, 0], var[:, 1]] + dq
        if clamp:
            q = np.clip(q, lim[:, 0], lim[:, 1])
        a[var[:, 0], var[:, 1]] = q
        it += 1
