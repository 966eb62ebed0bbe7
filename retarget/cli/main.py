"""The ``retarget`` console script's entry point.

It imports nothing until called: the spawned worker processes of ``retarget run``
import the console script again as their main module (multiprocessing's spawn does
that), and this way they do not load typer and every command module (~80 ms each).
The app itself is :data:`retarget.cli.app.app`.

``retarget run ...`` calls the command's function directly when
:func:`retarget.cli.direct.parse` reads its command line (everything but help and
mistakes): building the typer app would cost more than the interpreter and numpy
together before the first clip starts. Everything else, and ``run`` lines it does not
read, goes to the typer app.
"""

from __future__ import annotations

import sys


def main() -> None:
    if sys.argv[1:2] == ["run"]:
        from . import direct, run

        kwargs = direct.parse(run.run, sys.argv[2:])
        if kwargs is not None:
            sys.exit(direct.call(run.run, kwargs))
    from .app import app

    app()


if __name__ == "__main__":
    main()
