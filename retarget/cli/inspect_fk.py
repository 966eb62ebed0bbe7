"""``retarget inspect`` and ``retarget fk``."""

from __future__ import annotations

import io
import math
from pathlib import Path
from typing import Annotated, Optional

import numpy as np
import typer

from ..acclaim import read_amc
from ..atomic import atomic_write_bytes, atomic_write_text
from ..bvh import is_bvh, read_bvh, units_note
from ..clips import read_clip, read_skeleton_file
from ..errors import SkeletonError
from ..kinematics import motion_fk
from ..names import resolve_bone
from .common import EXIT_USAGE, Units, check_out_file, fail, friendly_errors, parse_frames


def _bvh_pair(skeleton: Path, clip: Optional[Path]) -> Optional[Path]:
    """The clip of ``retarget inspect/fk X.bvh [X.bvh]``: a BVH is its own skeleton."""
    if clip is not None and not is_bvh(clip) and is_bvh(skeleton):
        fail(f"{skeleton.name} is a BVH clip with its own skeleton; give it alone (or an ASF with {clip.name})",
             EXIT_USAGE)
    if clip is not None and is_bvh(clip) and not is_bvh(skeleton):
        fail(f"{clip.name} is a BVH clip with its own skeleton: give it alone, without {skeleton.name}", EXIT_USAGE)
    if is_bvh(skeleton) and clip is not None and clip.resolve() != skeleton.resolve():
        fail(f"{clip.name}: a BVH clip is its own skeleton; give one .bvh file", EXIT_USAGE)
    return skeleton if is_bvh(skeleton) else clip


def inspect(
    skeleton: Annotated[Path, typer.Argument(help="ASF skeleton file, or a BVH clip (its own skeleton)")],
    clip: Annotated[Optional[Path], typer.Argument(help="AMC clip to summarise too")] = None,
    fps: Annotated[float, typer.Option(help="frame rate of the clip (not stored in AMC; a BVH gives its own)")] = 120.0,
    metres_per_unit: Annotated[Optional[float], typer.Option(help="metres per file unit (default: the ASF units, or guessed for a BVH)")] = None,
    frame: Annotated[Optional[int], typer.Option("--frame", help="also print every bone's start and end at this 0-based frame of the clip, in metres (where to put a target or an obstacle)")] = None,
) -> None:
    """Bones, dofs and limits of a skeleton; frames and duration of a clip; bone positions at a frame."""
    clip = _bvh_pair(skeleton, clip)
    if frame is not None and clip is None:
        fail("--frame: needs a clip (SKELETON.asf CLIP.amc, or CLIP.bvh)", EXIT_USAGE)
    with friendly_errors():
        bvh_motion = None
        if is_bvh(skeleton):
            sk, bvh_motion = read_bvh(skeleton, metres_per_unit)
        else:
            sk = read_skeleton_file(skeleton, metres_per_unit)
        m = bvh_motion if bvh_motion is not None else read_amc(clip, sk, fps=fps) if clip is not None else None
        if frame is not None and not 0 <= frame < m.n_frames:
            fail(f"--frame: frame {frame} is outside the clip (0..{m.n_frames - 1}; frames are 0-based)", EXIT_USAGE)
        if bvh_motion is not None:
            typer.echo(units_note(sk, skeleton.name, "--metres-per-unit"))
        typer.echo(f"skeleton {skeleton.name}: {sk.n_bones} bones, units length {sk.units_length:g} "
                   f"({sk.metres_per_unit:.6f} m per unit), angles in {sk.angle_unit}")
        typer.echo(f"root order {' '.join(d.upper() for d in sk.dofs[0])}, axis {sk.axis_order[0]}")
        typer.echo(f"{'bone':<12} {'parent':<12} {'length m':>9}  {'dofs':<10} limits")
        for j in range(1, sk.n_bones):
            lim = " ".join(f"({_deg(lo)} {_deg(hi)})" for lo, hi in sk.dof_limits[j]) or "-"
            typer.echo(f"{sk.names[j]:<12} {sk.names[sk.parents[j]]:<12} {sk.length[j] * sk.metres_per_unit:9.4f}  "
                       f"{' '.join(sk.dofs[j]) or '-':<10} {lim}")
        if bvh_motion is not None:
            typer.echo(f"clip {clip.name}: {m.n_frames} frames, {m.duration:.3f} s at {m.fps:g} fps "
                       f"(Frame Time {1 / m.fps:.6g} s), angles in deg")
        elif clip is not None:
            typer.echo(f"clip {clip.name}: {m.n_frames} frames (numbered {m.first_frame}..{m.first_frame + m.n_frames - 1}), "
                       f"{m.duration:.3f} s at {fps:g} fps, angles in {m.angle_unit}")
        if frame is not None:
            pose = motion_fk(sk, m.take([frame]))
            typer.echo(f"frame {frame} (0-based), positions in metres in the clip's world frame "
                       "(the frame [[contacts]] targets and [[obstacles]] use):")
            w = max(12, *(len(n) for n in sk.names))
            typer.echo(f"{'bone':<{w}} {'start x':>9} {'start y':>9} {'start z':>9}   {'end x':>9} {'end y':>9} "
                       f"{'end z':>9}")
            mpu = sk.metres_per_unit
            for j in range(sk.n_bones):
                s, e = pose.start[0, j] * mpu, pose.end[0, j] * mpu
                typer.echo(f"{sk.names[j]:<{w}} " + " ".join(f"{v:9.4f}" for v in s) + "   "
                           + " ".join(f"{v:9.4f}" for v in e))


