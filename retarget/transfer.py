"""Retargeting: move a motion onto another skeleton (rotation transfer + root scaling).

The math (docs/retarget.md has the derivation):

- A non-root bone's rotation relative to its parent, in the world-aligned rest frame,
  is ``L = C M C^T`` (``W_b = W_parent @ L_b``). The target bone gets the same ``L``:
  ``M_t = C_t^T L C_t``, decomposed into the target bone's own dofs (exact Euler
  decomposition with all three dofs; the least-squares rotation over the available dofs
  otherwise; the decompositions are in ``rotations.py``). A target bone whose source
  skips bones gets the product of their ``L``.
- The root keeps its world rotation: ``M_t = C_t,root^T C_s,root M_s``.
- Skeletons in different rest poses (a T-pose rig against CMU's splayed legs) are
  aligned by world bone direction instead (``rest_pose``, :func:`rest_alignment`):
  ``W_t = W_s Q_t`` with ``Q_t`` the smallest rotation taking the target bone's rest
  direction to the source's.
- The root position is scaled about the world origin on the floor by ``scale``, by
  default the ratio of standing leg lengths (rest-pose root height above the feet, in
  metres), so root height and stride follow the target's legs.

:func:`retarget_clip` is the one retargeting path (the pipeline's load stage): the
transfer, plus the foot plants detected on the *source* clip, moved to the target's
scaled world, and the report. Solving them on the target is the IK's job (the
pipeline's solve stage, or ``retarget.ik.solve`` from Python).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, ClassVar, Mapping, NamedTuple, Sequence

import numpy as np

from .errors import ConfigError, choices_text
from .ranges import METRES_PER_UNIT_RANGE
from .rotations import dof_angles, euler_matrix, local_rotations, rotation_angle, shortest_arc
from .settings import (UNKNOWN_KEY_LISTED, Rule, TableForm, check_record, from_table, positive, resolve_path,
                       rule, setting, within)
from .skeleton import ROTATION_DOFS, UP_AXIS, Motion, Skeleton

if TYPE_CHECKING:  # feet.py (and the ik it needs) load on first use
    from .feet import FeetConfig, FootPlants

#: ``[retarget] rest_pose``: align rest poses by world bone direction, keep local rotations, or decide.
REST_POSES = ("auto", "align", "keep")
#: The limb bones (CMU ASF names) whose rest directions decide ``rest_pose = "auto"``.
REST_LIMBS = ("lfemur", "rfemur", "ltibia", "rtibia", "lhumerus", "rhumerus", "lradius", "rradius")
#: [deg] "auto" aligns when a limb's rest directions differ by more than this (CMU subjects: <= 0.07).
REST_AUTO_DEG = 1.0
#: The leg end bones: a leg is the chain from the root down to one of them.
FEET = ("ltoes", "rtoes")
#: Limbs reported in the length-ratio table (bones summed per limb, source names).
LIMBS = {
    "left leg": ("lfemur", "ltibia"),
    "right leg": ("rfemur", "rtibia"),
    "left arm": ("lhumerus", "lradius"),
    "right arm": ("rhumerus", "rradius"),
    "spine": ("lowerback", "upperback", "thorax"),
}


# ----------------------------------------------------------------------------- config
class _BoneMap(Rule):
    """``[retarget] map``: a table of source_bone = "target_bone", one source per target,
    never the root; each entry's error is keyed ``retarget.map.<source>``."""

    def __init__(self):
        super().__init__(lambda v: isinstance(v, Mapping), 'must be a table of source_bone = "target_bone", got {got}')

    def check(self, key: str, value) -> None:
        super().check(key, value)
        seen = {}
        for k, v in value.items():
            if not isinstance(k, str) or not isinstance(v, str) or not v:
                raise ConfigError(f"{key}.{k}", f"must name a target bone (a string), got {v!r}", value=v)
            if k == "root" or v == "root":
                raise ConfigError(f"{key}.{k}", "the roots always correspond; do not map 'root'", value=v)
            if v in seen:
                raise ConfigError(f"{key}.{k}", f"target bone {v!r} is already the target of {seen[v]!r}", value=v)
            seen[v] = k


