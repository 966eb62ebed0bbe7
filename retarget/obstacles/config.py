"""``[[obstacles]]`` tables -> Obstacle objects, with every mistake named by key.

One entry holds exactly one shape key: ``mesh`` (a file trimesh loads, relative paths
against the pipeline's folder) or ``sphere``/``box``/``capsule``/``plane`` (inline
tables), plus ``threshold`` [m], ``repulsion``, ``name`` and ``clips`` (the clips it is
in, as for contacts: names or fnmatch patterns, default every clip); meshes also take
``translate`` [m], ``rotate`` (degrees, XYZ order: first x, then y, then z) and
``scale``, and ``engine``. See docs/contacts-obstacles.md.
"""

from __future__ import annotations

import dataclasses
from functools import lru_cache
from pathlib import Path

import numpy as np

from ..clips import CLIP_PATTERNS, applies_to
from ..errors import ConfigError, ParseError
from ..rotations import euler_matrix
from ..settings import (Convert, Each, Rule, Setting, check_table, declared, finite, keys_of, nonempty_string,
                        one_of, resolve_path, rule, setting)
from .base import DEFAULT_THRESHOLD_M, EXTENT_M, LENGTH_M, NONZERO, REPULSIONS, THRESHOLD_M, Obstacle
from .mesh import ENGINES, load_mesh
from .primitives import Box, Capsule, Plane, Sphere

SHAPES = ("mesh", "sphere", "box", "capsule", "plane")


def _floats(v) -> np.ndarray:
    return np.array([float(x) for x in v])


#: [x, y, z]: three finite numbers, each checked as ``key[i]``, stored as a (3,) array
VECTOR = (rule(lambda v: isinstance(v, (list, tuple)) and len(v) == 3, "must be a list of 3 numbers"),
          Each(finite()))


def _vector(*rules, missing=None):
    return setting(dataclasses.MISSING if missing else None, *VECTOR, *rules, Convert(_floats),
                   missing=missing, optional=False)


def _length(missing):
    return setting(dataclasses.MISSING, finite(), LENGTH_M, Convert(float), missing=missing)


def _needs(shape: str, *keys: str) -> str:
    return f"missing; {shape} needs {', '.join(keys)}"


class SphereTable:
    """``sphere = { center, radius }`` [m]."""

    center: tuple = _vector(missing=_needs("sphere", "center", "radius"))
    radius: float = _length(_needs("sphere", "center", "radius"))


class BoxTable:
    """``box = { center, size, rotate }``: [m], [m] per axis, degrees (XYZ order)."""

    center: tuple = _vector(missing=_needs("box", "center", "size"))
    size: tuple = _vector(EXTENT_M, missing=_needs("box", "center", "size"))
    rotate: tuple | None = _vector()


class CapsuleTable:
    """``capsule = { a, b, radius }`` [m]: the segment a..b swept by a ball."""

    a: tuple = _vector(missing=_needs("capsule", "a", "b", "radius"))
    b: tuple = _vector(missing=_needs("capsule", "a", "b", "radius"))
    radius: float = _length(_needs("capsule", "a", "b", "radius"))


class PlaneTable:
    """``plane = { point, normal }`` [m]; the normal need not be unit length."""

    point: tuple = _vector(missing=_needs("plane", "point", "normal"))
    normal: tuple = _vector(NONZERO, missing=_needs("plane", "point", "normal"))


SHAPE_TABLES = {"sphere": SphereTable, "box": BoxTable, "capsule": CapsuleTable, "plane": PlaneTable}


class ObstacleTable:
    """The keys of every ``[[obstacles]]`` entry besides its one shape key."""

    threshold: float = setting(DEFAULT_THRESHOLD_M, finite(), THRESHOLD_M, convert=float)
    repulsion: str = setting("bone", one_of(REPULSIONS))
    name: str | None = setting(None, nonempty_string())
    clips: tuple | None = setting(None, CLIP_PATTERNS, convert=tuple)


class _Scale(Rule):
    """``scale``: one finite number, or a list of 3 (one per axis)."""

    def __init__(self):
        super().__init__(bool, "")

    def check(self, key: str, value) -> None:
        for r in VECTOR if isinstance(value, (list, tuple)) else (finite(),):
            r.check(key, value)


class MeshTable(ObstacleTable):
    """The keys of a ``mesh = "file"`` entry: placement of the file's vertices.

    translate [m], rotate [deg] (XYZ order: first x, then y, then z), scale (one number
    or one per axis), engine (``obstacles.mesh.ENGINES``)
    """

    translate: tuple | None = _vector()
    rotate: tuple | None = _vector()
    scale: float | tuple = setting(1.0, _Scale(), rule(lambda v: all(x > 0 for x in v) if isinstance(v, (list, tuple)) else v > 0,
                                                "must be > 0 (a number or 3 numbers)"),
                           Convert(lambda v: _floats(v) if isinstance(v, (list, tuple)) else np.full(3, float(v))))
    engine: str = setting("auto", one_of(ENGINES))


