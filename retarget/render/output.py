"""Writing previews: PNG bytes, frame labels and borders, the mp4 and the contact sheet.

Every file appears atomically: PNGs are encoded in memory and written with
``atomic_write_bytes``; the video is written under a temporary name in the same folder
and renamed when complete.
"""

from __future__ import annotations

import io
import os
import tempfile
from pathlib import Path

import numpy as np

from ..acclaim import atomic_write_bytes

BORDER_RGB = (230, 20, 20)


def png_bytes(image) -> bytes:
    """(H, W, 3) uint8 -> PNG file contents."""
    from PIL import Image

    buf = io.BytesIO()
    Image.fromarray(np.asarray(image, np.uint8)).save(buf, format="PNG", compress_level=1)
    return buf.getvalue()


def write_png(path: Path, image) -> Path:
    atomic_write_bytes(path, png_bytes(image))
    return Path(path)


def _font(size: int):
    from PIL import ImageFont

    try:
        return ImageFont.load_default(size=size)
    except TypeError:  # Pillow < 10.1 has only the fixed bitmap font
        return ImageFont.load_default()


def mark_frame(image, frame: int, status: str = "", rolled_back: bool = False) -> np.ndarray:
    """The frame number (and status) in the top-left corner; a red border if rolled back.

    image : (H, W, 3) uint8, changed in place and returned
    """
    from PIL import Image, ImageDraw

    h, w = image.shape[:2]
    if rolled_back:
        b = max(2, round(min(h, w) / 40))
        image[:b], image[-b:], image[:, :b], image[:, -b:] = BORDER_RGB, BORDER_RGB, BORDER_RGB, BORDER_RGB
    size = max(9, h // 28)
    text = f"frame {frame}" + (f"  {status.replace('_', ' ')}" if status and status != "free" else "")
    pil = Image.fromarray(image)
    ImageDraw.Draw(pil).text((max(4, size // 2) + 2, max(3, size // 3) + 2), text,
                             fill=BORDER_RGB if rolled_back else (40, 40, 40), font=_font(size))
    image[...] = np.asarray(pil)
    return image


def thumbnail(image, width: int) -> np.ndarray:
    """Downscaled copy keeping the aspect ratio."""
    from PIL import Image

    h, w = image.shape[:2]
    height = max(1, round(h * width / w))
    return np.asarray(Image.fromarray(image).resize((width, height), Image.BILINEAR))


def contact_sheet(thumbs, columns: int = 5, gap: int = 4, background=(255, 255, 255)) -> np.ndarray:
    """Thumbnails (all the same size) in a grid, row by row: (H, W, 3) uint8."""
    thumbs = [np.asarray(t, np.uint8) for t in thumbs]
    if not thumbs:
        raise ValueError("contact sheet: no frames")
    th, tw = thumbs[0].shape[:2]
    cols = min(columns, len(thumbs))
    rows = -(-len(thumbs) // cols)
    sheet = np.empty((rows * th + (rows + 1) * gap, cols * tw + (cols + 1) * gap, 3), np.uint8)
    sheet[...] = background
    for k, t in enumerate(thumbs):
        r, c = divmod(k, cols)
        y, x = gap + r * (th + gap), gap + c * (tw + gap)
        sheet[y:y + th, x:x + tw] = t
    return sheet


class VideoWriter:
    """An H.264 mp4 (imageio-ffmpeg's own ffmpeg) that appears only when closed.

    Frames of odd width/height are padded by one edge pixel (yuv420p needs even sizes).
    Use as a context manager: leaving with an exception removes the partial file.
    """

    def __init__(self, path: Path, fps: float):
        import imageio.v2 as imageio

        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{self.path.stem}.", suffix=".mp4", dir=self.path.parent)
        os.close(fd)
        self.tmp = Path(tmp)
        self.frames = 0
        self._writer = imageio.get_writer(
            self.tmp, format="FFMPEG", mode="I", fps=float(fps), codec="libx264", quality=7,
            pixelformat="yuv420p", macro_block_size=1, ffmpeg_log_level="error",
        )

    def append(self, image) -> None:
        h, w = image.shape[:2]
        if h % 2 or w % 2:
            image = np.pad(image, ((0, h % 2), (0, w % 2), (0, 0)), mode="edge")
        self._writer.append_data(image)
        self.frames += 1

    def __enter__(self):
        return self

    def __exit__(self, exc_type, exc, tb):
        try:
            self._writer.close()
        finally:
            if exc_type is None:
                os.replace(self.tmp, self.path)
            else:
                self.tmp.unlink(missing_ok=True)
        return False
