"""Foot plants: two points per foot, detected, pinned, measured, and never left worse.

A planted foot holds the **whole foot** (design section 9), the way Kovar et al. (2002,
"Footskate cleanup for motion capture editing") constrain heel and ball: two points per
foot are detected and pinned on their own,

- the **ankle**, the END of an ``ankles`` bone (``ltibia``/``rtibia`` in CMU naming, i.e.
  the start of ``lfoot``), and
- the **toe tip**, the END of a ``feet`` bone (``ltoes``/``rtoes``).

Each point has its own plants, so a step has natural phases: heel strike (the ankle
plants first, or with the toe), flat (both pinned: the foot neither slides nor twists),
toe-off (the ankle lifts while the toe is still pinned: the foot rolls off over it).

Detection (:func:`find`), per point: the point is *planted* on a frame when it is within
its height threshold (``height_m`` for the toe, ``ankle_height_m`` for the ankle) of its
own floor and moves horizontally slower than ``speed_mps`` (central differences x fps).
A point's floor is the FLOOR_PERCENTILE-th (5th) percentile of its own height over
``floor_window_s`` around the frame (the whole clip when 0): the ankle sits 5-10 cm above
the toe tip, and on uneven ground (CMU 03_01) or a drifting capture floor (the toes of
CMU 02_01 stand 4.5 cm higher at its end than at its start) each step lands at its own
height. Planted runs separated by at most ``gap_frames`` are merged, runs shorter than
``min_frames`` dropped.

Travelling stretches: a stretch whose point strays more than ``max_spread_m`` from its
median horizontal position (a pivot, a shuffle) is not one plant. It is cut where it
moves most (``2 * blend_frames`` frames dropped there, room for the blends) until every
piece stays within ``max_spread_m``; a piece too short to cut again is left alone
(status ``left_alone``, with the reason). The spread, not the path length, is the test:
capture jitter alone adds 1 mm a frame of path (CMU 01_01 stands 2 s on a spot and its
toe "travels" 23 cm, within 3.3 cm of one place).

Pins: the pinned pieces of a foot's two points that overlap in time form chains; the
longest piece of each is pinned at its median position (``pin = "first"``: its first
frame), and every other one at the foot pose of a frame ``ref`` in its overlap with an
already pinned neighbour, translated onto that neighbour's pin. So two pins held
together are always one real foot pose apart and the IK can meet both. A chain below
the ground is raised as a whole. The ground is ``ground_m``, else the
``ground_percentile``-th percentile (default 0: the lowest) of the toe heights.

Contacts (:func:`hold`, :func:`with_contacts`): each pinned piece is one ContactTargets
``foot:<bone>#<n>`` (n counts the pieces of that point, left-alone ones too, from 0;
design 4b) on the chain ``start .. bone``, easing in and out over ``blend_frames``: an
eased goal is the input moved by the correction of the plant's edge frame times the
ramp's weight (the foot keeps the input's motion while the correction fades); where
the foot's two points ease at once their goals keep the foot in one piece. A piece is
trimmed to the frames where its goals are within the leg's reach (heel-off: the stance
leg is straight and the input's heel rises); what cannot be held for ``min_frames`` is
left alone. With ``floor``, foot points below the ground are lifted onto it
(``floor:<bone>#<n>`` contacts where no pin holds them).

Skate metric (:func:`skate`): the mean horizontal speed of a foot point over the frames
it is planted -- the "foot skating" measure of motion-synthesis evaluations -- i.e. its
horizontal path length over the plant's frames ``first..last`` divided by their
duration (``last - first`` frames / fps). Per clip (:func:`summary`): total path length
over total duration of the held plants.

Never worse (:func:`keep_no_worse`): after the solve and the stability check, a plant
whose written skate exceeds the input's is restored to the input over its frames (the
leg blended back in and out over ``blend_frames``) and reported ``restored``.
"""

from __future__ import annotations

import heapq
from dataclasses import dataclass, replace
from typing import ClassVar

import numpy as np

from .contacts import smoothstep_ramp
from .errors import ConfigError, SkeletonError, choices_text
from .ik import ContactTargets
from .ik.config import blended_goal
from .ranges import MAX_BLEND_FRAMES
from .settings import (UNKNOWN_KEY_NAMED, Convert, TableForm, above, at_least, at_most, boolean, check_record, finite,
                       from_table, one_of, rule, setting)
from .skeleton import AXES, UP_AXIS

PIN_MODES = ("median", "first")
POINTS = ("ankle", "toe")
#: a point's floor is this percentile of its height around the frame (robust to a few low frames)
FLOOR_PERCENTILE = 5.0
#: [m] a written plant counts as worse than the input beyond this (float noise)
WORSE_TOLERANCE_M = 1e-9
#: [m] a plant whose input point travels at most this much is already still: if pinning
#: does not improve it (the solver settles within epsilon: tenths of a millimetre),
#: it is "kept" as captured -- restored, but nothing a person needs to look at
STILL_TRAVEL_M = 0.001


def _bad(key, msg, value=None, choices=None):
    return ConfigError(f"feet.{key}", msg, value=value, choices=choices)


def _bones(empty: bool = False):
    """A list of bone names (``empty``: or none)."""
    return rule(lambda v: not isinstance(v, str) and isinstance(v, (list, tuple)) and (bool(v) or empty)
                and all(isinstance(b, str) and b for b in v), "must be a list of bone names")


def _frames(low: int):
    """A whole number of frames >= ``low``."""
    return rule(lambda v: isinstance(v, int) and not isinstance(v, bool) and v >= low, f"must be a whole number >= {low}")


