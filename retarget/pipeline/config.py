"""The pipeline file: TOML -> one frozen configuration record per stage, validated.

A pipeline file is data (``tomllib``), never code. Every check that can be made before a
clip starts is made here: unknown keys (naming the valid ones), wrong types, missing
files, and -- once the skeletons the job will use are known -- unknown bones
(:func:`validate_for_skeletons`). Relative paths resolve against the pipeline file's own
folder and are stored absolute, so the record means the same thing in any process.
"""

from __future__ import annotations

import copy
import hashlib
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import ClassVar

from .. import contacts as contacts_mod
from .. import feet as feet_mod
from .. import transfer as transfer_mod
from ..clips import FORMATS
from ..errors import ConfigError, RetargetError
from ..ik.config import SolverConfig
from ..render.files import MAX_SIZE_PX, MIN_SIZE_PX
from ..ranges import FPS_RANGE, MAX_VALUE, METRES_PER_UNIT_RANGE
from ..settings import check_keys, check_record, from_table, keys_of, one_of, positive, resolve_path, rule, \
    setting, type_name, within
from ..stability import StabilityConfig

SECTIONS = ("input", "solver", "stability", "contacts", "feet", "obstacles", "retarget", "render", "output")
TABLE_SECTIONS = ("input", "solver", "stability", "feet", "retarget", "render", "output")
ARRAY_SECTIONS = ("contacts", "obstacles")
# Keys that hold file paths, per section: resolved against the pipeline file's folder.
PATH_KEYS = {"contacts": ("target_file",), "obstacles": ("mesh",), "retarget": ("skeleton",)}


@dataclass(frozen=True)
class InputConfig:
    """The ``[input]`` table.

    clips : absolute path of a folder of ``.amc`` and ``.bvh`` files or of one clip (None: give --clips)
    skeleton : absolute path of one ASF used for every AMC clip (None: pair each clip with
        ``SS.asf`` beside it, or the only ``.asf`` in its folder); a BVH clip has its own
    fps : [frames/s] frame rate of the AMC clips (AMC files do not store it; a BVH's
        ``Frame Time`` gives its own)
    metres_per_unit : [m per file unit] overrides ``0.0254 / :units length`` of the ASF
    bvh_metres_per_unit : [m per file unit] of the BVH clips; None guesses it per clip
        from the rest pose's height (``retarget.bvh_read.guess_units``, in report.json)
    """

    SECTION: ClassVar[str] = "input"

    clips: str | None = setting(None)  # resolved and checked by config_from_dict (they need the file's folder)
    skeleton: str | None = setting(None)
    fps: float = setting(120.0, rule(lambda v: math.isfinite(v) and v > 0, "must be a number > 0"),
                         within(*FPS_RANGE, "frames/s"))
    # outside the range, FK in metres could overflow
    metres_per_unit: float | None = setting(None, positive(), within(*METRES_PER_UNIT_RANGE, "m per file unit"))
    bvh_metres_per_unit: float | None = setting(None, positive(), within(*METRES_PER_UNIT_RANGE, "m per file unit"))

    def __post_init__(self):
        check_record(self)


@dataclass(frozen=True)
class OutputConfig:
    """The ``[output]`` table: how each clip's motion is written.

    format : "same" (BVH for a motion on a skeleton read from BVH, else AMC) | "amc" |
        "bvh" (see ``retarget.clips``)
    """

    SECTION: ClassVar[str] = "output"

    format: str = setting("same", one_of(FORMATS))

    def __post_init__(self):
        check_record(self)


def _listed(v) -> str:
    """``[640, 480]`` for a size given as a tuple too (the form a pipeline file writes it in)."""
    try:
        return repr(list(v))
    except TypeError:
        return repr(v)


@dataclass(frozen=True)
class RenderConfig:
    """The ``[render]`` table: offscreen previews of each solved clip.

    enabled : write previews (off when the table is absent)
    every : render every Nth frame
    size : (width, height) [pixels], each MIN_SIZE_PX..MAX_SIZE_PX (the CLI's ``--size`` range)
    video : also write preview.mp4
    """

    SECTION: ClassVar[str] = "render"

    enabled: bool = setting(False)
    every: int = setting(10, rule(lambda v: not v < 1, "must be an integer >= 1"))
    size: tuple = setting((640, 480), rule(
        lambda v: len(v) == 2 and all(not isinstance(x, bool) and isinstance(x, int) and MIN_SIZE_PX <= x <= MAX_SIZE_PX
                                      for x in v),
        f"must be [width, height], integers {MIN_SIZE_PX}..{MAX_SIZE_PX}", got=_listed))
    video: bool = setting(True)

    def __post_init__(self):
        check_record(self)


