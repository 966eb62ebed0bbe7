"""The preview scene: meshes built once, node poses moved per frame.

Arrays first: :func:`skeleton_track`, :func:`marker_track` and :func:`plant_track` turn
a motion and its contacts into per-frame poses and states (numpy, vectorized over
frames). :class:`PreviewScene` then builds one pyrender scene from them (every mesh
made once: a capsule per bone, one shared joint sphere, obstacle meshes, the floor) and
per frame only sets node poses, visibilities and material colours before drawing with
the process's one offscreen renderer.
"""

from __future__ import annotations

from typing import NamedTuple, Sequence

import numpy as np

from ..kinematics import motion_fk
from ..obstacles.base import BONE_RADIUS_M
from ..skeleton import Motion, Skeleton
from . import geometry
from .backend import offscreen_renderer, pyrender_module

# Bones are drawn as the very capsules the obstacle clearance uses, so what touches in
# a preview is what the report calls contact.
JOINT_RADIUS_M = BONE_RADIUS_M
TARGET_RADIUS_M = 0.05  # larger than a bone, so a reached target shows around the hand
PLANT_RADIUS_M = 0.07

# Colours (linear RGB floats in [0, 1]).
BACKGROUND = (0.96, 0.96, 0.95)
BONE = (0.30, 0.50, 0.85)  # the motion
COMPARE_BONE = (0.95, 0.55, 0.15)  # the compare motion
COMPARE_THICKNESS = 0.6  # compare bones' radius relative to the motion's
ROLLED_BACK = (0.90, 0.08, 0.08)  # bones of a rolled-back frame, and the frame border
REACHED = (0.10, 0.75, 0.20)
MISSED = (0.90, 0.10, 0.10)
BLENDING = (0.95, 0.80, 0.10)
PLANT = (0.10, 0.70, 0.85)
OBSTACLE = (0.62, 0.55, 0.48)

# Marker states per frame.
INACTIVE, REACHED_STATE, MISSED_STATE, BLENDING_STATE = 0, 1, 2, 3


class SkeletonTrack(NamedTuple):
    """A motion's bones and joints as instance poses, in metres.

    bone_poses : (T, B, 4, 4) float, poses of a unit cylinder (radius 1, length 1 along
        z, centred) onto each drawn bone (those with a length), scaled to the bone radius
    joint_poses : (T, J, 4, 4) float, poses of a unit sphere onto each bone's end
    joints : (T, J, 3) float [m], bone end points (root: its position)
    """

    bone_poses: np.ndarray
    joint_poses: np.ndarray
    joints: np.ndarray


def skeleton_track(sk: Skeleton, motion: Motion, thickness: float = 1.0) -> SkeletonTrack:
    """FK of a whole motion turned into bone and joint instance poses [m].

    A bone is drawn as a cylinder of BONE_RADIUS_M between its joints plus a sphere of
    JOINT_RADIUS_M at each joint, which together make its capsule; ``thickness`` scales
    both radii.
    """
    pose = motion_fk(sk, motion)
    m = sk.metres_per_unit
    bones = np.flatnonzero(sk.length * m > 1e-6)
    start, end = pose.start[:, bones] * m, pose.end[:, bones] * m
    bone_poses = geometry.segment_transforms(start, end, np.ones(len(bones)))
    bone_poses[..., :3, :2] *= BONE_RADIUS_M * thickness
    joints = pose.end * m
    joint_poses = geometry.translations(joints)
    joint_poses[..., [0, 1, 2], [0, 1, 2]] = JOINT_RADIUS_M * thickness
    return SkeletonTrack(bone_poses, joint_poses, joints)


class MarkerTrack(NamedTuple):
    """One contact's target marker per frame.

    state : (T,) int, INACTIVE / REACHED_STATE / MISSED_STATE / BLENDING_STATE
    position : (T, 3) float [m] target (undefined where inactive)
    error_m : (T,) float [m] effector-to-target distance (nan where inactive)
    """

    state: np.ndarray
    position: np.ndarray
    error_m: np.ndarray


