"""Re-rendering a finished run: new previews for every clip of ``OUT``, then its index page.

``retarget render OUT`` is :func:`rerender_run` (and ``retarget render SKELETON CLIP``
reads its clip with :func:`clip_preview`). Each clip folder ``OUT/<clip>/`` that
holds the written motion (``<clip>.amc`` or ``.bvh``), ``report.json`` and
``pipeline.toml`` is drawn again from those files alone: the skeleton the clip was
solved on, the input clip as the ghost (when it is a file of the same length and the
clip was not retargeted), the frames' statuses from the report, and the obstacles,
contact targets and foot plants rebuilt from the resolved ``pipeline.toml`` (its paths
are relative to the clip folder). The previews replace ``OUT/<clip>/preview``; a later
``retarget run --resume`` therefore redoes those clips.

The GL backend must be chosen before this draws anything (``render.configure_backend``).
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

from ..errors import ConfigError, ParseError, RetargetError
from ..settings import resolve_path
from .config import RenderConfig


def preview_settings(every: int | None, size: tuple | None, video: bool | None, table: dict | None = None) -> tuple:
    """(every, size, video) of a preview: those given, else a run's ``[render]`` ``table``'s,
    else ``[render]``'s own defaults (:class:`~retarget.pipeline.config.RenderConfig`)."""
    table, default = table or {}, RenderConfig()
    return (every or int(table.get("every", default.every)), size or tuple(table.get("size", default.size)),
            bool(table.get("video", default.video)) if video is None else video)


class NoClipFolders(RetargetError):
    """A folder holds no clip folder of a finished run (``out``: the folder)."""

    def __init__(self, out):
        self.out = str(out)
        super().__init__(f"{out}: no clip folders (OUT/<clip>/ with <clip>.amc, report.json and pipeline.toml)")


@dataclass(frozen=True)
class ClipSources:
    """What a finished clip was made from, read back from its folder.

    skeleton : the skeleton it was solved on [path]; input : the input clip [path]
        (None: not a file, or the clip was retargeted onto another skeleton)
    fps : [frames/s]; status : the frames' statuses in report.json ("ok" |
        "rolled_back" | "free"), one per frame; config : the resolved pipeline.toml
    """

    skeleton: Path
    input: Path | None
    fps: float
    status: tuple
    config: dict


def motion_file(clip_dir: Path) -> Path | None:
    """``OUT/<clip>/<clip>.bvh`` or ``.amc``, whichever the run wrote (None: neither)."""
    for suffix in (".bvh", ".amc"):
        if (clip_dir / f"{clip_dir.name}{suffix}").is_file():
            return clip_dir / f"{clip_dir.name}{suffix}"
    return None


def clip_dirs(out_dir: Path) -> list[Path]:
    """Clip folders of a run, in name order: OUT/<clip>/ holding <clip>.amc (or .bvh),
    report.json and pipeline.toml."""
    return sorted(d for d in Path(out_dir).iterdir() if d.is_dir() and motion_file(d) is not None
                  and (d / "report.json").is_file() and (d / "pipeline.toml").is_file())


def read_motion(path: Path, sk, fps: float, bvh_metres_per_unit=None):
    """A clip's motion for skeleton ``sk`` (a .bvh brings its own skeleton: it must have
    ``sk``'s bones); ParseError naming the file otherwise."""
    from ..clips import read_clip

    other, motion = read_clip(path, sk, fps=fps, bvh_metres_per_unit=bvh_metres_per_unit)
    if other.names != sk.names:
        raise ParseError(path, None, f"its skeleton has other bones than the clip's ({other.n_bones} vs {sk.n_bones})")
    return motion


@dataclass(frozen=True, eq=False)
class ClipPreview:
    """What ``retarget render SKELETON CLIP`` draws: the clip on its skeleton, or with
    ``compare`` the solved motion over the clip as the ghost, and the foot plants found
    on the clip (pins; empty unless asked for)."""

    skeleton: object
    motion: object
    ghost: object | None
    plants: tuple


def clip_preview(skeleton: Path, clip: Path, compare: Path | None = None, fps: float = 120.0,
                 feet: bool = False) -> ClipPreview:
    """Read a clip (``clip`` .amc on ``skeleton`` .asf, or a .bvh) for its previews.

    compare : a solved motion of the same clip (same bones and frame count, else a
        ParseError naming it): drawn in the clip's place, the clip becoming the ghost
    fps : [frames/s] of an AMC clip; feet : find the foot plants on the clip with the
        ``[feet]`` defaults (CMU bone names)
    """
    from ..clips import read_clip

    sk, motion = read_clip(clip, skeleton, fps=fps)
    source, ghost = motion, None
    if compare is not None:
        motion, ghost = read_motion(compare, sk, fps), motion
        if motion.n_frames != ghost.n_frames:
            raise ParseError(compare, None, f"has {motion.n_frames} frames but {Path(clip).name} has {ghost.n_frames}")
    plants = ()
    if feet:
        from ..feet import FeetConfig, detect

        plants = tuple(detect(sk, source, FeetConfig.from_table({"enabled": True})).pins)
    return ClipPreview(sk, motion, ghost, plants)


def _table(config: dict, name: str) -> dict:
    """A table of the resolved pipeline.toml ({} when it is missing or not a table)."""
    t = config.get(name)
    return t if isinstance(t, dict) else {}


