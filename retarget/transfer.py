"""Retargeting: move a motion onto another skeleton (rotation transfer + root scaling).

The math (docs/retarget.md has the derivation):

- A non-root bone's rotation relative to its parent, in the world-aligned rest frame,
  is ``L = C M C^T`` (``W_b = W_parent @ L_b``). The target bone gets the same ``L``:
  ``M_t = C_t^T L C_t``, decomposed into the target bone's own dofs (exact Euler
  decomposition with all three dofs; the least-squares rotation over the available dofs
  otherwise). A target bone whose source skips bones gets the product of their ``L``.
- The root keeps its world rotation: ``M_t = C_t,root^T C_s,root M_s``.
- Skeletons in different rest poses (a T-pose rig against CMU's splayed legs) are
  aligned by world bone direction instead (``rest_pose``, :func:`rest_alignment`):
  ``W_t = W_s Q_t`` with ``Q_t`` the smallest rotation taking the target bone's rest
  direction to the source's.
- The root position is scaled about the world origin on the floor by ``scale``, by
  default the ratio of standing leg lengths (rest-pose root height above the feet, in
  metres), so root height and stride follow the target's legs.

:func:`retarget_clip` adds the contact step: foot plants detected on the *source*
motion, moved to the target's scaled world, solved with IK on the target skeleton.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Mapping, NamedTuple, Sequence

import numpy as np

from .errors import ConfigError, choices_text
from .ranges import METRES_PER_UNIT_RANGE
from .rotations import OTHER_AXES, axis_rotation, euler_matrix
from .skeleton import ROTATION_DOFS, Motion, Skeleton

RETARGET_KEYS = ("skeleton", "map", "scale", "rest_pose", "metres_per_unit")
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
UP_AXIS = 1  # the ASF/AMC world is Y up (CMU); the floor is the plane y = ground
_CYCLIC = {(0, 1), (1, 2), (2, 0)}


# ----------------------------------------------------------------------------- config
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

    skeleton: Path
    map: Mapping[str, str] = field(default_factory=dict)
    scale: float | None = None
    rest_pose: str = "auto"
    metres_per_unit: float | None = None

    def __post_init__(self):
        if isinstance(self.skeleton, (str, Path)) and str(self.skeleton).strip():
            object.__setattr__(self, "skeleton", Path(self.skeleton))
        else:
            raise ConfigError("retarget.skeleton", f"must be a path to an ASF or BVH file, got {self.skeleton!r}",
                              value=self.skeleton)
        if not isinstance(self.map, Mapping):
            raise ConfigError("retarget.map", f"must be a table of source_bone = \"target_bone\", got {self.map!r}",
                              value=self.map)
        seen = {}
        for k, v in self.map.items():
            if not isinstance(k, str) or not isinstance(v, str) or not v:
                raise ConfigError(f"retarget.map.{k}", f"must name a target bone (a string), got {v!r}", value=v)
            if k == "root" or v == "root":
                raise ConfigError(f"retarget.map.{k}", "the roots always correspond; do not map 'root'", value=v)
            if v in seen:
                raise ConfigError(f"retarget.map.{k}", f"target bone {v!r} is already the target of {seen[v]!r}",
                                  value=v)
            seen[v] = k
        object.__setattr__(self, "map", dict(self.map))
        s = self.scale
        if s is not None:
            if isinstance(s, bool) or not isinstance(s, (int, float)) or not np.isfinite(s) or s <= 0:
                raise ConfigError("retarget.scale", f"must be a positive number, got {s!r}", value=s)
            object.__setattr__(self, "scale", float(s))
        if not isinstance(self.rest_pose, str) or self.rest_pose not in REST_POSES:
            raise ConfigError("retarget.rest_pose", f"must be one of {', '.join(REST_POSES)}, got {self.rest_pose!r}",
                              value=self.rest_pose, choices=REST_POSES)
        m = self.metres_per_unit
        if m is not None:
            if isinstance(m, bool) or not isinstance(m, (int, float)) or not np.isfinite(m) or m <= 0:
                raise ConfigError("retarget.metres_per_unit", f"must be a number > 0, got {m!r}", value=m)
            lo, hi = METRES_PER_UNIT_RANGE
            if not lo <= m <= hi:  # outside it, FK in metres could overflow
                raise ConfigError("retarget.metres_per_unit", f"must be {lo:g} to {hi:g} [m per file unit], "
                                  f"got {m!r}", value=m)
            object.__setattr__(self, "metres_per_unit", float(m))

    @classmethod
    def from_table(cls, table: Mapping, base_dir: Path | str = ".") -> "RetargetConfig":
        """Build from a parsed ``[retarget]`` TOML table; relative paths resolve against ``base_dir``.

        Unknown keys and a missing skeleton file raise ConfigError naming the key.
        """
        if not isinstance(table, Mapping):
            raise ConfigError("retarget", f"must be a table, got {table!r}", value=table)
        for k in table:
            if k not in RETARGET_KEYS:
                raise ConfigError(f"retarget.{k}", f"unknown key; keys: {', '.join(RETARGET_KEYS)}",
                                  value=k, choices=RETARGET_KEYS)
        if "skeleton" not in table:
            raise ConfigError("retarget.skeleton", "missing: the target skeleton (.asf or .bvh) to retarget onto")
        cfg = cls(table["skeleton"], table.get("map", {}), table.get("scale"), table.get("rest_pose", "auto"),
                  table.get("metres_per_unit"))
        path = cfg.skeleton if cfg.skeleton.is_absolute() else Path(base_dir) / cfg.skeleton
        if not path.is_file():
            raise ConfigError("retarget.skeleton", f"no such file: {path}", value=str(cfg.skeleton))
        return cls(path, cfg.map, cfg.scale, cfg.rest_pose, cfg.metres_per_unit)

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


# ------------------------------------------------------------------------ rotations
def local_rotations(sk: Skeleton, angles: np.ndarray) -> np.ndarray:
    """Each bone's rotation relative to its parent, in the world-aligned rest frame.

    angles : (T, J, 3) float [rad], indexed by axis (values on axes without a dof are ignored)
    returns : (T, J, 3, 3) float; bone b: ``L_b = C_b M_b C_b^T``; root: ``W_root = C_root M_root``
    """
    angles = np.asanyarray(angles, dtype=np.float64) * sk.dof_mask  # axes without a dof are 0
    M = np.stack([euler_matrix(angles[:, j], sk.rot_order[j]) for j in range(sk.n_bones)], axis=1)
    C = np.asarray(sk.C)
    Ct = np.swapaxes(C, -1, -2).copy()
    Ct[0] = np.eye(3)
    return C @ M @ Ct


def rotation_axes(sk: Skeleton, bone: int) -> tuple:
    """The axes (0, 1, 2 = x, y, z) of a bone's rotational dofs, in the order they apply."""
    return tuple(ROTATION_DOFS.index(d.lower()) for d in sk.dofs[bone] if d.lower() in ROTATION_DOFS)