@dataclass(frozen=True)
class FeetConfig:
    """The ``[feet]`` table: automatic foot-plant detection and pinning.

    enabled : detect and pin plants (default off)
    feet : toe bones, one per foot; the END of each is the toe tip
    start : chain start bone per foot (same length as ``feet``)
    ankles : ankle bones, one per foot, on the chain ``start .. foot``; the END of each is
        the ankle (CMU: ``ltibia``/``rtibia``); empty = toe tips only
    height_m : [m] a planted toe tip is at most this far above its floor
    ankle_height_m : [m] a planted ankle is at most this far above its floor
    speed_mps : [m/s] and a planted point moves horizontally slower than this
    floor_window_s : [s] window of a point's floor (its low percentile); 0 = whole clip
    max_spread_m : [m] a stretch straying further than this from its median is split
    min_frames : shortest plant kept [frames]
    gap_frames : planted runs separated by at most this many frames are merged
    blend_frames : ease-in/out length around each plant [frames] (0 = hard switch)
    ground_m : [m] ground height along ``up_axis``; None = estimate from the clip
    ground_percentile : percentile of heights taken as the ground (and as a point's floor)
    up_axis : "x" | "y" | "z", the world's up axis (CMU: "y")
    pin : "median" | "first", where on the plant the foot is pinned
    floor : lift foot points that are below the ground onto it (:func:`with_contacts`)
    """

    SECTION: ClassVar[str] = "feet"
    TABLE: ClassVar = TableForm(toml_types=False, not_table="must be a table, got {table!r}", unknown=UNKNOWN_KEY_NAMED)

    enabled: bool = setting(False, boolean())
    feet: tuple = setting(("ltoes", "rtoes"), _bones(), convert=tuple)
    start: tuple = setting(("lfemur", "rfemur"), _bones(), convert=tuple)
    ankles: tuple = setting(("ltibia", "rtibia"), _bones(empty=True), convert=tuple)
    height_m: float = setting(0.05, finite(), above(0), convert=float)
    ankle_height_m: float = setting(0.03, finite(), above(0), convert=float)
    speed_mps: float = setting(0.30, finite(), above(0), convert=float)
    floor_window_s: float = setting(1.0, finite(), Convert(), at_least(0))
    max_spread_m: float = setting(0.05, finite(), above(0), convert=float)
    min_frames: int = setting(10, _frames(1))
    gap_frames: int = setting(3, _frames(0))
    # its ramps hold that many weights per plant
    blend_frames: int = setting(5, _frames(0), at_most(MAX_BLEND_FRAMES, " frames", ","))
    ground_m: float | None = setting(None, finite(), convert=float)
    ground_percentile: float = setting(0.0, finite(), Convert(), rule(lambda v: 0 <= v <= 100, "must be in [0, 100]"))
    up_axis: str = setting(AXES[UP_AXIS], one_of(AXES))
    pin: str = setting("median", one_of(PIN_MODES))
    floor: bool = setting(True, boolean())

    def __post_init__(self):
        check_record(self)
        if len(self.start) != len(self.feet):
            raise _bad("start", f"needs one start per foot ({len(self.feet)}: {', '.join(self.feet)}), "
                       f"got {len(self.start)}", self.start)
        if self.ankles and len(self.ankles) != len(self.feet):
            raise _bad("ankles", f"needs one ankle bone per foot ({len(self.feet)}: {', '.join(self.feet)}) "
                       f"or none, got {len(self.ankles)}", self.ankles)

    @classmethod
    def from_table(cls, table: dict | None, path=None) -> "FeetConfig":
        """The ``[feet]`` TOML table -> FeetConfig; unknown keys list the valid ones
        (``path``: the pipeline file, named in any error)."""
        return cls() if table is None else from_table(cls, table, path)

    def for_skeleton(self, sk) -> "FeetConfig":
        """This config with its bones named as ``sk`` names them: CMU names (the defaults)
        resolve on a CMU BVH or Mixamo skeleton (``retarget.names.resolve_bone``)."""
        from .names import resolve_bones

        named = {k: resolve_bones(sk, getattr(self, k)) for k in ("feet", "start", "ankles")}
        return self if all(named[k] == getattr(self, k) for k in named) else replace(self, **named)

    def check_skeleton(self, sk) -> None:
        """Feet bones exist, each start is an ancestor of its foot and each ankle bone lies
        on the chain between them (ConfigError otherwise)."""
        if self.for_skeleton(sk) is not self:
            return self.for_skeleton(sk).check_skeleton(sk)
        for f, (foot, start) in enumerate(zip(self.feet, self.start)):
            if foot not in sk.names:
                raise _bad("feet", f"unknown bone {foot!r}; bones: {choices_text(sk.names)}", foot, sk.names)
            try:
                chain = sk.chain(start, foot)
            except SkeletonError as err:
                valid = [sk.names[j] for j in sk.ancestors(sk.bone(foot))]
                raise _bad("start", f"{start!r} is not a valid start for {foot!r}; valid starts: "
                           f"{', '.join(valid)}", start, valid) from err
            if self.ankles:
                ankle = self.ankles[f]
                valid = [sk.names[j] for j in chain[:-1]]
                if ankle not in valid:
                    raise _bad("ankles", f"{ankle!r} is not on the chain {start} .. {foot} above the toe; "
                               f"valid ankle bones: {', '.join(valid) or '(none: the chain is one bone)'}",
                               ankle, valid)

    @property
    def up(self) -> int:
        return AXES.index(self.up_axis)

    @property
    def points(self) -> tuple:
        """The foot points measured, in report order: ("ankle", "toe") or ("toe",)."""
        return POINTS if self.ankles else ("toe",)

    def point_bone(self, foot: int, point: str) -> str:
        """The bone whose END is ``point`` of foot number ``foot``."""
        return self.ankles[foot] if point == "ankle" else self.feet[foot]


# ----------------------------------------------------------------------------- records
@dataclass(frozen=True, eq=False)
class Plant:
    """One stretch of one foot point: a plant (held by a contact) or one left alone.

    name : "foot:<bone>#<n>"; foot : the foot's ``feet`` entry; point : "ankle" | "toe"
    bone : the bone whose END is the point; start : the chain's start bone
    first, last : inclusive 0-based frames of the stretch (the contact's full-weight frames)
    status : "pinned" | "restored" | "kept" | "left_alone"; reason : "" when pinned, else
        why ("kept": already still in the input, restored without a warning)
    pin : (3,) float [m] where the point is held (None when left alone)
    ref : the frame whose foot pose the pin was taken from (-1: a median, or left alone)
    partner : name of the toe plant whose pin an ankle pin follows ("" for none)
    contact : the ContactTargets holding it (None when left alone)
    """

    name: str
    foot: str
    point: str
    bone: str
    start: str
    first: int
    last: int
    status: str = "pinned"
    reason: str = ""
    pin: np.ndarray | None = None
    ref: int = -1
    partner: str = ""
    contact: ContactTargets | None = None

    @property
    def frames(self) -> int:
        return self.last - self.first + 1


