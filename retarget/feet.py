"""Foot-plant detection and pinning (foot-skate cleanup), and the skate metric.

A foot is *planted* on a frame when its effector (the END of ``ltoes``/``rtoes`` by
default) is within ``height_m`` of the ground and moves horizontally slower than
``speed_mps``. Runs of planted frames separated by at most ``gap_frames`` are merged;
runs shorter than ``min_frames`` are dropped. Each plant becomes one ContactTargets
named ``foot:<bone>#<n>`` (n counts a foot's plants from 0) that pins the effector at
one position: the median of its horizontal position over the plant, at the median
height clamped to be no lower than the ground (``pin = "first"`` uses the first
planted frame instead of the median). The pin eases in over ``blend_frames`` before
the plant and out after it (smoothstep weights, as for ``[[contacts]]``), shortened
so that two plants of one foot never overlap.

The ground height is ``ground_m`` when given, else the ``ground_percentile``-th
percentile (default 5) of all configured feet's effector heights over the clip.
Heights are along ``up_axis`` (Y for CMU); "horizontal" is the other two axes.
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np

from .contacts import smoothstep_ramp
from .errors import ConfigError, SkeletonError, choices_text
from .ik import ContactTargets

UP_AXES = ("x", "y", "z")
PIN_MODES = ("median", "first")


def _bad(key, msg, value=None, choices=None):
    return ConfigError(f"feet.{key}", msg, value=value, choices=choices)


@dataclass(frozen=True)
class FeetConfig:
    """The ``[feet]`` table: automatic foot-plant detection and pinning.

    enabled : detect and pin plants (default off)
    feet : effector bones, one per foot; the END of each is pinned
    start : chain start bone per foot (same length as ``feet``)
    height_m : [m] a planted effector is at most this far above the ground
    speed_mps : [m/s] and moves horizontally slower than this
    min_frames : shortest plant kept [frames]
    gap_frames : planted runs separated by at most this many frames are merged
    blend_frames : ease-in/out length around each plant [frames] (0 = hard switch)
    ground_m : [m] ground height along ``up_axis``; None = estimate from the clip
    ground_percentile : percentile of foot heights taken as the ground when estimating
    up_axis : "x" | "y" | "z", the world's up axis (CMU: "y")
    pin : "median" | "first", where on the plant the foot is pinned
    """

    enabled: bool = False
    feet: tuple = ("ltoes", "rtoes")
    start: tuple = ("lfemur", "rfemur")
    height_m: float = 0.05
    speed_mps: float = 0.30
    min_frames: int = 10
    gap_frames: int = 3
    blend_frames: int = 5
    ground_m: float | None = None
    ground_percentile: float = 5.0
    up_axis: str = "y"
    pin: str = "median"

    def __post_init__(self):
        if not isinstance(self.enabled, bool):
            raise _bad("enabled", f"must be true or false, got {self.enabled!r}", self.enabled)
        for key in ("feet", "start"):
            v = getattr(self, key)
            if isinstance(v, str) or not isinstance(v, (list, tuple)) or not v or \
                    not all(isinstance(b, str) and b for b in v):
                raise _bad(key, f"must be a list of bone names, got {v!r}", v)
            object.__setattr__(self, key, tuple(v))
        if len(self.start) != len(self.feet):
            raise _bad("start", f"needs one start per foot ({len(self.feet)}: {', '.join(self.feet)}), "
                       f"got {len(self.start)}", self.start)
        for key in ("height_m", "speed_mps"):
            self._number(key, positive=True)
        for key in ("min_frames", "gap_frames", "blend_frames"):
            v = getattr(self, key)
            if isinstance(v, bool) or not isinstance(v, int) or v < (1 if key == "min_frames" else 0):
                low = 1 if key == "min_frames" else 0
                raise _bad(key, f"must be a whole number >= {low}, got {v!r}", v)
        if self.ground_m is not None:
            self._number("ground_m")
        self._number("ground_percentile")
        if not 0 <= self.ground_percentile <= 100:
            raise _bad("ground_percentile", f"must be in [0, 100], got {self.ground_percentile!r}",
                       self.ground_percentile)
        if self.up_axis not in UP_AXES:
            raise _bad("up_axis", f"unknown value {self.up_axis!r}; choices: {', '.join(UP_AXES)}",
                       self.up_axis, UP_AXES)
        if self.pin not in PIN_MODES:
            raise _bad("pin", f"unknown value {self.pin!r}; choices: {', '.join(PIN_MODES)}", self.pin, PIN_MODES)

    def _number(self, key, positive=False):
        v = getattr(self, key)
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not np.isfinite(v):
            raise _bad(key, f"must be a finite number, got {v!r}", v)
        if positive and v <= 0:
            raise _bad(key, f"must be > 0, got {v!r}", v)
        object.__setattr__(self, key, float(v))

    @classmethod
    def from_table(cls, table: dict | None) -> "FeetConfig":
        """The ``[feet]`` TOML table -> FeetConfig; unknown keys list the valid ones."""
        if table is None:
            return cls()
        if not isinstance(table, dict):
            raise ConfigError("feet", f"must be a table, got {table!r}", value=table)
        valid = tuple(f.name for f in fields(cls))
        for k in table:
            if k not in valid:
                raise _bad(k, f"unknown key {k!r}; valid keys: {', '.join(valid)}", k, valid)
        return cls(**table)

    def check_skeleton(self, sk) -> None:
        """Feet bones exist and each start is an ancestor of its foot (ConfigError otherwise)."""
        for foot, start in zip(self.feet, self.start):
            if foot not in sk.names:
                raise _bad("feet", f"unknown bone {foot!r}; bones: {choices_text(sk.names)}", foot, sk.names)
            try:
                sk.chain(start, foot)
            except SkeletonError as err:
                valid = [sk.names[j] for j in sk.ancestors(sk.bone(foot))]
                raise _bad("start", f"{start!r} is not a valid start for {foot!r}; valid starts: "
                           f"{', '.join(valid)}", start, valid) from err

    @property
    def up(self) -> int:
        return UP_AXES.index(self.up_axis)


def _effector_paths(sk, motion, bones) -> np.ndarray:
    """(T, F, 3) [m] world END positions of ``bones``."""
    from .kinematics import motion_fk

    pose = motion_fk(sk, motion)
    return pose.end[:, [sk.bone(b) for b in bones]] * sk.metres_per_unit


def _runs(mask: np.ndarray):
    """(first, last) inclusive index pairs of the True runs of a (T,) bool array."""
    m = np.concatenate([[False], mask, [False]]).astype(np.int8)
    d = np.diff(m)
    return np.flatnonzero(d == 1), np.flatnonzero(d == -1) - 1


def detect_plants(sk, motion, config: FeetConfig):
    """Planted runs per foot: list (per foot) of (first, last) inclusive frame pairs, and the ground [m]."""
    config.check_skeleton(sk)
    P = _effector_paths(sk, motion, config.feet)  # (T, F, 3)
    up = config.up
    horiz = [a for a in range(3) if a != up]
    height = P[..., up]
    ground = config.ground_m if config.ground_m is not None else float(np.percentile(height, config.ground_percentile))
    T = motion.n_frames
    if T >= 2:
        speed = np.linalg.norm(np.gradient(P[..., horiz], axis=0), axis=-1) * motion.fps  # (T, F) [m/s]
    else:
        speed = np.zeros((T, len(config.feet)))
    planted = (height - ground <= config.height_m) & (speed < config.speed_mps)
    out = []
    for f in range(len(config.feet)):
        first, last = _runs(planted[:, f])
        if len(first) > 1:  # merge runs separated by short gaps
            keep = (first[1:] - last[:-1] - 1) > config.gap_frames
            first = first[np.concatenate([[True], keep])]
            last = last[np.concatenate([keep, [True]])]
        long = last - first + 1 >= config.min_frames
        out.append(list(zip(first[long].tolist(), last[long].tolist())))
    return out, ground, P


def foot_contacts(sk, motion, config: FeetConfig) -> list[ContactTargets]:
    """Detected plants as pinned ContactTargets with blend weights (empty when disabled)."""
    return plant_contacts(sk, motion, config)[0]


def plant_contacts(sk, motion, config: FeetConfig) -> tuple[list[ContactTargets], float]:
    """:func:`foot_contacts` and the ground height [m] they were detected against."""
    if not config.enabled:
        return [], 0.0
    plants, ground, P = detect_plants(sk, motion, config)
    T = motion.n_frames
    up = config.up
    B = config.blend_frames
    out = []
    for f, runs in enumerate(plants):
        for n, (a, b) in enumerate(runs):
            seg = P[a:b + 1, f]
            pos = np.median(seg, axis=0) if config.pin == "median" else seg[0].copy()
            pos[up] = max(pos[up], ground)
            prev_end = runs[n - 1][1] if n else -1 - 2 * B
            next_start = runs[n + 1][0] if n + 1 < len(runs) else T + 2 * B
            gap_before, gap_after = a - prev_end - 1, next_start - b - 1
            before = min(B, gap_before - gap_before // 2, a)
            after = min(B, gap_after // 2, T - 1 - b)
            frames = np.arange(a - before, b + after + 1)
            w = np.ones(len(frames))
            if B:
                w[:before] = smoothstep_ramp(B)[B - before:]
                w[len(w) - after:] = smoothstep_ramp(B)[::-1][:after]
            name = f"foot:{config.feet[f]}#{n}"
            out.append(ContactTargets(config.feet[f], config.start[f], frames,
                                      np.broadcast_to(pos, (len(frames), 3)).copy(),
                                      None if B == 0 else w, name))
    return out, ground


def foot_skate(sk, motion, plants, up_axis: str = "y") -> dict:
    """Horizontal travel [m] of each planted effector over its plant (weight-1 frames).

    plants : ContactTargets (e.g. from :func:`foot_contacts`); measured on ``motion``
    returns : {"total_m", "max_m", "plants": [{"name", "first", "last", "travel_m"}]}
        travel is the summed horizontal step length between consecutive planted frames
    """
    up = UP_AXES.index(up_axis)
    horiz = [a for a in range(3) if a != up]
    rows = []
    bones = sorted({p.effector for p in plants})
    P = _effector_paths(sk, motion, bones) if bones else None
    for p in plants:
        core = p.frames[p.weights() >= 1.0 - 1e-12]
        travel = 0.0
        if len(core) >= 2:
            xy = P[core, bones.index(p.effector)][:, horiz]
            step = np.linalg.norm(np.diff(xy, axis=0), axis=1)
            travel = float(step[np.diff(core) == 1].sum())
        rows.append({"name": p.label, "first": int(core[0]) if len(core) else -1,
                     "last": int(core[-1]) if len(core) else -1, "travel_m": travel})
    total = float(sum(r["travel_m"] for r in rows))
    return {"total_m": total, "max_m": max((r["travel_m"] for r in rows), default=0.0), "plants": rows}