def rotation_angle(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """Angle of ``A^T B`` [rad], accurate for small angles too. A, B : (..., 3, 3)."""
    d = np.linalg.norm(A - B, axis=(-2, -1))
    return 2.0 * np.arcsin(np.clip(d / (2.0 * np.sqrt(2.0)), 0.0, 1.0))


def _wrap_near(a: np.ndarray, ref: np.ndarray) -> np.ndarray:
    """``a + 2 pi k`` closest to ``ref``."""
    return ref + np.remainder(a - ref + np.pi, 2 * np.pi) - np.pi


def euler_angles(R: np.ndarray, axes: Sequence[int]) -> tuple[np.ndarray, np.ndarray]:
    """Both exact decompositions of rotations into three axis angles, first axis applied first.

    ``R = R_k(c) R_j(b) R_i(a)`` for ``axes = (i, j, k)``, a permutation of (0, 1, 2).
    Robust at gimbal lock (``b = +-90 deg``): the last angle comes from one column, the
    other two from the matrix with it removed, so the round trip is exact everywhere
    (there the split between ``a`` and ``c`` is arbitrary, their combination is not).

    R : (..., 3, 3) float
    returns : two (..., 3) float [rad] arrays indexed by axis (x, y, z): the principal
        solution (``|b| <= 90 deg``) and the other one ``(a + pi, pi - b, c + pi)``
    """
    R = np.asanyarray(R, dtype=np.float64)
    i, j, k = axes
    e = 1.0 if (i, j) in _CYCLIC else -1.0
    c = np.arctan2(e * R[..., j, i], R[..., i, i])
    N = np.swapaxes(axis_rotation(k, c), -1, -2) @ R
    b = np.arctan2(-e * N[..., k, i], N[..., i, i])
    a = np.arctan2(-e * N[..., j, k], N[..., j, j])
    out = np.empty(R.shape[:-2] + (3,))
    out[..., i], out[..., j], out[..., k] = a, b, c
    alt = np.empty_like(out)
    alt[..., i] = _wrap_near(a + np.pi, 0.0)
    alt[..., j] = _wrap_near(np.pi - b, 0.0)
    alt[..., k] = _wrap_near(c + np.pi, 0.0)
    return out, alt


def _fit_one(N: np.ndarray, axis: int) -> np.ndarray:
    """Angle of the rotation about ``axis`` closest to N (max trace of R^T N). N : (..., 3, 3)."""
    p, q = OTHER_AXES[axis]
    return np.arctan2(N[..., q, p] - N[..., p, q], N[..., p, p] + N[..., q, q])


def dof_angles(R: np.ndarray, axes: Sequence[int], reference: np.ndarray | None = None,
               tol: float = 1e-14, max_iterations: int = 200) -> tuple[np.ndarray, np.ndarray]:
    """Angles of a bone's dofs that best reproduce a rotation.

    R : (T, 3, 3) float, the wanted ``M`` in the bone's axis frame
    axes : the dof axes in the order they apply (0..3 distinct of 0, 1, 2)
    reference : (T, 3) float [rad] or None; among equivalent solutions (other Euler
        branch, +-2 pi) the one closest to it is returned (e.g. the source angles);
        None: the principal branch, unwrapped over frames
    returns : angles (T, 3) float [rad] indexed by axis (0 on absent axes) and the
        residual (T,) float [rad], the angle between the result and R (0 when R is
        representable). Three dofs: exact Euler decomposition. Fewer: the rotation
        of the dofs' form nearest to R (Frobenius norm, i.e. smallest residual angle),
        closed form for one dof, a global search plus Newton steps for two.
    """
    R = np.asanyarray(R, dtype=np.float64)
    T = R.shape[0]
    axes = tuple(axes)
    out = np.zeros((T, 3))
    if len(axes) == 3:
        cands = list(euler_angles(R, axes))
    elif len(axes) == 1:
        (a,) = axes
        out[:, a] = _fit_one(R, a)
        cands = [out]
    elif len(axes) == 2:
        cands = [_fit_two(R, axes, tol, max_iterations)]
    elif len(axes) == 0:
        cands = [out]
    else:
        raise ValueError(f"a bone has at most 3 rotational dofs, got axes {axes}")
    if reference is not None:
        ref = np.asanyarray(reference, dtype=np.float64)
        wrapped = [np.where(np.isin(np.arange(3), axes), _wrap_near(c, ref), 0.0) for c in cands]
        best = wrapped[0]
        if len(wrapped) > 1:
            d0 = np.sum((wrapped[0] - ref) ** 2, axis=-1)
            d1 = np.sum((wrapped[1] - ref) ** 2, axis=-1)
            best = np.where((d1 < d0)[:, None], wrapped[1], wrapped[0])
        ang = best
    else:
        ang = np.unwrap(cands[0], axis=0) if T > 1 else cands[0]
    order = "".join("XYZ"[a] for a in axes)
    residual = rotation_angle(euler_matrix(ang, order), R)
    return ang, residual


def _skew(axis: int) -> np.ndarray:
    K = np.zeros((3, 3))
    p, q = OTHER_AXES[axis]
    K[q, p], K[p, q] = 1.0, -1.0
    return K


def _fit_two(R: np.ndarray, axes: tuple, tol: float, max_iterations: int, samples: int = 72) -> np.ndarray:
    """Least-squares ``R ~ R_j(b) R_i(a)``: global search over ``a``, then Newton.

    For a fixed ``a`` the best ``b`` is closed form, so ``a`` is sampled on a grid (and
    the two Euler truncations are tried, which are exact for representable R); the best
    start is refined by Newton steps on ``f(a, b) = tr(M^T R_j(b) R_i(a))``, each step
    kept only when it raises f (a coordinate-ascent step otherwise).
    """
    i, j = axes
    k = 3 - i - j
    T = R.shape[0]
    e1, _ = euler_angles(R, (i, j, k))
    e2, _ = euler_angles(R, (k, i, j))
    starts = [e1[:, i], e2[:, i]] + [np.full(T, v) for v in np.linspace(-np.pi, np.pi, samples, endpoint=False)]
    A = np.stack(starts, axis=1)  # (T, S)
    N = R[:, None] @ np.swapaxes(axis_rotation(i, A), -1, -2)  # (T, S, 3, 3)
    B = _fit_one(N, j)
    F = _trace_two(R[:, None], A, B, i, j)
    best = np.argmax(F, axis=1)
    a = A[np.arange(T), best]
    b = B[np.arange(T), best]
    f = F[np.arange(T), best]
    Ki, Kj = _skew(i), _skew(j)
    Mt = np.swapaxes(R, -1, -2)
    for _ in range(max_iterations):
        Ri, Rj = axis_rotation(i, a), axis_rotation(j, b)
        tr = lambda X: np.trace(Mt @ X, axis1=-2, axis2=-1)  # noqa: E731
        ga, gb = tr(Rj @ Ki @ Ri), tr(Kj @ Rj @ Ri)
        haa, hbb, hab = tr(Rj @ Ki @ Ki @ Ri), tr(Kj @ Kj @ Rj @ Ri), tr(Kj @ Rj @ Ki @ Ri)
        det = haa * hbb - hab * hab
        ok = (haa < 0) & (det > 1e-300)
        safe = np.where(ok, det, 1.0)
        da = np.where(ok, -(hbb * ga - hab * gb) / safe, 0.0)
        db = np.where(ok, -(haa * gb - hab * ga) / safe, 0.0)
        a_n, b_n = a + da, b + db
        f_n = _trace_two(R, a_n, b_n, i, j)
        take = ok & (f_n >= f)
        # Where Newton does not apply or does not help, one exact coordinate step.
        a_c = _fit_one(np.swapaxes(Rj, -1, -2) @ R, i)
        b_c = _fit_one(R @ np.swapaxes(axis_rotation(i, a_c), -1, -2), j)
        f_c = _trace_two(R, a_c, b_c, i, j)
        a_new = np.where(take, a_n, np.where(f_c >= f, a_c, a))
        b_new = np.where(take, b_n, np.where(f_c >= f, b_c, b))
        step = np.maximum(np.abs(a_new - a), np.abs(b_new - b))
        a, b = a_new, b_new
        f = np.maximum(f, np.where(take, f_n, f_c))
        if step.max() <= tol:
            break
    out = np.zeros((T, 3))
    out[:, i], out[:, j] = _wrap_near(a, 0.0), _wrap_near(b, 0.0)
    return out


def _trace_two(R, a, b, i, j):
    """``tr(R^T R_j(b) R_i(a))`` (3 - it is half the squared Frobenius misfit)."""
    X = axis_rotation(j, b) @ axis_rotation(i, a)
    return np.einsum("...kl,...kl->...", R, X)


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
def shortest_arc(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The smallest rotation taking direction ``a`` to direction ``b`` (3,) -> (3, 3).

    Exactly the identity when the unit vectors are equal; a half turn about an axis
    perpendicular to ``a`` when they are opposite.
    """
    a = np.asarray(a, dtype=np.float64) / np.linalg.norm(a)
    b = np.asarray(b, dtype=np.float64) / np.linalg.norm(b)
    if np.array_equal(a, b):
        return np.eye(3)
    v = np.cross(a, b)
    sin, cos = float(np.linalg.norm(v)), float(a @ b)
    angle = np.arctan2(sin, cos)
    if sin < 1e-15:
        if cos > 0:
            return np.eye(3)
        v = np.cross(a, np.eye(3)[int(np.argmin(np.abs(a)))])  # any axis perpendicular to a
    k = v / np.linalg.norm(v)
    K = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.eye(3) + np.sin(angle) * K + (1.0 - np.cos(angle)) * (K @ K)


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


# ------------------------------------------------------------------- contacts + IK
class Retargeted(NamedTuple):
    """What :func:`retarget_clip` returns; unpacks as ``motion, report``.

    motion : the target skeleton's motion (after IK when contacts were solved)
    report : JSON-ready dict (see :func:`retarget_clip`)
    """

    motion: Motion
    report: dict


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


def contact_errors(sk: Skeleton, motion: Motion, contacts: Sequence) -> list[dict]:
    """Per contact: distance [m] of the effector's end from its target on its full-weight frames."""
    from .kinematics import motion_fk

    if not contacts:
        return []
    end = motion_fk(sk, motion).end
    rows = []
    for c in contacts:
        full = np.asarray(c.weights()) >= 1.0 - 1e-12
        f = np.asarray(c.frames)[full]
        d = np.linalg.norm(end[f, sk.bone(c.effector)] * sk.metres_per_unit - np.asarray(c.target)[full], axis=1)
        rows.append({"name": c.label, "effector": c.effector, "frames": int(len(f)),
                     "max_m": float(d.max()) if len(d) else 0.0, "mean_m": float(d.mean()) if len(d) else 0.0})
    return rows


def transfer_with_plants(src_sk: Skeleton, motion: Motion, dst_sk: Skeleton, config: RetargetConfig,
                         feet_config=None) -> tuple:
    """:func:`transfer`, plus (with ``feet_config.enabled``) the foot plants of the SOURCE clip.

    Plants are a property of the performance, so they are detected on the clip as captured
    (``retarget.feet.find``), and the root path is scaled about their floor; then they are
    moved into the target world (``retarget.feet.move_plants``): the pin each chain of a
    foot's plants hangs from by :func:`move_contacts`, the others from the target's own
    foot pose, so both pins of a foot stay reachable together.

    returns : (Transfer, source plants, target plants, ground [m]); the plants are
        ``retarget.feet.FootPlants`` with contacts (empty without feet)
    """
    from . import feet
    from .ik import ContactTargets

    up = feet_config.up if feet_config is not None else UP_AXIS
    found = feet.FootPlants((), 0.0, "xyz"[up])
    plants_src = found
    if feet_config is not None and feet_config.enabled:
        feet_config.check_skeleton(src_sk)
        found = feet.find(src_sk, motion, feet_config)
        plants_src = feet.hold(src_sk, motion, found, feet_config)
    ground = found.ground_m
    result = transfer(src_sk, motion, dst_sk, config.map, config.scale, ground_m=ground, up_axis=up,
                      rest_pose=config.rest_pose)
    anchors = [p for p in found.plants if p.status == "pinned" and not p.partner]
    moved = move_contacts([ContactTargets(p.bone, p.start, np.array([p.first]), p.pin[None], name=p.name)
                           for p in anchors], src_sk, dst_sk, result.source_of, result.scale, ground, up)
    rename = {}
    for t in range(dst_sk.n_bones):  # the first target bone of each source bone, as move_contacts picks
        if result.source_of[t] >= 0:
            rename.setdefault(src_sk.names[int(result.source_of[t])], dst_sk.names[t])
    plants = found
    if feet_config is not None and feet_config.enabled:
        plants = feet.move_plants(found, {p.name: c.target[0] for p, c in zip(anchors, moved)}, rename,
                                  dst_sk, result.motion, feet_config)
    return result, plants_src, plants, ground


def retarget_clip(src_sk: Skeleton, motion: Motion, dst_sk: Skeleton, config: RetargetConfig,
                  feet_config=None, solver_config=None, *, contacts: Sequence = (), obstacles: Sequence = ()
                  ) -> Retargeted:
    """Move a clip onto ``dst_sk``: rotation transfer and root scaling, then contacts by IK.

    With ``feet_config.enabled``, foot plants (ankle and toe) are detected on the SOURCE
    motion (``retarget.feet.detect``), moved to the target world (:func:`transfer_with_plants`:
    horizontal positions scaled, heights on the floor) and solved on the target
    together with ``contacts`` (already in the target world, e.g. hand targets) by
    ``retarget.ik.solve`` (``solver_config``, default SolverConfig()). Without feet and
    contacts only the transfer runs.

    returns : Retargeted(motion, report); report = transfer_report(...) plus, when IK
        ran, "contacts": {"plants" (pinned), "ground_m", "foot_skate_source_m",
        "foot_skate_before_m", "foot_skate_after_m" (total horizontal travel of the planted
        foot points over their plants on the source, the transferred and the solved
        motion), "foot_skate_after", per-plant table, "errors" (per contact, on
        full-weight frames), "max_error_m", "min_foot_height_m" (lowest pinned point above
        the floor over its plant), "min_foot_height_all_frames_m" (every foot point on
        every frame), "converged_frames", "active_frames"}; with feet also "feet": ``retarget.feet.summary`` of the
        transferred against the solved motion (the pipeline's ``summary.feet`` record)
    """
    feet_on = feet_config is not None and feet_config.enabled
    up = feet_config.up if feet_config is not None else UP_AXIS
    result, plants_src, plants, ground = transfer_with_plants(src_sk, motion, dst_sk, config, feet_config)
    report = transfer_report(src_sk, dst_sk, result, config.map)
    report["target_skeleton"] = str(config.skeleton)
    if not feet_on and not contacts:
        return Retargeted(result.motion, report)
    from . import feet as feet_mod
    from .ik import SolverConfig, solve

    everything = list(plants.contacts) + list(contacts)  # pins, floor contacts, then the caller's
    solution = solve(dst_sk, result.motion, everything, solver_config or SolverConfig(), obstacles)
    after = feet_mod.foot_skate(dst_sk, solution.motion, plants)
    errors = contact_errors(dst_sk, solution.motion, everything)
    report["contacts"] = {
        "plants": len(plants.pins),
        "ground_m": float(ground),
        "foot_skate_source_m": feet_mod.foot_skate(src_sk, motion, plants_src)["total_m"],
        "foot_skate_before_m": feet_mod.foot_skate(dst_sk, result.motion, plants)["total_m"],
        "foot_skate_after_m": after["total_m"],
        "foot_skate_after": after["plants"],
        "errors": errors,
        "max_error_m": max((e["max_m"] for e in errors), default=0.0),
        "min_foot_height_m": _lowest_planted(dst_sk, solution.motion, plants, up, ground),
        "min_foot_height_all_frames_m": _lowest(dst_sk, solution.motion, plants, up, ground),
        "active_frames": int(solution.active.sum()),
        "converged_frames": int((solution.converged & solution.active).sum()),
    }
    if feet_on:
        report["feet"] = feet_mod.summary(dst_sk, result.motion, solution.motion, plants)
    return Retargeted(solution.motion, report)


def _lowest(sk: Skeleton, motion: Motion, plants, up: int, ground: float):
    """[m] lowest foot point (every ``plants.point_bones`` end, every frame) above the ground."""
    from .kinematics import motion_fk

    bones = sorted({sk.bone(b) for _, b, _ in plants.point_bones})
    if not bones:
        return None
    return float((motion_fk(sk, motion).end[:, bones, up] * sk.metres_per_unit).min() - ground)


def _lowest_planted(sk: Skeleton, motion: Motion, plants, up: int, ground: float):
    """[m] lowest point of a pinned plant on its frames first..last, above the ground."""
    from .kinematics import motion_fk

    held = [p for p in plants.plants if p.status == "pinned"]
    if not held:
        return None
    end = motion_fk(sk, motion).end * sk.metres_per_unit
    return float(min(end[p.first:p.last + 1, sk.bone(p.bone), up].min() for p in held) - ground)
