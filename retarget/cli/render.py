"""``retarget render``: previews for one clip, or re-rendered for a finished run's output."""

from __future__ import annotations

import tomllib
from pathlib import Path
from typing import Annotated, Optional

import typer

from ..errors import ConfigError, ParseError
from .common import EXIT_FAILED, EXIT_USAGE, check_out_folder, fail, friendly_errors


def parse_size(text: str) -> tuple[int, int]:
    """``640x480`` -> (640, 480); both 16..8192 px (the range ``[render] size`` has too)."""
    from ..render.preview import MAX_SIZE_PX, MIN_SIZE_PX  # here: the command line starts without the renderer

    parts = text.lower().replace("×", "x").split("x")
    try:
        w, h = (int(p) for p in parts)
    except ValueError:
        fail(f"--size: expected WIDTHxHEIGHT in pixels (e.g. 640x480), got {text!r}", EXIT_USAGE)
    if not (MIN_SIZE_PX <= w <= MAX_SIZE_PX and MIN_SIZE_PX <= h <= MAX_SIZE_PX):
        fail(f"--size: width and height must be {MIN_SIZE_PX}..{MAX_SIZE_PX} pixels, got {text!r}", EXIT_USAGE)
    return w, h


def render(
    target: Annotated[Path, typer.Argument(help="ASF skeleton (then CLIP is needed), or a finished run's output folder")],
    clip: Annotated[Optional[Path], typer.Argument(help="AMC clip to preview (with a skeleton)")] = None,
    out: Annotated[Optional[Path], typer.Option("-o", "--out", help="folder for the clip's preview files")] = None,
    every: Annotated[Optional[int], typer.Option(help="draw every Nth frame (default 10, or the run's render.every)")] = None,
    size: Annotated[Optional[str], typer.Option(help="WIDTHxHEIGHT pixels (default 640x480, or the run's render.size)")] = None,
    video: Annotated[Optional[bool], typer.Option("--video/--no-video", help="also write preview.mp4 (default on, or the run's render.video)")] = None,
    compare: Annotated[Optional[Path], typer.Option(help="solved AMC to draw in blue, with CLIP over it as a thin dark ghost")] = None,
    feet: Annotated[bool, typer.Option("--feet/--no-feet", help="mark the foot plants found on CLIP ([feet] defaults: CMU bone names): footprints, pins, the clip's foot trails, a zoomed foot inset")] = False,
    fps: Annotated[float, typer.Option(help="frame rate of the clip (not stored in AMC)")] = 120.0,
    backend: Annotated[Optional[str], typer.Option(help="GL backend: egl or osmesa (default: $PYOPENGL_PLATFORM, else egl)")] = None,
) -> None:
    """Offscreen previews: frame_NNNNN.png every Nth frame, preview.mp4, contact_sheet.png.

    retarget render SKELETON.asf CLIP.amc -o DIR (or CLIP.bvh -o DIR): previews of one clip in DIR.
    retarget render OUT_DIR: re-render OUT/<clip>/preview for every clip of a finished
    run (skeleton from report.json "skeleton", else pipeline.toml input.skeleton), then rebuild
    OUT/index.html.
    """
    if every is not None and every < 1:
        fail(f"--every: must be >= 1, got {every}", EXIT_USAGE)
    wh = parse_size(size) if size is not None else None
    with friendly_errors():
        from ..render import configure_backend

        # The program picks the GL backend before anything imports pyrender.
        configure_backend(backend)
        if target.is_dir():
            if clip is not None or compare is not None or out is not None or feet:
                fail("a run folder takes no CLIP, --compare, --feet or --out (previews go to OUT/<clip>/preview; "
                     "its [feet] marks the plants)", EXIT_USAGE)
            _render_run(target, every, wh, video)
        else:
            if clip is None and target.suffix.lower() == ".bvh":
                clip = target  # a BVH clip is its own skeleton
            if clip is None:
                fail(f"{target}: not a folder; give SKELETON.asf CLIP.amc -o DIR, CLIP.bvh -o DIR, or a run's output "
                     "folder", EXIT_USAGE)
            if out is None:
                fail("--out/-o: needed for a single clip (the folder for its previews)", EXIT_USAGE)
            check_out_folder(out, "--out/-o")
            _render_clip(target, clip, out, every or 10, wh or (640, 480), True if video is None else video, compare,
                         fps, feet)


def _render_clip(asf: Path, amc: Path, out: Path, every, size, video, compare, fps, feet=False) -> None:
    from ..clips import read_clip
    from ..render import render_preview

    sk, motion = read_clip(amc, asf, fps=fps)
    clip = motion
    other = None
    if compare is not None:
        motion, other = _read_motion(compare, sk, fps), motion
        if motion.n_frames != other.n_frames:
            raise ParseError(compare, None, f"has {motion.n_frames} frames but {amc.name} has {other.n_frames}")
    plants = ()
    if feet:
        from ..feet import FeetConfig, detect

        plants = detect(sk, clip, FeetConfig.from_table({"enabled": True})).pins
        typer.echo(f"{len(plants)} foot plants found on {amc.name}")
    paths = render_preview(sk, motion, out, every=every, size=size, video=video, compare=other, feet=plants)
    typer.echo(f"wrote {len(paths)} files to {out}")


def _read_motion(path: Path, sk, fps: float, bvh_metres_per_unit=None):
    """A clip's motion for skeleton ``sk`` (a .bvh brings its own skeleton: it must match)."""
    from ..clips import read_clip

    other, motion = read_clip(path, sk, fps=fps, bvh_metres_per_unit=bvh_metres_per_unit)
    if other.names != sk.names:
        raise ParseError(path, None, f"its skeleton has other bones than the clip's ({other.n_bones} vs {sk.n_bones})")
    return motion


