"""The ``retarget`` command's typer app: registers one module per command."""

from __future__ import annotations

from typing import Annotated

import typer

from . import export, inspect_fk, render, run

app = typer.Typer(
    name="retarget",
    help="Motion retargeting for Acclaim ASF/AMC and BVH clips: inspect, FK, IK pipelines, previews.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
    rich_markup_mode=None,  # help texts say [input] and [default: ...] literally
)


def _version(value: bool) -> None:
    if value:
        from .. import __version__

        typer.echo(f"retarget {__version__}")
        raise typer.Exit(0)


@app.callback()
def _options(
    version: Annotated[bool, typer.Option("--version", is_eager=True, callback=_version,
                                          help="print the version and exit")] = False,
) -> None:
    # the options of `retarget` itself (no command); the help text is the Typer's
    pass


# Each command's line in `retarget --help`: given whole, since click would cut the
# docstring's first sentence at about 45 characters with "...".
app.command("inspect", short_help="Bones, lengths [m], dofs and limits of a skeleton; frames and duration of a "
            "clip; with --frame, every bone's position [m].")(inspect_fk.inspect)
app.command("fk", short_help="World positions and rotations of every bone per frame: .npz, or CSV "
            "(--csv) to place targets.")(inspect_fk.fk)
app.command("export", short_help="A clip as BVH (for Blender and BVH readers), or a BVH clip as "
            "ASF/AMC.")(export.export)
app.command("run", short_help="Run a pipeline file over a folder of clips: solved clips, reports, "
            "previews, summary.json, index.html.")(run.run)
app.command("render", short_help="Offscreen previews (frames, preview.mp4, contact sheet) of one clip, "
            "or of a finished run again.")(render.render)
