"""The ``retarget`` console script's entry point.

It imports nothing until called: the spawned worker processes of ``retarget run``
import the console script again as their main module (multiprocessing's spawn does
that), and this way they do not load typer and every command module (~80 ms each).
The app itself is :data:`retarget.cli.app.app`.
"""

from __future__ import annotations


def main() -> None:
    from .app import app

    app()


if __name__ == "__main__":
    main()