@dataclass(frozen=True)
class RetargetConfig:
    """The ``[retarget]`` table: which skeleton to move onto and how names and sizes map.

    skeleton : path of the target skeleton (``.asf`` or ``.bvh``)
    map : source bone name -> target bone name, for bones named differently; bones not
        in the map pair by equal names
    scale : root-position scale (root height and stride); None derives it from the
        standing leg lengths (:func:`leg_length_m`: target over source, in metres)
    rest_pose : "auto" | "align" | "keep": how rotations carry over between rest poses
        (:func:`transfer`; "auto" aligns when the limbs' rest directions differ)
    metres_per_unit : [m per target file unit] overrides the target ASF's ``:units
        length`` or the target BVH's unit guess; None keeps them
    """

    SECTION: ClassVar[str] = "retarget"
    TABLE: ClassVar = TableForm(toml_types=False, not_table="must be a table, got {table!r}", unknown=UNKNOWN_KEY_LISTED)

    skeleton: Path = setting(dataclasses.MISSING, rule(lambda v: isinstance(v, (str, Path)) and str(v).strip(),
                                                       "must be a path to an ASF or BVH file"),
                             convert=Path, missing="missing: the target skeleton (.asf or .bvh) to retarget onto")
    map: Mapping[str, str] = setting(dataclasses.MISSING, _BoneMap(), convert=dict, factory=dict)
    scale: float | None = setting(None, positive("must be a positive number"), convert=float)
    rest_pose: str = setting("auto", rule(lambda v: isinstance(v, str) and v in REST_POSES,
                                          f"must be one of {', '.join(REST_POSES)}", choices=REST_POSES))
    # outside the range, FK in metres could overflow
    metres_per_unit: float | None = setting(None, positive(), within(*METRES_PER_UNIT_RANGE, "m per file unit"),
                                            convert=float)

    def __post_init__(self):
        check_record(self)

    @classmethod
    def from_table(cls, table: Mapping, base_dir: Path | str = ".", path=None) -> "RetargetConfig":
        """Build from a parsed ``[retarget]`` TOML table; relative paths resolve against ``base_dir``.

        Unknown keys and a missing skeleton file raise ConfigError naming the key (and
        ``path``, the pipeline file, when given).
        """
        cfg = from_table(cls, table, path)
        skeleton = resolve_path(base_dir, cfg.skeleton)
        if not skeleton.is_file():
            raise ConfigError("retarget.skeleton", f"no such file: {skeleton}", value=str(cfg.skeleton), path=path)
        return dataclasses.replace(cfg, skeleton=skeleton)

    def to_table(self) -> dict:
        """The resolved table, for writing back beside the outputs (defaults left out)."""
        out = {"skeleton": str(self.skeleton)}
        if self.map:
            out["map"] = dict(self.map)
        if self.scale is not None:
            out["scale"] = self.scale
        if self.rest_pose != "auto":
            out["rest_pose"] = self.rest_pose
        if self.metres_per_unit is not None:
            out["metres_per_unit"] = self.metres_per_unit
        return out


# ------------------------------------------------------------------- correspondence
def bone_map(src: Skeleton, dst: Skeleton, names: Mapping[str, str] | None = None) -> np.ndarray:
    """The source bone that drives each target bone.

    names : source name -> target name for bones named differently; other bones pair
        by equal names (a source bone mapped elsewhere does not also pair by name), or
        by the shipped name maps when the skeletons name them in different schemes
        (``retarget.names.auto_map``: an ASF and a CMU BVH or Mixamo skeleton)
    returns : (J_dst,) int, source bone index per target bone, -1 where none
    raises : ConfigError (key ``retarget.map.<bone>``) for unknown bones and for maps
        that break the hierarchy (a target bone's mapped ancestor must map to an
        ancestor of its source)
    """
    from .names import auto_map

    names = dict(names or {})
    for s, t in names.items():
        if s not in src.index:
            raise ConfigError(f"retarget.map.{s}", f"unknown source bone {s!r}; bones: {choices_text(src.names)}",
                              value=s, choices=src.names)
        if t not in dst.index:
            raise ConfigError(f"retarget.map.{s}", f"unknown target bone {t!r}; bones: {choices_text(dst.names)}",
                              value=t, choices=dst.names)
    names = auto_map(src, dst, names)  # bones named in other schemes (CMU BVH, Mixamo) pair too
    explicit = {t: s for s, t in names.items()}
    out = np.full(dst.n_bones, -1, np.int64)
    out[0] = 0
    for t in range(1, dst.n_bones):
        tn = dst.names[t]
        if tn in explicit:
            out[t] = src.index[explicit[tn]]
        elif tn in src.index and tn not in names:
            out[t] = src.index[tn]
    for t in range(1, dst.n_bones):
        if out[t] < 0:
            continue
        a = _mapped_ancestor(dst, out, t)
        if a not in src.ancestors(int(out[t]))[1:]:
            sname = src.names[out[t]]
            raise ConfigError(
                f"retarget.map.{sname}",
                f"target bone {dst.names[t]!r} hangs below {dst.names[t if a < 0 else _target_of(out, a)]!r} "
                f"but its source {sname!r} does not hang below {src.names[a]!r}: the map breaks the hierarchy",
                value=dst.names[t])
    return out


