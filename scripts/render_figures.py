"""The pictures in docs/render.md, made from real CMU clips by the previews' own code.

    python scripts/render_figures.py [--only feet|marks|plots] [--clip 02_01]

- docs/figures/feet_before_after.png: foot-plant cleanup ([feet] defaults, nothing else)
  run on a walk through the pipeline's own stages; of its toe plants, the one whose
  input toe gets furthest from its pin, in the previews' zoomed foot inset on the first,
  middle and last frame the inset is on that foot: the written motion in blue, the input
  as the thin dark ghost, the pin as a cyan ring, the input toe's trail (from the
  plant's first full-weight frame) in white.
- docs/figures/render_marks.png: three preview frames of the walk with a ball obstacle,
  its foot plants and a left-hand target 10 cm above and 8 cm beside the hand on frames
  20-60, out of reach on 45-55 (solved and stability-checked): a planted foot, a reached
  target, a rolled-back frame whose target is missed.
- docs/figures/report_error.svg, docs/figures/report_feet.svg: two of the run report's
  per-clip plots (docs/render.md, "The run report") of ``retarget run`` with the feet
  job (``[feet]`` defaults, render off) on the walk: max contact error per frame, and
  each foot plant's travel in the input and in the written motion.

The CMU clips are read from $RETARGET_CMU, else ../shared/data/cmu beside the
repository. Prints what each picture shows.
"""

from __future__ import annotations

import argparse
import io
import os
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
CMU = Path(os.environ.get("RETARGET_CMU", ROOT.parent / "shared" / "data" / "cmu"))
PANEL = (420, 315)  # [px] each close-up
GAP = 6


def cleaned(clip: str):
    """(skeleton, input motion, written motion, pins, report plant records) of ``clip`` with [feet] on."""
    from retarget.pipeline import stages
    from retarget.pipeline.config import config_from_dict

    amc, asf = CMU / f"{clip}.amc", CMU / f"{clip.split('_')[0]}.asf"
    for p in (amc, asf):
        if not p.is_file():
            sys.exit(f"{p}: not found (set RETARGET_CMU to the folder holding the CMU clips)")
    cfg = config_from_dict({"input": {"clips": str(amc)}, "feet": {"enabled": True}}, ROOT)
    loaded = stages.load(stages.ClipTask(clip, str(amc), str(asf)), cfg)
    tg = stages.targets(loaded, cfg)
    result = stages.check(stages.solve(tg, cfg), cfg)
    return loaded.skeleton, loaded.motion, result.motion, tg.feet.pins, result.feet["plants"]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--clip", default="02_01", help="CMU walk (SS_TT)")
    ap.add_argument("--only", choices=("feet", "marks", "plots"), help="make one of the pictures")
    ap.add_argument("--out-dir", type=Path, default=ROOT / "docs" / "figures")
    args = ap.parse_args()

    from retarget.render import configure_backend

    configure_backend()
    if args.only in (None, "feet"):
        feet_figure(args.clip, args.out_dir / "feet_before_after.png")
    if args.only in (None, "marks"):
        marks_figure(args.clip, args.out_dir / "render_marks.png")
    if args.only in (None, "plots"):
        plots_figures(args.clip, args.out_dir)


def plots_figures(clip: str, out_dir: Path) -> None:
    """The report plots of ``clip`` run through ``retarget run``'s runner with the feet job."""
    import shutil
    import tempfile

    from retarget import report_html
    from retarget.pipeline import prepare, run_job
    from retarget.pipeline.progress import NoProgress

    amc, asf = CMU / f"{clip}.amc", CMU / f"{clip.split('_')[0]}.asf"
    for p in (amc, asf):
        if not p.is_file():
            sys.exit(f"{p}: not found (set RETARGET_CMU to the folder holding the CMU clips)")
    with tempfile.TemporaryDirectory(prefix="retarget-figures-") as d:
        job = Path(d) / "feet.toml"
        job.write_text(f'[input]\nclips = "{amc.as_posix()}"\n[feet]\nenabled = true\n')
        (summary,) = run_job(prepare(job), Path(d) / "out", workers=1, progress=NoProgress).clips
        plots = Path(d) / "out" / clip / report_html.PLOTS_DIR
        for name, dest in ((report_html.ERROR_PLOT, "report_error.svg"), (report_html.FEET_PLOT, "report_feet.svg")):
            shutil.copyfile(plots / name, out_dir / dest)
            print(f"{out_dir / dest}: {clip} ({summary.frames} frames, {summary.status}), {name}")


def small_png(image) -> bytes:
    """PNG bytes in 256 colours: flat shading and a few marks, so this keeps the file small."""
    from PIL import Image

    buf = io.BytesIO()
    Image.fromarray(image).quantize(256, dither=Image.Dither.NONE).save(buf, format="PNG", optimize=True)
    return buf.getvalue()


