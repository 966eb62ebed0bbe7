"""The preview scene: meshes built once, node poses moved per frame.

Arrays first: :func:`skeleton_track`, :func:`marker_track`, :func:`plant_track` and
:func:`foot_centres` turn a motion and its contacts into per-frame poses and states
(numpy, vectorized over frames). :class:`PreviewScene` then builds pyrender scenes from
them (every mesh made once: a capsule per bone, one shared joint sphere, obstacle
meshes, the floor) and per frame only sets node poses, visibilities and material colours
before drawing with the process's one offscreen renderer. Marks that must never hide
behind a bone (foot pins and trails, missed targets) are drawn flat over the image with
Pillow, at the points the camera projects them to.
"""

from __future__ import annotations

from typing import NamedTuple, Sequence

import numpy as np

from ..kinematics import motion_fk
from ..obstacles.base import BONE_RADIUS_M
from ..skeleton import UP_AXIS, Motion, Skeleton
from . import geometry
from .backend import offscreen_renderer, pyrender_module

# Bones are drawn as the very capsules the obstacle clearance uses, so what touches in
# a preview is what the report calls contact.
JOINT_RADIUS_M = BONE_RADIUS_M
TARGET_RADIUS_M = 0.05  # larger than a bone, so a reached target shows around the hand
PLANT_RADIUS_M = 0.07

# The compare motion (the input) is a thin "ghost" drawn over the motion: a millimetre
# to centimetre correction moves a bone by less than its own 3 cm radius, so a ghost
# drawn by depth alone would stay inside the motion's capsules and never show.
GHOST_THICKNESS = 0.3  # the ghost's wire: this times a bone's radius either side of its axis
GHOST_MIN_PX = 1.2  # ... but at least this many pixels either side
GHOST_OPACITY = 0.9  # over the background, the floor and obstacles
GHOST_SEEN_THROUGH = 0.55  # over the motion's bones

# The zoomed foot inset: a second camera that follows the planted foot.
INSET_FRACTION = 0.4  # inset width and height relative to the frame
INSET_VIEW_M = 0.4  # width of the world it shows at the foot [m]
INSET_LIFT_M = 0.06  # it looks this far above the pinned point, so the ankle is in view
INSET_NEAR_M = 0.15  # and clips everything nearer than this in front of the foot [m]
INSET_TILE_M = 0.1  # its floor's finer tiles, a ruler for sliding
INSET_TEXTURE_M = 1.2  # its floor texture reaches this far from the foot [m] (a multiple of 2 tiles)
INSET_TEXTURE_PPM = 300  # texels a metre
SAME_FOOT_M = 0.3  # plants pinned this close together on a frame are one foot (ankle + toe)

# Colours (linear RGB floats in [0, 1]).
BACKGROUND = (0.96, 0.96, 0.95)
BONE = (0.30, 0.50, 0.85)  # the motion (normally the solved one)
GHOST = (0.10, 0.09, 0.13)  # the compare motion (normally the input): dark ink over the blue
ROLLED_BACK = (0.93, 0.42, 0.0)  # amber-orange: bones of a rolled-back frame, the frame border and label box
REACHED = (0.10, 0.75, 0.20)
MISSED = (0.85, 0.10, 0.75)  # magenta, and a cross with a dark outline: never amber on amber
BLENDING = (0.95, 0.85, 0.10)
PLANT = (0.10, 0.70, 0.85)
OBSTACLE = (0.62, 0.55, 0.48)
INK = (0.08, 0.08, 0.10)  # outlines of the flat marks, the inset's frame


def rgb8(colour) -> tuple:
    """A [0, 1] float colour as a 0-255 integer triple (for Pillow and pixel tests)."""
    return tuple(int(round(255 * float(c))) for c in colour)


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


def skeleton_track(sk: Skeleton, motion: Motion, radius_m: float = BONE_RADIUS_M) -> SkeletonTrack:
    """FK of a whole motion turned into bone and joint instance poses [m].

    A bone is drawn as a cylinder of ``radius_m`` between its joints plus a sphere of
    the same radius at each joint, which together make its capsule.
    """
    pose = motion_fk(sk, motion)
    m = sk.metres_per_unit
    bones = np.flatnonzero(sk.length * m > 1e-6)
    start, end = pose.start[:, bones] * m, pose.end[:, bones] * m
    bone_poses = geometry.segment_transforms(start, end, np.ones(len(bones)))
    bone_poses[..., :3, :2] *= radius_m
    joints = pose.end * m
    joint_poses = geometry.translations(joints)
    joint_poses[..., [0, 1, 2], [0, 1, 2]] = radius_m * JOINT_RADIUS_M / BONE_RADIUS_M
    return SkeletonTrack(bone_poses, joint_poses, joints)