def _mapped_ancestor(dst: Skeleton, src_of: np.ndarray, t: int) -> int:
    """Source index of the nearest mapped strict ancestor of target bone ``t`` (the root maps)."""
    p = int(dst.parents[t])
    while src_of[p] < 0:
        p = int(dst.parents[p])
    return int(src_of[p])


def _target_of(src_of: np.ndarray, s: int) -> int:
    return int(np.flatnonzero(src_of == s)[0])


# ------------------------------------------------ dof axes (decompositions: rotations.py)
def rotation_axes(sk: Skeleton, bone: int) -> tuple:
    """The axes (0, 1, 2 = x, y, z) of a bone's rotational dofs, in the order they apply."""
    return tuple(ROTATION_DOFS.index(d.lower()) for d in sk.dofs[bone] if d.lower() in ROTATION_DOFS)


# ------------------------------------------------------------------------ scaling
def leg_length_m(sk: Skeleton, feet: Sequence[str] = FEET) -> float:
    """Standing leg length [m]: in the rest pose, the height of the root above the lowest
    point of each leg chain (root .. foot end bone), averaged over the legs. The rest pose
    is taken from the bone vectors as written (the root's ``orientation`` left out).

    This is the hip height the root keeps when the skeleton stands with its feet on the
    floor, so scaling the root by a ratio of these keeps rest-pose feet on the floor.
    """
    from .names import resolve_bones

    feet = resolve_bones(sk, feet)  # CMU names work on a BVH skeleton too
    missing = [b for b in feet if b not in sk.index]
    if missing:
        raise ConfigError(
            "retarget.scale",
            f"cannot derive the scale: skeleton lacks {', '.join(missing)} (map them or set retarget.scale)",
            value=None)
    heights = []
    for f in feet:
        # Rest pose without the root's orientation: joints at the running sum of bone vectors.
        chain = sk.chain("root", f)
        drop = np.cumsum([sk.length[b] * sk.direction[b][UP_AXIS] for b in chain])
        heights.append(-min(drop.min(), 0.0))
    h = float(np.mean(heights)) * sk.metres_per_unit
    if not h > 0:
        raise ConfigError("retarget.scale", f"cannot derive the scale: the rest-pose legs of {sk.name!r} do not "
                                            "reach below the root; set retarget.scale", value=None)
    return h


def _target_names(names: Mapping[str, str], bones: Sequence[str]) -> tuple:
    return tuple(names.get(b, b) for b in bones)


def derive_scale(src: Skeleton, dst: Skeleton, names: Mapping[str, str] | None = None,
                 source_of: np.ndarray | None = None, alignment: np.ndarray | None = None) -> float:
    """Root-position scale from the skeletons: target standing leg length / source's.

    With ``alignment`` (``rest_pose = "align"``: ``source_of`` and the offsets of
    :func:`rest_alignment`) the target's legs are measured posed as the source stands
    (:func:`aligned_leg_length_m`), so both legs are compared in the same pose.
    """
    feet = _target_names(dict(names or {}), FEET)
    target = leg_length_m(dst, feet) if alignment is None else aligned_leg_length_m(src, dst, source_of,
                                                                                     alignment, feet)
    return target / leg_length_m(src, FEET)