def marker_track(sk: Skeleton, joints, contact, epsilon: float) -> MarkerTrack:
    """Where a contact's target is and whether the drawn motion reaches it, per frame.

    joints : (T, J, 3) [m] bone end points of the drawn motion
    contact : anything with ``effector``, ``frames`` (K,) and ``target`` (K, 3) [m] and
        optionally ``weight`` (K,) (a retarget.ik.ContactTargets)
    Reached means the effector's end is within ``epsilon`` [m] of the target; frames
    where the contact is only partly blended in (weight < 1) are BLENDING.
    """
    T = joints.shape[0]
    frames = np.asarray(contact.frames, dtype=np.int64).reshape(-1)
    target = np.asarray(contact.target, dtype=np.float64).reshape(-1, 3)
    keep = (frames >= 0) & (frames < T)
    frames, target = frames[keep], target[keep]
    weight = getattr(contact, "weight", None)
    weight = np.ones(len(frames)) if weight is None else np.asarray(weight, float).reshape(-1)[keep]
    effector = sk.bone(contact.effector)
    state = np.zeros(T, np.int64)
    position = np.zeros((T, 3))
    error = np.full(T, np.nan)
    position[frames] = target
    error[frames] = np.linalg.norm(joints[frames, effector] - target, axis=-1)
    state[frames] = np.where(error[frames] <= epsilon, REACHED_STATE, MISSED_STATE)
    state[frames[(weight < 1.0) & (weight > 0.0)]] = BLENDING_STATE
    state[frames[weight <= 0.0]] = INACTIVE
    return MarkerTrack(state, position, error)


def plant_track(plant, T: int, floor_y: float) -> tuple[np.ndarray, np.ndarray]:
    """A planted foot's footprint: (T,) bool where planted, (T, 3) [m] on the floor below the pin."""
    frames = np.asarray(plant.frames, dtype=np.int64).reshape(-1)
    target = np.asarray(plant.target, dtype=np.float64).reshape(-1, 3)
    keep = (frames >= 0) & (frames < T)
    frames, target = frames[keep], target[keep]
    weight = getattr(plant, "weight", None)
    if weight is not None:
        on = np.asarray(weight, float).reshape(-1)[keep] > 0.0
        frames, target = frames[on], target[on]
    active = np.zeros(T, bool)
    active[frames] = True
    position = np.zeros((T, 3))
    position[frames] = target
    position[frames, 1] = floor_y + 0.003
    return active, position


def status_array(status, T: int) -> np.ndarray:
    """Per-frame status strings from None, a (T,) array or a record with ``.status``."""
    if status is None:
        return np.full(T, "free", dtype=object)
    status = getattr(status, "status", status)
    arr = np.asarray(status).reshape(-1)
    if arr.shape != (T,):
        raise ValueError(f"status: expected ({T},) per-frame values, got shape {arr.shape}")
    return arr.astype(str)


def _material(pyrender, colour, roughness=0.65):
    return pyrender.MetallicRoughnessMaterial(
        baseColorFactor=(float(colour[0]), float(colour[1]), float(colour[2]), 1.0),
        metallicFactor=0.0, roughnessFactor=float(roughness),
    )


def _mesh(pyrender, mesh, material, smooth=True):
    """A pyrender mesh that keeps ``material`` itself (from_trimesh would deep-copy it)."""
    if smooth:
        positions, normals, indices = mesh.vertices, mesh.vertex_normals, mesh.faces
    else:
        positions = mesh.vertices[mesh.faces].reshape(-1, 3)
        normals = np.repeat(mesh.face_normals, 3, axis=0)
        indices = None
    prim = pyrender.Primitive(positions=np.array(positions, np.float32), normals=np.array(normals, np.float32),
                              indices=None if indices is None else np.array(indices), material=material)
    return pyrender.Mesh([prim])


def _set_colour(material, colour) -> None:
    material.baseColorFactor = (float(colour[0]), float(colour[1]), float(colour[2]), 1.0)


class _Instanced:
    """A mesh drawn once per pose with one draw call; poses change every frame.

    pyrender uploads instance poses when a primitive first meets the GL context, so a
    new pose set means a new (tiny) primitive over the same vertex arrays and material;
    the renderer frees the old one's buffers.
    """

    def __init__(self, pyrender, scene, mesh, material, poses):
        self._pr = pyrender
        self._arrays = dict(positions=np.array(mesh.vertices, np.float32),
                            normals=np.array(mesh.vertex_normals, np.float32),
                            indices=np.array(mesh.faces, np.uint32))
        self.material = material
        self.node = scene.add(self._make(poses))

    def _make(self, poses):
        prim = self._pr.Primitive(**self._arrays, material=self.material, poses=poses)
        return self._pr.Mesh([prim])

    def set_poses(self, poses) -> None:
        self.node.mesh = self._make(poses)


class _SkeletonNodes(NamedTuple):
    track: SkeletonTrack
    bones: _Instanced
    joints: _Instanced
    colour: tuple


def _behind(depth, bg_depth, covered) -> np.ndarray:
    """(H, W) bool: moving-layer pixels hidden by the static layer.

    Edge pixels only partly covered can resolve to depth 0 (no sample there); they take
    the nearest depth of their 4-neighbours so a hidden limb leaves no dotted outline.
    """
    d = np.where(depth > 0, depth, np.inf).astype(np.float32)
    near = d.copy()
    near[1:] = np.minimum(near[1:], d[:-1])
    near[:-1] = np.minimum(near[:-1], d[1:])
    near[:, 1:] = np.minimum(near[:, 1:], d[:, :-1])
    near[:, :-1] = np.minimum(near[:, :-1], d[:, 1:])
    d = np.where(depth > 0, d, near)
    return covered & np.isfinite(d) & (bg_depth > 0) & (d >= bg_depth)