class MarkerTrack(NamedTuple):
    """One contact's target marker per frame.

    state : (T,) int, INACTIVE / REACHED_STATE / MISSED_STATE / BLENDING_STATE
    position : (T, 3) float [m] target (undefined where inactive)
    error_m : (T,) float [m] effector-to-target distance (nan where inactive)
    effector : index of the bone whose END should reach the target
    """

    state: np.ndarray
    position: np.ndarray
    error_m: np.ndarray
    effector: int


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
    return MarkerTrack(state, position, error, effector)


class PlantTrack(NamedTuple):
    """One foot plant (one pinned foot point) per frame.

    bone : index of the bone whose END is the pinned point
    active : (T,) bool, frames where the pin is on (weight > 0)
    pin : (T, 3) float [m] where the point is pinned (undefined where inactive)
    footprint : (T, 3) float [m] the floor just below the pin
    since : (T,) int, first frame of the run of active frames that holds each frame
        (-1 where inactive)
    trail_from : (T,) int, first full-weight frame of that run, where a trail starts
        (-1 where inactive or still blending in: the foot is landing, not skating)
    """

    bone: int
    active: np.ndarray
    pin: np.ndarray
    footprint: np.ndarray
    since: np.ndarray
    trail_from: np.ndarray


def plant_track(sk: Skeleton, plant, T: int, floor_y: float) -> PlantTrack:
    """A foot plant (ContactTargets-like: ``effector``, ``frames``, ``target`` [m],
    optional ``weight``) as per-frame arrays over a clip of ``T`` frames."""
    frames = np.asarray(plant.frames, dtype=np.int64).reshape(-1)
    target = np.asarray(plant.target, dtype=np.float64).reshape(-1, 3)
    keep = (frames >= 0) & (frames < T)
    frames, target = frames[keep], target[keep]
    weight = getattr(plant, "weight", None)
    weight = np.ones(len(frames)) if weight is None else np.asarray(weight, float).reshape(-1)[keep]
    on = weight > 0.0
    frames, target, weight = frames[on], target[on], weight[on]
    active = np.zeros(T, bool)
    active[frames] = True
    held = np.zeros(T, bool)
    held[frames[weight >= 1.0]] = True
    pin = np.zeros((T, 3))
    pin[frames] = target
    footprint = pin.copy()
    footprint[frames, UP_AXIS] = floor_y + 0.003
    idx = np.arange(T)
    starts = active & ~np.concatenate([[False], active[:-1]])
    since = np.where(active, np.maximum.accumulate(np.where(starts, idx, -1)), -1) if T else np.zeros(0, np.int64)
    # the first held frame at or after each run's start, carried forward within the run
    first_held = held & ~np.concatenate([[False], held[:-1]])
    mark = np.maximum.accumulate(np.where(first_held, idx, -1)) if T else np.zeros(0, np.int64)
    trail_from = np.where(active & (mark >= since), mark, -1)
    return PlantTrack(sk.bone(plant.effector), active, pin, footprint, since, trail_from)


def foot_centres(plants: Sequence[PlantTrack]) -> np.ndarray | None:
    """(T, 3) [m] the point a foot close-up follows, or None when no plant is ever on.

    On a frame with plants on, it is the pin of the foot planted longest (the plant on
    since the earliest frame, averaged with any other pin within SAME_FOOT_M of it: the
    same foot's other point), so the view stays on the standing foot until it lifts and
    then cuts to the one that took over (previews skip frames, so a cut reads better than
    a pan); between plants (a run's flight) it glides from one to the next (linear in
    frames) and holds before the first and after the last.
    """
    if not plants:
        return None
    active = np.stack([p.active for p in plants])  # (P, T)
    T = active.shape[1]
    on = active.any(axis=0)
    if not on.any():
        return None
    since = np.where(active, np.stack([p.since for p in plants]), np.iinfo(np.int64).max)
    pins = np.stack([p.pin for p in plants])  # (P, T, 3)
    lead = pins[since.argmin(axis=0), np.arange(T)]
    same = active & (np.linalg.norm(pins - lead[None], axis=-1) < SAME_FOOT_M)
    n = np.maximum(same.sum(axis=0), 1)[:, None]
    centre = (pins * same[..., None]).sum(axis=0) / n
    known = np.flatnonzero(on)
    frames = np.arange(T)
    return np.stack([np.interp(frames, known, centre[known, k]) for k in range(3)], axis=-1)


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