@dataclass(frozen=True, eq=False)
class FootPlants:
    """Every detected stretch of a clip's foot points, and the ground they stand on.

    plants : Plant records in (foot, point, first frame) order
    ground_m : [m] ground height along ``up_axis``; points : the foot points measured
    point_bones : (foot, bone, start) of every foot point, whether or not it has plants
    floor : ContactTargets ``floor:<bone>#<n>`` lifting foot points onto the ground
        (:func:`with_contacts`)
    """

    plants: tuple = ()
    ground_m: float = 0.0
    up_axis: str = AXES[UP_AXIS]
    points: tuple = POINTS
    point_bones: tuple = ()
    floor: tuple = ()

    @property
    def pins(self) -> tuple:
        """The ContactTargets of the plants the solver holds (status "pinned")."""
        return tuple(p.contact for p in self.plants if p.status == "pinned")

    @property
    def contacts(self) -> tuple:
        """Everything the solver holds: the pins, then the floor contacts."""
        return self.pins + tuple(self.floor)

    @property
    def up(self) -> int:
        return AXES.index(self.up_axis)


# -------------------------------------------------------------------------- detection
#: frames per FK call: a whole long clip's FK holds (T, J, 3, 3) rotations; only the
#: few foot points are kept
FK_CHUNK_FRAMES = 8192


def _fk_points(sk, motion, ends, starts=()) -> tuple:
    """(T, K, 3) [file units] world END positions of the bone indices ``ends`` and (T, L, 3)
    START positions of ``starts``, from FK in chunks of FK_CHUNK_FRAMES frames."""
    from .kinematics import motion_fk

    T = motion.n_frames
    end, start = np.empty((T, len(ends), 3)), np.empty((T, len(starts), 3))
    for a in range(0, T, FK_CHUNK_FRAMES):
        sl = slice(a, min(T, a + FK_CHUNK_FRAMES))
        pose = motion_fk(sk, motion, frames=sl)
        end[sl], start[sl] = pose.end[:, list(ends)], pose.start[:, list(starts)]
    return end, start


def _end_paths(sk, motion, bones, ends=None) -> np.ndarray:
    """(T, K, 3) [m] world END positions of ``bones``.

    ends : (T, J, 3) [m] every bone's end on ``motion`` when the caller has them
        (``ik.continuity.bone_ends_m``: the same FK, so the same values): no FK here
    """
    idx = [sk.bone(b) for b in bones]
    if ends is not None:
        return ends[:, idx]
    return _fk_points(sk, motion, idx)[0] * sk.metres_per_unit


def _ends_and_starts(sk, motion, ends_of, starts_of, ends=None) -> tuple:
    """(T, K, 3) [m] END positions of the bone indices ``ends_of`` and (T, L, 3) [m] START
    positions of ``starts_of``: one FK, or none with ``ends`` ((T, J, 3) [m], as
    :func:`_end_paths`) on a motion without translation dofs, where a bone starts at its
    parent's end (the root bone starts where it ends)."""
    if ends is None or motion.translation is not None:
        end, start = _fk_points(sk, motion, ends_of, starts_of)
        return end * sk.metres_per_unit, start * sk.metres_per_unit
    parents = [b if sk.parents[b] < 0 else int(sk.parents[b]) for b in starts_of]
    return ends[:, list(ends_of)], ends[:, parents]


def _runs(mask: np.ndarray):
    """(first, last) inclusive index arrays of the True runs of a (T,) bool array."""
    m = np.concatenate([[False], mask, [False]]).astype(np.int8)
    d = np.diff(m)
    return np.flatnonzero(d == 1), np.flatnonzero(d == -1) - 1


def _merged_runs(mask: np.ndarray, gap: int, min_frames: int) -> list:
    first, last = _runs(mask)
    if len(first) > 1:  # merge runs separated by short gaps
        keep = (first[1:] - last[:-1] - 1) > gap
        first = first[np.concatenate([[True], keep])]
        last = last[np.concatenate([keep, [True]])]
    long = last - first + 1 >= min_frames
    return list(zip(first[long].tolist(), last[long].tolist()))


_FLOOR_CHUNK = 4096  # frames per block of windows: memory ~ chunk x window floats


