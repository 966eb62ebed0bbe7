"""``retarget run``: a pipeline file over a folder of clips."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Optional

from .common import EXIT_USAGE, check_out_folder, fail, friendly_errors, is_tty
from .direct import typer  # imported on first use: `retarget run` starts without it


def run(
    pipeline: Annotated[Path, typer.Argument(help="pipeline file (TOML), e.g. pipelines/main.toml")],
    clips: Annotated[Optional[Path], typer.Option(help="folder of .amc and .bvh clips, or one clip; overrides [input] clips")] = None,
    out: Annotated[Optional[Path], typer.Option(help="output folder [default: ./out/<pipeline name>]")] = None,
    workers: Annotated[Optional[int], typer.Option(help="local worker processes, this one included [default: CPU count]; 1 runs in this process only")] = None,
    scheduler: Annotated[Optional[str], typer.Option(help="Dask scheduler address, e.g. tcp://host:8786 (instead of local workers)")] = None,
    resume: Annotated[bool, typer.Option("--resume/--no-resume", help="skip clips whose outputs are complete and match their inputs")] = True,
    strict: Annotated[bool, typer.Option("--strict", help="exit 1 when some clip needs review, not only when one failed")] = False,
) -> None:
    """Run a pipeline over clips: solved AMC, report and pipeline.toml per clip, summary.json.

    Each clip ends ok, review (processed, but something needs a person: missed or
    rolled-back contact frames, penetration, a warning) or failed. Exit code 0 when no
    clip failed (review included; with --strict 1 when some clip needs review), 1 when
    some clip failed (the others are still done; reasons in summary.json), 2 for a bad
    command line or pipeline file.
    """
    from ..clips import units_lines
    from ..pipeline.progress import make_progress
    from ..pipeline.runner import prepare, run_job

    if workers is not None and workers < 1:
        fail(f"--workers: must be >= 1, got {workers}", EXIT_USAGE)
    if workers is not None and scheduler:
        fail("--workers and --scheduler exclude each other (the cluster decides its workers)", EXIT_USAGE)
    out_dir = out if out is not None else Path("out") / pipeline.stem
    check_out_folder(out_dir, "--out")
    with friendly_errors():
        job = prepare(pipeline, clips)
        for line in units_lines([t.amc for t in job.tasks], job.config.input.bvh_metres_per_unit):
            typer.echo(line, err=True)
        result = run_job(job, out_dir, workers=workers, scheduler=scheduler, resume=resume,
                         progress=lambda n: make_progress(n, is_tty()))
    for line in result.errors:  # summary.json or index.html not written (a full disk): exit 1
        typer.echo(f"error: {line}", err=True)
    typer.echo(f"{result.closing_line()}; outputs in {result.out} ({result.seconds:.1f} s)", err=True)
    raise typer.Exit(result.exit_code_for(strict))
