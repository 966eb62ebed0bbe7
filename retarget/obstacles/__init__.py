"""Obstacles: signed clearance (positive outside, negative = penetration) of points and bones.

    from retarget.obstacles import Sphere, obstacle_from_config, bone_clearance
    ball = Sphere(center=(0.2, 1.0, 0.4), radius=0.15)
    dist, normal = ball.clearance(points_m)            # (N,), (N, 3)
    bc = bone_clearance(starts_m, ends_m, [ball])      # (T, J) clearance, point, normal, ...

See docs/contacts-obstacles.md for the keys, sign conventions, bone radius and figures.
"""

from .base import BONE_RADIUS_M, DEFAULT_THRESHOLD_M, REPULSIONS, SAMPLES_PER_BONE, Clearance, Obstacle
from .config import obstacle_from_config, obstacles_from_config
from .mesh import ENGINES, Mesh, from_trimesh, load_mesh
from .primitives import Box, Capsule, Plane, Sphere
from .segments import BoneClearance, bone_clearance, frame_clearance, motion_bone_clearance, penetrating_frames

__all__ = [
    "BONE_RADIUS_M", "DEFAULT_THRESHOLD_M", "ENGINES", "REPULSIONS", "SAMPLES_PER_BONE",
    "BoneClearance", "Box", "Capsule", "Clearance", "Mesh", "Obstacle", "Plane", "Sphere",
    "bone_clearance", "frame_clearance", "from_trimesh", "load_mesh", "motion_bone_clearance",
    "obstacle_from_config", "obstacles_from_config", "penetrating_frames",
]
