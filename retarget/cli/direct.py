"""A command's function called straight from the command line, without building the typer app.

typer (0.29) converts every parameter through a pydantic ``TypeAdapter``: importing
typer and pydantic and building the app's commands takes about 0.3 s on a 2-core
machine, more than the interpreter and numpy together, before a command does anything.
``retarget run`` is started once per batch job (and by job schedulers once per folder),
so :mod:`retarget.cli.main` calls its function through :func:`parse` instead.

:func:`parse` reads a command function's signature the way typer does: the
``typer.Argument`` / ``typer.Option`` metadata in its ``Annotated`` annotations (which
``from __future__ import annotations`` keeps as text) are evaluated here against a
stand-in for typer that only records them. It returns the keyword arguments typer would
pass, or None whenever the command line needs typer: ``--help``, an unknown or malformed
option, a missing or extra argument, a value that does not read as its type, or a
parameter setting or type handled here not. The caller then runs the typer app on the
same command line, so help, every error message and exit code stay typer's own.
tests/test_cli_direct.py checks the arguments against typer's for the same lines.
"""

from __future__ import annotations

import importlib
import inspect
import re
import sys
from pathlib import Path
from typing import Annotated, Optional, Union, get_args, get_origin


class LazyModule:
    """A module imported on its first attribute use (``typer.echo``, ``typer.Exit``):
    the command modules name typer at the top, but the direct path never needs it
    unless something goes wrong."""

    def __init__(self, name: str):
        self._name = name

    def __getattr__(self, attr: str):
        return getattr(importlib.import_module(self._name), attr)


typer = LazyModule("typer")


class _Info:
    """What a ``typer.Argument(...)`` / ``typer.Option(...)`` call said."""

    def __init__(self, kind: str, decls: tuple, settings: dict):
        self.kind, self.decls, self.settings = kind, decls, settings


class _TyperStandIn:
    @staticmethod
    def Argument(*decls, **settings):
        return _Info("argument", decls, settings)

    @staticmethod
    def Option(*decls, **settings):
        return _Info("option", decls, settings)


# settings that change only the help text: anything else (callback, envvar, exists,
# min/max, prompt, ...) is typer's to apply
_HELP_ONLY = {"help", "show_default", "metavar", "rich_help_panel", "hidden"}
_INT = re.compile(r"[+-]?[0-9]+")
_FLOAT = re.compile(r"[+-]?([0-9]+\.?[0-9]*|\.[0-9]+)([eE][+-]?[0-9]+)?")


def _convert(kind: type, text: str):
    """``text`` as ``kind`` (Path, str, int, float), or raise ValueError where typer
    could read it otherwise (it then decides)."""
    if kind is str:
        return text
    if kind is Path:
        if not text:
            raise ValueError("empty path")
        return Path(text)
    if kind is int and _INT.fullmatch(text):
        return int(text)
    if kind is float and _FLOAT.fullmatch(text):
        return float(text)
    raise ValueError(f"{text!r} as {kind}")


class _Param:
    def __init__(self, name: str, kind: type, info: _Info, default):
        self.name, self.kind, self.info, self.default = name, kind, info, default
        self.required = default is inspect.Parameter.empty or default is ...
        self.on, self.off = [], []  # option names; a bool flag's "off" names
        if info.kind == "option":
            flag = f"--{name.replace('_', '-')}"
            for decl in info.decls or ((f"{flag}/--no-{name.replace('_', '-')}",) if kind is bool else (flag,)):
                first, _, second = decl.partition("/")
                self.on.append(first.strip())
                if second:
                    self.off.append(second.strip())


def _params(func) -> list[_Param] | None:
    """The function's parameters as typer reads them, or None if one is beyond this module."""
    namespace = {"Annotated": Annotated, "Optional": Optional, "Union": Union, "Path": Path,
                 "typer": _TyperStandIn}
    out = []
    for p in inspect.signature(func).parameters.values():
        try:
            hint = eval(p.annotation, namespace) if isinstance(p.annotation, str) else p.annotation
        except Exception:  # a name only typer's own module globals know: leave it to typer
            return None
        if get_origin(hint) is not Annotated:
            return None
        kind, *meta = get_args(hint)
        infos = [m for m in meta if isinstance(m, _Info)]
        if len(infos) != 1 or set(infos[0].settings) - _HELP_ONLY:
            return None
        if get_origin(kind) is Union:  # Optional[X]
            inner = [a for a in get_args(kind) if a is not type(None)]
            if len(inner) != 1 or p.default is not None:
                return None
            kind = inner[0]
        if kind not in (Path, str, int, float, bool) or not all(isinstance(d, str) for d in infos[0].decls):
            return None
        param = _Param(p.name, kind, infos[0], p.default)
        if kind is bool and (param.info.kind != "option" or param.default not in (True, False)
                             or (not param.off and param.default is not False)):
            return None  # a one-name flag whose default is True would set False in click
        out.append(param)
    return out


def parse(func, args: list[str]) -> dict | None:
    """The keyword arguments typer would call ``func`` with for the command line
    ``args`` (the words after the command's name), or None: let typer handle it."""
    params = _params(func)
    if params is None:
        return None
    options = {}
    for p in params:
        for name in p.on:
            options[name] = (p, True)
        for name in p.off:
            options[name] = (p, False)
    positional = [p for p in params if p.info.kind == "argument"]
    values: dict = {}
    words: list[str] = []
    i, only_words = 0, False
    while i < len(args):
        a = args[i]
        i += 1
        if only_words or a == "-" or not a.startswith("-"):
            words.append(a)
            continue
        if a == "--":
            only_words = True
            continue
        name, eq, attached = a.partition("=") if a.startswith("--") else (a, "", "")
        if name not in options:
            return None  # --help, an unknown or abbreviated option, -ovalue: typer's
        p, on = options[name]
        if p.kind is bool:
            if eq:
                return None
            values[p.name] = on
            continue
        if eq:
            text = attached
        elif i < len(args):  # the next word, whatever it is, as click takes it
            text = args[i]
            i += 1
        else:
            return None  # a missing value
        try:
            values[p.name] = _convert(p.kind, text)
        except ValueError:
            return None
    if len(words) > len(positional):
        return None
    for p, text in zip(positional, words):
        try:
            values[p.name] = _convert(p.kind, text)
        except ValueError:
            return None
    for p in params:
        if p.name not in values:
            if p.required:
                return None
            values[p.name] = p.default
    return values


def call(func, kwargs: dict) -> int:
    """Run ``func(**kwargs)`` as typer's standalone mode would; returns the exit code."""
    try:
        func(**kwargs)
        return 0
    except KeyboardInterrupt:
        return 130  # typer's code for an interrupt, and no message either
    except Exception as e:
        # typer.Exit and click's exceptions can only come from a loaded typer
        exits = sys.modules.get("typer.exceptions")
        click = sys.modules.get("typer._click.exceptions")
        if exits is not None and isinstance(e, exits.Exit):
            return e.exit_code
        if click is not None and isinstance(e, click.ClickException):
            e.show()
            return e.exit_code
        raise
