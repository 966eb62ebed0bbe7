"""``retarget export``: a clip in the other format (AMC -> BVH for Blender, BVH -> ASF/AMC)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Optional

import typer

from ..acclaim import format_asf, write_amc
from ..atomic import atomic_write_text
from ..bvh import is_bvh, units_note, write_bvh
from ..clips import read_clip
from ..errors import ConfigError
from .common import EXIT_USAGE, Units, check_out_file, fail, friendly_errors


def export(
    clip: Annotated[Path, typer.Argument(help="AMC clip (with --skeleton) or BVH clip")],
    to: Annotated[Path, typer.Option("--to", help="output .bvh, or .amc (an .asf of the same name is written beside it for a BVH clip)")],
    skeleton: Annotated[Optional[Path], typer.Option("--skeleton", "-s", help="ASF skeleton of an AMC clip")] = None,
    units: Annotated[Units, typer.Option(help="BVH output lengths in file units or metres")] = Units.file,
    fps: Annotated[float, typer.Option(help="frame rate of an AMC clip (not stored in AMC); Frame Time = 1/fps")] = 120.0,
    metres_per_unit: Annotated[Optional[float], typer.Option(help="metres per unit of a BVH clip (default: guessed from its height)")] = None,
) -> None:
    """Write a clip as BVH (one joint per ASF bone, rotations in degrees, End Sites at
    leaves), or a BVH clip as ASF/AMC."""
    suffix = to.suffix.lower()
    if suffix not in (".bvh", ".amc"):
        fail(f"--to: {to.name!r} should end in .bvh or .amc", EXIT_USAGE)
    if not fps > 0:
        fail(f"--fps: must be positive, got {fps:g}", EXIT_USAGE)
    if not is_bvh(clip) and skeleton is None:
        fail("--skeleton: an AMC clip needs its ASF skeleton", EXIT_USAGE)
    if suffix == ".amc" and not is_bvh(clip):
        fail(f"--to: {clip.name} is an AMC clip already; export it to .bvh", EXIT_USAGE)
    check_out_file(to, "--to")
    if suffix == ".amc":
        check_out_file(to.with_suffix(".asf"), "--to")
    with friendly_errors():
        sk, motion = read_clip(clip, skeleton, fps=fps, bvh_metres_per_unit=metres_per_unit)
        if is_bvh(clip):
            typer.echo(units_note(sk, clip.name, "--metres-per-unit"))
        if suffix == ".amc":
            asf = to.with_suffix(".asf")
            atomic_write_text(asf, format_asf(sk))
            write_amc(motion, sk, to)
            typer.echo(f"wrote {to} and {asf.name}: {motion.n_frames} frames x {sk.n_bones} bones "
                       f"({motion.fps:g} fps, {sk.metres_per_unit:.6g} m per unit)")
            return
        try:
            write_bvh(sk, motion, to, units=units.value)
        except ValueError as e:
            raise ConfigError("export", f"{clip.name}: {e}") from None
        typer.echo(f"wrote {to}: {motion.n_frames} frames x {sk.n_bones} joints ({units.value} units, "
                   f"{motion.fps:g} fps)")