def _deg(v: float) -> str:
    return "inf" if v == math.inf else "-inf" if v == -math.inf else f"{v:g}"


def fk(
    skeleton: Annotated[Path, typer.Argument(help="ASF skeleton file, or a BVH clip (its own skeleton)")],
    clip: Annotated[Optional[Path], typer.Argument(help="AMC clip (none for a BVH)")] = None,
    out: Annotated[Optional[Path], typer.Option("-o", "--out", help="output .npz (-o, --csv or both)")] = None,
    frames: Annotated[Optional[str], typer.Option(help="0-based frames, e.g. 0,10,99 or 20-30; default all")] = None,
    csv: Annotated[Optional[Path], typer.Option("--csv", help="also (or instead of -o) write bone END positions as CSV rows frame,bone,x,y,z")] = None,
    bone: Annotated[Optional[str], typer.Option("--bone", help="with --csv: only this bone, rows frame,x,y,z (a [[contacts]] target_file as it is)")] = None,
    units: Annotated[Units, typer.Option(help="lengths in file units or metres")] = Units.m,
    metres_per_unit: Annotated[Optional[float], typer.Option(help="metres per file unit (default: the ASF units, or guessed for a BVH)")] = None,
) -> None:
    """World positions and rotations of every bone, saved as .npz and/or CSV.

    Arrays: bones (B,) str, parents (B,) int, frames (F,) int, start (F,B,3),
    end (F,B,3), rotation (F,B,3,3). For a BVH clip, bone ``J`` starts at joint J
    (``root`` is its ROOT) and a leaf joint's End Site is the end of its bone (docs/bvh.md).
    --csv writes the bones' END positions (where a contact's effector is, the pipeline's
    world frame and, by default, metres like [[contacts]] targets), one row per frame and bone.
    """
    clip = _bvh_pair(skeleton, clip)
    if clip is None:
        fail("CLIP: an AMC clip is needed with an ASF skeleton", EXIT_USAGE)
    if out is None and csv is None:
        fail("-o/--out or --csv: say where to write the positions (.npz, .csv or both)", EXIT_USAGE)
    if bone is not None and csv is None:
        fail("--bone: goes with --csv (the .npz always holds every bone)", EXIT_USAGE)
    for path, option in ((out, "-o/--out"), (csv, "--csv")):
        if path is not None:
            check_out_file(path, option)
    with friendly_errors():
        sk, m = read_clip(clip, skeleton, metres_per_unit=metres_per_unit, bvh_metres_per_unit=metres_per_unit)
        only = None
        if bone is not None:
            try:
                only = sk.bone(resolve_bone(sk, bone))
            except SkeletonError as e:
                fail(f"--bone: {e}", EXIT_USAGE)
        idx = parse_frames(frames, m.n_frames)
        pose = motion_fk(sk, m.take(idx))
        scale = sk.metres_per_unit if units is Units.m else 1.0
        if out is not None:
            buf = io.BytesIO()
            np.savez(buf, bones=np.array(sk.names), parents=np.array(sk.parents), frames=idx,
                     start=np.ascontiguousarray(pose.start) * scale, end=np.ascontiguousarray(pose.end) * scale,
                     rotation=np.ascontiguousarray(pose.rotation))
            atomic_write_bytes(out, buf.getvalue())
            typer.echo(f"wrote {out}: {len(idx)} frames x {sk.n_bones} bones ({units.value})")
        if csv is not None:
            atomic_write_text(csv, end_positions_csv(sk.names, idx, pose.end * scale, only))
            what = f"bone {sk.names[only]}" if only is not None else f"{sk.n_bones} bones"
            typer.echo(f"wrote {csv}: {len(idx)} frames x {what}, END positions ({units.value})")


def end_positions_csv(names, frames, end, only: int | None = None) -> str:
    """CSV text of bone END positions: a header, then ``frame,bone,x,y,z`` per frame and
    bone (bones in skeleton order), or ``frame,x,y,z`` for the one bone ``only``.

    names : (B,) bone names; frames : (F,) 0-based frame numbers; end : (F, B, 3) positions
    [m or file units], written to 1e-6 of them
    """
    if only is not None:
        lines = ["frame,x,y,z"]
        lines += [f"{f},{p[0]:.6f},{p[1]:.6f},{p[2]:.6f}" for f, p in zip(frames, end[:, only])]
    else:
        lines = ["frame,bone,x,y,z"]
        lines += [f"{f},{name},{p[0]:.6f},{p[1]:.6f},{p[2]:.6f}"
                  for f, row in zip(frames, end) for name, p in zip(names, row)]
    return "\n".join(lines) + "\n"