def aligned_leg_length_m(src: Skeleton, dst: Skeleton, source_of: np.ndarray, alignment: np.ndarray,
                         feet: Sequence[str] = FEET) -> float:
    """Standing leg length [m] of ``dst`` in the SOURCE's rest pose (:func:`leg_length_m`'s
    measure after the source's rest pose is transferred with ``rest_pose = "align"``).

    A T-pose rig's straight legs splayed like CMU's stand lower than straight: measured
    so, the root height and stride scale by the legs as they will move, and a source
    foot plant stays within the target leg's reach.
    """
    from .names import resolve_bones

    leg_length_m(dst, feet)  # the same errors for missing feet and legs that do not reach down
    feet = resolve_bones(dst, feet)
    zero = np.zeros((1, src.n_bones, 3))
    L_src = local_rotations(src, zero)
    L_src[:, 0] = np.eye(3)  # the root's orientation left out, as in leg_length_m
    angles, _ = _aligned_angles(src, zero, dst, source_of, L_src, alignment)
    L = local_rotations(dst, angles)[0]
    L[0] = np.eye(3)
    W = np.empty_like(L)
    for b in np.argsort(dst.depth, kind="stable"):
        p = int(dst.parents[b])
        W[b] = L[b] if p < 0 else W[p] @ L[b]
    heights = []
    for f in feet:
        chain = dst.chain("root", f)
        drop = np.cumsum([dst.length[b] * (W[b] @ dst.direction[b])[UP_AXIS] for b in chain])
        heights.append(-min(drop.min(), 0.0))
    h = float(np.mean(heights)) * dst.metres_per_unit
    if not h > 0:
        raise ConfigError("retarget.scale", f"cannot derive the scale: posed as the source stands, the legs of "
                                            f"{dst.name!r} do not reach below the root; set retarget.scale", value=None)
    return h


def limb_ratios(src: Skeleton, dst: Skeleton, names: Mapping[str, str] | None = None) -> dict:
    """Target/source length ratio (metres) of the limbs both skeletons have, by limb name."""
    from .names import resolve_bones

    names = dict(names or {})
    out = {}
    for limb, bones in LIMBS.items():
        bones = resolve_bones(src, bones)
        tb = resolve_bones(dst, _target_names(names, bones))
        if all(b in src.index for b in bones) and all(b in dst.index for b in tb):
            ls = sum(src.length[src.index[b]] for b in bones) * src.metres_per_unit
            lt = sum(dst.length[dst.index[b]] for b in tb) * dst.metres_per_unit
            out[limb] = float(lt / ls) if ls > 0 else float("nan")
    return out


# ------------------------------------------------------------------------ transfer
@dataclass(frozen=True, eq=False)
class Transfer:
    """The result of :func:`transfer`.

    motion : Motion for the target skeleton
    source_of : (J_dst,) int, source bone index per target bone (-1: none, rest pose)
    residual : (T, J_dst) float [rad], angle between the wanted and the achieved
        local rotation (non-zero where a target bone lacks dofs the source uses)
    scale : the root-position scale used
    """

    motion: Motion
    source_of: np.ndarray
    residual: np.ndarray
    scale: float
    rest_pose: str = "keep"
    alignment: np.ndarray | None = None


# ------------------------------------------------------------------ rest poses
def rest_alignment(src: Skeleton, dst: Skeleton, source_of: np.ndarray) -> np.ndarray:
    """Per target bone, the rest offset ``Q_t`` with ``Q_t d_t = d_s``.

    ``d_t``, ``d_s`` are the rest directions (``Skeleton.direction``, the bone vectors as
    written) of target bone t and its source bone. A target motion with world rotations
    ``W_s Q_t`` points every such bone where its source points. Where a direction is
    undefined (a bone of length 0 on either side, an unmapped bone) the bone takes its
    target parent's offset, so it turns with its parent's rest offset; the root's is the
    identity (both skeletons face the same way at rest).

    source_of : (J_dst,) int, from :func:`bone_map`
    returns : (J_dst, 3, 3) float
    """
    Q = np.tile(np.eye(3), (dst.n_bones, 1, 1))
    for t in np.argsort(dst.depth, kind="stable"):
        p, s = int(dst.parents[t]), int(source_of[t])
        if p < 0:
            continue
        if s >= 0 and dst.length[t] > 0 and src.length[s] > 0:
            Q[t] = shortest_arc(dst.direction[t], src.direction[s])
        else:
            Q[t] = Q[p]
    return Q


