"""``[[obstacles]]`` tables -> Obstacle objects, with every mistake named by key.

One entry holds exactly one shape key: ``mesh`` (a file trimesh loads, relative paths
against the pipeline's folder) or ``sphere``/``box``/``capsule``/``plane`` (inline
tables), plus ``threshold`` [m], ``repulsion``, ``name`` and ``clips`` (the clips it is
in, as for contacts: names or fnmatch patterns, default every clip); meshes also take
``translate`` [m], ``rotate`` (degrees, XYZ order: first x, then y, then z) and
``scale``, and ``engine``. See docs/contacts-obstacles.md.
"""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path

import numpy as np

from ..clips import applies_to, clip_patterns
from ..errors import ConfigError, ParseError
from ..rotations import euler_matrix
from .base import DEFAULT_THRESHOLD_M, REPULSIONS, Obstacle
from .mesh import ENGINES, load_mesh
from .primitives import Box, Capsule, Plane, Sphere

SHAPES = ("mesh", "sphere", "box", "capsule", "plane")
COMMON_KEYS = ("threshold", "repulsion", "name", "clips")
MESH_KEYS = ("translate", "rotate", "scale", "engine")
SHAPE_KEYS = {
    "sphere": {"center": "vec", "radius": "pos"},
    "box": {"center": "vec", "size": "vec", "rotate": "vec"},
    "capsule": {"a": "vec", "b": "vec", "radius": "pos"},
    "plane": {"point": "vec", "normal": "vec"},
}
REQUIRED = {"sphere": ("center", "radius"), "box": ("center", "size"), "capsule": ("a", "b", "radius"),
            "plane": ("point", "normal")}


def _number(key: str, value) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not np.isfinite(value):
        raise ConfigError(key, f"must be a finite number, got {value!r}", value=value)
    return float(value)


def _vector(key: str, value) -> np.ndarray:
    if not isinstance(value, (list, tuple)) or len(value) != 3:
        raise ConfigError(key, f"must be a list of 3 numbers, got {value!r}", value=value)
    return np.array([_number(f"{key}[{i}]", v) for i, v in enumerate(value)])


def _unknown(key: str, table: dict, valid) -> None:
    for k in table:
        if k not in valid:
            raise ConfigError(f"{key}.{k}", f"unknown key {k!r}; valid keys: {', '.join(valid)}",
                              value=k, choices=valid)


def rotation_from_degrees(key: str, value) -> np.ndarray:
    """(3, 3) rotation from ``rotate = [x, y, z]`` degrees, XYZ order (x applied first)."""
    return euler_matrix(np.radians(_vector(key, value)), "XYZ")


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
    valid = (shape,) + COMMON_KEYS + (MESH_KEYS if shape == "mesh" else ())
    _unknown(key, table, valid)
    common = {}
    if "threshold" in table:
        common["threshold"] = _number(f"{key}.threshold", table["threshold"])
        if common["threshold"] < 0:
            raise ConfigError(f"{key}.threshold", f"must be >= 0 [m], got {table['threshold']!r}",
                              value=table["threshold"])
    else:
        common["threshold"] = DEFAULT_THRESHOLD_M
    repulsion = table.get("repulsion", "bone")
    if repulsion not in REPULSIONS:
        raise ConfigError(f"{key}.repulsion", f"unknown value {repulsion!r}; choices: {', '.join(REPULSIONS)}",
                          value=repulsion, choices=REPULSIONS)
    common["repulsion"] = repulsion
    name = table.get("name")
    if name is not None and (not isinstance(name, str) or not name):
        raise ConfigError(f"{key}.name", f"must be a non-empty string, got {name!r}", value=name)
    clip_patterns(f"{key}.clips", table.get("clips"))  # checked here; obstacle_applies reads it
    if shape == "mesh":
        return _mesh(key, table, Path(base_dir), name, common)
    spec = table[shape]
    skey = f"{key}.{shape}"
    if not isinstance(spec, dict):
        raise ConfigError(skey, f"must be an inline table like {{ {', '.join(REQUIRED[shape])} = ... }}, got {spec!r}",
                          value=spec)
    _unknown(skey, spec, tuple(SHAPE_KEYS[shape]))
    for k in REQUIRED[shape]:
        if k not in spec:
            raise ConfigError(f"{skey}.{k}", f"missing; {shape} needs {', '.join(REQUIRED[shape])}")
    vals = {}
    for k, kind in SHAPE_KEYS[shape].items():
        if k in spec:
            vals[k] = _vector(f"{skey}.{k}", spec[k]) if kind == "vec" else _number(f"{skey}.{k}", spec[k])
            if kind == "pos" and vals[k] <= 0:
                raise ConfigError(f"{skey}.{k}", f"must be > 0 [m], got {spec[k]!r}", value=spec[k])
    label = name or f"{shape}{index}"
    if shape == "sphere":
        return Sphere(vals["center"], vals["radius"], name=label, **common)
    if shape == "box":
        if np.any(vals["size"] <= 0):
            raise ConfigError(f"{skey}.size", f"must be > 0 on every axis [m], got {spec['size']!r}",
                              value=spec["size"])
        R = rotation_from_degrees(f"{skey}.rotate", spec["rotate"]) if "rotate" in spec else np.eye(3)
        return Box(vals["center"], vals["size"], R, name=label, **common)
    if shape == "capsule":
        return Capsule(vals["a"], vals["b"], vals["radius"], name=label, **common)
    if not np.any(vals["normal"]):
        raise ConfigError(f"{skey}.normal", "must be non-zero", value=spec["normal"])
    return Plane(vals["point"], vals["normal"], name=label, **common)


def _mesh(key: str, table: dict, base_dir: Path, name, common):
    mkey = f"{key}.mesh"
    value = table["mesh"]
    if not isinstance(value, str) or not value:
        raise ConfigError(mkey, f"must be a file path, got {value!r}", value=value)
    path = Path(value)
    if not path.is_absolute():
        path = base_dir / path
    if not path.is_file():
        raise ConfigError(mkey, f"no such file: {path}", value=value)
    translate = _vector(f"{key}.translate", table["translate"]) if "translate" in table else np.zeros(3)
    rotate = _vector(f"{key}.rotate", table["rotate"]) if "rotate" in table else np.zeros(3)
    scale = table.get("scale", 1.0)
    if isinstance(scale, (list, tuple)):
        scale = _vector(f"{key}.scale", scale)
    else:
        scale = np.full(3, _number(f"{key}.scale", scale))
    if np.any(scale <= 0):
        raise ConfigError(f"{key}.scale", f"must be > 0 (a number or 3 numbers), got {table.get('scale')!r}",
                          value=table.get("scale"))
    engine = table.get("engine", "auto")
    if engine not in ENGINES:
        raise ConfigError(f"{key}.engine", f"unknown value {engine!r}; choices: {', '.join(ENGINES)}",
                          value=engine, choices=ENGINES)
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
