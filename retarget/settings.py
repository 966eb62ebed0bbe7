"""Configuration records: each field declares its rules, one function checks them all.

Every table of a pipeline file is read into a frozen dataclass (``SolverConfig``,
``FeetConfig``, ...) or checked entry by entry (``[[contacts]]``, ``[[obstacles]]``,
declared by plain classes: ``contacts.ContactTable``, ``obstacles.config.SphereTable``).
Each field is made with :func:`setting`: its default and the :class:`Rule` s its value
must pass, in order, plus how an accepted value is stored (``convert``, e.g. ``float``).

- :func:`check_record` (called by a record's ``__post_init__``) checks every field and
  raises ConfigError at the first rule a value fails, keyed ``section.field``;
- :func:`check_table` checks the keys a TOML table gives against a declaration (the
  entries of ``[[contacts]]`` and ``[[obstacles]]``, whose meaning depends on the keys
  present), with the unknown-key check (:func:`check_keys`) and missing keys;
- :func:`from_table` builds a record from its TOML table (keys, TOML types, the record's
  own rules) and attaches the pipeline file to any error (``ConfigError.at``);
- :func:`resolve_path` is the one rule for relative paths (against the pipeline file's
  folder).

A rule is data: a test and the sentence that says what the value must be, so every
message is written once, beside the value it is about. This module imports nothing
heavy: a record's rules run when it is built, before any clip starts.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import numbers
import os
from pathlib import Path
from typing import Callable, Mapping

from .errors import ConfigError

#: The key of a field's :class:`Setting` in its dataclass metadata.
SETTING = "setting"

#: How the unknown-key check words its message (``{key}``: the key given, ``{valid}``:
#: the valid keys); each table keeps the wording its users and docs know.
UNKNOWN_KEY = "unknown key; valid keys: {valid}"
UNKNOWN_KEY_NAMED = "unknown key {key!r}; valid keys: {valid}"
UNKNOWN_KEY_LISTED = "unknown key; keys: {valid}"


def type_name(value) -> str:
    """How a TOML value's type is named in messages ("an integer", "a table", ...)."""
    return {bool: "a boolean", int: "an integer", float: "a number", str: "a string",
            list: "an array", dict: "a table"}.get(type(value), type(value).__name__)


class Rule:
    """One condition on a value: ``test(value)`` is true when the value is fine.

    template : the message when it is not, ``{got}`` standing for ``got(value)``
        (e.g. ``"must be > 0, got {got}"``)
    choices : the valid alternatives, for the error's ``choices`` field
    A test that raises TypeError or ValueError (a value of the wrong type) fails.
    """

    # plain classes, not dataclasses: a dataclass costs ~0.5 ms to create, and these
    # modules load before a run's first clip
    __slots__ = ("test", "template", "got", "choices")

    def __init__(self, test: Callable[[object], bool], template: str, got: Callable[[object], str] = repr,
                 choices=None):
        self.test, self.template, self.got = test, template, got
        self.choices = None if choices is None else tuple(choices)

    def apply(self, key: str, value):
        """``value`` when it passes this rule (a :class:`Convert` returns it converted)."""
        self.check(key, value)
        return value

    def passes(self, value) -> bool:
        try:
            return bool(self.test(value))
        except (TypeError, ValueError):
            return False

    def message(self, value) -> str:
        """What ``value`` must be, e.g. ``must be > 0 [m], got -1``."""
        return self.template.replace("{got}", self.got(value))

    def check(self, key: str, value) -> None:
        """Raise ConfigError(key) when ``value`` fails this rule."""
        if not self.passes(value):
            raise ConfigError(key, self.message(value), value=value, choices=self.choices)


class Each(Rule):
    """``rules`` applied to every item of a sequence, each keyed ``key[i]``."""

    __slots__ = ("rules",)

    def __init__(self, *rules: Rule):
        super().__init__(bool, "")
        self.rules = rules

    def check(self, key: str, value) -> None:
        for i, v in enumerate(value):
            for r in self.rules:
                r.check(f"{key}[{i}]", v)


class Convert(Rule):
    """Not a check: the rules after it see ``convert(value)`` (and so do their messages)."""

    __slots__ = ("convert",)

    def __init__(self, convert: Callable = float):
        super().__init__(bool, "")
        self.convert = convert

    def apply(self, key: str, value):
        return self.convert(value)


def rule(test, must: str, got=repr, choices=None) -> Rule:
    """A rule worded ``{must}, got {value!r}``."""
    return Rule(test, f"{must}, got {{got}}", got, None if choices is None else tuple(choices))


# ------------------------------------------------------------------- common rules
def is_real(v) -> bool:
    """A number that is not a boolean (TOML's true is no number)."""
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def is_whole(v) -> bool:
    """An integer that is not a boolean (numpy integers too: library callers pass them)."""
    return isinstance(v, numbers.Integral) and not isinstance(v, bool)


