"""Writing previews: PNG bytes, frame labels and borders, the mp4 and the contact sheet.

Every file appears atomically: PNGs are encoded in memory and written with
``atomic_write_bytes``; the video is written under a temporary name in the same folder
and renamed when complete.
"""

from __future__ import annotations

import errno
import io
import os
import re
import subprocess
import tempfile
from pathlib import Path

import numpy as np

from ..atomic import atomic_write_bytes, new_file_mode, temp_prefix

BORDER_RGB = (237, 107, 0)  # amber-orange, as the rolled-back bones (scene.ROLLED_BACK)
LABEL_BOX = (30, 30, 34)  # the dark box behind a label
LABEL_TEXT = (255, 255, 255)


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
    """Pillow's own scalable font at ``size`` [px] (FreeType, bundled with Pillow >= 10.1).

    Raises RuntimeError when only the fixed 11 px bitmap font is there: labels in it
    would be unreadable at the sizes asked for.
    """
    from PIL import ImageFont

    try:
        return ImageFont.load_default(size=size)
    except (TypeError, ImportError, OSError) as e:  # old Pillow, or one built without FreeType
        raise RuntimeError(f"labels need Pillow >= 10.1 built with FreeType (pip install -U pillow): {e}") from None


def draw_label(image, text: str, size: int, xy=None, box=LABEL_BOX, colour=LABEL_TEXT) -> np.ndarray:
    """``text`` in a ``size`` px font on a filled box at ``xy`` (default: top left).

    image : (H, W, 3) uint8, changed in place and returned
    """
    from PIL import Image, ImageDraw

    font = _font(size)
    pad = max(2, size // 4)
    x, y = xy if xy is not None else (max(2, size // 3), max(2, size // 3))
    pil = Image.fromarray(image)
    draw = ImageDraw.Draw(pil)
    left, top, right, bottom = draw.textbbox((x + pad, y + pad), text, font=font)
    draw.rectangle((x, y, right + pad, bottom + pad), fill=box)
    draw.text((x + pad, y + pad), text, fill=colour, font=font)
    image[...] = np.asarray(pil)
    return image


def frame_text(frame: int, status: str = "") -> str:
    """A frame's label: "frame 120", with its status unless it is "free"."""
    return f"frame {frame}" + (f"  {status.replace('_', ' ')}" if status and status != "free" else "")


def mark_border(image, rolled_back: bool) -> np.ndarray:
    """An amber border round a rolled-back frame; image (H, W, 3) uint8 changed in place."""
    if rolled_back:
        h, w = image.shape[:2]
        b = max(2, round(min(h, w) / 40))
        image[:b], image[-b:], image[:, :b], image[:, -b:] = BORDER_RGB, BORDER_RGB, BORDER_RGB, BORDER_RGB
    return image


def label_frame(image, frame: int, status: str = "", rolled_back: bool = False, size: int | None = None) -> np.ndarray:
    """The frame's label top left, white on a dark box (black on amber if rolled back)."""
    h = image.shape[0]
    size = size or max(10, h // 28)
    box, colour = (BORDER_RGB, (0, 0, 0)) if rolled_back else (LABEL_BOX, LABEL_TEXT)
    b = max(2, round(min(image.shape[:2]) / 40)) if rolled_back else 0
    at = (b + max(2, size // 3), b + max(2, size // 3))
    return draw_label(image, frame_text(frame, status), size, at, box, colour)


def mark_frame(image, frame: int, status: str = "", rolled_back: bool = False) -> np.ndarray:
    """The frame number (and status) in the top-left corner; an amber border if rolled back.

    image : (H, W, 3) uint8, changed in place and returned
    """
    return label_frame(mark_border(image, rolled_back), frame, status, rolled_back)


def thumbnail(image, width: int) -> np.ndarray:
    """Downscaled copy keeping the aspect ratio."""
    from PIL import Image

    h, w = image.shape[:2]
    height = max(1, round(h * width / w))
    return np.asarray(Image.fromarray(image).resize((width, height), Image.LANCZOS))


def contact_sheet(thumbs, columns: int = 5, gap: int = 4, background=(255, 255, 255),
                  caption: str = "") -> np.ndarray:
    """Thumbnails (all the same size) in a grid, row by row, under a one-line ``caption``:
    (H, W, 3) uint8."""
    from PIL import Image, ImageDraw

    thumbs = [np.asarray(t, np.uint8) for t in thumbs]
    if not thumbs:
        raise ValueError("contact sheet: no frames")
    th, tw = thumbs[0].shape[:2]
    cols = min(columns, len(thumbs))
    rows = -(-len(thumbs) // cols)
    width = cols * tw + (cols + 1) * gap
    size = max(11, min(16, th // 9))
    font = _font(size)
    top = 0
    if caption:
        # wrap the caption to the sheet's width, word by word
        lines, line = [], ""
        for word in caption.split(" "):
            trial = f"{line} {word}".strip()
            if line and font.getlength(trial) > width - 2 * gap:
                lines.append(line)
                line = word
            else:
                line = trial
        lines.append(line)
        top = gap + len(lines) * round(size * 1.3)
    sheet = np.empty((top + rows * th + (rows + 1) * gap, width, 3), np.uint8)
    sheet[...] = background
    for k, t in enumerate(thumbs):
        r, c = divmod(k, cols)
        y, x = top + gap + r * (th + gap), gap + c * (tw + gap)
        sheet[y:y + th, x:x + tw] = t
    if caption:
        pil = Image.fromarray(sheet)
        draw = ImageDraw.Draw(pil)
        for i, text in enumerate(lines):
            draw.text((gap, gap + i * round(size * 1.3)), text, fill=(20, 20, 20), font=font)
        sheet = np.asarray(pil).copy()
    return sheet


_FRAME_COUNT = re.compile(rb"frame=\s*(\d+)")


def video_frames(path: Path) -> int:
    """The number of video frames in ``path``, read back with ffmpeg (imageio-ffmpeg's).

    The packets are copied, not decoded (~0.1 s for 600 frames at 640x480). Raises
    OSError naming the file when ffmpeg cannot read it (e.g. "moov atom not found": the
    writer stopped before finishing the file).
    """
    import imageio_ffmpeg

    cmd = [imageio_ffmpeg.get_ffmpeg_exe(), "-hide_banner", "-nostdin", "-i", str(path), "-map", "0:v:0",
           "-c", "copy", "-f", "null", "-"]
    done = subprocess.run(cmd, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    counts = _FRAME_COUNT.findall(done.stderr)
    if done.returncode != 0 or not counts:
        lines = [ln.strip() for ln in done.stderr.decode("utf-8", "replace").splitlines() if ln.strip()]
        why = lines[-1] if lines else f"ffmpeg exit code {done.returncode}"
        raise OSError(errno.EIO, f"the video does not read back, ffmpeg did not finish it (a full disk?): {why}",
                      str(path))
    return int(counts[-1])


class VideoWriter:
    """An H.264 mp4 (imageio-ffmpeg's own ffmpeg) that appears only when closed and complete.

    Frames of odd width/height are padded by one edge pixel (yuv420p needs even sizes).
    Use as a context manager: leaving with an exception removes the partial file. On a
    normal exit the video is read back (:func:`video_frames`) before it is renamed into
    place: when ffmpeg failed (a full disk) the file would not play, and ffmpeg's exit
    status does not reach imageio, so a short or unreadable video raises OSError here.
    """

    def __init__(self, path: Path, fps: float):
        import imageio.v2 as imageio

        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=temp_prefix(self.path.stem), suffix=".mp4", dir=self.path.parent)
        try:
            os.fchmod(fd, new_file_mode())  # mkstemp makes it 0600; ffmpeg keeps the mode it finds
        finally:
            os.close(fd)
        self.tmp = Path(tmp)
        self.frames = 0
        try:
            self._writer = imageio.get_writer(
                self.tmp, format="FFMPEG", mode="I", fps=float(fps), codec="libx264", quality=7,
                pixelformat="yuv420p", macro_block_size=1, ffmpeg_log_level="error",
            )
        except BaseException:
            self.tmp.unlink(missing_ok=True)
            raise

    def append(self, image) -> None:
        h, w = image.shape[:2]
        if h % 2 or w % 2:
            image = np.pad(image, ((0, h % 2), (0, w % 2), (0, 0)), mode="edge")
        self._writer.append_data(image)
        self.frames += 1

    def __enter__(self):
        return self

    def __exit__(self, exc_type, exc, tb):
        done = False
        try:
            self._writer.close()
            if exc_type is None:
                try:
                    got = video_frames(self.tmp)
                except OSError as e:  # name the video, not its temp file
                    raise OSError(e.errno, e.strerror, str(self.path)) from None
                if got != self.frames:
                    raise OSError(errno.EIO, f"ffmpeg wrote {got} of {self.frames} frames", str(self.path))
                os.replace(self.tmp, self.path)
                done = True
        finally:
            if not done:
                self.tmp.unlink(missing_ok=True)
        return False
