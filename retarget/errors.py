"""The exception hierarchy: one root, a few subclasses that carry their data as fields.

The fields let a batch report use an error without parsing its text; a configuration
record's messages are declared with its fields (``retarget.settings``).
"""

from __future__ import annotations

from pathlib import Path


class RetargetError(Exception):
    """Root of every error this package raises on purpose."""


class ParseError(RetargetError):
    """A file could not be read: names the file, the 1-based line and what was wrong.

    ``str(err)`` is the one-line form ``FILE:LINE: message`` that the CLI prints.
    """

    def __init__(self, path: str | Path | None, line: int | None, message: str):
        self.path = None if path is None else str(path)
        self.line = line
        self.message = message
        super().__init__(self._render())

    def _render(self) -> str:
        where = Path(self.path).name if self.path else "<text>"
        if self.line is not None:
            where = f"{where}:{self.line}"
        return f"{where}: {self.message}"


class ConfigError(RetargetError):
    """A pipeline or command-line setting is invalid.

    ``key`` is the dotted key (``solver.method``), ``value`` what was given and
    ``choices`` the valid alternatives when there is a closed set.
    """

    def __init__(self, key: str, message: str, value=None, choices=None, path=None):
        self.key = key
        self.value = value
        self.choices = tuple(choices) if choices is not None else None
        self.path = None if path is None else str(path)
        self.message = message
        prefix = f"{Path(self.path).name}: " if self.path else ""
        super().__init__(f"{prefix}{key}: {message}")

    def at(self, path) -> "ConfigError":
        """This error (key, message, value, choices kept) naming the file ``path``
        instead (None or "": no file), for ``raise err.at(path) from None`` where a
        table's check meets the pipeline file it came from."""
        return type(self)(self.key, self.message, self.value, self.choices, path or None)


class SkeletonError(RetargetError):
    """A request does not fit the skeleton (unknown bone, start not an ancestor, ...)."""

    def __init__(self, message: str, bone: str | None = None, choices=None):
        self.bone = bone
        self.choices = tuple(choices) if choices is not None else None
        super().__init__(message)


def choices_text(choices, limit: int = 40) -> str:
    """Render valid choices for an error message, e.g. ``lhand, lradius, ...``."""
    items = list(choices)
    text = ", ".join(str(c) for c in items[:limit])
    if len(items) > limit:
        text += f", ... ({len(items)} in all)"
    return text


def unknown_bone(bone: str, names, what: str = "bone") -> SkeletonError:
    """The standard error for a bone name the skeleton lacks."""
    return SkeletonError(
        f"unknown {what} {bone!r}; bones: {choices_text(names)}", bone=bone, choices=names
    )