def rest_pose_differs(src: Skeleton, dst: Skeleton, source_of: np.ndarray) -> bool:
    """Whether ``rest_pose = "auto"`` aligns: some limb (:data:`REST_LIMBS`: upper and
    lower arms and legs, found through the shipped name maps) points more than
    :data:`REST_AUTO_DEG` away from its source at rest (a T-pose against CMU's splayed
    legs, an A-pose against a T-pose); CMU subjects, their BVH release included, differ
    by at most 0.07 deg there."""
    from .names import resolve_bone

    for name in REST_LIMBS:
        s = src.index.get(resolve_bone(src, name))
        hits = np.flatnonzero(source_of == s) if s is not None else ()
        if len(hits) == 0 or not (src.length[s] > 0 and dst.length[hits[0]] > 0):
            continue
        a, b = src.direction[s], dst.direction[hits[0]]
        cos = float(a @ b) / float(np.linalg.norm(a) * np.linalg.norm(b))
        if np.degrees(np.arccos(np.clip(cos, -1.0, 1.0))) > REST_AUTO_DEG:
            return True
    return False


def transfer(src: Skeleton, motion: Motion, dst: Skeleton, names: Mapping[str, str] | None = None,
             scale: float | None = None, ground_m: float = 0.0, up_axis: int = UP_AXIS,
             rest_pose: str = "auto") -> Transfer:
    """Move a motion of ``src`` onto ``dst``: same rotations, scaled root path.

    names : source -> target bone names for bones named differently (see :func:`bone_map`)
    scale : root-position scale; None derives it from leg lengths (:func:`derive_scale`)
    ground_m : [m] height of the floor along ``up_axis`` (0, 1, 2; CMU: 1 = y); the root
        path is scaled about the point (0, ground, 0), so the floor stays where it is
    rest_pose : "keep": each bone keeps its local rotation ``L`` (skeletons sharing a rest
        pose); "align": each mapped bone's world rotation is its source's composed with
        the rest offset (:func:`rest_alignment`), so bones point the same way in the
        world whatever the rest poses; "auto": "align" when :func:`rest_pose_differs`
    returns : Transfer (the motion lists bones for AMC writing in the source's order)
    """
    if rest_pose not in REST_POSES:
        raise ConfigError("retarget.rest_pose", f"must be one of {', '.join(REST_POSES)}, got {rest_pose!r}",
                          value=rest_pose, choices=REST_POSES)
    src_of = bone_map(src, dst, names)
    align = rest_pose == "align" or (rest_pose == "auto" and rest_pose_differs(src, dst, src_of))
    Q = rest_alignment(src, dst, src_of) if align else None
    if scale is None:
        scale = derive_scale(src, dst, names) if Q is None else derive_scale(src, dst, names, src_of, Q)
    if scale == 1.0 and np.array_equal(src_of, np.arange(src.n_bones)) and src.same_as(dst):
        # The same skeleton at the same size: the transfer is the identity, so the motion
        # comes back as read (bit for bit, with its file text and header), not re-derived.
        return Transfer(motion, src_of, np.zeros((motion.n_frames, dst.n_bones)), 1.0)
    T = motion.n_frames
    L_src = local_rotations(src, motion.angles)
    if align:
        angles, residual = _aligned_angles(src, motion.angles, dst, src_of, L_src, Q)
        return _finish(src, motion, dst, src_of, angles, residual, scale, ground_m, up_axis, "align", Q)
    angles = np.zeros((T, dst.n_bones, 3))
    residual = np.zeros((T, dst.n_bones))
    Cd = np.asarray(dst.C)
    for t in range(dst.n_bones):
        s = int(src_of[t])
        axes = rotation_axes(dst, t)
        if s < 0 or not axes:
            if s >= 0 and t > 0:
                residual[:, t] = rotation_angle(np.eye(3), _chain_rotation(src, L_src, src_of, dst, t))
            continue
        L = L_src[:, 0] if t == 0 else _chain_rotation(src, L_src, src_of, dst, t)
        # Root: W = C M, so M = C^T W; bones: L = C M C^T, so M = C^T L C.
        M = Cd[t].T @ L if t == 0 else Cd[t].T @ L @ Cd[t]
        ref = motion.angles[:, s] if set(axes) == set(rotation_axes(src, s)) else None
        angles[:, t], residual[:, t] = dof_angles(M, axes, ref)
    return _finish(src, motion, dst, src_of, angles, residual, scale, ground_m, up_axis, "keep", None)


