"""What a job writes: atomic JSON/TOML files, the per-clip completion marker, safe names.

Every file goes through :func:`retarget.atomic.atomic_write_bytes` (temp file, fsync,
rename), so a reader -- or a resumed job -- sees a whole file or none. A clip's marker
``OUT/<clip>/.done.json`` is written last; it holds the sha256 of the input AMC, the ASF
and the resolved configuration, the list of files the clip wrote and the clip's summary
record. A clip is complete when its marker matches and every listed file is there with
the size and sha256 the marker holds.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import os
import re
from pathlib import Path

from .. import clips as clips_mod
from ..atomic import atomic_write_bytes
from ..errors import ConfigError
from .config import PATH_KEYS, PipelineConfig, file_sha256
from .summary import ClipSummary

MARKER = ".done.json"
# 2: summaries carry the verdict (ok | review, warnings); 3: every output's size and sha256,
# and a configuration digest of only what applies to the clip. Older markers are redone.
MARKER_VERSION = 3
RESERVED = {"summary.json", "index.html"}
_UNSAFE = re.compile(r"[^A-Za-z0-9._-]+")


# ------------------------------------------------------------------- names and paths
def safe_name(stem: str) -> str:
    """A clip folder name from a clip's base name: only ``[A-Za-z0-9._-]``, no leading dot."""
    name = _UNSAFE.sub("_", stem).lstrip(".") or "clip"
    if name in RESERVED or name in (".", ".."):
        name = f"{name}_clip"
    return name[:120]


def inside(root: Path, path: Path) -> Path:
    """``path`` resolved, after checking it stays inside ``root`` (symlinks followed) and is
    not a symlink to a file (a write would land wherever that points)."""
    root_r = Path(root).resolve()
    path = Path(path)
    p = path.resolve()
    if p != root_r and root_r not in p.parents:
        via = f" through a symbolic link, to {p}" if p != path.absolute() else ""
        raise ConfigError("--out", f"refusing to write {path}{via}: it is outside the output folder {root_r}; "
                                   f"remove the link or point it inside")
    if path.is_symlink() and not p.is_dir():
        raise ConfigError("--out", f"refusing to write {path}: it is a symbolic link (to {os.readlink(path)}), "
                                   f"and outputs are never written through links to files; remove it")
    return p


# ------------------------------------------------------------------- JSON
def _jsonable(x):
    if isinstance(x, float):
        return x if math.isfinite(x) else None
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if hasattr(x, "item") and callable(x.item):  # numpy scalar
        return _jsonable(x.item())
    if hasattr(x, "tolist"):
        return _jsonable(x.tolist())
    return x


def json_bytes(obj) -> bytes:
    """Deterministic JSON (inf/NaN become null: JSON has no infinity)."""
    return (json.dumps(_jsonable(obj), indent=1, allow_nan=False) + "\n").encode("utf-8")


def write_json(path, obj) -> None:
    atomic_write_bytes(path, json_bytes(obj))


def report_bytes(report: dict) -> bytes:
    """report.json text: indented, but one line per frame (long clips stay readable)."""
    head = {k: v for k, v in report.items() if k != "frames"}
    text = json.dumps(_jsonable(head), indent=1, allow_nan=False)
    frames = report.get("frames", [])
    rows = _frame_rows(frames)
    if rows is None:
        rows = [json.dumps(_jsonable(f), allow_nan=False) for f in frames]
    return (text[:-2] + ',\n "frames": [\n  ' + ",\n  ".join(rows) + "\n ]\n}\n").encode("utf-8")


_JSON_WORDS = {None: "null", True: "true", False: "false"}


def _json_column(values: list) -> list | None:
    """Each value's text as ``json.dumps(_jsonable(v))`` writes it, for a column of one
    simple kind (ints, floats and None, strings, bools and None); None for anything else."""
    kinds = set(map(type, values))
    if kinds <= {int}:
        return list(map(int.__repr__, values))
    if kinds <= {float, int, type(None)} and int not in kinds:
        return [repr(v) if v is not None and math.isfinite(v) else "null" for v in values]
    if kinds <= {str}:
        memo = {v: json.dumps(v) for v in set(values)}  # the reasons repeat over a stretch of frames
        return list(map(memo.__getitem__, values))
    if kinds <= {bool, type(None)}:
        return list(map(_JSON_WORDS.__getitem__, values))
    return None