def clip_sources(clip_dir: Path) -> ClipSources:
    """What a finished clip was made from: skeleton, input clip, fps, statuses, configuration.

    The skeleton is report.json ``"skeleton"``, else pipeline.toml ``[input] skeleton``;
    relative paths are relative to the clip folder. Raises ConfigError naming the file
    when neither is there.
    """
    from ..report_html import read_json

    report_path, toml_path = clip_dir / "report.json", clip_dir / "pipeline.toml"
    report = read_json(report_path)
    try:
        config = tomllib.loads(toml_path.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as e:
        raise ParseError(toml_path, None, f"invalid TOML: {e}") from None
    inp = _table(config, "input")
    skeleton = report.get("skeleton") if isinstance(report, dict) else None
    skeleton = skeleton or inp.get("skeleton")
    if not isinstance(skeleton, str):
        raise ConfigError("skeleton", 'no skeleton path: expected report.json "skeleton" or pipeline.toml '
                          "[input] skeleton", path=report_path)
    clips = inp.get("clips")
    source = resolve_path(clip_dir, clips) if isinstance(clips, str) and clips.lower().endswith((".amc", ".bvh")) else None
    frames = report.get("frames") if isinstance(report.get("frames"), list) else []
    return ClipSources(
        skeleton=resolve_path(clip_dir, skeleton),
        input=source if source is not None and source.is_file() and "retarget" not in config else None,
        fps=float(report.get("fps") or inp.get("fps") or 120.0),
        status=tuple(f.get("status", "free") if isinstance(f, dict) else "free" for f in frames),
        config=config,
    )


def decorations(config: dict, clip_dir: Path, sk, motion) -> tuple[list, list, list]:
    """(obstacles, contact targets, foot plants) of a clip from its resolved pipeline.toml
    ``config`` (paths relative to ``clip_dir``), on skeleton ``sk`` and the clip's ``motion``
    (the input where there is one: the plants are found, and pins placed, on it)."""
    obstacles, contacts, feet = [], [], []
    if config.get("obstacles"):
        from ..obstacles import obstacles_from_config

        obstacles = obstacles_from_config(config["obstacles"], clip_dir, clip=clip_dir.name)
    if config.get("contacts"):
        from ..contacts import contacts_from_config

        contacts = contacts_from_config(config["contacts"], sk, motion, clip_dir, clip=clip_dir.name)
    table = config.get("feet")
    if isinstance(table, dict) and table.get("enabled"):
        from ..feet import FeetConfig, detect

        feet = list(detect(sk, motion, FeetConfig.from_table(table)).pins)  # the plants, not the floor contacts
    return obstacles, contacts, feet


def rerender_clip(clip_dir: Path, every: int | None = None, size: tuple | None = None,
                  video: bool | None = None) -> list[Path]:
    """Draw a finished clip's previews again into ``clip_dir/preview``; returns the files.

    every, size (width, height) [px], video : None keeps the run's ``[render]`` settings
    (else every 10th frame, 640 x 480, with an mp4)
    """
    import numpy as np

    from ..bvh import is_bvh
    from ..clips import read_skeleton_file
    from ..render import render_preview

    clip_dir = Path(clip_dir)
    src = clip_sources(clip_dir)
    cfg = src.config
    table, inp = _table(cfg, "render"), _table(cfg, "input")
    bvh_mpu = inp.get("bvh_metres_per_unit")
    # the [input] unit overrides apply to the clips' own skeletons, [retarget] metres_per_unit to its target
    own = "retarget" not in cfg
    target_mpu = cfg["retarget"].get("metres_per_unit") if isinstance(cfg.get("retarget"), dict) else None
    sk = read_skeleton_file(src.skeleton, target_mpu if not own else bvh_mpu if is_bvh(src.skeleton)
                            else inp.get("metres_per_unit"))
    motion = read_motion(motion_file(clip_dir), sk, src.fps, bvh_mpu)
    original = read_motion(src.input, sk, src.fps, bvh_mpu) if src.input is not None else None
    if original is not None and original.n_frames != motion.n_frames:
        original = None
    status = src.status if len(src.status) == motion.n_frames else None
    obstacles, contacts, feet = decorations(cfg, clip_dir, sk, original if original is not None else motion)
    every, size, video = preview_settings(every, size, video, table)
    paths = render_preview(
        sk, motion, clip_dir / "preview", every=every, size=size, video=video,
        obstacles=obstacles, contacts=contacts, feet=feet,
        status=None if status is None else np.array(status), compare=original,
    )
    return [Path(p) for p in paths]


def rerender_run(out_dir: Path, every: int | None = None, size: tuple | None = None, video: bool | None = None,
                 on_clip: Callable[[Path, list], object] | None = None) -> Path | None:
    """Re-render every clip of the finished run in ``out_dir`` (:func:`rerender_clip`, in
    name order; ``on_clip(clip_dir, files)`` after each), then rebuild its index page.

    Returns the index page's path (None: no ``summary.json`` there, so no page). Raises
    :class:`NoClipFolders` when ``out_dir`` holds no clip folder of a run.
    """
    out_dir = Path(out_dir)
    dirs = clip_dirs(out_dir)
    if not dirs:
        raise NoClipFolders(out_dir)
    for d in dirs:
        paths = rerender_clip(d, every, size, video)
        if on_clip is not None:
            on_clip(d, paths)
    if not (out_dir / "summary.json").is_file():
        return None
    from ..report_html import write_index

    return write_index(out_dir)
