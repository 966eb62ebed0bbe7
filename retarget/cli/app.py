"""The ``retarget`` command's typer app: registers one module per command."""

from __future__ import annotations

import typer

from . import export, inspect_fk, render, run

app = typer.Typer(
    name="retarget",
    help="Motion retargeting for Acclaim ASF/AMC clips: inspect, FK, IK pipelines, previews.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
    rich_markup_mode=None,  # help texts say [input] and [default: ...] literally
)
app.command("inspect")(inspect_fk.inspect)
app.command("fk")(inspect_fk.fk)
app.command("export")(export.export)

# Commands added by later modules register here, one line each.
app.command("run")(run.run)
app.command("render")(render.render)