def _frame_rows(frames: list) -> list | None:
    """The per-frame lines of report.json column by column (a clip's rows share their keys
    and each column one kind of value): the same text as ``json.dumps`` of each row, without
    a Python call per value. None when the rows are not so regular (encoded row by row)."""
    if not frames or set(map(type, frames)) != {dict}:
        return None if frames else []
    keys = tuple(frames[0])
    if set(map(tuple, frames)) != {keys} or not all(isinstance(k, str) for k in keys):
        return None
    columns = []
    for k in keys:
        col = _json_column([f[k] for f in frames])
        if col is None:
            return None
        columns.append(col)
    template = "{" + ", ".join(json.dumps(k).replace("%", "%%") + ": %s" for k in keys) + "}"
    return [template % row for row in zip(*columns)]


# ------------------------------------------------------------------- TOML
_BARE = re.compile(r"^[A-Za-z0-9_-]+$")


def _key(k: str) -> str:
    return k if _BARE.match(k) else _string(k)


def _string(s: str) -> str:
    out = ['"']
    for c in s:
        if c == '"':
            out.append('\\"')
        elif c == "\\":
            out.append("\\\\")
        elif c == "\n":
            out.append("\\n")
        elif c == "\t":
            out.append("\\t")
        elif ord(c) < 0x20 or ord(c) == 0x7F:
            out.append(f"\\u{ord(c):04x}")
        else:
            out.append(c)
    out.append('"')
    return "".join(out)


def _value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, str):
        return _string(v)
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_value(x) for x in v if x is not None) + "]"
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{_key(k)} = {_value(x)}" for k, x in v.items() if x is not None) + " }"
    raise TypeError(f"cannot write {type(v).__name__} {v!r} as TOML")


def dumps_toml(data: dict) -> str:
    """TOML text for a dict of tables / arrays of tables (None values are left out).

    Top-level scalars come first, then ``[table]`` per dict and ``[[name]]`` per list of
    dicts; nested dicts inside a table are written inline. ``tomllib.loads`` of the
    result equals ``data`` with None values removed and tuples as lists.
    """
    head, body = [], []
    for k, v in data.items():
        if v is None:
            continue
        if isinstance(v, dict):
            body.append(f"\n[{_key(k)}]")
            body += [f"{_key(a)} = {_value(b)}" for a, b in v.items() if b is not None]
        elif isinstance(v, (list, tuple)) and v and all(isinstance(t, dict) for t in v):
            for t in v:
                body.append(f"\n[[{_key(k)}]]")
                body += [f"{_key(a)} = {_value(b)}" for a, b in t.items() if b is not None]
        else:
            head.append(f"{_key(k)} = {_value(v)}")
    return ("\n".join(head + body)).lstrip("\n") + "\n"


def _record(rec) -> dict:
    return {f.name: getattr(rec, f.name) for f in dataclasses.fields(rec) if f.init}


def resolved_dict(cfg: PipelineConfig, amc: str, asf: str, relative_to: Path | None = None,
                  clip: str | None = None) -> dict:
    """The configuration one clip ran with, every default filled in.

    Paths are absolute or, given ``relative_to`` (the folder the written pipeline.toml
    sits in), relative to it whenever the two share a folder below the filesystem root,
    so that the file can be run again from there. Given ``clip`` (its folder name), only
    what acts on that clip: the contacts and obstacles that apply to it (:func:`applies`;
    without their ``clips`` patterns, which did their work) and, with rendering off,
    ``[render]`` as ``enabled = false`` alone. So a clip's pipeline.toml, like its resume
    digest (:func:`config_sha256`), changes only when something that acts on it does.
    """
    def p(x):
        if x is None or relative_to is None:
            return x
        common = Path(os.path.commonpath([x, relative_to]))
        return x if common == Path(common.anchor) else os.path.relpath(x, relative_to)

    inp = _record(cfg.input)
    inp["clips"], inp["skeleton"] = p(amc), p(asf)
    out = {"input": inp, "solver": _record(cfg.solver), "stability": _record(cfg.stability)}
    for section in ("contacts", "obstacles"):
        tables = []
        for t in getattr(cfg, section):
            if clip is not None and not applies(t, clip):
                continue
            t = {k: v for k, v in t.items() if clip is None or k != "clips"}
            for k in PATH_KEYS[section]:
                if isinstance(t.get(k), str):
                    t[k] = p(t[k])
            tables.append(t)
        if tables:
            out[section] = tables
    if cfg.feet is not None:
        out["feet"] = _record(cfg.feet)
    if cfg.retarget is not None:
        r = cfg.retarget.to_table()
        for k in PATH_KEYS["retarget"]:
            if k in r:
                r[k] = p(str(r[k]))
        out["retarget"] = r
    out["render"] = _record(cfg.render) if cfg.render.enabled or clip is None else {"enabled": False}
    out["output"] = _record(cfg.output)
    return out


