"""Pipelines: a TOML job file -> validated stage records -> every clip through the stages.

    from retarget.pipeline import prepare, run_job
    job = prepare("pipelines/main.toml")          # validates everything, raises ConfigError
    result = run_job(job, "out/main", workers=2)   # writes OUT/<clip>/..., OUT/summary.json

See docs/pipeline.md for the file format, the output layout and the resume rule.
"""

from .config import InputConfig, PipelineConfig, RenderConfig, config_from_dict, load_pipeline
from .outputs import dumps_toml
from .discovery import discover_clips
from .runner import Job, JobResult, prepare, run_clip, run_job
from .stages import ClipTask, check, load, render, solve, targets, write
from .summary import ClipSummary

__all__ = [
    "InputConfig", "PipelineConfig", "RenderConfig", "config_from_dict", "load_pipeline", "dumps_toml",
    "Job", "JobResult", "ClipSummary", "discover_clips", "prepare", "run_clip", "run_job",
    "ClipTask", "load", "targets", "solve", "check", "render", "write",
]