@dataclass(frozen=True)
class PipelineConfig:
    """A whole job's resolved configuration (picklable; sent to every worker).

    path : absolute path of the pipeline file; base_dir : its folder
    contacts, obstacles : the ``[[contacts]]`` / ``[[obstacles]]`` tables as plain dicts
        (file paths made absolute); their modules resolve them per clip
    feet, retarget : the stage records, or None when the table is absent
    raw : every table as given after path resolution, for the written pipeline.toml
    """

    path: str
    base_dir: str
    input: InputConfig
    solver: SolverConfig
    stability: StabilityConfig
    render: RenderConfig
    contacts: tuple = ()
    obstacles: tuple = ()
    feet: object | None = None
    retarget: object | None = None
    raw: dict = field(default_factory=dict, compare=False)
    output: OutputConfig = field(default_factory=lambda: OutputConfig())

    def contact_tables(self) -> list[dict]:
        return copy.deepcopy(list(self.contacts))

    def obstacle_tables(self) -> list[dict]:
        return copy.deepcopy(list(self.obstacles))

    @property
    def feet_on(self) -> bool:
        """True when ``[feet]`` asks for foot-plant cleanup."""
        return self.feet is not None and self.feet.enabled


# ------------------------------------------------------------------- checks
def check_numbers(data, path, key: str = "") -> None:
    """Raise ConfigError at the first number of parsed TOML ``data`` that is not finite or
    is larger than :data:`MAX_VALUE` in magnitude, naming its key (``contacts[0].target``)."""
    if isinstance(data, dict):
        for k, v in data.items():
            check_numbers(v, path, f"{key}.{k}" if key else str(k))
    elif isinstance(data, list):
        for i, v in enumerate(data):
            check_numbers(v, path, key if not isinstance(v, dict) else f"{key}[{i}]")
    elif isinstance(data, (int, float)) and not isinstance(data, bool):
        if not math.isfinite(data):
            raise ConfigError(key, f"must be a finite number, got {data!r}", value=data, path=path)
        if abs(data) > MAX_VALUE:
            raise ConfigError(key, f"{data!r} is out of range: no number in a pipeline file may exceed "
                              f"{MAX_VALUE:,.0f} in magnitude", value=data, path=path)


def _resolve(base: Path, value, key: str, path, must_exist=True) -> str:
    if not isinstance(value, str) or not value:
        raise ConfigError(key, f"must be a file path (a string), got {type_name(value)} {value!r}", value=value, path=path)
    p = resolve_path(base, value)
    if must_exist and not p.exists():
        raise ConfigError(key, f"no such file or folder: {p}", value=value, path=path)
    return str(p)


# ------------------------------------------------------------------- loading
def load_pipeline(path, clips_override=None) -> PipelineConfig:
    """Read and validate a pipeline file (everything that does not need a skeleton).

    ``clips_override`` (the ``--clips`` option, relative to the current folder) replaces
    ``[input] clips``. Raises ConfigError (CLI exit 2) naming the key and valid choices.
    """
    path = Path(path)
    if not path.is_file():
        raise ConfigError("pipeline", f"no such pipeline file: {path}", value=str(path))
    try:
        data = tomllib.loads(path.read_bytes().decode("utf-8"))
    except UnicodeDecodeError:
        raise ConfigError("pipeline", "not UTF-8 text, expected a TOML pipeline file", path=path) from None
    except tomllib.TOMLDecodeError as e:
        raise ConfigError("pipeline", f"invalid TOML: {e}", path=path) from None
    path = resolve_path(".", path)
    return config_from_dict(data, path.parent, path, clips_override)