def _layer(out, rgba, depth, under_depth) -> np.ndarray:
    """Blend a premultiplied RGBA layer over ``out`` (changed in place) by depth.

    under_depth : (H, W) depth of what is already drawn (0 = nothing there); layer
        pixels behind it are left out
    Returns (H, W) bool, the pixels where the layer shows.
    """
    covered = rgba[..., 3] > 0
    rows, cols = np.flatnonzero(covered.any(axis=1)), np.flatnonzero(covered.any(axis=0))
    if len(rows) == 0:
        return covered
    box = np.s_[max(rows[0] - 1, 0):rows[-1] + 2, max(cols[0] - 1, 0):cols[-1] + 2]
    covered[box] &= ~_behind(depth[box], under_depth[box], covered[box])
    a = rgba[covered, 3:4].astype(np.float32) / 255.0
    blended = out[covered].astype(np.float32) * (1.0 - a) + rgba[covered, :3]
    out[covered] = np.clip(blended + 0.5, 0, 255).astype(np.uint8)
    return covered


class PreviewScene:
    """One clip's scene, built once; ``draw(t)`` renders frame ``t`` as (H, W, 3) uint8.

    sk : the skeleton of every motion drawn
    motion : the motion drawn in BONE blue (normally the solved one); ``draw``'s
        ``rolled_back`` refers to it: its bones turn ROLLED_BACK amber
    compare : another motion (normally the input) drawn as a thin dark wire GHOST over
        everything, fainter where it lies over the motion's bones, so a correction of a
        centimetre shows as the wire leaving the middle of the bone
    obstacles : objects with ``to_trimesh()`` returning a mesh in [m]
    contacts : ContactTargets-like records drawn as target spheres (a missed one also
        gets a magenta cross with a dark outline and a line from its effector)
    feet : ContactTargets-like foot plants, any number (e.g. ankle and toe per foot):
        a footprint on the floor, a cyan ring at the pinned point and the trail of the
        compare motion's point (else the motion's) since the plant's first full-weight frame
    inset : draw a zoomed close-up of the planted foot in a corner; None: when there
        are plants and no contact target is ever active (the feet are the only change)
    size : (width, height) [px]
    epsilon : [m] a target counts as reached within this distance

    The main camera is fixed, so the static part (floor, obstacles) is drawn once with
    its depth; each frame draws only the moving part (skeleton, targets, footprints) on
    a transparent background and composites it over the static image by depth. That
    keeps the expensive per-pixel shading to the few pixels that change. The ghost and
    the marks are flat drawings over the result (no GL pass). The inset camera moves
    with the foot, so it draws the moving part over a floor mapped from a tile texture.
    """

    def __init__(self, sk: Skeleton, motion: Motion, *, size=(640, 480), obstacles=(),
                 contacts: Sequence = (), feet: Sequence = (), compare: Motion | None = None,
                 epsilon: float = 0.001, inset: bool | None = None):
        pr = pyrender_module()
        import trimesh

        from PIL import Image

        self._pr, self._pil = pr, Image
        self.size = (int(size[0]), int(size[1]))
        if min(self.size) < 8:
            raise ValueError(f"size: at least 8x8 pixels, got {self.size[0]}x{self.size[1]}")
        self.n_frames = motion.n_frames
        track = skeleton_track(sk, motion)
        joints_all = [track.joints.reshape(-1, 3)]
        self.ghost = None  # (starts, ends) (T, B, 3) [m] of the compare motion's bones
        if compare is not None:
            if compare.n_frames != motion.n_frames:
                raise ValueError(
                    f"compare: the motions differ in length ({motion.n_frames} and {compare.n_frames} frames)"
                )
            pose = motion_fk(sk, compare)
            m = sk.metres_per_unit
            bones = np.flatnonzero(sk.length * m > 1e-6)
            self.ghost = (pose.start[:, bones] * m, pose.end[:, bones] * m)
            compare_joints = pose.end * m
            joints_all.append(compare_joints.reshape(-1, 3))
        joints_all = np.concatenate(joints_all)

        # The floor lies just under the lowest joint of any frame.
        self.floor_y = float(np.nanmin(joints_all[:, UP_AXIS])) - JOINT_RADIUS_M
        view_points = [joints_all[:: max(1, len(joints_all) // 20000)]]
        obstacle_meshes = [o.to_trimesh() for o in obstacles]
        view_points += [np.asarray(mesh.bounds, float) for mesh in obstacle_meshes]
        self.markers = [marker_track(sk, track.joints, c, epsilon) for c in contacts]
        view_points += [m.position[m.state != INACTIVE] for m in self.markers]
        self.plants = [plant_track(sk, f, self.n_frames, self.floor_y) for f in feet]
        points = np.concatenate(view_points)
        aspect = self.size[0] / self.size[1]
        direction = geometry.view_direction(track.joints[:, 0, [0, 2]])
        self.camera = geometry.fit_camera(points, aspect, direction)
        lo, hi = points.min(axis=0), points.max(axis=0)
        centre = 0.5 * (lo + hi)

        # The foot point each trail follows: the compare motion's (the input) if given.
        self._trail_joints = compare_joints if compare is not None else track.joints
        self._joints = track.joints
        if inset is None:
            inset = bool(self.plants) and not any((m.state != INACTIVE).any() for m in self.markers)
        centres = foot_centres(self.plants) if inset else None
        self.inset_size = (max(8, round(self.size[0] * INSET_FRACTION)), max(8, round(self.size[1] * INSET_FRACTION)))
        self.inset_poses = None  # (T, 4, 4) the inset camera per frame
        # follow_poses' distance from the inset camera to the point it looks at [m]
        self._inset_d = 0.5 * INSET_VIEW_M / (np.tan(self.camera.yfov / 2.0) * aspect)
        if centres is not None:
            self.inset_poses = geometry.follow_poses(centres + [0.0, INSET_LIFT_M, 0.0], self.camera.pose[:3, 2],
                                                     INSET_VIEW_M, aspect, self.camera.yfov)
        self.inset_corners = None  # (T,) the inset's corner per frame
        if self.inset_poses is not None:
            both = track.joints if compare is None else np.concatenate([track.joints, compare_joints], axis=1)
            self.inset_corners = self._pick_corners(both)

        self.static = pr.Scene(bg_color=(*BACKGROUND, 1.0), ambient_light=(0.35, 0.35, 0.35))
        self.dynamic = pr.Scene(bg_color=(0.0, 0.0, 0.0, 0.0), ambient_light=(0.35, 0.35, 0.35))
        for scene in (self.static, self.dynamic):
            cam = pr.PerspectiveCamera(yfov=self.camera.yfov, aspectRatio=aspect,
                                       znear=self.camera.znear, zfar=self.camera.zfar)
            self._main_camera = scene.add(cam, pose=self.camera.pose)  # the dynamic scene's is kept
            # A key light from above the camera and a weaker fill light from the far side.
            key = geometry.look_at(self.camera.pose[:3, 3] + 3.0 * geometry.UP, centre)
            scene.add(pr.DirectionalLight(color=np.ones(3), intensity=3.0), pose=key)
            fill = geometry.look_at(centre - direction * np.array([1.0, -1.0, 1.0]), centre)
            scene.add(pr.DirectionalLight(color=np.ones(3), intensity=1.0), pose=fill)

        verts, faces, colours = geometry.checker_floor(lo[[0, 2]] - 1.0, hi[[0, 2]] + 1.0, self.floor_y)
        floor = trimesh.Trimesh(verts, faces, face_colors=(colours * 255).astype(np.uint8), process=False)
        self.static.add(pr.Mesh.from_trimesh(floor, smooth=False))
        self._texture = None  # the inset floor's (Pillow image, far colour), made on first use
        for mesh in obstacle_meshes:
            self.static.add(_mesh(pr, mesh, _material(pr, OBSTACLE, 0.8), smooth=False))
        self._inset_meshes = []  # obstacles again, in the moving scene, shown to the inset camera only
        self._inset_camera = None
        if self.inset_poses is not None:
            for mesh in obstacle_meshes:
                node_mesh = _mesh(pr, mesh, _material(pr, OBSTACLE, 0.8), smooth=False)
                node_mesh.is_visible = False
                self.dynamic.add(node_mesh)
                self._inset_meshes.append(node_mesh)
            # Its near plane cuts away whatever passes between it and the foot (the other leg).
            near = pr.PerspectiveCamera(yfov=self.camera.yfov, aspectRatio=aspect,
                                        znear=max(0.01, self._inset_d - INSET_NEAR_M), zfar=self._inset_d + 20.0)
            self._inset_camera = self.dynamic.add(near, pose=self.inset_poses[0])
            self.dynamic.main_camera_node = self._main_camera

        sphere = trimesh.creation.icosphere(subdivisions=2, radius=1.0)
        cylinder = trimesh.creation.cylinder(radius=1.0, height=1.0, sections=14)
        bones = _Instanced(pr, self.dynamic, cylinder, _material(pr, BONE), track.bone_poses[0])
        joints = _Instanced(pr, self.dynamic, sphere, _material(pr, np.asarray(BONE) * 0.7), track.joint_poses[0])
        self.skeleton = _SkeletonNodes(track, bones, joints, BONE)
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
        self._background = None  # (colour (H, W, 3) uint8, depth (H, W)), drawn on first use
        self._t = 0

    def _pick_corners(self, joints) -> list:
        """The inset's corner on each frame: it stays where it is until the skeleton
        (``joints`` (T, J, 3) [m] of every motion drawn, stacked on J) comes under it, then
        moves to the corner the skeleton covers least on that frame (the top left only
        below the frame label)."""
        w, h = self.size
        iw, ih = self.inset_size
        T, J = joints.shape[:2]
        px, depth = geometry.project(self.camera, self.size, joints.reshape(-1, 3))
        px = px.reshape(T, J, 2)
        # a joint this close to the inset's edge already puts its capsule under it
        pad = BONE_RADIUS_M / geometry.metres_per_pixel(self.camera, h, float(np.median(depth))) + 2.0
        corners = ("bottom-left", "bottom-right", "top-right", "top-left")
        counts = []
        for corner in corners:
            x0, y0 = self.inset_origin(corner, w, h, iw, ih)
            inside = ((px[..., 0] >= x0 - pad) & (px[..., 0] < x0 + iw + pad)
                      & (px[..., 1] >= y0 - pad) & (px[..., 1] < y0 + ih + pad))
            counts.append(inside.sum(axis=1))
        counts = np.stack(counts)  # (4, T)
        # start in the corner that stays clear longest from the first frame
        clear = np.cumprod(counts == 0, axis=1).sum(axis=1)
        k = int(np.argmax(clear)) if clear.max() > 0 else int(np.argmin(counts[:, 0]))
        chosen = []
        for t in range(T):
            if counts[k, t] > 0:
                k = int(np.argmin(counts[:, t]))
            chosen.append(corners[k])
        return chosen

    @staticmethod
    def inset_origin(corner: str, w: int, h: int, iw: int, ih: int) -> tuple[int, int]:
        """Top-left pixel (x, y) of the inset in ``corner`` of a w x h frame."""
        m = max(2, round(min(w, h) / 80))
        top = max(m, round(h / 14) + m) if corner == "top-left" else m  # under the label
        x = w - iw - m if corner.endswith("right") else m
        y = h - ih - m if corner.startswith("bottom") else top
        return x, min(y, h - ih)

    def set_frame(self, t: int, rolled_back: bool = False) -> None:
        """Move every moving node to frame ``t``; colour the motion's bones amber if rolled back."""
        self._t = int(t)
        sknodes = self.skeleton
        sknodes.bones.set_poses(sknodes.track.bone_poses[t])
        sknodes.joints.set_poses(sknodes.track.joint_poses[t])
        colour = np.asarray(ROLLED_BACK if rolled_back else sknodes.colour)
        _set_colour(sknodes.bones.material, colour)
        _set_colour(sknodes.joints.material, colour * 0.7)
        for (node, mesh, mat), marker in zip(self.marker_nodes, self.markers):
            state = marker.state[t]
            mesh.is_visible = bool(state != INACTIVE)
            if state != INACTIVE:
                self.dynamic.set_pose(node, geometry.translations(marker.position[t]))
                _set_colour(mat, {REACHED_STATE: REACHED, MISSED_STATE: MISSED, BLENDING_STATE: BLENDING}[int(state)])
        for (node, mesh), plant in zip(self.plant_nodes, self.plants):
            mesh.is_visible = bool(plant.active[t])
            if plant.active[t]:
                self.dynamic.set_pose(node, geometry.translations(plant.footprint[t]))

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
        shown = _layer(out, rgba, depth, bg_depth)
        self._draw_flat(out, shown, self.camera, self.size)
        if self.inset_poses is not None:
            self._paste_inset(out, self.render_inset())
        return out

    def inset_camera(self, t: int | None = None) -> geometry.Camera:
        """The foot inset's camera on frame ``t`` (default: the frame set last)."""
        cam = self._inset_camera.camera
        return geometry.Camera(self.inset_poses[self._t if t is None else t], self.camera.yfov, cam.znear, cam.zfar)

    def render_inset(self) -> np.ndarray:
        """The zoomed foot close-up of the frame set last: (h, w, 3) uint8 at ``inset_size``."""
        if self.inset_poses is None:
            raise ValueError("this scene has no foot inset (no plants, or inset=False)")
        cam = self.inset_camera()
        self.dynamic.set_pose(self._inset_camera, cam.pose)
        self.dynamic.main_camera_node = self._inset_camera
        for mesh in self._inset_meshes:
            mesh.is_visible = True
        try:
            rgba, depth = offscreen_renderer(*self.inset_size).render(self.dynamic, flags=self._pr.RenderFlags.RGBA)
        finally:
            for mesh in self._inset_meshes:
                mesh.is_visible = False
            self.dynamic.main_camera_node = self._main_camera
        out = self._inset_floor(cam)
        # nothing drawn is under the floor, so every pixel of the moving layer shows
        shown = _layer(out, rgba, depth, np.zeros(depth.shape, np.float32))
        self._draw_flat(out, shown, cam, self.inset_size)
        return out

    def _inset_floor(self, cam: geometry.Camera):
        """The inset's floor, mapped rather than drawn: the camera moves, so no image of
        it can be kept, and shading a whole floor costs as much as the main view. A
        texture of INSET_TILE_M tiles in the colours the main view's floor shows, fading
        to their mean far from the foot, is laid on the floor plane by Pillow's
        perspective transform (bilinear: near the foot a texel covers about a pixel, so
        the tiles' edges come out smooth): (h, w, 3) uint8."""
        iw, ih = self.inset_size
        texture, mean = self._floor_texture()
        look = self.inset_look_at()
        period = 2 * INSET_TILE_M  # the pattern repeats every two tiles, so the texture can jump by it
        origin = np.floor(look[[0, 2]] / period) * period - INSET_TEXTURE_M
        coeffs, below = geometry.floor_homography(cam, self.inset_size, self.floor_y, origin, INSET_TEXTURE_PPM)
        floor = np.asarray(texture.transform((iw, ih), self._pil.Transform.PERSPECTIVE, tuple(coeffs),
                                             self._pil.Resampling.BILINEAR, fillcolor=tuple(int(c) for c in mean)))
        ground = (below[0] * (np.arange(iw) + 0.5)[None, :] + below[1] * (np.arange(ih) + 0.5)[:, None] + below[2]) < 0
        return np.where(ground[..., None], floor, np.asarray(rgb8(BACKGROUND), np.uint8))

    def _floor_texture(self):
        """The inset floor's texture (a Pillow image) and its far colour (3,), made once from
        the two tile colours as lit in the main view's static layer."""
        if self._texture is None:
            from PIL import Image

            bg, bg_depth = self._static_layer()
            coeffs, below = geometry.floor_homography(self.camera, self.size, self.floor_y, (0.0, 0.0), 1.0)
            x = np.arange(self.size[0]) + 0.5
            y = (np.arange(self.size[1]) + 0.5)[:, None]
            den = coeffs[6] * x + coeffs[7] * y + 1.0
            xz = np.stack([(coeffs[0] * x + coeffs[1] * y + coeffs[2]) / den,
                           (coeffs[3] * x + coeffs[4] * y + coeffs[5]) / den], axis=-1)
            seen = ((below[0] * x + below[1] * y + below[2]) < 0) & (bg_depth > 0)
            parity = geometry.checker_parity(xz, 0.5)
            grey = np.asarray(rgb8(BACKGROUND), float)
            tiles = np.stack([np.median(bg[seen & (parity == k)], axis=0) if (seen & (parity == k)).any()
                              else grey for k in (0, 1)])
            n = int(round(2 * INSET_TEXTURE_M * INSET_TEXTURE_PPM))
            c = (np.arange(n) + 0.5) / INSET_TEXTURE_PPM - INSET_TEXTURE_M  # texel centres from the middle [m]
            cx, cz = np.meshgrid(c, c)
            colour = tiles[geometry.checker_parity(np.stack([cx, cz], -1) + INSET_TEXTURE_M, INSET_TILE_M)]
            mean = tiles.mean(axis=0)
            r = np.hypot(cx, cz)
            fade = np.clip((r - 0.6 * INSET_TEXTURE_M) / (0.35 * INSET_TEXTURE_M), 0.0, 1.0)[..., None]
            colour = colour * (1.0 - fade) + mean * fade
            self._texture = (Image.fromarray(np.clip(colour + 0.5, 0, 255).astype(np.uint8)), mean)
        return self._texture

    def inset_look_at(self, t: int | None = None) -> np.ndarray:
        """(3,) [m] the point the foot inset looks at on frame ``t`` (default: the frame set last)."""
        pose = self.inset_poses[self._t if t is None else t]
        return pose[:3, 3] - pose[:3, 2] * self._inset_d

    def inset_zoom(self) -> float:
        """How many times larger the foot is in the inset than in the main view (frame set last)."""
        _, d_main = geometry.project(self.camera, self.size, self.inset_look_at()[None])
        return float(d_main[0] / self._inset_d * self.inset_size[1] / self.size[1])

    def _paste_inset(self, out, inset) -> None:
        from PIL import Image, ImageDraw

        from .output import draw_label

        h, w = out.shape[:2]
        ih, iw = inset.shape[:2]
        x, y = self.inset_origin(self.inset_corners[self._t], w, h, iw, ih)
        framed = Image.fromarray(inset)
        ImageDraw.Draw(framed).rectangle((0, 0, iw - 1, ih - 1), outline=rgb8(INK), width=max(1, round(ih / 90)))
        framed = np.asarray(framed).copy()
        draw_label(framed, f"feet x{self.inset_zoom():.0f}", max(9, ih // 12))
        out[y:y + ih, x:x + iw] = framed

    def _draw_flat(self, out, shown, camera: geometry.Camera, size) -> None:
        """The ghost, then the marks, flat over ``out`` (H, W, 3) uint8 (changed in place).

        shown : (H, W) bool, where the motion's layer shows (the ghost is fainter there)
        """
        if self.ghost is not None:
            self._draw_ghost(out, shown, camera, size)
        self._draw_marks(out, camera, size)

    def _draw_ghost(self, out, shown, camera: geometry.Camera, size) -> None:
        """The compare motion as round-capped lines, drawn at twice the size and averaged
        down (Pillow draws no smooth edges), GHOST_OPACITY over the background and
        GHOST_SEEN_THROUGH over the motion."""
        from PIL import Image, ImageDraw

        starts, ends = self.ghost[0][self._t], self.ghost[1][self._t]
        B = len(starts)
        px, depth = geometry.project(camera, size, np.concatenate([starts, ends]))
        front = (depth[:B] > camera.znear) & (depth[B:] > camera.znear)
        if not front.any():
            return
        a, b = px[:B][front], px[B:][front]
        mpp = geometry.metres_per_pixel(camera, size[1], 1.0) * 0.5 * (depth[:B] + depth[B:])[front]
        width = np.maximum(2.0 * GHOST_THICKNESS * BONE_RADIUS_M / mpp, 2.0 * GHOST_MIN_PX)
        pad = float(width.max()) + 2.0
        h, w = out.shape[:2]
        x0 = int(np.clip(np.floor(min(a[:, 0].min(), b[:, 0].min()) - pad), 0, w))
        x1 = int(np.clip(np.ceil(max(a[:, 0].max(), b[:, 0].max()) + pad), 0, w))
        y0 = int(np.clip(np.floor(min(a[:, 1].min(), b[:, 1].min()) - pad), 0, h))
        y1 = int(np.clip(np.ceil(max(a[:, 1].max(), b[:, 1].max()) + pad), 0, h))
        if x1 <= x0 or y1 <= y0:
            return
        S = 2
        mask = Image.new("L", ((x1 - x0) * S, (y1 - y0) * S), 0)
        draw = ImageDraw.Draw(mask)
        # pixel centres sit at +0.5 in the supersampled image's own coordinates
        o = np.array([x0, y0], float)
        for p, q, wd in zip((a - o + 0.5) * S - 0.5, (b - o + 0.5) * S - 0.5, width * S):
            r = wd / 2.0
            draw.line([tuple(p), tuple(q)], fill=255, width=max(1, int(round(wd))))
            for c in (p, q):
                draw.ellipse((c[0] - r, c[1] - r, c[0] + r, c[1] + r), fill=255)
        k = np.asarray(mask.reduce(S), np.float32) / 255.0
        k *= np.where(shown[y0:y1, x0:x1], GHOST_SEEN_THROUGH, GHOST_OPACITY).astype(np.float32)
        part = out[y0:y1, x0:x1].astype(np.float32)
        part += (np.asarray(rgb8(GHOST), np.float32) - part) * k[..., None]
        out[y0:y1, x0:x1] = np.clip(part + 0.5, 0, 255).astype(np.uint8)

    def _draw_marks(self, out, camera: geometry.Camera, size) -> None:
        """Flat marks over the image ``out`` (changed in place): foot pins and trails, missed targets."""
        t = self._t
        plants = [p for p in self.plants if p.active[t]]
        missed = [m for m in self.markers if m.state[t] == MISSED_STATE]
        if not plants and not missed:
            return
        from PIL import Image, ImageDraw

        pil = Image.fromarray(out)
        draw = ImageDraw.Draw(pil)
        scale = max(1.0, size[1] / 240)  # line widths grow with the image
        ink, white = rgb8(INK), (255, 255, 255)
        for p in plants:
            (pin,), _ = geometry.project(camera, size, p.pin[t][None])
            ring = max(2.5 * scale, self._px(camera, size, p.pin[t], 0.012))
            _ring(draw, pin, ring, rgb8(PLANT), ink, max(1, round(scale)))
            if p.trail_from[t] < 0:
                continue
            pts, _ = geometry.project(camera, size, self._trail_joints[p.trail_from[t]:t + 1, p.bone])
            line = [tuple(q) for q in pts]
            if len(line) > 1:
                draw.line(line, fill=ink, width=max(3, round(3 * scale)), joint="curve")
                draw.line(line, fill=white, width=max(1, round(1.4 * scale)), joint="curve")
            dot = 1.5 * scale
            x, y = pts[-1]
            draw.ellipse((x - dot, y - dot, x + dot, y + dot), fill=white, outline=ink, width=1)
        for m in missed:
            (target, effector), _ = geometry.project(camera, size, np.stack([m.position[t], self._joints[t, m.effector]]))
            draw.line([tuple(effector), tuple(target)], fill=rgb8(MISSED), width=max(1, round(scale)))
            arm = max(4.0 * scale, self._px(camera, size, m.position[t], 0.5 * TARGET_RADIUS_M))
            _cross(draw, target, arm, rgb8(MISSED), ink, round(2 * scale))
        out[...] = np.asarray(pil)

    @staticmethod
    def _px(camera, size, point, metres) -> float:
        """``metres`` at ``point`` in pixels of ``camera``'s image."""
        _, depth = geometry.project(camera, size, np.asarray(point, float)[None])
        return float(metres / geometry.metres_per_pixel(camera, size[1], max(float(depth[0]), 1e-6)))

    def draw(self, t: int, rolled_back: bool = False) -> np.ndarray:
        self.set_frame(t, rolled_back)
        return self.render()


def _ring(draw, centre, radius, colour, outline, width) -> None:
    """A ring of ``colour`` between two dark outlines."""
    x, y = centre
    r, w = float(radius), max(1, int(width))
    draw.ellipse((x - r - w, y - r - w, x + r + w, y + r + w), outline=outline, width=3 * w)
    draw.ellipse((x - r, y - r, x + r, y + r), outline=colour, width=w)


def _cross(draw, centre, arm, colour, outline, width) -> None:
    """An X of ``colour`` over a wider dark X."""
    x, y = centre
    a, w = float(arm), max(1, int(width))
    for dx in (a, -a):
        draw.line([(x - dx, y - a), (x + dx, y + a)], fill=outline, width=w + 2 * max(1, w // 2 + 1))
    for dx in (a, -a):
        draw.line([(x - dx, y - a), (x + dx, y + a)], fill=colour, width=w)
