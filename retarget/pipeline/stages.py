"""The stages of one clip: load -> targets -> solve -> check -> render -> write.

Each stage is a function from one frozen record to the next, so it can be run, tested
and timed alone::

    loaded = load(task, cfg)             # Loaded: skeleton + motion (retargeted if asked)
    tg = targets(loaded, cfg)            # Targets: resolved contacts, foot plants, obstacles
    solved = solve(tg, cfg)              # Solved: the IK Solution
    result = check(solved, cfg)          # Result: the stability-checked final motion
    previews = render(result, cfg, dir)  # preview files (when [render] enabled)
    files = write(result, cfg, dir)      # <clip>.amc, report.json, pipeline.toml

When a pipeline gives the solver nothing to do (no contacts, no enabled feet, no
obstacles) the solve stage returns the input motion unchanged -- which is what the solver
returns for frames without an active contact -- and every frame is "free".
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from ..acclaim import read_amc, representable
from ..skeleton import Motion, Skeleton
from .. import clips as clips_mod
from .. import contacts as contacts_mod
from .. import feet as feet_mod
from .. import ik, stability, transfer
from . import config as config_mod
from .config import PipelineConfig, build_obstacles
from ..atomic import atomic_write_bytes, atomic_write_text
from . import outdir, verdicts
from .outputs import dumps_toml, inside, report_bytes, resolved_dict

INCHES_TO_METRES = 0.0254


@dataclass(frozen=True)
class ClipTask:
    """One clip of a job: what a worker receives besides the configuration.

    name : output folder name (sanitized clip base name); amc, asf : absolute paths
    warnings : what discovery wants a person to look at (e.g. a skeleton of another
        subject, paired as the only .asf in the folder); each makes the clip "review"
    """

    name: str
    amc: str
    asf: str
    warnings: tuple = ()


@dataclass(frozen=True, eq=False)
class Loaded:
    """A clip read from disk. ``skeleton``/``motion`` are what the rest solves on
    (the [retarget] target when given); ``source_*`` are the clip as read."""

    task: ClipTask
    skeleton: Skeleton
    motion: Motion
    source_skeleton: Skeleton
    source_motion: Motion
    skeleton_path: str
    retarget: dict = field(default_factory=dict)
    seconds: float = 0.0
    plants: feet_mod.FootPlants | None = None  # with [retarget] + [feet]: the plants found on the source, moved to the target


@dataclass(frozen=True, eq=False)
class Targets:
    """Everything the solver must satisfy on this clip.

    contacts : [[contacts]] resolved (ContactTargets, targets [m]); plants : foot-plant
    contacts from [feet] (the pinned ones of ``feet``); obstacles : Obstacle objects [m];
    feet : the feet.FootPlants record (None without [feet])
    bone_ends : (T, J, 3) [m] every bone's end on ``loaded.motion``
        (``ik.continuity.bone_ends_m``), made once with [feet] and handed to the solve
        and the check (None without [feet]: the solver makes its own)
    """

    loaded: Loaded
    contacts: tuple = ()
    plants: tuple = ()
    obstacles: tuple = ()
    seconds: float = 0.0
    feet: feet_mod.FootPlants | None = None
    bone_ends: np.ndarray | None = None

    @property
    def all_contacts(self) -> tuple:
        return tuple(self.contacts) + tuple(self.plants)


@dataclass(frozen=True, eq=False)
class Solved:
    targets: Targets
    solution: ik.Solution | None  # None: nothing to solve (every frame free)
    seconds: float = 0.0


@dataclass(frozen=True, eq=False)
class Result:
    """The final, checked clip: ``checked`` is a retarget.stability.Checked (all frames
    "free" when there was nothing to solve); ``feet`` holds foot-skate figures.

    contact_error_m : [(K_c,) [m] per contact]: each of ``targets.all_contacts``' distance
        from its blended goal in the final motion on each of its ``frames``
        (``ik.contact_errors(...).per_contact``: stored per contact, not as a (T, C) table)
    epsilon : [m] the solver's epsilon: a contact within it of its goal is met
    (both set by :func:`check`)
    """

    targets: Targets
    checked: stability.Checked
    feet: dict = field(default_factory=dict)
    seconds: float = 0.0
    contact_error_m: list | None = None
    epsilon: float = 0.0

    @property
    def motion(self) -> Motion:
        return self.checked.motion


# ------------------------------------------------------------------- load
def read_skeleton(path: str, cfg: PipelineConfig, override: bool = True) -> Skeleton:
    """An ASF (or a BVH file's skeleton), with the pipeline's ``[input] metres_per_unit``
    (``bvh_metres_per_unit``) override when ``override`` (it applies to the clips' own
    skeletons); ``override=False`` reads the [retarget] target, with ``[retarget]
    metres_per_unit`` when set (else the ASF's units, or the BVH unit guess)."""
    bvh = clips_mod.is_bvh(path)
    if override:
        mpu = cfg.input.bvh_metres_per_unit if bvh else cfg.input.metres_per_unit
    else:
        mpu = cfg.retarget.metres_per_unit if cfg.retarget is not None else None
    return clips_mod.read_skeleton_file(path, mpu)


def load(task: ClipTask, cfg: PipelineConfig) -> Loaded:
    """Read the clip (and move it onto the [retarget] skeleton when asked)."""
    t0 = time.perf_counter()
    if clips_mod.is_bvh(task.amc):  # a BVH clip: its own skeleton, fps and (guessed) units
        sk, motion = clips_mod.read_clip(task.amc, bvh_metres_per_unit=cfg.input.bvh_metres_per_unit)
    else:
        sk = read_skeleton(task.asf, cfg)
        motion = read_amc(task.amc, sk, fps=cfg.input.fps)
    out_sk, out_motion, info, used, plants = sk, motion, {}, task.asf, None
    if cfg.retarget is not None:
        used = str(cfg.retarget.skeleton)
        out_sk = read_skeleton(used, cfg, override=False)
        # the transfer, the source's foot plants moved onto the target, the summary.retarget record
        out_motion, info, plants = transfer.retarget_clip(sk, motion, out_sk, cfg.retarget,
                                                          cfg.feet if cfg.feet_on else None)
    return Loaded(task, out_sk, out_motion, sk, motion, used, info, time.perf_counter() - t0, plants)


# ------------------------------------------------------------------- targets
def obstacles(cfg: PipelineConfig) -> tuple:
    """The job's obstacles, built once per process and job (the ones validation built),
    not once per clip (``config.build_obstacles``)."""
    return build_obstacles(cfg)


preload_obstacles = config_mod.preload_obstacles  # the pool's initializer (executors._pool)


def targets(loaded: Loaded, cfg: PipelineConfig) -> Targets:
    """Resolve [[contacts]] on this clip, detect foot plants, build obstacles."""
    t0 = time.perf_counter()
    contacts = ()
    if cfg.contacts:
        contacts = tuple(contacts_mod.contacts_from_config(cfg.contact_tables(), loaded.skeleton, loaded.motion,
                                                  Path(cfg.base_dir), clip=loaded.task.name))
    feet, ends = loaded.plants, None
    if cfg.feet_on:  # one FK of the clip for the feet, the solve and the check
        ends = ik.continuity.bone_ends_m(loaded.skeleton, loaded.motion)
        ends.flags.writeable = False  # shared by the stages: none may change it
    if feet is None and cfg.feet_on:
        feet = feet_mod.detect(loaded.skeleton, loaded.motion, cfg.feet, ends)
    plants = feet.contacts if feet is not None else ()
    # an obstacle's clips = [...] keeps it to the clips it is meant for, as a contact's does
    scene = ()
    if cfg.obstacles:  # (a job without obstacles never loads their code)
        from ..obstacles.config import obstacle_applies

        scene = tuple(o for o, t in zip(obstacles(cfg), cfg.obstacles) if obstacle_applies(t, loaded.task.name))
    return Targets(loaded, contacts, plants, scene, time.perf_counter() - t0, feet, ends)


# ------------------------------------------------------------------- solve
def _keep_exact(solved: Motion, original: Motion) -> Motion:
    """``representable(solved)`` except where a value is the input's own (already exact)."""
    if solved.angle_unit != "deg":
        return representable(solved)
    angles = np.rad2deg(solved.angles)
    np.deg2rad(angles, out=angles)  # representable(), in place: no whole-clip temporaries
    np.copyto(angles, original.angles, where=solved.angles == original.angles)
    angles.flags.writeable = False  # the Motion takes it as it is
    return solved.with_changes(angles=angles)


def solve(tg: Targets, cfg: PipelineConfig) -> Solved:
    """Per-frame IK over every contact and plant, with the job's obstacles.

    The solved motion is snapped to values a ``:DEGREES`` AMC holds exactly *before* the
    check, so the check's errors (and so the report) describe the file that is written.
    """
    t0 = time.perf_counter()
    loaded = tg.loaded
    if not (tg.all_contacts or tg.obstacles):
        return Solved(tg, None, time.perf_counter() - t0)
    sol = ik.solve(loaded.skeleton, loaded.motion, list(tg.all_contacts), cfg.solver, obstacles=tg.obstacles,
                   bone_ends=tg.bone_ends)
    p_in = None if sol.steps is None else sol.steps.p_in  # the check reuses the input's bone ends
    sol = replace(sol, motion=_keep_exact(sol.motion, loaded.motion), steps=None)  # (frees the solver's copies)
    if p_in is not None:  # the snapped frames are posed again
        sol = replace(sol, steps=ik.continuity.Steps(loaded.skeleton, loaded.motion, list(tg.all_contacts),
                                                     sol.motion.angles, p_in))
    return Solved(tg, sol, time.perf_counter() - t0)


# ------------------------------------------------------------------- check
def check(solved: Solved, cfg: PipelineConfig) -> Result:
    """Stability check and rollback; foot plants kept no worse than the input
    (``feet.keep_no_worse``) and their skate before/after (``feet.summary``)."""
    t0 = time.perf_counter()
    tg = solved.targets
    loaded = tg.loaded
    T = loaded.motion.n_frames
    snapped = False
    if solved.solution is None:
        # Nothing was solved: every frame is free and the motion is the input exactly.
        checked = stability.Checked(
            motion=loaded.motion, status=np.full(T, "free", dtype="<U11"), reason=np.full(T, "", dtype="<U1"),
            error_m=np.zeros(T), iterations=np.zeros(T, np.int64), min_clearance_m=np.full(T, np.inf),
            limit_violations=0,
        )
    else:
        checked = stability.check(loaded.skeleton, loaded.motion, solved.solution, list(tg.all_contacts),
                                  cfg.solver, cfg.stability, obstacles=tg.obstacles)
        final = _keep_exact(checked.motion, loaded.motion)
        snapped = not (np.array_equal(final.angles, checked.motion.angles)
                       and np.array_equal(final.root, checked.motion.root))
        if snapped:
            checked = replace(checked, motion=final)
    plants = tg.feet
    ends_in = tg.bone_ends  # the input's bone ends [m] (with [feet]); the written motion's: one FK below
    if ends_in is None and solved.solution is not None and solved.solution.steps is not None:
        ends_in = solved.solution.steps.p_in
    ends_out = ends_in if solved.solution is None else None
    if plants is not None and plants.contacts and solved.solution is not None:
        # Never worse than the input: a plant the written motion skates more is restored.
        ends_out = ik.continuity.bone_ends_m(loaded.skeleton, checked.motion)
        kept, plants = feet_mod.keep_no_worse(loaded.skeleton, loaded.motion, checked.motion, plants,
                                              cfg.feet.blend_frames, snap=lambda m: _keep_exact(m, loaded.motion),
                                              ends_original=ends_in, ends_written=ends_out)
        if kept is not checked.motion:
            # restored legs step differently: measure the continuity of what is written
            checked, snapped = replace(checked, motion=kept), True
            ends_out = ik.continuity.bone_ends_m(loaded.skeleton, kept)
            step, at = ik.continuity.worst_step(ik.continuity.excess_steps(
                loaded.skeleton, loaded.motion, kept, list(tg.all_contacts), p_in_m=ends_in, p_out_m=ends_out))
            checked = replace(checked, max_added_step_m=step, max_added_step_frame=at)
    # Per contact, on the motion that is written (after the snap above): one FK of it.
    per_contact = checked.contact_errors_m  # the check measured them on this motion, unless it changed since
    if snapped or per_contact is None:
        per_contact = ik.contact_errors(loaded.skeleton, loaded.motion, checked.motion,
                                        list(tg.all_contacts)).per_contact
    if snapped:
        # the check measured the motion before the snap; the report describes the file
        # (the snap moves an angle by at most an ulp: the continuity figure stands)
        error = np.zeros(T)
        for ct, e in zip(tg.all_contacts, per_contact):  # a contact's frames are unique
            error[ct.frames] = np.maximum(error[ct.frames], e)
        checked = replace(checked, error_m=error)
    feet = {}
    if plants is not None:
        checked = _mark_restored(checked, plants, tg.all_contacts, per_contact, cfg.solver.epsilon)
        feet = feet_mod.summary(loaded.skeleton, loaded.motion, checked.motion, plants, ends_in, ends_out)
    m, clear = checked.motion, np.asarray(checked.min_clearance_m, dtype=np.float64)
    # a non-finite value anywhere fails the clip here, before anything is drawn or written
    verdicts.require_finite((m.angles, m.root, m.translation, m.stretch), contact_errors=(per_contact, checked.error_m),
                            clearances=np.where(clear == np.inf, 0.0, clear),  # inf: no obstacle near
                            continuity_step=checked.max_added_step_m, feet_figures=feet,
                            retarget_figures=loaded.retarget)
    return Result(tg, checked, feet, time.perf_counter() - t0, per_contact, cfg.solver.epsilon)


def _mark_restored(checked, plants, contacts, per_contact: list, epsilon: float):
    """Frames a restored plant's contact now misses are "rolled_back" (the leg is the input's there)."""
    restored = {p.name: p for p in plants.plants if p.status == "restored"}
    if not restored:
        return checked
    status = np.array(checked.status, dtype=object)
    reason = np.array(checked.reason, dtype=object)
    for c, ct in enumerate(contacts):
        if ct.name not in restored:
            continue
        f = np.asarray(ct.frames)
        missed = f[(per_contact[c] > epsilon) & (status[f] == "ok")]
        status[missed] = "rolled_back"
        reason[missed] = f"foot plant {ct.name} restored to the input: {restored[ct.name].reason}"
    return replace(checked, status=status.astype(str), reason=reason.astype(str))


# ------------------------------------------------------------------- render
def render(result: Result, cfg: PipelineConfig, clip_dir: Path) -> list[Path]:
    """Offscreen previews into ``clip_dir/preview`` (nothing when [render] is off)."""
    if not cfg.render.enabled:
        return []
    preview = inside(clip_dir, Path(clip_dir) / "preview")
    # a rerun must not leave frames of an older configuration; files of the user's there stay
    outdir.remove_preview(preview)
    from .. import render as render_mod  # here: a run without previews never loads the scene code

    tg = result.targets
    ck = result.checked
    render_mod.configure_backend()  # PYOPENGL_PLATFORM: the user's choice, else the default (before pyrender loads)
    paths = render_mod.render_preview(
        tg.loaded.skeleton, ck.motion, preview, every=cfg.render.every, size=tuple(cfg.render.size),
        video=cfg.render.video, obstacles=tg.obstacles, contacts=tg.contacts, status=ck.status,
        feet=tg.feet.pins if tg.feet is not None else (), compare=tg.loaded.motion, epsilon=cfg.solver.epsilon,
    )
    return [Path(p) for p in paths]


# ------------------------------------------------------------------- write
def _none_if_inf(x: float):
    return float(x) if np.isfinite(x) else None


def report(result: Result, seconds: float | None = None) -> dict:
    """The report.json record (design section 7) of a checked clip."""
    tg, ck = result.targets, result.checked
    loaded = tg.loaded
    status = np.asarray(ck.status).astype(str)
    err = np.asarray(ck.error_m, dtype=np.float64)
    clear = np.asarray(ck.min_clearance_m, dtype=np.float64)
    active = status != "free"
    summary = {
        "frames": int(len(status)),
        "stable": int(np.count_nonzero(status != "rolled_back")),
        "rolled_back": int(np.count_nonzero(status == "rolled_back")),
        "max_error_m": float(err[active].max()) if active.any() else 0.0,
        "mean_error_m": float(err[active].mean()) if active.any() else 0.0,
        "min_clearance_m": _none_if_inf(clear.min()) if clear.size else None,
        "penetrating_frames": int(np.count_nonzero(clear < 0)),
        "limit_violations": int(ck.limit_violations),
        "max_added_step_m": float(ck.max_added_step_m),
        "max_added_step_frame": int(ck.max_added_step_frame),
        "fallback_frames": int(np.count_nonzero(ck.fallback)) if ck.fallback is not None else 0,
        "contacts": verdicts.contact_records(tg.all_contacts, result.contact_error_m, status, result.epsilon),
        "seconds": seconds,
    }
    if result.feet:
        summary["feet"] = result.feet
    bvh_units = {k: s.layout.units for k, s in (("clip", loaded.source_skeleton), ("target", loaded.skeleton))
                 if getattr(s, "layout", None) is not None and not (k == "target" and s is loaded.source_skeleton)}
    if bvh_units:  # how each BVH skeleton's length unit was chosen (guessed or given)
        summary["bvh_units"] = bvh_units
    if loaded.retarget or loaded.skeleton_path != loaded.task.asf:
        summary["retarget"] = {"source_skeleton": loaded.task.asf, **loaded.retarget}
    finite = bool(np.isfinite(err).all() and not np.isnan(clear).any()
                  and np.isfinite(ck.motion.angles).all() and np.isfinite(ck.motion.root).all())
    warnings = list(loaded.task.warnings) + verdicts.plant_warnings(summary.get("feet"))
    verdicts.require_finite((ck.motion.angles, ck.motion.root), report_figures=summary, frame_errors=err,
                            frame_clearances=np.where(clear == np.inf, 0.0, clear))  # inf: no obstacle near
    summary = {**verdicts.verdict(summary, warnings, finite), **summary}
    fallback = np.zeros(len(status), bool) if ck.fallback is None else np.asarray(ck.fallback, bool)
    frames = [
        {"frame": i, "status": s, "error_m": e, "iterations": n, "min_clearance_m": c, "reason": r, "fallback": b}
        for i, (s, e, n, c, r, b) in enumerate(zip(
            status.tolist(), err.tolist(), np.asarray(ck.iterations).astype(int).tolist(),
            [None if not np.isfinite(v) else v for v in clear.tolist()], np.asarray(ck.reason).astype(str).tolist(),
            fallback.tolist()))
    ]
    # "frames" is the per-frame list (design section 7 names it twice); the count is
    # summary["frames"].
    return {"clip": loaded.task.name, "fps": float(loaded.motion.fps), "skeleton": loaded.skeleton_path,
            "summary": summary, "frames": frames}


def plot_series(result: Result) -> dict:
    """The per-frame arrays the report plots draw, straight from the check's arrays (what
    ``report_html.frame_series`` reads back from ``report.json``, value for value):
    frame (T,) int, error_m (T,) [m], min_clearance_m (T,) [m] (nan: no obstacle near),
    rolled_back (T,) bool. ``report_html.write_plots(clip_dir, report, series)`` takes it."""
    ck = result.checked
    status = np.asarray(ck.status).astype(str)
    clear = np.array(ck.min_clearance_m, dtype=np.float64)
    clear[~np.isfinite(clear)] = np.nan
    err = np.array(ck.error_m, dtype=np.float64)
    err[~np.isfinite(err)] = np.nan
    return {"frame": np.arange(len(status)), "error_m": err, "min_clearance_m": clear,
            "rolled_back": status == "rolled_back"}


def write(result: Result, cfg: PipelineConfig, clip_dir: Path, rep: dict | None = None) -> list[str]:
    """Write ``<clip>.amc`` or ``<clip>.bvh`` ([output] format, ``retarget.clips``),
    ``report.json`` and ``pipeline.toml``; returns their names.

    rep : the clip's :func:`report`, when the caller has built it already (with its
        time); else it is built here, without one (``"seconds": null``)
    """
    clip_dir = Path(clip_dir)
    task = result.targets.loaded.task
    names = clips_mod.output_names(task.name)
    for n in names:
        inside(clip_dir, clip_dir / n)  # no planted symlink leads a motion file out
    # unchanged values keep their input text (AMC and BVH alike)
    written = clips_mod.write_motion(clip_dir, task.name, result.targets.loaded.skeleton, result.motion,
                                     cfg.output.format)
    for n in set(names) - set(written):  # another format's file from an earlier run
        (clip_dir / n).unlink(missing_ok=True)
    if rep is None:
        rep = report(result)
    atomic_write_bytes(inside(clip_dir, clip_dir / "report.json"), report_bytes(rep))
    resolved = resolved_dict(cfg, task.amc, task.asf, relative_to=clip_dir.resolve(), clip=task.name)
    atomic_write_text(inside(clip_dir, clip_dir / "pipeline.toml"),
                      "# the resolved configuration that produced this clip (retarget run)\n" + dumps_toml(resolved))
    return written + ["report.json", "pipeline.toml"]
