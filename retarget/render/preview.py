"""``render_preview``: a clip's frames, video and contact sheet in one call."""

from __future__ import annotations

import contextlib

import re
from pathlib import Path
from typing import Sequence

import numpy as np

from ..skeleton import Motion, Skeleton
from . import output
from .scene import PreviewScene, status_array

FRAME_NAME = "frame_{:05d}.png"
VIDEO_NAME = "preview.mp4"
SHEET_NAME = "contact_sheet.png"
_FRAME_RE = re.compile(r"^frame_\d{5,}\.png$")


def preview_frames(n_frames: int, every: int) -> np.ndarray:
    """0-based indices of the frames a preview draws: 0, every, 2*every, ..."""
    if isinstance(every, bool) or not isinstance(every, (int, np.integer)) or every < 1:
        raise ValueError(f"every: must be an integer >= 1, got {every!r}")
    return np.arange(0, n_frames, int(every))


def sheet_picks(n: int, limit: int) -> np.ndarray:
    """Positions (into the drawn frames) shown on the contact sheet: all, or ``limit`` evenly spread."""
    if n <= limit:
        return np.arange(n)
    return np.unique(np.round(np.linspace(0, n - 1, limit)).astype(int))


def render_preview(sk: Skeleton, motion: Motion, out_dir: Path, *, every: int = 10, size=(640, 480),
                   video: bool = True, obstacles=(), contacts: Sequence = (), status=None,
                   feet: Sequence = (), compare: Motion | None = None, epsilon: float = 0.001,
                   sheet_frames: int = 20, sheet_width: int = 200) -> list[Path]:
    """Draw every ``every``-th frame of a motion and write the preview files.

    out_dir : folder for ``frame_NNNNN.png`` (NNNNN = 0-based frame index), ``preview.mp4``
        (the same frames at ``motion.fps / every`` frames/s, i.e. real time) and
        ``contact_sheet.png`` (up to ``sheet_frames`` thumbnails ``sheet_width`` px wide).
        Frame PNGs and a video left there by an earlier render are removed, so the folder
        always holds one consistent preview.
    size : (width, height) [px]
    obstacles : objects with ``to_trimesh()`` [m]; contacts, feet : ContactTargets-like
        (``effector``, ``frames``, ``target`` [m], optional ``weight``)
    status : None, (T,) per-frame "ok" | "rolled_back" | "free", or a record with
        ``.status`` (retarget.stability.Checked); rolled-back frames get red bones, a red
        border and the word in their label
    compare : a second motion on the same skeleton drawn in orange (``motion`` is blue)
    epsilon : [m] a contact target is drawn green when its effector is this close
    Returns the paths written: the frames in order, then the video (if any), then the sheet.
    """
    width, height = (int(v) for v in size)
    frames = preview_frames(motion.n_frames, every)
    status = status_array(status, motion.n_frames)
    rolled = status == "rolled_back"
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    scene = PreviewScene(sk, motion, size=(width, height), obstacles=obstacles, contacts=contacts,
                         feet=feet, compare=compare, epsilon=epsilon)
    picks = set(sheet_picks(len(frames), sheet_frames).tolist())
    written, thumbs = [], []
    fps = max(1.0, motion.fps / int(every))
    video_path = out_dir / VIDEO_NAME
    # Leaving the writer's block with an exception removes the partial video.
    with output.VideoWriter(video_path, fps) if video else contextlib.nullcontext() as writer:
        for k, t in enumerate(frames):
            image = scene.draw(int(t), bool(rolled[t]))
            output.mark_frame(image, int(t), str(status[t]), bool(rolled[t]))
            written.append(output.write_png(out_dir / FRAME_NAME.format(int(t)), image))
            if writer is not None:
                writer.append(image)
            if k in picks:
                thumbs.append(output.thumbnail(image, min(sheet_width, width)))
    if video:
        written.append(video_path)
    else:
        video_path.unlink(missing_ok=True)
    keep = {p.name for p in written}
    for stale in out_dir.iterdir():
        if _FRAME_RE.match(stale.name) and stale.name not in keep:
            stale.unlink()
    written.append(output.write_png(out_dir / SHEET_NAME, output.contact_sheet(thumbs)))
    return written