def _finish(src, motion, dst, src_of, angles, residual, scale, ground_m, up_axis, rest_pose, Q) -> Transfer:
    """The target Motion around transferred angles: scaled root path, bone order, Transfer."""
    root = _scaled_root(src, motion.root, dst, scale, ground_m, up_axis)
    order = [int(np.flatnonzero(src_of == s)[0]) for s in (motion.bone_order or range(src.n_bones))
             if np.any(src_of == s)]
    order = [t for t in order if dst.dofs[t]]
    order += [t for t in range(dst.n_bones) if dst.dofs[t] and t not in order]
    out = Motion(root=root, angles=angles, fps=motion.fps, first_frame=motion.first_frame,
                 bone_order=tuple(order), header=(), angle_unit=motion.angle_unit)
    return Transfer(out, src_of, residual, float(scale), rest_pose, Q)


def _aligned_angles(src, src_angles, dst, src_of, L_src, Q) -> tuple[np.ndarray, np.ndarray]:
    """Target dof angles for ``rest_pose = "align"``: world rotation ``W_s Q_t`` per bone.

    Bones are solved parents first against the rotation the target parent really got
    (a parent short of dofs, or without a source, leaves its error out of the child's
    world rotation): ``L_t = W_t,parent^T W_s Q_t``, ``M_t = C_t^T L_t C_t``, decomposed
    into the bone's dofs as in the plain transfer; the root: ``M = C^T W_s,root Q_root``.

    src_angles : (T, J_src, 3) [rad] the source dofs (the branch reference of bones
        without a rest offset); L_src : (T, J_src, 3, 3) from :func:`local_rotations`;
        Q : (J_dst, 3, 3) from :func:`rest_alignment`
    returns : angles (T, J_dst, 3) [rad] and residual (T, J_dst) [rad]
    """
    T = len(src_angles)
    Ws = np.empty_like(L_src)
    for b in np.argsort(src.depth, kind="stable"):
        p = int(src.parents[b])
        Ws[:, b] = L_src[:, b] if p < 0 else Ws[:, p] @ L_src[:, b]
    Wt = np.empty((T, dst.n_bones, 3, 3))
    angles = np.zeros((T, dst.n_bones, 3))
    residual = np.zeros((T, dst.n_bones))
    Cd = np.asarray(dst.C)
    eye = np.eye(3)
    for t in np.argsort(dst.depth, kind="stable"):
        s, p = int(src_of[t]), int(dst.parents[t])
        axes = rotation_axes(dst, t)
        if s < 0 or not axes:
            # no source, or no dofs: the bone stays at rest relative to its parent
            Wt[:, t] = Cd[t] if p < 0 else Wt[:, p]
            if s >= 0 and t > 0:
                residual[:, t] = rotation_angle(eye, _chain_rotation(src, L_src, src_of, dst, t))
            continue
        wanted = Ws[:, s] @ Q[t]
        if p < 0:
            M = Cd[t].T @ wanted
        else:
            M = Cd[t].T @ np.swapaxes(Wt[:, p], -1, -2) @ wanted @ Cd[t]
        same = (set(axes) == set(rotation_axes(src, s)) and np.array_equal(Q[t], eye)
                and (p < 0 or np.array_equal(Q[p], eye)))
        angles[:, t], residual[:, t] = dof_angles(M, axes, src_angles[:, s] if same else None)
        M_fit = euler_matrix(angles[:, t] * dst.dof_mask[t], dst.rot_order[t])
        Wt[:, t] = Cd[t] @ M_fit if p < 0 else Wt[:, p] @ Cd[t] @ M_fit @ Cd[t].T
    return angles, residual


