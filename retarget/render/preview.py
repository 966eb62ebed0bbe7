"""``render_preview``: a clip's frames, video and contact sheet in one call."""

from __future__ import annotations

import contextlib

from pathlib import Path
from typing import Sequence

import numpy as np

from ..errors import ConfigError
from ..skeleton import Motion, Skeleton
from . import output
from .files import FRAME_NAME, FRAME_RE, MAX_SIZE_PX, MIN_SIZE_PX, SHEET_NAME, VIDEO_NAME
from .scene import PreviewScene, status_array


def preview_frames(n_frames: int, every: int) -> np.ndarray:
    """0-based indices of the frames a preview draws: 0, every, 2*every, ..."""
    if isinstance(every, bool) or not isinstance(every, (int, np.integer)) or every < 1:
        raise ValueError(f"every: must be an integer >= 1, got {every!r}")
    return np.arange(0, n_frames, int(every))


def sheet_picks(n: int, limit: int) -> np.ndarray:
    """Positions (into the drawn frames) shown on the contact sheet: all of them, or
    every k-th (k = ceil(n / limit)) so that at most ``limit`` show and the caption can
    say which."""
    if limit < 1:
        raise ValueError(f"sheet_frames: must be >= 1, got {limit!r}")
    return np.arange(0, n, max(1, -(-n // limit)))


def ordinal(n: int) -> str:
    """1 -> "1st", 2 -> "2nd", 11 -> "11th", 23 -> "23rd"."""
    n = int(n)
    suffix = "th" if 10 <= n % 100 <= 20 else {1: "st", 2: "nd", 3: "rd"}.get(n % 10, "th")
    return f"{n}{suffix}"


def sheet_caption(frames, picks, n_frames: int, every: int) -> str:
    """The contact sheet's caption: which of the rendered frames it shows.

    frames : (N,) the frame indices drawn; picks : (M,) positions into ``frames`` shown,
        evenly spaced (:func:`sheet_picks`)
    """
    frames, picks = np.asarray(frames), np.asarray(picks)
    n = len(frames)
    drawn = f"{n} rendered frame{'' if n == 1 else 's'} " + \
        (f"(every {ordinal(every)} of {n_frames})" if every > 1 else f"(all {n_frames})")
    if len(picks) == n:
        return f"All {drawn} shown."
    shown = [str(f) for f in frames[picks]]
    listed = ", ".join(shown) if len(shown) <= 4 else f"{shown[0]}, {shown[1]}, ..., {shown[-1]}"
    stride = int(picks[1] - picks[0]) if len(picks) > 1 else n
    return (f"{len(picks)} of {drawn} shown: every {ordinal(stride)} one, frames {listed}. "
            f"The other {n - len(picks)} are the frame_NNNNN.png files beside this sheet.")


def render_preview(sk: Skeleton, motion: Motion, out_dir: Path, *, every: int = 10, size=(640, 480),
                   video: bool = True, obstacles=(), contacts: Sequence = (), status=None,
                   feet: Sequence = (), compare: Motion | None = None, epsilon: float = 0.001,
                   inset: bool | None = None, sheet_frames: int = 40, sheet_width: int = 200) -> list[Path]:
    """Draw every ``every``-th frame of a motion and write the preview files.

    out_dir : folder for ``frame_NNNNN.png`` (NNNNN = 0-based frame index), ``preview.mp4``
        (the same frames at ``motion.fps / every`` frames/s, i.e. real time) and
        ``contact_sheet.png`` (every rendered frame, ``sheet_width`` px wide each, or
        when there are more than ``sheet_frames`` every k-th, as its caption says).
        Frame PNGs and a video left there by an earlier render are removed, so the folder
        always holds one consistent preview.
    size : (width, height) [px], each MIN_SIZE_PX..MAX_SIZE_PX (else a ConfigError)
    obstacles : objects with ``to_trimesh()`` [m]; contacts, feet : ContactTargets-like
        (``effector``, ``frames``, ``target`` [m], optional ``weight``); feet may hold
        any number of plants (one per pinned foot point)
    status : None, (T,) per-frame "ok" | "rolled_back" | "free", or a record with
        ``.status`` (retarget.stability.Checked); rolled-back frames get amber bones, an
        amber border and the word in their label
    compare : a second motion on the same skeleton (normally the input) drawn as a thin
        dark ghost over ``motion`` (blue)
    inset : a zoomed close-up of the planted foot in a corner; None = when there are
        plants and no contact target is ever active
    epsilon : [m] a contact target is drawn green when its effector is this close
    Returns the paths written: the frames in order, then the video (if any), then the sheet.
    """
    width, height = (int(v) for v in size)
    if not (MIN_SIZE_PX <= width <= MAX_SIZE_PX and MIN_SIZE_PX <= height <= MAX_SIZE_PX):
        raise ConfigError("size", f"width and height must be {MIN_SIZE_PX}..{MAX_SIZE_PX} px, got {width}x{height}",
                          value=(width, height))
    frames = preview_frames(motion.n_frames, every)
    status = status_array(status, motion.n_frames)
    rolled = status == "rolled_back"
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    scene = PreviewScene(sk, motion, size=(width, height), obstacles=obstacles, contacts=contacts,
                         feet=feet, compare=compare, epsilon=epsilon, inset=inset)
    shown = sheet_picks(len(frames), sheet_frames)
    picks = set(shown.tolist())
    thumb_width = min(sheet_width, width)
    written, thumbs = [], []
    fps = max(1.0, motion.fps / int(every))
    video_path = out_dir / VIDEO_NAME
    # Leaving the writer's block with an exception removes the partial video.
    with output.VideoWriter(video_path, fps) if video else contextlib.nullcontext() as writer:
        for k, t in enumerate(frames):
            image = output.mark_border(scene.draw(int(t), bool(rolled[t])), bool(rolled[t]))
            if k in picks:
                # labelled at the thumbnail's own size, so they stay readable there
                thumb = output.thumbnail(image, thumb_width)
                thumbs.append(output.label_frame(thumb.copy(), int(t), str(status[t]), bool(rolled[t]),
                                                 size=max(11, thumb.shape[0] // 10)))
            output.label_frame(image, int(t), str(status[t]), bool(rolled[t]))
            written.append(output.write_png(out_dir / FRAME_NAME.format(int(t)), image))
            if writer is not None:
                writer.append(image)
    if video:
        written.append(video_path)
    else:
        video_path.unlink(missing_ok=True)
    keep = {p.name for p in written}
    for stale in out_dir.iterdir():
        if FRAME_RE.match(stale.name) and stale.name not in keep:
            stale.unlink()
    caption = sheet_caption(frames, shown, motion.n_frames, int(every))
    written.append(output.write_png(out_dir / SHEET_NAME, output.contact_sheet(thumbs, caption=caption)))
    return written