def _motion_file(d: Path):
    """OUT/<clip>/<clip>.bvh or .amc, whichever the run wrote (None: neither)."""
    for suffix in (".bvh", ".amc"):
        if (d / f"{d.name}{suffix}").is_file():
            return d / f"{d.name}{suffix}"
    return None


def _run_clip_dirs(out_dir: Path) -> list[Path]:
    """Clip folders of a run: OUT/<clip>/ holding <clip>.amc (or .bvh), report.json and pipeline.toml."""
    return sorted(d for d in out_dir.iterdir() if d.is_dir() and _motion_file(d) is not None
                  and (d / "report.json").is_file() and (d / "pipeline.toml").is_file())


def _resolve(base: Path, value) -> Path:
    p = Path(value)
    return p if p.is_absolute() else base / p


def clip_sources(clip_dir: Path) -> dict:
    """What a finished clip was made from: skeleton, input clip, fps, tables, statuses.

    The skeleton is report.json ``"skeleton"``, else pipeline.toml ``[input]
    skeleton_resolved``, else ``[input] skeleton``; relative paths are relative to the
    clip folder. Raises ConfigError naming the file when none is there.
    """
    from ..report_html import read_json

    report_path, toml_path = clip_dir / "report.json", clip_dir / "pipeline.toml"
    report = read_json(report_path)
    try:
        config = tomllib.loads(toml_path.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as e:
        raise ParseError(toml_path, None, f"invalid TOML: {e}") from None
    inp = config.get("input", {}) if isinstance(config.get("input"), dict) else {}
    skeleton = report.get("skeleton") if isinstance(report, dict) else None
    skeleton = skeleton or inp.get("skeleton_resolved") or inp.get("skeleton")
    if not isinstance(skeleton, str):
        raise ConfigError("skeleton", 'no skeleton path: expected report.json "skeleton" or pipeline.toml '
                          "[input] skeleton_resolved / skeleton", path=report_path)
    clips = inp.get("clips")
    source = _resolve(clip_dir, clips) if isinstance(clips, str) and clips.lower().endswith((".amc", ".bvh")) else None
    frames = report.get("frames") if isinstance(report.get("frames"), list) else []
    return {
        "skeleton": _resolve(clip_dir, skeleton),
        "input": source if source is not None and source.is_file() and "retarget" not in config else None,
        "fps": float(report.get("fps") or inp.get("fps") or 120.0),
        "status": [f.get("status", "free") if isinstance(f, dict) else "free" for f in frames],
        "config": config,
    }


def _render_run(out_dir: Path, every, size, video) -> None:
    import numpy as np

    from ..bvh import is_bvh
    from ..clips import read_skeleton_file
    from ..render import render_preview

    dirs = _run_clip_dirs(out_dir)
    if not dirs:
        fail(f"{out_dir}: no clip folders (OUT/<clip>/ with <clip>.amc, report.json and pipeline.toml)", EXIT_FAILED)
    for d in dirs:
        src = clip_sources(d)
        cfg = src["config"]
        table = cfg.get("render", {}) if isinstance(cfg.get("render"), dict) else {}
        inp = cfg.get("input", {}) if isinstance(cfg.get("input"), dict) else {}
        bvh_mpu = inp.get("bvh_metres_per_unit")
        # the [input] unit overrides apply to the clips' own skeletons, [retarget] metres_per_unit to its target
        own = "retarget" not in cfg
        target_mpu = cfg["retarget"].get("metres_per_unit") if isinstance(cfg.get("retarget"), dict) else None
        sk = read_skeleton_file(src["skeleton"], target_mpu if not own else bvh_mpu if is_bvh(src["skeleton"])
                                else inp.get("metres_per_unit"))
        motion = _read_motion(_motion_file(d), sk, src["fps"], bvh_mpu)
        original = _read_motion(src["input"], sk, src["fps"], bvh_mpu) if src["input"] is not None else None
        if original is not None and original.n_frames != motion.n_frames:
            original = None
        status = src["status"] if len(src["status"]) == motion.n_frames else None
        obstacles, contacts, feet = _decorations(cfg, d, sk, original if original is not None else motion)
        paths = render_preview(
            sk, motion, d / "preview", every=every or int(table.get("every", 10)),
            size=size or tuple(table.get("size", (640, 480))),
            video=bool(table.get("video", True)) if video is None else video,
            obstacles=obstacles, contacts=contacts, feet=feet,
            status=None if status is None else np.array(status), compare=original,
        )
        typer.echo(f"{d.name}: wrote {len(paths)} preview files")
    if (out_dir / "summary.json").is_file():
        from ..report_html import write_index

        typer.echo(f"wrote {write_index(out_dir)}")


def _decorations(cfg: dict, clip_dir: Path, sk, motion):
    """Obstacles, contact targets and foot plants from a resolved pipeline.toml (paths relative to it)."""
    obstacles, contacts, feet = [], [], []
    if cfg.get("obstacles"):
        from ..obstacles import obstacles_from_config

        obstacles = obstacles_from_config(cfg["obstacles"], clip_dir, clip=clip_dir.name)
    if cfg.get("contacts"):
        from ..contacts import contacts_from_config

        contacts = contacts_from_config(cfg["contacts"], sk, motion, clip_dir, clip=clip_dir.name)
    table = cfg.get("feet")
    if isinstance(table, dict) and table.get("enabled"):
        from ..feet import FeetConfig, detect

        feet = list(detect(sk, motion, FeetConfig.from_table(table)).pins)  # the plants, not the floor contacts
    return obstacles, contacts, feet
