"""retarget: motion retargeting for Acclaim ASF/AMC clips.

The library is usable without the CLI::

    from retarget import read_asf, read_amc, motion_fk
    sk = read_asf("02.asf")
    clip = read_amc("02_01.amc", sk)
    pose = motion_fk(sk, clip)          # pose.end: (T, J, 3) [file units]
"""

from .acclaim import read_amc, read_asf, write_amc, write_asf
from .errors import ConfigError, ParseError, RetargetError, SkeletonError
from .kinematics import Pose, dof_table, forward_kinematics, motion_fk
from .skeleton import Motion, Skeleton

__all__ = [
    "ConfigError", "Motion", "ParseError", "Pose", "RetargetError", "Skeleton", "SkeletonError",
    "dof_table", "forward_kinematics", "motion_fk", "read_amc", "read_asf", "write_amc", "write_asf",
]
__version__ = "0.1.0"
