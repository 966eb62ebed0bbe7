"""``retarget export``: an AMC clip as BVH (for Blender and other BVH tools)."""

from __future__ import annotations

from enum import Enum
from pathlib import Path
from typing import Annotated

import typer

from ..acclaim import read_amc, read_asf
from ..bvh import write_bvh
from ..errors import ConfigError
from .common import EXIT_USAGE, fail, friendly_errors


class Units(str, Enum):
    file = "file"
    m = "m"


def export(
    clip: Annotated[Path, typer.Argument(help="AMC clip")],
    skeleton: Annotated[Path, typer.Option("--skeleton", "-s", help="ASF skeleton of the clip")],
    to: Annotated[Path, typer.Option("--to", help="output .bvh file")],
    units: Annotated[Units, typer.Option(help="lengths in ASF file units or metres")] = Units.file,
    fps: Annotated[float, typer.Option(help="frame rate of the clip (not stored in AMC); Frame Time = 1/fps")] = 120.0,
) -> None:
    """Write a clip as BVH: one joint per ASF bone, rotations in degrees, End Sites at leaves."""
    if to.suffix.lower() != ".bvh":
        fail(f"--to: {to.name!r} should end in .bvh", EXIT_USAGE)
    if not fps > 0:
        fail(f"--fps: must be positive, got {fps:g}", EXIT_USAGE)
    with friendly_errors():
        sk = read_asf(skeleton)
        motion = read_amc(clip, sk, fps=fps)
        try:
            write_bvh(sk, motion, to, units=units.value)
        except ValueError as e:
            raise ConfigError("export", f"{clip.name}: {e}") from None
        typer.echo(f"wrote {to}: {motion.n_frames} frames x {sk.n_bones} joints ({units.value} units, {fps:g} fps)")