class PreviewScene:
    """One clip's scene, built once; ``draw(t)`` renders frame ``t`` as (H, W, 3) uint8.

    sk : the skeleton of every motion drawn
    motion : the motion drawn in BONE blue (normally the solved one); ``draw``'s
        ``rolled_back`` refers to it: its bones turn ROLLED_BACK red
    compare : another motion drawn at the same time in COMPARE_BONE orange (e.g. the input)
    obstacles : objects with ``to_trimesh()`` returning a mesh in [m]
    contacts : ContactTargets-like records drawn as target spheres
    feet : ContactTargets-like foot plants drawn as footprints on the floor
    size : (width, height) [px]
    epsilon : [m] a target counts as reached within this distance

    The camera is fixed, so the static part (floor, obstacles) is drawn once with its
    depth; each frame draws only the moving part (skeletons, targets, footprints) on a
    transparent background and composites it over the static image by depth. That
    keeps the expensive per-pixel shading to the few pixels that change.
    """

    def __init__(self, sk: Skeleton, motion: Motion, *, size=(640, 480), obstacles=(),
                 contacts: Sequence = (), feet: Sequence = (), compare: Motion | None = None,
                 epsilon: float = 0.001):
        pr = pyrender_module()
        import trimesh

        self._pr = pr
        self.size = (int(size[0]), int(size[1]))
        if min(self.size) < 8:
            raise ValueError(f"size: at least 8x8 pixels, got {self.size[0]}x{self.size[1]}")
        self.n_frames = motion.n_frames
        tracks = [(skeleton_track(sk, motion), BONE)]
        if compare is not None:
            if compare.n_frames != motion.n_frames:
                raise ValueError(
                    f"compare: the motions differ in length ({motion.n_frames} and {compare.n_frames} frames)"
                )
            # Thinner, so it hides inside the motion where the two agree and shows
            # only where they differ (a same-size copy z-fights over the motion).
            tracks.append((skeleton_track(sk, compare, COMPARE_THICKNESS), COMPARE_BONE))

        # The floor lies just under the lowest joint of any frame.
        joints_all = np.concatenate([t.joints.reshape(-1, 3) for t, _ in tracks])
        self.floor_y = float(np.nanmin(joints_all[:, 1])) - JOINT_RADIUS_M
        view_points = [joints_all[:: max(1, len(joints_all) // 20000)]]
        obstacle_meshes = [o.to_trimesh() for o in obstacles]
        view_points += [np.asarray(mesh.bounds, float) for mesh in obstacle_meshes]
        self.markers = [marker_track(sk, tracks[0][0].joints, c, epsilon) for c in contacts]
        view_points += [m.position[m.state != INACTIVE] for m in self.markers]
        self.plants = [plant_track(f, self.n_frames, self.floor_y) for f in feet]
        points = np.concatenate(view_points)
        direction = geometry.view_direction(tracks[0][0].joints[:, 0, [0, 2]])
        self.camera = geometry.fit_camera(points, self.size[0] / self.size[1], direction)

        self.static = pr.Scene(bg_color=(*BACKGROUND, 1.0), ambient_light=(0.35, 0.35, 0.35))
        self.dynamic = pr.Scene(bg_color=(0.0, 0.0, 0.0, 0.0), ambient_light=(0.35, 0.35, 0.35))
        lo, hi = points.min(axis=0), points.max(axis=0)
        centre = 0.5 * (lo + hi)
        for scene in (self.static, self.dynamic):
            scene.add(pr.PerspectiveCamera(yfov=self.camera.yfov, aspectRatio=self.size[0] / self.size[1],
                                           znear=self.camera.znear, zfar=self.camera.zfar), pose=self.camera.pose)
            # A key light from above the camera and a weaker fill light from the far side.
            key = geometry.look_at(self.camera.pose[:3, 3] + np.array([0.0, 3.0, 0.0]), centre)
            scene.add(pr.DirectionalLight(color=np.ones(3), intensity=3.0), pose=key)
            fill = geometry.look_at(centre - direction * np.array([1.0, -1.0, 1.0]), centre)
            scene.add(pr.DirectionalLight(color=np.ones(3), intensity=1.0), pose=fill)

        verts, faces, colours = geometry.checker_floor(lo[[0, 2]] - 1.0, hi[[0, 2]] + 1.0, self.floor_y)
        floor = trimesh.Trimesh(verts, faces, face_colors=(colours * 255).astype(np.uint8), process=False)
        self.static.add(pr.Mesh.from_trimesh(floor, smooth=False))
        for mesh in obstacle_meshes:
            self.static.add(_mesh(pr, mesh, _material(pr, OBSTACLE, 0.8), smooth=False))

        sphere = trimesh.creation.icosphere(subdivisions=2, radius=1.0)
        cylinder = trimesh.creation.cylinder(radius=1.0, height=1.0, sections=14)
        self.skeletons = []
        for track, colour in tracks:
            bones = _Instanced(pr, self.dynamic, cylinder, _material(pr, colour), track.bone_poses[0])
            joints = _Instanced(pr, self.dynamic, sphere, _material(pr, np.asarray(colour) * 0.7), track.joint_poses[0])
            self.skeletons.append(_SkeletonNodes(track, bones, joints, colour))
        self.marker_nodes = []
        for _ in self.markers:
            mat = _material(pr, REACHED, 0.4)
            mesh = _mesh(pr, sphere.copy().apply_scale(TARGET_RADIUS_M), mat)
            self.marker_nodes.append((self.dynamic.add(mesh), mesh, mat))
        self.plant_nodes = []
        disc = trimesh.creation.cylinder(radius=PLANT_RADIUS_M, height=0.004, sections=24)
        disc.apply_transform(np.array([[1, 0, 0, 0], [0, 0, -1, 0], [0, 1, 0, 0], [0, 0, 0, 1.0]]))
        for _ in self.plants:
            mesh = _mesh(pr, disc.copy(), _material(pr, PLANT, 0.5), smooth=False)
            self.plant_nodes.append((self.dynamic.add(mesh), mesh))
        self._background = None  # (colour (H, W, 3) float, depth (H, W)), drawn on first use

    def set_frame(self, t: int, rolled_back: bool = False) -> None:
        """Move every moving node to frame ``t``; colour the motion's bones red if rolled back."""
        for k, sknodes in enumerate(self.skeletons):
            sknodes.bones.set_poses(sknodes.track.bone_poses[t])
            sknodes.joints.set_poses(sknodes.track.joint_poses[t])
            red = rolled_back and k == 0
            colour = np.asarray(ROLLED_BACK if red else sknodes.colour)
            _set_colour(sknodes.bones.material, colour)
            _set_colour(sknodes.joints.material, colour * 0.7)
        for (node, mesh, mat), marker in zip(self.marker_nodes, self.markers):
            state = marker.state[t]
            mesh.is_visible = bool(state != INACTIVE)
            if state != INACTIVE:
                self.dynamic.set_pose(node, geometry.translations(marker.position[t]))
                _set_colour(mat, {REACHED_STATE: REACHED, MISSED_STATE: MISSED, BLENDING_STATE: BLENDING}[int(state)])
        for (node, mesh), (active, position) in zip(self.plant_nodes, self.plants):
            mesh.is_visible = bool(active[t])
            if active[t]:
                self.dynamic.set_pose(node, geometry.translations(position[t]))

    def background(self) -> np.ndarray:
        """The static layer alone (floor, obstacles): (H, W, 3) uint8."""
        return self._static_layer()[0].copy()

    def _static_layer(self):
        if self._background is None:
            color, depth = offscreen_renderer(*self.size).render(self.static)
            self._background = (np.ascontiguousarray(color[..., :3]), depth)
        return self._background

    def render(self) -> np.ndarray:
        """Draw the scene as it stands: (H, W, 3) uint8."""
        bg, bg_depth = self._static_layer()
        rgba, depth = offscreen_renderer(*self.size).render(self.dynamic, flags=self._pr.RenderFlags.RGBA)
        # Over a (0,0,0,0) clear colour the multisample resolve gives premultiplied colour;
        # only pixels the moving layer touches are blended.
        out = bg.copy()
        covered = rgba[..., 3] > 0
        rows, cols = np.flatnonzero(covered.any(axis=1)), np.flatnonzero(covered.any(axis=0))
        if len(rows) == 0:
            return out
        box = np.s_[max(rows[0] - 1, 0):rows[-1] + 2, max(cols[0] - 1, 0):cols[-1] + 2]
        covered[box] &= ~_behind(depth[box], bg_depth[box], covered[box])
        a = rgba[covered, 3:4].astype(np.float32) / 255.0
        blended = out[covered].astype(np.float32) * (1.0 - a) + rgba[covered, :3]
        out[covered] = np.clip(blended + 0.5, 0, 255).astype(np.uint8)
        return out

    def draw(self, t: int, rolled_back: bool = False) -> np.ndarray:
        self.set_frame(t, rolled_back)
        return self.render()