def _chain_rotation(src, L_src, src_of, dst, t) -> np.ndarray:
    """Product of source local rotations from the target parent's source down to t's source."""
    s = int(src_of[t])
    top = _mapped_ancestor(dst, src_of, t)
    path = src.ancestors(s)
    path = path[: path.index(top)][::-1]  # below `top`, down to s
    L = L_src[:, path[0]]
    for b in path[1:]:
        L = L @ L_src[:, b]
    return L


def _scaled_root(src: Skeleton, root: np.ndarray, dst: Skeleton, scale: float, ground_m: float,
                 up_axis: int) -> np.ndarray:
    """Target root translation [dst file units]: source world root position scaled about the floor."""
    pos_m = (src.position + root) * src.metres_per_unit
    pivot = np.zeros(3)
    pivot[up_axis] = ground_m
    world_m = pivot + scale * (pos_m - pivot)
    return world_m / dst.metres_per_unit - dst.position


def transfer_report(src: Skeleton, dst: Skeleton, result: Transfer, names: Mapping[str, str] | None = None) -> dict:
    """A JSON-ready summary of a transfer: scale, limb ratios, unmapped bones, residuals."""
    src_of = result.source_of
    used = set(int(s) for s in src_of if s >= 0)
    lost = [src.names[s] for s in range(1, src.n_bones) if s not in used and src.dofs[s]]
    res_deg = np.rad2deg(result.residual.max(axis=0)) if result.residual.size else np.zeros(dst.n_bones)
    return {
        "scale": result.scale,
        "leg_length_source_m": _safe(lambda: leg_length_m(src)),
        "leg_length_target_m": _safe(lambda: leg_length_m(dst, _target_names(dict(names or {}), FEET))),
        **({} if result.alignment is None else {"leg_length_target_aligned_m": _safe(
            lambda: aligned_leg_length_m(src, dst, src_of, result.alignment, _target_names(dict(names or {}), FEET)))}),
        "limb_length_ratio": limb_ratios(src, dst, names),
        "unmapped_target_bones": [dst.names[t] for t in range(1, dst.n_bones) if src_of[t] < 0],
        "dropped_source_bones": lost,
        "max_residual_deg": {dst.names[t]: float(res_deg[t]) for t in range(dst.n_bones) if res_deg[t] > 1e-9},
        "rest_pose": result.rest_pose,
        "rest_alignment_deg": {} if result.alignment is None else _alignment_deg(dst, result),
    }


def _alignment_deg(dst: Skeleton, result: Transfer) -> dict:
    """[deg] per mapped target bone with dofs, the angle of its rest offset (when not 0)."""
    deg = np.rad2deg(rotation_angle(np.eye(3), result.alignment))
    return {dst.names[t]: float(deg[t]) for t in range(1, dst.n_bones)
            if result.source_of[t] >= 0 and dst.dofs[t] and deg[t] > 1e-9}


def _safe(f):
    try:
        return f()
    except ConfigError:
        return None


# ------------------------------------------------------------ the clip and its plants
class Retargeted(NamedTuple):
    """What :func:`retarget_clip` returns; unpacks as ``motion, report, plants``.

    motion : the clip on the target skeleton (the transfer; the plants are not solved yet)
    report : JSON-ready dict, the pipeline's ``summary.retarget`` record (see :func:`retarget_clip`)
    plants : with feet, the source clip's foot plants moved onto the target
        (``retarget.feet.FootPlants`` with their contacts, for ``retarget.ik.solve``); else None
    """

    motion: Motion
    report: dict
    plants: FootPlants | None = None