MESH_PATH = nonempty_string("must be a file path")


def rotation_from_degrees(key: str, value) -> np.ndarray:
    """(3, 3) rotation from ``rotate = [x, y, z]`` degrees, XYZ order (x applied first)."""
    return euler_matrix(np.radians(Setting(VECTOR, _floats).checked(key, value)), "XYZ")


def obstacle_from_config(table: dict, base_dir: Path, index: int) -> Obstacle:
    """One ``[[obstacles]]`` entry -> an Obstacle; a bad entry raises ConfigError(key="obstacles[i]....")."""
    key = f"obstacles[{index}]"
    if not isinstance(table, dict):
        raise ConfigError(key, f"must be a table, got {table!r}", value=table)
    shapes = [s for s in SHAPES if s in table]
    if len(shapes) != 1:
        got = ", ".join(shapes) if shapes else "none"
        raise ConfigError(key, f"needs exactly one of {', '.join(SHAPES)}; got {got}", choices=SHAPES)
    shape = shapes[0]
    entry = MeshTable if shape == "mesh" else ObstacleTable
    given = check_table(entry, table, key, valid=(shape,) + keys_of(entry))
    common = {"threshold": given.get("threshold", DEFAULT_THRESHOLD_M), "repulsion": given.get("repulsion", "bone")}
    name = given.get("name")
    if shape == "mesh":
        return _mesh(key, table, given, Path(base_dir), name, common)
    spec = table[shape]
    skey = f"{key}.{shape}"
    decl = SHAPE_TABLES[shape]
    if not isinstance(spec, dict):
        needs = [k for k, s in declared(decl).items() if s.missing]
        raise ConfigError(skey, f"must be an inline table like {{ {', '.join(needs)} = ... }}, got {spec!r}",
                          value=spec)
    vals = check_table(decl, spec, skey)
    label = name or f"{shape}{index}"
    if shape == "sphere":
        return Sphere(vals["center"], vals["radius"], name=label, **common)
    if shape == "box":
        R = euler_matrix(np.radians(vals["rotate"]), "XYZ") if "rotate" in vals else np.eye(3)
        return Box(vals["center"], vals["size"], R, name=label, **common)
    if shape == "capsule":
        return Capsule(vals["a"], vals["b"], vals["radius"], name=label, **common)
    return Plane(vals["point"], vals["normal"], name=label, **common)


def _mesh(key: str, table: dict, given: dict, base_dir: Path, name, common):
    mkey = f"{key}.mesh"
    value = table["mesh"]
    MESH_PATH.check(mkey, value)
    path = resolve_path(base_dir, value)
    if not path.is_file():
        raise ConfigError(mkey, f"no such file: {path}", value=value)
    translate, rotate = given.get("translate", np.zeros(3)), given.get("rotate", np.zeros(3))
    scale, engine = given.get("scale", np.full(3, 1.0)), given.get("engine", "auto")
    try:
        return _load_cached(str(path.resolve()), path.stat().st_mtime_ns, tuple(translate), tuple(rotate),
                            tuple(scale), name or path.stem, common["threshold"], common["repulsion"], engine)
    except (ParseError, ValueError) as err:  # load_mesh words every failure of the file as a ParseError
        raise ConfigError(mkey, f"cannot load {path.name}: {getattr(err, 'message', err)}", value=value) from None


@lru_cache(maxsize=32)
def _load_cached(path, mtime_ns, translate, rotate, scale, name, threshold, repulsion, engine):
    # Keyed by the file's modification time, so an edited file is reloaded.
    R = euler_matrix(np.radians(rotate), "XYZ")
    return load_mesh(path, translate=translate, rotation=R, scale=np.array(scale), name=name,
                     threshold=threshold, repulsion=repulsion, engine=engine)


def obstacle_applies(table: dict, clip: str) -> bool:
    """Whether a validated ``[[obstacles]]`` entry is in the clip named ``clip`` (its
    ``clips`` patterns, fnmatch on the clip's base name; no ``clips``: every clip; an
    empty ``clip``: every entry)."""
    return applies_to(table.get("clips"), clip)


def obstacles_from_config(tables, base_dir: Path, clip: str = "") -> list[Obstacle]:
    """Every ``[[obstacles]]`` entry (a list of tables) -> Obstacles, validated in order;
    given ``clip``, only the entries whose ``clips`` take it (every entry is still validated)."""
    if not isinstance(tables, (list, tuple)):
        raise ConfigError("obstacles", "must be an array of tables ([[obstacles]])", value=tables)
    built = [obstacle_from_config(t, base_dir, i) for i, t in enumerate(tables)]
    return [o for o, t in zip(built, tables) if obstacle_applies(t, clip)]
