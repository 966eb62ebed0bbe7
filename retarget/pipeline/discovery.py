"""Which clips a job runs: ``[input] clips`` (a folder or one file) -> :class:`ClipTask` s.

An AMC clip is paired with its skeleton: ``[input] skeleton`` when given, else
``SS.asf`` beside ``SS_TT.amc``, else the only ``.asf`` in its folder (with a warning when
that one names another subject). A BVH clip is its own skeleton. Each clip gets an
output folder name that is safe on every filesystem and unique within the job.
"""

from __future__ import annotations

import os
from pathlib import Path

from .. import clips
from ..errors import ConfigError
from .config import PipelineConfig
from .outputs import safe_name
from .stages import ClipTask


def skeleton_for(amc: Path, explicit: str | None) -> tuple[str, tuple]:
    """The clip's ASF and the warnings its pairing raises (a skeleton of another subject)."""
    if clips.is_bvh(amc):
        return os.path.abspath(amc), ()  # a BVH clip carries its own skeleton
    if explicit:
        return explicit, ()
    subject = amc.stem.split("_")[0]
    beside = amc.parent / f"{subject}.asf"
    if beside.is_file():
        return os.path.abspath(beside), ()
    asfs = sorted(p for p in amc.parent.iterdir() if p.suffix.lower() == ".asf" and p.is_file())
    if len(asfs) == 1:
        warn = ()
        if asfs[0].stem.lower() != subject.lower():
            # SS_TT.amc names subject SS: another subject's bone lengths may fit it badly
            warn = (f"skeleton {asfs[0].name} paired as the only .asf in the folder, but {amc.name} "
                    f"names subject {subject}",)
        return os.path.abspath(asfs[0]), warn
    found = ", ".join(p.name for p in asfs) or "none"
    raise ConfigError("input.skeleton", f"no skeleton for {amc.name}: expected {subject}.asf beside it, "
                                        f"the only .asf in its folder (found: {found}), or [input] skeleton")


def discover_clips(cfg: PipelineConfig) -> list[ClipTask]:
    """The clips of ``[input] clips`` (a folder's ``*.amc`` and ``*.bvh``, or one file), AMC
    clips paired with skeletons (a BVH clip is its own)."""
    if cfg.input.clips is None:
        raise ConfigError("input.clips", "no clips: set [input] clips in the pipeline or pass --clips",
                          path=cfg.path or None)
    src = Path(cfg.input.clips)
    if src.is_dir():
        amcs = sorted(p for p in src.iterdir() if clips.is_clip(p) and p.is_file())
        if not amcs:
            raise ConfigError("input.clips", f"no .amc or .bvh files in {src}", value=str(src), path=cfg.path or None)
    else:
        amcs = [src]
    tasks, used = [], set()
    for amc in amcs:
        name = safe_name(amc.stem)
        base, k = name, 2
        while name.lower() in used:  # names differing only after sanitizing (or in case) stay apart
            name, k = f"{base}_{k}", k + 1
        used.add(name.lower())
        asf, warnings = skeleton_for(amc, cfg.input.skeleton)
        tasks.append(ClipTask(name=name, amc=os.path.abspath(amc), asf=asf, warnings=warnings))
    return tasks