def config_from_dict(data: dict, base_dir: Path, path=None, clips_override=None) -> PipelineConfig:
    """Validate parsed TOML ``data`` whose relative paths are relative to ``base_dir``."""
    base = Path(base_dir)
    check_keys(data, SECTIONS, path=path)
    for s in TABLE_SECTIONS:
        if s in data and not isinstance(data[s], dict):
            raise ConfigError(s, f"must be a table ([{s}]), got {type_name(data[s])}", value=data[s], path=path)
    for s in ARRAY_SECTIONS:
        if s in data and not (isinstance(data[s], list) and all(isinstance(t, dict) for t in data[s])):
            raise ConfigError(s, f"must be an array of tables ([[{s}]])", value=data[s], path=path)
    raw = copy.deepcopy(data)

    inp = dict(raw.get("input", {}))
    check_keys(inp, keys_of(InputConfig), "input", path=path)
    if clips_override is not None:
        p = resolve_path(".", clips_override)
        if not p.exists():
            raise ConfigError("--clips", f"no such file or folder: {p}", value=str(clips_override))
        inp["clips"] = str(p)
    elif "clips" in inp:
        inp["clips"] = _resolve(base, inp["clips"], "input.clips", path)
    if "skeleton" in inp:
        inp["skeleton"] = _resolve(base, inp["skeleton"], "input.skeleton", path)
        if not Path(inp["skeleton"]).is_file():
            raise ConfigError("input.skeleton", f"is a folder, expected an .asf file: {inp['skeleton']}", path=path)
    if "clips" in inp:
        c = Path(inp["clips"])
        if c.is_file() and c.suffix.lower() not in (".amc", ".bvh"):
            raise ConfigError("input.clips", f"expected a folder, an .amc or a .bvh file, got {c.name}", value=str(c),
                              path=path)
    raw["input"] = inp
    input_cfg = from_table(InputConfig, inp, path)
    solver = from_table(SolverConfig, raw.get("solver", {}), path)
    stability = from_table(StabilityConfig, raw.get("stability", {}), path)
    render = from_table(RenderConfig, raw.get("render", {}), path)
    output = from_table(OutputConfig, raw.get("output", {}), path)

    def resolved_tables(section: str) -> list:
        tables = []
        for i, t in enumerate(raw.get(section, [])):
            for k in PATH_KEYS[section]:
                if k in t:
                    t[k] = _resolve(base, t[k], f"{section}[{i}].{k}", path)
            tables.append(t)
        return tables

    contacts = resolved_tables("contacts")
    obstacles = resolved_tables("obstacles")
    if "retarget" in raw:
        for k in PATH_KEYS["retarget"]:
            if k in raw["retarget"]:
                raw["retarget"][k] = _resolve(base, raw["retarget"][k], f"retarget.{k}", path)

    feet = feet_mod.FeetConfig.from_table(raw["feet"], path) if "feet" in raw else None
    retarget = transfer_mod.RetargetConfig.from_table(raw["retarget"], base, path) if "retarget" in raw else None

    # every number of every section, after each key's own range (the more telling error)
    # and before any mesh or target file is loaded with them
    check_numbers(data, path)
    cfg = PipelineConfig(
        path=str(path) if path else "", base_dir=str(base), input=input_cfg, solver=solver,
        stability=stability, render=render, contacts=tuple(contacts), obstacles=tuple(obstacles),
        feet=feet, retarget=retarget, raw=raw, output=output,
    )
    if obstacles:
        build_obstacles(cfg)  # loads every mesh once: a bad file fails here, before any clip
    if contacts:
        # keys, types and target files now; bones once the skeletons are known
        try:
            contacts_mod.validate_contacts(cfg.contact_tables(), None, base)
        except ConfigError as e:
            raise e.at(path) from None
    return cfg


# The obstacles of the last job this process built (or was handed): validation, every
# clip's targets stage and the pool's workers share one set (obstacles_key -> tuple).
_obstacles_built: dict = {}


def obstacles_key(cfg: PipelineConfig) -> tuple:
    """What the job's obstacles depend on: the tables, where relative paths lead, and each
    mesh file's size and modification time (an edited mesh is loaded again)."""
    files = []
    for t in cfg.obstacles:
        if isinstance(t, dict) and isinstance(t.get("mesh"), str):
            path = resolve_path(cfg.base_dir, t["mesh"])
            try:
                st = path.stat()
                files.append((str(path), st.st_size, st.st_mtime_ns))
            except OSError:
                files.append((str(path), None, None))  # the build says what is wrong with it
    return (cfg.path, repr(cfg.obstacles), cfg.base_dir, tuple(files))


def build_obstacles(cfg: PipelineConfig) -> tuple:
    """The ``[[obstacles]]`` entries as Obstacle objects (metres, world), built once per
    process and job (:data:`_obstacles_built`)."""
    if not cfg.obstacles:
        return ()
    key = obstacles_key(cfg)
    if key in _obstacles_built:
        return _obstacles_built[key]
    from ..obstacles import obstacle_from_config  # here: a job without obstacles never loads their code

    out = []
    for i, t in enumerate(cfg.obstacle_tables()):
        try:
            out.append(obstacle_from_config(t, Path(cfg.base_dir), i))
        except ConfigError as e:
            raise e.at(cfg.path) from None
    preload_obstacles(cfg, tuple(out))
    return _obstacles_built[key]


def preload_obstacles(cfg: PipelineConfig, built: tuple) -> None:
    """Make ``built`` this process's obstacles of ``cfg`` (a pool worker is handed the
    parent's: vertex and face arrays, so it never imports trimesh or reads the files)."""
    _obstacles_built.clear()
    _obstacles_built[obstacles_key(cfg)] = tuple(built)


# ------------------------------------------------------------------- skeleton checks
def validate_for_skeletons(cfg: PipelineConfig, skeletons) -> None:
    """Check every bone the pipeline names against each skeleton the job will solve on.

    ``skeletons`` : iterable of Skeleton (with [retarget], the target skeleton). Raises
    ConfigError naming the key (``contacts[0].effector``) and the valid bones.
    """
    for sk in skeletons:
        if cfg.contacts:
            try:
                contacts_mod.validate_contacts(cfg.contact_tables(), sk, Path(cfg.base_dir))
            except ConfigError as e:
                raise e.at(cfg.path) from None
        if cfg.feet_on:
            try:
                cfg.feet.check_skeleton(sk)
            except ConfigError as e:
                raise e.at(cfg.path) from None


def file_sha256(path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


__all__ = [
    "InputConfig", "OutputConfig", "RenderConfig", "PipelineConfig", "load_pipeline", "config_from_dict",
    "validate_for_skeletons", "build_obstacles", "file_sha256", "RetargetError",
]