def real(must: str = "must be a number") -> Rule:
    """A finite number (not a boolean)."""
    return rule(lambda v: is_real(v) and math.isfinite(v), must)


def positive(must: str = "must be a number > 0") -> Rule:
    """A finite number > 0 (not a boolean), in one rule: one message for all three."""
    return rule(lambda v: is_real(v) and math.isfinite(v) and v > 0, must)


def finite() -> Rule:
    return real("must be a finite number")


def integer(must: str = "must be an integer") -> Rule:
    return rule(lambda v: isinstance(v, int) and not isinstance(v, bool), must)


def boolean() -> Rule:
    return rule(lambda v: isinstance(v, bool), "must be true or false")


def above(limit: float, unit: str = "") -> Rule:
    return rule(lambda v: v > limit, f"must be > {limit:g}{unit}")


def at_least(limit: float, unit: str = "", worded: bool = False, or_zero: bool = False) -> Rule:
    """``must be >= 0``, or worded: ``must be at least 0.001 [m]`` (``or_zero``: 0 passes too)."""
    if not worded:
        return rule(lambda v: v >= limit, f"must be >= {limit:g}{unit}")
    return rule(lambda v: v >= limit or (or_zero and v == 0),
                f"must be at least {limit:g}{unit}{' (or 0)' if or_zero else ''}")


def at_most(limit: float, unit: str = "", fmt: str = "g") -> Rule:
    """``must be at most 2``, ``... 10 [m]``, ``... 100,000 frames`` (``fmt`` formats the limit)."""
    return rule(lambda v: v <= limit, f"must be at most {limit:{fmt}}{unit}")


def within(lo: float, hi: float, unit: str) -> Rule:
    """``must be {lo} to {hi} [unit]``, both ends included."""
    return rule(lambda v: lo <= v <= hi, f"must be {lo:g} to {hi:g} [{unit}]")


def one_of(choices) -> Rule:
    """The value is one of ``choices``: ``unknown value 'x'; choices: a, b``."""
    choices = tuple(choices)
    return Rule(lambda v: v in choices, f"unknown value {{got}}; choices: {', '.join(choices)}", choices=choices)


def nonempty_string(must: str = "must be a non-empty string") -> Rule:
    return rule(lambda v: isinstance(v, str) and v != "", must)


# ------------------------------------------------------------------- fields
class Setting:
    """What a field declares: its rules, how an accepted value is stored, and, for a
    key a table must give, the message when it is missing.

    optional : None passes unchecked, as "not given"
    """

    __slots__ = ("rules", "convert", "optional", "missing")

    def __init__(self, rules=(), convert=None, optional: bool = False, missing: str | None = None):
        self.rules, self.convert, self.optional, self.missing = tuple(rules), convert, optional, missing

    def checked(self, key: str, value):
        """``value`` after every rule (ConfigError(key) at the first it fails), converted."""
        if value is None and self.optional:
            return None
        for r in self.rules:
            value = r.apply(key, value)
        return value if self.convert is None else self.convert(value)


def setting(default=dataclasses.MISSING, *rules: Rule, convert=None, factory=dataclasses.MISSING,
            missing: str | None = None, optional: bool | None = None):
    """A dataclass field whose value must pass ``rules`` (in order); ``convert`` stores
    an accepted value (``float``, ``tuple``); ``missing`` words the error for a table
    that lacks a required key (no default); ``optional``: None passes unchecked (by
    default when the default is None; False: a key given as None is checked)."""
    optional = default is None if optional is None else optional
    meta = {SETTING: Setting(tuple(rules), convert, optional, missing)}
    if factory is not dataclasses.MISSING:
        return dataclasses.field(default_factory=factory, metadata=meta)
    return dataclasses.field(default=default, metadata=meta)


@functools.lru_cache(maxsize=None)
def declared(cls) -> dict:
    """Field name -> :class:`Setting` of a record (a dataclass) or of a table declaration
    (a plain class whose attributes are :func:`setting` s, base classes' first), in order."""
    if dataclasses.is_dataclass(cls):
        return {f.name: f.metadata[SETTING] for f in dataclasses.fields(cls) if SETTING in f.metadata}
    return {k: v.metadata[SETTING] for c in reversed(cls.__mro__) for k, v in vars(c).items()
            if isinstance(v, dataclasses.Field) and SETTING in v.metadata}


def keys_of(cls) -> tuple:
    """The keys a TOML table of ``cls`` may hold: its fields, in order."""
    if dataclasses.is_dataclass(cls):
        return tuple(f.name for f in dataclasses.fields(cls) if f.init)
    return tuple(declared(cls))


def check_record(record) -> None:
    """Check every declared field of a frozen dataclass (from its ``__post_init__``) and
    store the converted values; ConfigError keyed ``SECTION.field`` (the record's
    ``SECTION`` class attribute: ``solver``, ``feet``, ...)."""
    section = type(record).SECTION
    for name, s in declared(type(record)).items():
        value = getattr(record, name)
        new = s.checked(f"{section}.{name}", value)
        if new is not value:
            object.__setattr__(record, name, new)


