"""``retarget render``: previews for one clip, or re-rendered for a finished run's output."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Optional

import typer

from .common import EXIT_USAGE, check_out_folder, fail, friendly_errors


def parse_size(text: str) -> tuple[int, int]:
    """``640x480`` -> (640, 480); both 16..8192 px (the range ``[render] size`` has too)."""
    from ..render.files import MAX_SIZE_PX, MIN_SIZE_PX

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
            _render_clip(target, clip, out, every, wh, video, compare, fps, feet)


def _render_clip(asf: Path, amc: Path, out: Path, every, size, video, compare, fps, feet=False) -> None:
    """One clip's previews; every, size, video: None takes ``[render]``'s defaults."""
    from ..pipeline.rerender import clip_preview, preview_settings
    from ..render import render_preview

    every, size, video = preview_settings(every, size, video)

    clip = clip_preview(asf, amc, compare, fps, feet)
    if feet:
        typer.echo(f"{len(clip.plants)} foot plants found on {amc.name}")
    paths = render_preview(clip.skeleton, clip.motion, out, every=every, size=size, video=video, compare=clip.ghost,
                           feet=clip.plants)
    typer.echo(f"wrote {len(paths)} files to {out}")


def _render_run(out_dir: Path, every, size, video) -> None:
    """Re-render a finished run (``pipeline.rerender.rerender_run``), a line per clip."""
    from ..pipeline.rerender import rerender_run

    index = rerender_run(out_dir, every, size, video,
                         on_clip=lambda d, paths: typer.echo(f"{d.name}: wrote {len(paths)} preview files"))
    if index is not None:
        typer.echo(f"wrote {index}")