def feet_figure(clip: str, out: Path) -> None:
    """Three close-ups of one foot plant of ``clip`` side by side, into ``out``."""
    from retarget.atomic import atomic_write_bytes
    from retarget.kinematics import motion_fk
    from retarget.render.output import draw_label
    from retarget.render.scene import PreviewScene

    sk, original, written, pins, records = cleaned(clip)
    ends = motion_fk(sk, original).end * sk.metres_per_unit

    def off_pin(r) -> float:
        """[m] how far (horizontally) the input's toe gets from the plant's pin."""
        c = next(p for p in pins if p.name == r["name"])
        f = np.arange(r["first"], r["last"] + 1)
        return float(np.linalg.norm((ends[f, sk.bone(c.effector)] - c.target[0])[:, [0, 2]], axis=1).max())

    toes = [r for r in records if r["point"] == "toe" and r["status"] == "pinned"]
    plant = max(toes, key=off_pin)
    size = (round(PANEL[0] / 0.4), round(PANEL[1] / 0.4))  # the inset is 0.4 of the frame
    scene = PreviewScene(sk, written, size=size, feet=pins, compare=original, inset=True)
    assert scene.inset_size == PANEL, scene.inset_size
    pin = next(p for p in pins if p.name == plant["name"]).target[0]
    first, last = plant["first"], plant["last"]
    # frames of the plant where the close-up looks at this foot (it follows the standing foot)
    on_foot = [t for t in range(first, last + 1) if np.linalg.norm((scene.inset_look_at(t) - pin)[[0, 2]]) < 0.15]
    if len(on_foot) < 3:
        sys.exit(f"{plant['name']}: the close-up is on this foot on only {len(on_foot)} frames")
    frames = [on_foot[0], on_foot[len(on_foot) // 2], on_foot[-1]]
    panels = []
    for t in frames:
        scene.set_frame(t)
        img = scene.render_inset()
        draw_label(img, f"frame {t}", 15, (6, PANEL[1] - 30))
        panels.append(img)
    sheet = np.full((PANEL[1], 3 * PANEL[0] + 2 * GAP, 3), 255, np.uint8)
    for k, img in enumerate(panels):
        sheet[:, k * (PANEL[0] + GAP):k * (PANEL[0] + GAP) + PANEL[0]] = img
    draw_label(sheet, f"{clip} {plant['name']}, frames {first}-{last}: the input's toe (ghost, white trail) gets "
               f"{off_pin(plant) * 1000:.0f} mm from the pin (ring); travel {plant['travel_before_m'] * 1000:.0f} mm "
               f"in the input, {plant['travel_after_m'] * 1000:.1f} mm written", 14, (6, 6))
    data = small_png(sheet)
    atomic_write_bytes(out, data)
    print(f"{plant['name']} frames {first}-{last}: input toe up to {off_pin(plant) * 1000:.1f} mm from the pin, "
          f"input travel {plant['travel_before_m'] * 1000:.1f} mm, "
          f"written {plant['travel_after_m'] * 1000:.1f} mm; panels at frames {frames}")
    print(f"wrote {out} ({len(data) // 1024} KB)")


class Ball:
    """A sphere obstacle as the previews take it (anything with ``to_trimesh()`` in [m])."""

    def __init__(self, centre, radius: float):
        self.centre, self.radius = np.asarray(centre, float), float(radius)

    def to_trimesh(self):
        import trimesh

        return trimesh.creation.icosphere(subdivisions=3, radius=self.radius).apply_translation(self.centre)


def marks_figure(clip: str, out: Path) -> None:
    """Three preview frames of ``clip`` showing the marks, into ``out``."""
    from retarget.acclaim import read_amc, read_asf
    from retarget.atomic import atomic_write_bytes
    from retarget.feet import FeetConfig, detect
    from retarget.ik import ContactTargets, SolverConfig, solve
    from retarget.kinematics import motion_fk
    from retarget.render.output import mark_frame
    from retarget.render.scene import PreviewScene
    from retarget.stability import StabilityConfig, check

    sk = read_asf(CMU / f"{clip.split('_')[0]}.asf")
    motion = read_amc(CMU / f"{clip}.amc", sk)
    ends = motion_fk(sk, motion).end * sk.metres_per_unit
    frames = np.arange(20, 61)
    target = ends[frames, sk.bone("lhand")] + [0.0, 0.10, 0.08]
    target[(frames >= 45) & (frames <= 55), 1] += 0.6  # out of reach
    reach = ContactTargets("lhand", "lclavicle", frames, target, name="lhand")
    checked = check(sk, motion, solve(sk, motion, [reach], SolverConfig()), [reach], SolverConfig(), StabilityConfig())
    pins = detect(sk, motion, FeetConfig.from_table({"enabled": True})).pins
    root = ends[:, 0]
    ball = Ball(root[len(root) // 2] + [0.0, -0.3, 0.8], 0.35)
    scene = PreviewScene(sk, checked.motion, size=(480, 360), obstacles=[ball], contacts=[reach], feet=pins,
                         compare=motion)
    status = np.asarray(checked.status)
    planted = next(t for t in range(10, 20) if any(t in set(p.frames.tolist()) for p in pins))
    reached = next(t for t in frames if status[t] == "ok" and scene.markers[0].state[t] == 1)
    rolled = next(t for t in frames if status[t] == "rolled_back" and 45 <= t <= 55)
    panels = []
    for t in (planted, reached, rolled):
        back = status[t] == "rolled_back"
        panels.append(mark_frame(scene.draw(int(t), back), int(t), str(status[t]), back))
    sheet = np.full((360, 3 * 480 + 2 * GAP, 3), 255, np.uint8)
    for k, img in enumerate(panels):
        sheet[:, k * (480 + GAP):k * (480 + GAP) + 480] = img
    data = small_png(sheet)
    atomic_write_bytes(out, data)
    print(f"marks: planted foot on frame {planted}, target reached on {reached}, rolled back and missed on {rolled}")
    print(f"wrote {out} ({len(data) // 1024} KB)")


if __name__ == "__main__":
    main()