def check_keys(table: Mapping, valid, key: str = "", wording: str = UNKNOWN_KEY, path=None) -> None:
    """ConfigError for the first key of ``table`` not in ``valid``, listing the valid keys.

    key : the table's own key (``feet``, ``contacts[0]``; "" for the file's top level)
    wording : :data:`UNKNOWN_KEY` or one of its variants
    """
    valid = tuple(valid)
    for k in table:
        if k not in valid:
            raise ConfigError(f"{key}.{k}" if key else k, wording.format(key=k, valid=", ".join(valid)),
                              value=k, choices=valid, path=path)


def check_table(cls, table: Mapping, key: str, valid=None, wording: str = UNKNOWN_KEY_NAMED) -> dict:
    """Check the keys ``table`` gives against the declaration ``cls`` (a dataclass of
    :func:`setting` fields): unknown keys (``valid``: defaults to ``cls``'s keys), then
    missing required keys, then each given value, in field order.

    returns : key -> converted value, for the keys given (absent keys are not checked;
        None, where a field's default is None, counts as not given)
    """
    check_keys(table, keys_of(cls) if valid is None else valid, key, wording)
    fields = declared(cls)
    for name, s in fields.items():
        if s.missing is not None and name not in table:
            raise ConfigError(f"{key}.{name}", s.missing)
    given = {name: s.checked(f"{key}.{name}", table[name]) for name, s in fields.items() if name in table}
    return {k: v for k, v in given.items() if v is not None}


# ------------------------------------------------------------------- TOML tables
class TableForm:
    """How a record's TOML table is read.

    toml_types : check each value against its field default's type first ("must be an
        integer, got a string 'x'") and store numbers as floats where the default is one
    not_table : the message for a value that is not a table (``{section}``, ``{kind}``,
        ``{table}``); unknown : the unknown-key wording
    """

    __slots__ = ("toml_types", "not_table", "unknown")

    def __init__(self, toml_types: bool = True, not_table: str = "must be a table ([{section}]), got {kind}",
                 unknown: str = UNKNOWN_KEY):
        self.toml_types, self.not_table, self.unknown = toml_types, not_table, unknown


def from_table(cls, table, path=None):
    """Build the record ``cls`` from one TOML table: its keys, their TOML types, then the
    record's own rules; every ConfigError names the pipeline file ``path``.

    cls : a record with a ``SECTION`` (its key) and optionally a ``TABLE``
        (:class:`TableForm`, default ``TableForm()``) class attribute
    """
    section = cls.SECTION
    form = getattr(cls, "TABLE", TableForm())
    if not isinstance(table, Mapping):
        raise ConfigError(section, form.not_table.format(section=section, kind=type_name(table), table=table),
                          value=table, path=path)
    check_keys(table, keys_of(cls), section, form.unknown, path)
    kw = dict(table)
    if form.toml_types:
        defaults = {f.name: _default(f) for f in dataclasses.fields(cls)}
        kw = {k: _toml_type(f"{section}.{k}", v, defaults[k], path) for k, v in table.items()}
    for name, s in declared(cls).items():
        if s.missing is not None and name not in kw:
            raise ConfigError(f"{section}.{name}", s.missing, path=path)
    try:
        return cls(**kw)
    except ConfigError as e:
        raise e.at(path) from None
    except (TypeError, ValueError) as e:
        raise ConfigError(section, str(e), path=path) from None


def _default(f):
    if f.default is not dataclasses.MISSING:
        return f.default
    return f.default_factory() if f.default_factory is not dataclasses.MISSING else None


def _toml_type(key: str, value, default, path):
    """``value`` checked against the type of the field's default (lists become tuples)."""
    def bad(want):
        raise ConfigError(key, f"must be {want}, got {type_name(value)} {value!r}", value=value, path=path)

    if isinstance(default, bool):
        if not isinstance(value, bool):
            bad("true or false")
    elif isinstance(default, int):
        if not is_real(value) or not isinstance(value, int):
            bad("an integer")
    elif isinstance(default, float):
        if not is_real(value):
            bad("a number")
        return float(value)
    elif isinstance(default, str):
        if not isinstance(value, str):
            bad("a string")
    elif isinstance(default, tuple):
        if not isinstance(value, (list, tuple)):
            bad(f"an array like {list(default)!r}")
        if default:
            for v in value:
                _toml_type(key, v, default[0], path)
        return tuple(value)
    return value


# ------------------------------------------------------------------- paths
def resolve_path(base, value) -> Path:
    """Where a path of a pipeline file leads: ``value`` (``~`` expanded) against the
    folder ``base`` unless absolute, made absolute and normalised (symlinks are kept, so
    a clip folder of links stays as named)."""
    return Path(os.path.abspath(Path(base) / Path(value).expanduser()))