def _floor(height: np.ndarray, window: int, percentile: float) -> np.ndarray:
    """(T,) [m] the low ``percentile`` of ``height`` over ``window`` frames around each frame.

    The window is ``window | 1`` frames centred on the frame, the clip's first and last
    heights repeated past its ends; the value is the window's element of rank
    ``int(size * percentile / 100)`` (no interpolation), as scipy.ndimage's
    ``percentile_filter(mode="nearest")`` gives, whose import would cost every worker
    process ~0.2 s (scipy's docstring processing) for this one call.
    """
    if window <= 1 or window >= len(height):
        return np.full(len(height), np.percentile(height, percentile) if len(height) else 0.0)
    size = window | 1
    rank = size - 1 if percentile >= 100.0 else int(float(size) * percentile / 100.0)
    padded = np.pad(np.asarray(height, float), size // 2, mode="edge")
    out = np.empty(len(height))
    for a in range(0, len(height), _FLOOR_CHUNK):
        b = min(a + _FLOOR_CHUNK, len(height))
        windows = np.lib.stride_tricks.sliding_window_view(padded[a:b + size - 1], size)
        out[a:b] = np.partition(windows, rank, axis=-1)[:, rank]
    return out


def _horizontal_speed(P: np.ndarray, horiz: list, fps: float) -> np.ndarray:
    """(T, K) [m/s] central-difference horizontal speed of (T, K, 3) paths."""
    if len(P) < 2:
        return np.zeros(P.shape[:2])
    return np.linalg.norm(np.gradient(P[..., horiz], axis=0), axis=-1) * fps


def _spread(xy: np.ndarray) -> float:
    """[m] largest horizontal distance of (K, 2) positions from their median."""
    return float(np.linalg.norm(xy - np.median(xy, axis=0), axis=1).max())


def _split(xy: np.ndarray, a: int, b: int, config: FeetConfig) -> list:
    """Pieces ``(first, last, reason)`` of stretch ``a..b`` (reason "" = a plant).

    xy : (T, 2) [m] the point's horizontal path. A stretch straying more than
    ``max_spread_m`` from its median is cut where it moves most: the window of
    ``2 * blend_frames`` frames (at least 2) with the longest path is dropped, leaving
    room for the blends, while both sides keep ``min_frames``; pieces that cannot be cut
    so are left alone.
    """
    spread = _spread(xy[a:b + 1])
    if spread <= config.max_spread_m:
        return [(a, b, "")]
    cut = max(2, 2 * config.blend_frames)
    lo, hi = a + config.min_frames, b - config.min_frames - cut + 1  # first frame of the cut
    if hi < lo:
        return [(a, b, f"strays {spread:.3g} m from its median > max_spread_m {config.max_spread_m:g} "
                       f"(a pivot or a shuffle)")]
    step = np.linalg.norm(np.diff(xy[lo - 1:hi + cut], axis=0), axis=1)  # steps into frames lo .. hi+cut-1
    moved = np.convolve(step, np.ones(cut), mode="valid")  # path into the frames c .. c+cut-1, c = lo..hi
    c = lo + int(np.argmax(moved))
    return _split(xy, a, c - 1, config) + _split(xy, c + cut, b, config)


def detect(sk, motion, config: FeetConfig, ends=None) -> FootPlants:
    """The foot plants of a clip with their contacts (:class:`FootPlants`; no plants when
    disabled): :func:`find`, then :func:`hold`.

    sk, motion : the clip whose feet are detected and pinned (targets [m] in its world)
    ends : (T, J, 3) [m] the bone ends of ``motion`` when the caller has them (one FK
        of the clip shared by every stage, ``ik.continuity.bone_ends_m``)
    """
    plants = find(sk, motion, config, ends)
    return hold(sk, motion, plants, config, ends) if config.enabled else plants


def find(sk, motion, config: FeetConfig, ends=None) -> FootPlants:
    """The stretches of every foot point and their pins, without contacts (the detection
    of the module docstring; :func:`hold` fits them to the legs' reach and adds contacts)."""
    if not config.enabled:
        return FootPlants((), 0.0, config.up_axis, config.points)
    config = config.for_skeleton(sk)
    config.check_skeleton(sk)
    T = motion.n_frames
    F, points = len(config.feet), config.points
    bones = [config.point_bone(f, pt) for f in range(F) for pt in points]
    P = _end_paths(sk, motion, bones, ends).reshape(T, F, len(points), 3)
    up = config.up
    horiz = [a for a in range(3) if a != up]
    height = P[..., up]
    toe = points.index("toe")
    if config.ground_m is not None:
        ground = config.ground_m
    else:
        ground = float(np.percentile(height[:, :, toe], config.ground_percentile)) if T else 0.0
    speed = _horizontal_speed(P.reshape(T, -1, 3), horiz, motion.fps).reshape(height.shape)
    window = int(round(config.floor_window_s * motion.fps))
    plants = []
    for f in range(F):
        found = {}
        for k, pt in enumerate(points):
            floor = _floor(height[:, f, k], window, FLOOR_PERCENTILE)
            limit = config.height_m if pt == "toe" else config.ankle_height_m
            planted = (height[:, f, k] - floor <= limit) & (speed[:, f, k] < config.speed_mps)
            pieces = []
            xy = P[:, f, k][:, horiz]  # (T, 2): once per point, not per stretch
            for a, b in _merged_runs(planted, config.gap_frames, config.min_frames):
                pieces += _split(xy, a, b, config)
            found[pt] = pieces
        plants += _foot_plants(config, f, found, P[:, f], ground)
    point_bones = tuple((config.feet[f], config.point_bone(f, pt), config.start[f]) for f in range(F) for pt in points)
    return FootPlants(tuple(plants), float(ground), config.up_axis, points, point_bones)


def _foot_plants(config: FeetConfig, f: int, found: dict, P: np.ndarray, ground: float) -> list:
    """Plant records (no contacts yet) of one foot, ankle then toe, from its pieces per point.

    found : point -> [(first, last, reason)]; P : (T, points, 3) [m] the foot's point paths.
    Pinned pieces of the two points that overlap in time form chains (ankle, toe, ankle,
    ...); in each, the longest piece is pinned at its median (or first) position and the
    others, one overlap at a time, at the foot pose of the frame ``ref`` in the overlap
    where the already pinned neighbour is closest to its pin, translated onto that pin.
    So every two pins that are held together are one real foot pose apart.
    """
    points = config.points
    nodes = []  # [point, n, first, last] of the pinned pieces
    rows = {}
    for pt in points:
        bone = config.point_bone(f, pt)
        for n, (a, b, why) in enumerate(found[pt]):
            name = f"foot:{bone}#{n}"
            rows[name] = Plant(name, config.feet[f], pt, bone, config.start[f], a, b,
                               "left_alone" if why else "pinned", why)
            if not why:
                nodes.append(name)
    pins = _chained_pins([rows[n] for n in nodes], lambda p, t: P[t, points.index(p.point)],
                         config.pin, config.up, ground)
    for name, (pin, ref, partner) in pins.items():
        rows[name] = replace(rows[name], pin=pin, ref=ref, partner=partner)
    return [rows[n] for n in rows]


def _chained_pins(plants: list, position, mode: str, up: int, ground: float, anchor_pins=None) -> dict:
    """Pins of one foot's pinned plants: name -> (pin (3,) [m], ref frame, partner name).

    position(plant, frames) : (K, 3) [m] the plant's point on those frames
    anchor_pins : name -> pin for plants whose pin is given (the moved anchors); others
        follow their partner; None: chains are built here (longest piece the anchor)
    """
    out = {}
    by_name = {p.name: p for p in plants}
    if anchor_pins is None:
        left = sorted(plants, key=lambda p: (-(p.last - p.first), p.point != "toe"))  # longest; toes on ties
        overlapping = _overlap_index(left)
        taken = np.zeros(len(left), bool)
        for i, anchor in enumerate(left):
            if taken[i]:
                continue
            taken[i] = True
            seg = position(anchor, np.arange(anchor.first, anchor.last + 1))
            pin = np.median(seg, axis=0) if mode == "median" else seg[0].copy()
            chain = {anchor.name: (pin, -1 if mode == "median" else anchor.first, "")}
            # Passes over the plants left, in order, each adding every plant that overlaps
            # a plant of the chain on the other point (partner: the first such in the
            # chain), until a pass adds none. Only plants overlapping the chain can join,
            # so each pass visits those, in ``left`` order (a heap): one that overlaps a plant
            # added in the pass is visited later in it, or in the next pass if it came before.
            now = sorted(j for j in overlapping(i) if not taken[j])
            later = []
            while now:
                heapq.heapify(now)
                seen = set(now)
                while now:
                    j = heapq.heappop(now)
                    p = left[j]
                    if taken[j]:
                        continue
                    partner = next((q for q in chain if _overlap(by_name[q], p) > 0 and
                                    by_name[q].point != p.point), None)
                    if partner is None:
                        continue  # no partner yet (one joining later puts it in the next pass)
                    chain[p.name] = _follow(p, by_name[partner], chain[partner][0], position)
                    taken[j] = True
                    for k in overlapping(j):
                        if taken[k]:
                            continue
                        if k < j:
                            later.append(k)  # visited already in this pass: again in the next
                        elif k not in seen:
                            seen.add(k)
                            heapq.heappush(now, k)
                now, later = sorted(set(k for k in later if not taken[k])), []
            out.update(_lifted(chain, up, ground))
        return out
    pending = list(plants)
    chain = {}
    while pending:
        for p in list(pending):
            if p.name in anchor_pins:
                chain[p.name] = (np.array(anchor_pins[p.name]), p.ref, "")
            elif p.partner in chain:
                chain[p.name] = _follow(p, by_name[p.partner], chain[p.partner][0], position, p.ref)
            elif p.partner not in by_name:  # its partner is no longer pinned: keep its own pin
                chain[p.name] = (np.array(p.pin), p.ref, "")
            else:
                continue
            pending.remove(p)
    return _lifted(chain, up, ground)


def _overlap_index(plants: list):
    """``overlapping(i)``: indices of the plants of ``plants`` whose frames overlap plant i's."""
    first = np.array([p.first for p in plants], np.int64)
    last = np.array([p.last for p in plants], np.int64)
    order = np.argsort(first, kind="stable")
    firsts = first[order]
    longest = int((last - first).max(initial=0))

    def overlapping(i: int) -> list:
        # a plant overlapping i starts no earlier than first[i] - longest and no later than last[i]
        a, b = np.searchsorted(firsts, [first[i] - longest, last[i] + 1])
        js = order[a:b]
        return [int(j) for j in js if j != i and last[j] >= first[i]]

    return overlapping


def _overlap(p: Plant, q: Plant) -> int:
    return min(p.last, q.last) - max(p.first, q.first) + 1


def _follow(p: Plant, partner: Plant, partner_pin: np.ndarray, position, ref: int | None = None) -> tuple:
    """(pin, ref, partner name): ``p``'s point in the foot pose of frame ``ref`` (default: the
    frame of the overlap where the partner is closest to its pin), moved so the partner's
    point lands on ``partner_pin``."""
    if ref is None:
        ov = np.arange(max(p.first, partner.first), min(p.last, partner.last) + 1)
        ref = int(ov[np.argmin(np.linalg.norm(position(partner, ov) - partner_pin, axis=1))])
    frame = np.array([ref])
    pin = position(p, frame)[0] + (partner_pin - position(partner, frame)[0])
    return pin, ref, partner.name


def _lifted(chain: dict, up: int, ground: float) -> dict:
    """The chain's pins raised together (so they stay one pose apart) until none is below the ground."""
    low = min((pin[up] for pin, _, _ in chain.values()), default=ground)
    lift = max(0.0, ground - low)
    out = {}
    for name, (pin, ref, partner) in chain.items():
        pin = np.array(pin, dtype=np.float64)
        pin[up] += lift
        out[name] = (pin, ref, partner)
    return out


#: a goal is reachable on a frame when it is within this fraction of its chain's length
#: (all bones straight) from the chain's fixed start: a leg near full extension pops its
#: knee, converges slowly, and cannot meet a goal beyond it at all
REACH_FRACTION = 0.99
#: rounds of trimming in :func:`hold` at most (each round only shortens plants)
MAX_FIT_ROUNDS = 20


def hold(sk, motion, plants: FootPlants, config: FeetConfig, ends=None) -> FootPlants:
    """The plants with their contacts (:func:`with_contacts`), each trimmed to the frames
    where every goal of it is within reach.

    The solver moves the chain ``start .. bone`` only, so the chain's start stays where
    ``motion`` has it; a goal further from it than REACH_FRACTION of the chain's length,
    and further than the input point is, asks the leg to stretch beyond that (ankle
    plants meet this at heel-off: the stance leg is nearly straight and the heel rises
    in the input). A plant keeps the longest run of its frames that
    has no unreachable goal within ``blend_frames`` (so its ramps are clear too); shorter
    than ``min_frames`` it is left alone, with the reason. Trimming changes the goals of
    the foot's other point, so this repeats until nothing changes.

    ends : (T, J, 3) [m] the bone ends of ``motion`` when the caller has them (else one FK
        here, shared by every round)
    """
    T, B = motion.n_frames, config.blend_frames
    mpu = sk.metres_per_unit
    # FK of the plants' points and of their chains' starts only (index k of each bone list)
    point_bones = sorted({sk.bone(p.bone) for p in plants.plants})
    chain_starts = sorted({sk.chain(p.start, p.bone)[0] for p in plants.plants})
    if ends is None:  # every round's contacts start from the input's foot points: one FK for all
        ends = _fk_points(sk, motion, range(sk.n_bones))[0] * mpu
    end, start = _ends_and_starts(sk, motion, point_bones, chain_starts, ends)  # [m]
    for _ in range(MAX_FIT_ROUNDS):
        held = with_contacts(sk, motion, plants, B, config.floor, ends)
        rows = list(held.plants)
        changed = False
        for i, p in enumerate(rows):
            if p.status != "pinned":
                continue
            c = p.contact
            chain = sk.chain(p.start, p.bone)
            reach = REACH_FRACTION * float(np.sum(sk.length[chain])) * mpu
            p_in = end[c.frames, point_bones.index(sk.bone(p.bone))]
            goal = blended_goal(p_in, c.weights(), c.target)
            base = start[c.frames, chain_starts.index(chain[0])]
            dist = np.linalg.norm(goal - base, axis=1)
            # no further than the input point is never asks the leg to stretch more than it does
            far = (dist > reach) & (dist > np.linalg.norm(p_in - base, axis=1))
            if not far.any():
                continue
            # frames t of the plant with no far goal within t - B .. t + B, counted over the
            # contact's own frames (its ramps span at most B either side): O(K), not O(T)
            lo, hi = max(p.first - B, 0), min(p.last + B, T - 1)
            bad = np.zeros(hi - lo + 2, np.int64)
            bad[c.frames[far] - lo + 1] = 1
            np.cumsum(bad, out=bad)
            t = np.arange(p.first, p.last + 1)
            clear = (bad[np.minimum(t + B, T - 1) + 1 - lo] - bad[np.maximum(t - B, 0) - lo]) == 0
            first, last = _runs(clear)
            if len(first) and np.max(last - first + 1) >= config.min_frames:
                k = int(np.argmax(last - first + 1))
                rows[i] = replace(p, first=p.first + int(first[k]), last=p.first + int(last[k]), contact=None)
            else:
                rows[i] = replace(p, status="left_alone", pin=None, contact=None, reason=(
                    f"out of reach: its goals are up to {float(dist[far].max()):.3g} m from the start of "
                    f"{p.start}, more than {REACH_FRACTION:g} of the chain's {reach / REACH_FRACTION:.3g} m "
                    f"and than the input point"))
            changed = True
        if not changed:
            return held
        plants = replace(held, plants=tuple(rows), floor=())
    return with_contacts(sk, motion, plants, B, config.floor, ends)


def _ramps(rows: list, idx: list, B: int, T: int) -> list:
    """(frames, weights) of the pinned plants ``rows[i]``, ``i`` in ``idx`` (one point, by
    first frame): 1 on first..last, smoothstep ramps of ``B`` frames either side, shortened
    so that neighbouring plants never overlap and clipped to the clip."""
    out = []
    for n, i in enumerate(idx):
        p = rows[i]
        prev_end = rows[idx[n - 1]].last if n else -1 - 2 * B
        next_start = rows[idx[n + 1]].first if n + 1 < len(idx) else T + 2 * B
        gap_before, gap_after = p.first - prev_end - 1, next_start - p.last - 1
        before = min(B, gap_before - gap_before // 2, p.first)
        after = min(B, gap_after // 2, T - 1 - p.last)
        frames = np.arange(p.first - before, p.last + after + 1)
        w = np.ones(len(frames))
        if B:
            w[:before] = smoothstep_ramp(B)[B - before:]
            w[len(w) - after:] = smoothstep_ramp(B)[::-1][:after]
        out.append((frames, w))
    return out


def _turned(x: np.ndarray, u: np.ndarray, v: np.ndarray, w: np.ndarray) -> np.ndarray:
    """``x`` turned by the fraction ``w`` of the rotation taking ``u`` onto ``v`` (about
    their common normal), its length changed by ``w (|v| - |u|)``: (..., 3) vectors,
    ``w`` (...). Where ``u`` is ``x`` and ``w`` is 1 that is ``v``; where ``w`` is 0, ``x``."""
    lu, lv, lx = (np.linalg.norm(y, axis=-1) for y in (u, v, x))
    n = np.cross(u, v)
    sin = np.linalg.norm(n, axis=-1)
    k = n / np.where(sin > 0, sin, 1.0)[..., None]
    angle = w * np.arctan2(sin, np.sum(u * v, axis=-1))
    c, s = np.cos(angle)[..., None], np.sin(angle)[..., None]
    turned = x * c + np.cross(k, x) * s + k * np.sum(k * x, axis=-1)[..., None] * (1 - c)
    length = lx + w * (lv - lu)
    return turned * np.where(lx > 0, length / np.where(lx > 0, lx, 1.0), 1.0)[..., None]


def with_contacts(sk, motion, plants: FootPlants, blend_frames: int, floor: bool = True, ends=None) -> FootPlants:
    """The plants with their contacts (the solver's goals for every foot point).

    Each pinned plant holds its pin on ``first..last`` and eases in and out over
    ``blend_frames`` either side (smoothstep weights w; shortened so that two plants of one
    point never overlap). An eased goal fades the correction of the plant's edge frame
    ``e`` (its first frame on the ease-in, its last on the ease-out) rather than blending
    toward the pin: the point with the larger weight (the toe on a tie) is the anchor,
    ``g = p + w (pin - p_e)`` from its input positions ``p`` (this frame) and ``p_e``.
    A blend toward the fixed pin, ``p + w (pin - p)``, steps faster and faster as the
    input foot leaves the pin at toe-off, and the knee of a straight leg turns that into
    more than a centimetre a frame (CMU 01_01). The other point hangs off the anchor's
    goal by the input's foot vector of this frame, turned by the fraction w' (its own
    weight) of the turn that took the input's foot vector onto the pins' at its edge
    frame, with its length eased the same way (:func:`_turned`). So the two goals stay a
    foot apart, and while the toe is held and the heel lifts (or the heel is down and
    the toe comes down) the foot pivots as the input's does and the IK can meet both
    goals. A goal that is not the plain blend of the input and the pin (every eased
    frame the input moves on) is given as a weight-1 target.

    floor : also keep the foot points on or above the ground: a free position below it
        (the input's, or ``q``) is lifted onto it first; frames where a point has no pin
        but its free position is below the ground get a weight-1 contact
        ``floor:<bone>#<n>`` on the lifted position (it starts and ends where the point
        crosses the ground, so the goal is continuous)
    ends : (T, J, 3) [m] the bone ends of ``motion`` when the caller has them (no FK here)
    """
    B = blend_frames
    T = motion.n_frames
    up, ground = plants.up, plants.ground_m
    rows = list(plants.plants)
    bones = list(plants.point_bones)  # (foot, bone, start) of every foot point
    P = _end_paths(sk, motion, [b for _, b, _ in bones], ends) if bones else np.zeros((T, 0, 3))

    def lift(x):
        if floor:
            x = x.copy()
            x[..., up] = np.maximum(x[..., up], ground)
        return x

    floor_contacts = []
    for foot in dict.fromkeys(f for f, _, _ in bones):
        ks = [k for k, (f, _, _) in enumerate(bones) if f == foot]
        w = np.zeros((T, len(ks)))
        pin = np.zeros((T, len(ks), 3))
        spans = []  # (row index, point slot, frames, weights)
        for j, k in enumerate(ks):
            _, bone, _ = bones[k]
            idx = sorted((i for i, p in enumerate(rows) if p.status == "pinned" and p.foot == foot and p.bone == bone),
                         key=lambda i: rows[i].first)
            for i, (frames, wt) in zip(idx, _ramps(rows, idx, B, T)):
                w[frames, j], pin[frames, j] = wt, rows[i].pin
                spans.append((i, j, frames, wt))
        p_in = P[:, ks]
        # the frame each eased goal's correction comes from: the plant's nearest frame
        # (its first on the ease-in, its last on the ease-out; the frame itself elsewhere)
        src = np.repeat(np.arange(T)[:, None], len(ks), axis=1)
        for i, j, frames, _ in spans:
            src[frames, j] = np.clip(frames, rows[i].first, rows[i].last)
        # the anchor: the point with the larger weight (the toe, listed last, on a tie)
        anchor = len(ks) - 1 - np.argmax(w[:, ::-1], axis=1)
        t = np.arange(T)
        a = (t, anchor)
        free = lift(p_in)
        # an eased goal is the input moved by the fading correction of the plant's edge,
        # so it moves with the input (a foot lifting off keeps its speed) and its offset
        # shrinks smoothly; a blend toward a fixed pin would step faster and faster as
        # the input leaves it
        free_anchor = free[a]
        goal_anchor = free_anchor + w[a][:, None] * (pin[a] - free[src[a], anchor])
        # the other point hangs off the anchor's goal by the input's foot vector turned by
        # the fading part of the turn that took it onto the pins at the plant's edge, and
        # of the length eased the same way
        v_free = p_in - p_in[a][:, None, :]
        v_pin = pin - pin[a][:, None, :]
        v_edge = p_in[src, np.arange(len(ks))] - p_in[src, anchor[:, None]]
        v = _turned(v_free, v_edge, v_pin, w)
        raw = goal_anchor[:, None, :] + v
        raw[a] = goal_anchor
        goal = lift(raw)
        lifted = goal[..., up] > raw[..., up]
        lifted[a] = free_anchor[:, up] > p_in[a][:, up]
        # where the goal is the solver's own blend of the input and the pin, give it so
        plain = np.zeros((T, len(ks)), bool)
        plain[a] = ~lifted[a] & (src[a] == t)
        for i, j, frames, wt in spans:
            p = rows[i]
            exact = ~plain[frames, j]
            weight = np.where(exact, 1.0, wt)
            target = np.where(exact[:, None], goal[frames, j], p.pin)
            rows[i] = replace(p, contact=ContactTargets(p.bone, p.start, frames, target,
                                                        None if np.all(weight == 1.0) else weight, p.name))
        if floor:
            for j, k in enumerate(ks):
                _, bone, start = bones[k]
                first, last = _runs((w[:, j] == 0) & lifted[:, j])
                for n, (f0, f1) in enumerate(zip(first.tolist(), last.tolist())):
                    frames = np.arange(f0, f1 + 1)
                    floor_contacts.append(ContactTargets(bone, start, frames, goal[frames, j], None,
                                                         f"floor:{bone}#{n}"))
    return replace(plants, plants=tuple(rows), floor=tuple(floor_contacts))


def foot_contacts(sk, motion, config: FeetConfig) -> list[ContactTargets]:
    """The ContactTargets of a clip's pinned plants (empty when disabled; the floor
    contacts are in :attr:`FootPlants.floor`)."""
    return list(detect(sk, motion, config).pins)


def _renamed(name: str, rename) -> str:
    """``foot:<bone>#<n>`` with the bone renamed."""
    bone, n = name[len("foot:"):].rsplit("#", 1)
    return f"foot:{rename.get(bone, bone)}#{n}"


def move_plants(plants: FootPlants, anchor_pins, rename, sk, motion, config: FeetConfig) -> FootPlants:
    """A source clip's plants (:func:`find`: pins, no contacts yet) in a target's world.

    anchor_pins : source plant name -> (3,) [m] target-world pin of every pinned plant
        that has no partner (the anchors of the chains, moved by
        ``transfer.move_contacts``: scaled, heights kept above the floor)
    rename : mapping source bone -> target bone
    sk, motion : the target skeleton and the motion moved onto it. A pin that follows a
        partner is taken again from the TARGET's foot pose at its ``ref``, translated
        onto the partner's target pin: a foot's pins stay one real pose of the target's
        own feet apart, whatever its foot lengths. Then the plants get their contacts,
        fitted to the target legs' reach (:func:`hold`, with the floor lift measured on
        ``motion``).
    config : the FeetConfig the plants were found with (blends, min_frames, floor)
    returns : FootPlants on the target (names, feet, bones and starts renamed)
    """
    out = [replace(p, name=_renamed(p.name, rename), foot=rename.get(p.foot, p.foot),
                   bone=rename.get(p.bone, p.bone), start=rename.get(p.start, p.start),
                   partner=_renamed(p.partner, rename) if p.partner else "", contact=None)
           for p in plants.plants]
    anchors = {_renamed(name, rename): pin for name, pin in anchor_pins.items()}
    missing = [p.name for p in out if p.status == "pinned" and not p.partner and p.name not in anchors]
    if missing:
        raise ValueError(f"no target pin for the anchor plants {', '.join(missing)}")
    pinned = [p for p in out if p.status == "pinned"]
    refs = sorted({p.ref for p in pinned if p.partner})
    if refs:
        from .kinematics import motion_fk

        end = motion_fk(sk, motion.take(refs)).end * sk.metres_per_unit
        at = {t: i for i, t in enumerate(refs)}  # frame -> row of ``end``
    pins = {}
    for foot in dict.fromkeys(p.foot for p in pinned):
        def position(p, frames):
            return end[[at[int(t)] for t in frames], sk.bone(p.bone)]

        pins.update(_chained_pins([p for p in pinned if p.foot == foot], position, config.pin, plants.up,
                                  plants.ground_m, anchor_pins=anchors))
    out = [replace(p, pin=pins[p.name][0]) if p.name in pins else p for p in out]
    point_bones = tuple((rename.get(f, f), rename.get(b, b), rename.get(s, s)) for f, b, s in plants.point_bones)
    return hold(sk, motion, replace(plants, plants=tuple(out), point_bones=point_bones, floor=()), config)


# ------------------------------------------------------------------------------ skate
def skate(sk, motion, plants: FootPlants, ends=None) -> list[dict]:
    """Horizontal travel and skate of every plant's point on ``motion``.

    ends : (T, J, 3) [m] the bone ends of ``motion`` when the caller has them (no FK here)

    returns : per plant (``plants.plants`` order) {"travel_m": horizontal path length over
        frames first..last [m], "skate_mps": that over their duration (last - first) / fps,
        i.e. the mean horizontal speed while planted [m/s]; 0 for a one-frame plant}
    """
    rows = plants.plants
    if not rows:
        return []
    horiz = [a for a in range(3) if a != plants.up]
    bones = sorted({p.bone for p in rows})
    P = _end_paths(sk, motion, bones, ends)
    out = []
    for p in rows:
        xy = P[p.first:p.last + 1, bones.index(p.bone)][:, horiz]
        travel = float(np.linalg.norm(np.diff(xy, axis=0), axis=1).sum())
        duration = (p.last - p.first) / motion.fps
        out.append({"travel_m": travel, "skate_mps": travel / duration if duration > 0 else 0.0})
    return out


def _held(p: Plant) -> bool:
    return p.status != "left_alone"


def _clip_figures(plants: FootPlants, rows: list, fps: float) -> tuple:
    """(skate [m/s], travel [m], worst travel [m]) over the held plants (pinned or restored)."""
    held = [r for p, r in zip(plants.plants, rows) if _held(p)]
    steps = sum(p.last - p.first for p in plants.plants if _held(p))
    travel = float(sum(r["travel_m"] for r in held))
    return (travel * fps / steps if steps else 0.0, travel, max((r["travel_m"] for r in held), default=0.0))


def clip_skate(sk, motion, plants: FootPlants) -> dict:
    """{"skate_mps", "travel_m"} of a clip's held plants on ``motion`` (see :func:`summary`)."""
    s, t, _ = _clip_figures(plants, skate(sk, motion, plants), motion.fps)
    return {"skate_mps": s, "travel_m": t}


def summary(sk, before, after, plants: FootPlants, ends_before=None, ends_after=None) -> dict:
    """The ``report.json`` ``summary.feet`` record: skate before (``before``, the input) and
    after (``after``, the written motion) per plant and per clip.

    Clip figures (``skate_*_mps``: total path length over total duration; ``travel_*_m``:
    summed; ``worst_travel_after_m``) cover the held plants (pinned or restored); a
    left-alone stretch has its own record but is not a plant the cleanup held.
    ends_before, ends_after : (T, J, 3) [m] bone ends of ``before`` and ``after`` when the
        caller has them (``ik.continuity.bone_ends_m``; no FK here)
    """
    rb, ra = skate(sk, before, plants, ends_before), skate(sk, after, plants, ends_after)
    sb, tb, _ = _clip_figures(plants, rb, before.fps)
    sa, ta, worst = _clip_figures(plants, ra, after.fps)
    return {
        "ground_m": float(plants.ground_m),
        "points": list(plants.points),
        "skate_before_mps": sb,
        "skate_after_mps": sa,
        "travel_before_m": tb,
        "travel_after_m": ta,
        "worst_travel_after_m": worst,
        "plants": [{"name": p.name, "foot": p.foot, "point": p.point, "bone": p.bone,
                    "first": int(p.first), "last": int(p.last), "frames": int(p.frames),
                    "status": p.status, "reason": p.reason,
                    "travel_before_m": b["travel_m"], "travel_after_m": a["travel_m"],
                    "skate_before_mps": b["skate_mps"], "skate_after_mps": a["skate_mps"]}
                   for p, b, a in zip(plants.plants, rb, ra)],
    }


# ----------------------------------------------------------------------- never worse
def restore_weights(first: int, last: int, blend: int, T: int) -> np.ndarray:
    """(T,) weights of a restore: 1 on ``first..last``, smoothstep ramps of ``blend`` frames outside."""
    w = np.zeros(T)
    w[first:last + 1] = 1.0
    if blend:
        ramp = smoothstep_ramp(blend)
        lo = max(0, first - blend)
        w[lo:first] = ramp[blend - (first - lo):]
        hi = min(T, last + 1 + blend)
        w[last + 1:hi] = ramp[::-1][:hi - last - 1]
    return w


def keep_no_worse(sk, original, written, plants: FootPlants, blend_frames: int, snap=None,
                  ends_original=None, ends_written=None) -> tuple:
    """Restore every plant whose written skate exceeds the input's; returns (motion, plants).

    original : the solver's input; written : the checked motion about to be written
    A worse plant gets its foot's leg (the dofs of the chain ``start .. foot``) blended back
    to ``original``: fully on its frames, easing over ``blend_frames`` either side
    (:func:`restore_weights`), so no snap is introduced. A restore changes the other plants
    of that foot too, so the check repeats until no pinned plant is worse (each round
    restores at least one, so it ends). Left-alone stretches are not plants the cleanup
    holds and are not restored (their records still give before and after: holding the
    foot's other point can move them). ``snap`` (Motion -> Motion) is applied after every restore, so the
    comparison is on the values that are written (e.g. AMC-exact angles). Restored
    plants get status "restored" and a one-line reason; a plant the input already held
    still (travel <= STILL_TRAVEL_M) is restored as "kept" (nothing to review).
    ends_original, ends_written : (T, J, 3) [m] bone ends of ``original`` and ``written``
        when the caller has them (``ik.continuity.bone_ends_m``): only a restored motion
        gets an FK here
    """
    rows = list(plants.plants)
    if not rows:
        return written, plants
    before = skate(sk, original, plants, ends_original)
    T = original.n_frames
    current, ends = written, ends_written
    weight = {}
    while True:
        after = skate(sk, current, replace(plants, plants=tuple(rows)), ends)
        ends = None  # a restore below makes a new motion
        worse = [i for i, p in enumerate(rows)
                 if p.status == "pinned" and after[i]["travel_m"] > before[i]["travel_m"] + WORSE_TOLERANCE_M]
        if not worse:
            break
        for i in worse:
            p = rows[i]
            if before[i]["travel_m"] <= STILL_TRAVEL_M:
                rows[i] = replace(p, status="kept", reason=(
                    f"already still in the input (travel {before[i]['travel_m'] * 1000:.2g} mm; written "
                    f"{after[i]['travel_m'] * 1000:.2g} mm): kept as captured"))
            else:
                rows[i] = replace(p, status="restored", reason=(
                    f"written skate {after[i]['skate_mps']:.3g} m/s > input {before[i]['skate_mps']:.3g} m/s "
                    f"(travel {after[i]['travel_m']:.3g} m > {before[i]['travel_m']:.3g} m); restored to the input"))
            key = (p.foot, p.start)
            if key not in weight:
                weight[key] = np.zeros(T)
            # the restore's weights are 0 beyond its blends: raise only that window (O(K), not O(T))
            lo, hi = max(0, p.first - blend_frames), min(T, p.last + 1 + blend_frames)
            w = restore_weights(p.first - lo, p.last - lo, blend_frames, hi - lo)
            np.maximum(weight[key][lo:hi], w, out=weight[key][lo:hi])
        angles = np.array(written.angles)
        for (foot, start), w in weight.items():
            chain = sk.chain(start, foot)
            on = np.flatnonzero(w)
            for b in chain:
                angles[on, b] += w[on, None] * (original.angles[on, b] - angles[on, b])
                exact = w[on] == 1.0  # bit-exact input values where fully restored
                angles[on[exact], b] = original.angles[on[exact], b]
        current = written.with_changes(angles=angles)
        if snap is not None:
            current = snap(current)
    return current, replace(plants, plants=tuple(rows))


# ------------------------------------------------------------------ travel table
def foot_skate(sk, motion, plants: FootPlants) -> dict:
    """Horizontal travel [m] of each held plant's point over its frames first..last.

    returns : {"total_m", "max_m", "plants": [{"name", "first", "last", "travel_m"}]} over
        the plants that are not left alone, measured on ``motion``
    """
    rows = [(p, r) for p, r in zip(plants.plants, skate(sk, motion, plants)) if _held(p)]
    table = [{"name": p.name, "first": int(p.first), "last": int(p.last), "travel_m": r["travel_m"]} for p, r in rows]
    return {"total_m": float(sum(t["travel_m"] for t in table)),
            "max_m": max((t["travel_m"] for t in table), default=0.0), "plants": table}
