"""What a preview folder holds and how large a preview may be: names and ranges only.

Kept apart from the renderer (:mod:`.preview` imports the scene, the GL backend loads
pyrender) so that the pipeline's configuration and its ``--out`` rules read them without
loading any of it.
"""

from __future__ import annotations

import re

FRAME_NAME = "frame_{:05d}.png"
VIDEO_NAME = "preview.mp4"
SHEET_NAME = "contact_sheet.png"
#: a frame of ours: ``frame_`` and five or more digits (a clip of 100,000+ frames has six)
FRAME_RE = re.compile(r"^frame_\d{5,}\.png$")
#: [px] width and height of a preview, each (``[render] size`` and ``retarget render --size``):
#: 8192 x 8192 already takes ~4 GB and minutes per frame on a software rasterizer
MIN_SIZE_PX, MAX_SIZE_PX = 16, 8192