def move_contacts(contacts: Sequence, src: Skeleton, dst: Skeleton, source_of: np.ndarray, scale: float,
                  ground_m: float = 0.0, up_axis: int = UP_AXIS) -> list:
    """Source-world contacts (e.g. detected foot plants) as target-world contacts.

    Bones are renamed through the bone map; horizontal target positions are scaled by
    ``scale`` about the world origin (like the root path) while heights keep their
    distance above the floor ``ground_m`` (and never go below it): a planted foot stays
    on the floor. Contacts whose effector or start has no target bone raise ConfigError.

    contacts : ContactTargets with targets [m] in the source world
    returns : list of ContactTargets for ``dst`` (same frames, weights and names)
    """
    from .ik import ContactTargets

    def target_bone(name: str, what: str) -> str:
        hits = np.flatnonzero(source_of == src.bone(name))
        if hits.size == 0:
            raise ConfigError("retarget.map", f"contact {what} {name!r} has no bone on the target skeleton; "
                                              "map it to one", value=name)
        return dst.names[int(hits[0])]

    horiz = [a for a in range(3) if a != up_axis]
    out = []
    for c in contacts:
        tgt = np.array(c.target, dtype=np.float64)
        tgt[:, horiz] *= scale
        tgt[:, up_axis] = np.maximum(tgt[:, up_axis], ground_m)
        out.append(ContactTargets(target_bone(c.effector, "effector"), target_bone(c.start, "start"),
                                  np.array(c.frames), tgt, None if c.weight is None else np.array(c.weight), c.name))
    return out


def retarget_clip(src_sk: Skeleton, motion: Motion, dst_sk: Skeleton, config: RetargetConfig,
                  feet_config: FeetConfig | None = None) -> Retargeted:
    """Move a clip onto ``dst_sk`` with its foot plants: the one retargeting path (the
    pipeline's load stage calls it; solving the plants on the target is its solve stage).

    :func:`transfer` moves the rotations and scales the root path (``config``: map, scale,
    rest_pose). With ``feet_config.enabled`` the foot plants are detected on the SOURCE
    clip (``retarget.feet.find``, then ``hold``): plants are a property of the performance,
    so they are found on the clip as captured, and the root path is scaled about their
    floor. Then they are moved into the target world (``retarget.feet.move_plants``): the
    pin each chain of a foot's plants hangs from by :func:`move_contacts` (horizontal
    positions scaled, heights on the floor), the others from the target's own foot pose,
    so both pins of a foot stay reachable together.

    returns : Retargeted(motion, report, plants); report = :func:`transfer_report` plus,
        with feet, ``foot_skate_source_mps`` and ``foot_travel_source_m`` (the source's held
        plants on the clip as captured, ``retarget.feet.clip_skate``); plants : the target's
        ``FootPlants`` with their contacts, None without feet
    """
    feet_on = feet_config is not None and feet_config.enabled
    if not feet_on:  # the floor is y = 0
        result = transfer(src_sk, motion, dst_sk, config.map, config.scale, ground_m=0.0, up_axis=UP_AXIS,
                          rest_pose=config.rest_pose)
        return Retargeted(result.motion, transfer_report(src_sk, dst_sk, result, config.map))
    from . import feet
    from .ik import ContactTargets

    up = feet_config.up
    feet_config.check_skeleton(src_sk)
    found = feet.find(src_sk, motion, feet_config)
    plants_src = feet.hold(src_sk, motion, found, feet_config)
    ground = found.ground_m
    result = transfer(src_sk, motion, dst_sk, config.map, config.scale, ground_m=ground, up_axis=up,
                      rest_pose=config.rest_pose)
    report = transfer_report(src_sk, dst_sk, result, config.map)
    anchors = [p for p in found.plants if p.status == "pinned" and not p.partner]
    moved = move_contacts([ContactTargets(p.bone, p.start, np.array([p.first]), p.pin[None], name=p.name)
                           for p in anchors], src_sk, dst_sk, result.source_of, result.scale, ground, up)
    rename = {}
    for t in range(dst_sk.n_bones):  # the first target bone of each source bone, as move_contacts picks
        if result.source_of[t] >= 0:
            rename.setdefault(src_sk.names[int(result.source_of[t])], dst_sk.names[t])
    plants = feet.move_plants(found, {p.name: c.target[0] for p, c in zip(anchors, moved)}, rename,
                              dst_sk, result.motion, feet_config)
    source = feet.clip_skate(src_sk, motion, plants_src)  # the plants on the clip as captured
    report["foot_skate_source_mps"], report["foot_travel_source_m"] = source["skate_mps"], source["travel_m"]
    return Retargeted(result.motion, report, plants)