def applies(table: dict, clip: str | None) -> bool:
    """Whether a ``[[contacts]]`` or ``[[obstacles]]`` table acts on the clip named
    ``clip``, as the stages decide it (:func:`retarget.clips.applies_to` of its ``clips``
    patterns). ``clip=None``: every table applies."""
    return clip is None or clips_mod.applies_to(table.get("clips"), clip)


def referenced_files(cfg: PipelineConfig, clip: str | None = None) -> list[str]:
    """Files besides the clip and its ASF whose content changes a clip's result (of the
    tables that apply to ``clip``; None: of every table)."""
    files = []
    for section in ("contacts", "obstacles"):
        for t in getattr(cfg, section):
            if applies(t, clip):
                files += [t[k] for k in PATH_KEYS[section] if isinstance(t.get(k), str)]
    if cfg.retarget is not None:
        files += [str(getattr(cfg.retarget, k)) for k in PATH_KEYS["retarget"]
                  if getattr(cfg.retarget, k, None) is not None]
    return files


def config_sha256(cfg: PipelineConfig, amc: str, asf: str, clip: str | None = None) -> str:
    """Digest of what in the resolved configuration acts on the clip named ``clip``,
    including referenced files' content.

    Only :func:`resolved_dict` for ``clip`` counts (the contacts and obstacles that
    apply to it, without their ``clips`` patterns; ``[render]`` only when rendering is
    on) and the files it refers to: a change elsewhere does not redo the clip. The
    clip's own paths are left out (their content is hashed separately), so the same
    data found at a new place still counts as done. ``clip=None`` digests every table.
    """
    d = resolved_dict(cfg, None, None, clip=clip)
    h = hashlib.sha256(dumps_toml(d).encode("utf-8"))
    for f in referenced_files(cfg, clip):
        h.update(f.encode("utf-8") + b"\0" + (file_sha256(f).encode() if Path(f).is_file() else b"missing"))
    return h.hexdigest()


# ------------------------------------------------------------------- markers
def input_digests(cfg: PipelineConfig, amc: str, asf: str, clip: str | None = None) -> dict:
    """sha256 of the clip's AMC, its ASF and of the configuration that acts on ``clip``
    (the clip's folder name, which the ``clips`` patterns match)."""
    return {"amc_sha256": file_sha256(amc), "asf_sha256": file_sha256(asf),
            "config_sha256": config_sha256(cfg, amc, asf, clip)}


def output_record(path: Path) -> dict:
    """``{"size": bytes, "sha256": hex}`` of a written file, read back from disk."""
    return {"size": Path(path).stat().st_size, "sha256": file_sha256(path)}


def _matches(path: Path, record) -> bool:
    """Whether the file at ``path`` is the one ``record`` (:func:`output_record`) describes:
    the size first (a truncated file fails without being read), then the digest."""
    if not isinstance(record, dict) or not path.is_file() or path.is_symlink():
        return False
    try:
        return path.stat().st_size == record.get("size") and file_sha256(path) == record.get("sha256")
    except OSError:
        return False


def read_marker(clip_dir: Path, digests: dict) -> ClipSummary | None:
    """The summary stored in a clip's marker when the clip is complete, else None:
    the marker is of this version, its input digests equal ``digests``, every output
    it lists is on disk with its recorded size and sha256, and its summary reads back."""
    m = Path(clip_dir) / MARKER
    try:
        data = json.loads(m.read_bytes())
    except (OSError, ValueError):
        return None
    if not isinstance(data, dict) or data.get("version") != MARKER_VERSION:
        return None
    if any(data.get(k) != v for k, v in digests.items()):
        return None
    outputs = data.get("outputs")
    if not isinstance(outputs, dict) or not outputs:
        return None
    for f, record in outputs.items():
        if Path(f).is_absolute() or ".." in Path(f).parts:
            return None
        if not _matches(Path(clip_dir) / f, record):
            return None
    try:
        return ClipSummary.from_json(data.get("summary"))
    except ValueError:  # an edited marker: the clip is redone
        return None


def write_marker(clip_dir: Path, digests: dict, files: list[str], summary: ClipSummary) -> None:
    """The clip's marker, written last: the input digests, each output's
    :func:`output_record` (``files``: names relative to ``clip_dir``) and the summary."""
    outputs = {f: output_record(Path(clip_dir) / f) for f in sorted(files)}
    write_json(Path(clip_dir) / MARKER, {"version": MARKER_VERSION, **digests, "outputs": outputs,
                                         "summary": summary.marker_json()})


def remove_marker(clip_dir: Path) -> None:
    (Path(clip_dir) / MARKER).unlink(missing_ok=True)
