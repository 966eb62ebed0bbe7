"""Upper bounds in the pipeline validator (issue 20.4): the render size as the CLI's,
meshes refused above a face count before any index is built, one place that turns any
mesh-loading failure into a one-line error naming the file, and a target CSV that is
not UTF-8."""

from __future__ import annotations

import json
import struct
import zipfile
from pathlib import Path

import numpy as np
import pytest
import trimesh

from retarget.errors import ConfigError, ParseError
from retarget.obstacles import mesh as mesh_mod
from retarget.obstacles import obstacle_from_config
from retarget.obstacles.mesh import MAX_FACES, load_mesh
from retarget.pipeline import config_from_dict
from retarget.render.preview import MAX_SIZE_PX, MIN_SIZE_PX, render_preview

ROOT = Path(__file__).resolve().parents[1]


# ---------------------------------------------------------------------------- render size
@pytest.mark.parametrize("size", [[100000, 100000], [8193, 480], [640, 15], [640, 480, 3]])
def test_render_size_has_the_cli_range(size, tmp_path):
    with pytest.raises(ConfigError) as err:
        config_from_dict({"render": {"enabled": True, "size": size}}, tmp_path, tmp_path / "job.toml")
    assert err.value.key == "render.size"
    assert f"integers {MIN_SIZE_PX}..{MAX_SIZE_PX}" in str(err.value)


def test_render_size_ends_pass(tmp_path):
    cfg = config_from_dict({"render": {"size": [MAX_SIZE_PX, MIN_SIZE_PX]}}, tmp_path)
    assert cfg.render.size == (8192, 16)


def test_cli_size_and_the_library_share_the_range():
    import typer

    from retarget.cli.render import parse_size

    assert parse_size("8192x16") == (8192, 16)
    with pytest.raises((SystemExit, typer.Exit)):
        parse_size("8193x480")
    with pytest.raises(ConfigError, match=r"^size: width and height must be 16\.\.8192 px, got 100000x100000$"):
        render_preview(None, None, Path("unused"), size=(100000, 100000))  # refused before any GL


# ---------------------------------------------------------------------------- mesh limits
def _binary_stl_header(n_triangles: int, body: bytes = b"") -> bytes:
    return b"\0" * 80 + struct.pack("<I", n_triangles) + body


def _no_trimesh_load(monkeypatch):
    def refuse(*a, **kw):
        raise AssertionError("trimesh.load must not be reached")

    monkeypatch.setattr(trimesh, "load", refuse)


def test_a_binary_stl_declaring_5m_triangles_is_refused_from_its_header(tmp_path, monkeypatch):
    p = tmp_path / "huge.stl"
    p.write_bytes(_binary_stl_header(5_000_000, b"\1" * 500))  # 584 bytes claiming 250 MB of triangles
    _no_trimesh_load(monkeypatch)
    with pytest.raises(ParseError) as err:
        load_mesh(p)
    assert str(err.value) == "huge.stl: binary STL declares 5,000,000 triangles: at most 2,000,000 per mesh"


def test_a_zipped_stl_of_5m_triangles_is_refused_before_unpacking(tmp_path, monkeypatch):
    p = tmp_path / "bomb.zip"
    with zipfile.ZipFile(p, "w", zipfile.ZIP_DEFLATED) as z:
        z.writestr("table.stl", _binary_stl_header(5_000_000, b"\0" * 50 * 20_000))
    assert p.stat().st_size < 20_000  # the case in small: a few KB that claim 250 MB
    _no_trimesh_load(monkeypatch)
    with pytest.raises(ParseError, match=r"^bomb\.zip: binary STL \(table\.stl\) declares 5,000,000 triangles"):
        load_mesh(p)


def test_an_stl_named_solid_with_the_binary_size_is_still_counted(tmp_path, monkeypatch):
    # SolidWorks writes binary STL headers starting "solid": the size tells them apart
    monkeypatch.setattr(mesh_mod, "MAX_FACES", 2)
    p = tmp_path / "sw.stl"
    p.write_bytes(b"solid part".ljust(80, b" ") + struct.pack("<I", 3) + b"\0" * 150)
    with pytest.raises(ParseError, match="binary STL declares 3 triangles: at most 2 per mesh"):
        load_mesh(p)


def test_faces_after_loading_are_checked_before_any_index(tmp_path, monkeypatch):
    trimesh.creation.icosphere(subdivisions=1).export(tmp_path / "ball.obj")  # 80 faces, OBJ: no header count
    monkeypatch.setattr(mesh_mod, "MAX_FACES", 79)  # a test-only limit just under the mesh

    def no_index(*a, **kw):
        raise AssertionError("no index may be built for a refused mesh")

    monkeypatch.setattr(mesh_mod, "_build_index", no_index)
    with pytest.raises(ParseError) as err:
        load_mesh(tmp_path / "ball.obj")
    assert str(err.value) == "ball.obj: 80 triangles: at most 79 per mesh"
    with pytest.raises(ValueError, match="80 triangles, at most 79 per mesh"):  # a Mesh made in code too
        mesh_mod.from_trimesh(trimesh.creation.icosphere(subdivisions=1))
    monkeypatch.setattr(mesh_mod, "MAX_FACES", 80)
    assert len(load_mesh(tmp_path / "ball.obj").faces) == 80


def test_a_file_above_the_byte_limit_is_refused_unread(tmp_path, monkeypatch):
    trimesh.creation.box().export(tmp_path / "box.ply")
    monkeypatch.setattr(mesh_mod, "MAX_FILE_BYTES", 100)
    _no_trimesh_load(monkeypatch)
    with pytest.raises(ParseError, match=r"^box\.ply: [\d,]+ bytes: a mesh file may hold at most 100$"):
        load_mesh(tmp_path / "box.ply")


def test_vertices_placed_too_far_are_refused(tmp_path):
    trimesh.creation.box().export(tmp_path / "box.obj")
    with pytest.raises(ParseError, match=r"^box\.obj: mesh 'box': a vertex lies 2000000000\.5 m from the origin "
                                         r"on an axis: at most 1,000,000,000 m$"):
        load_mesh(tmp_path / "box.obj", translate=(0.0, 2e9, 0.0))


# ---------------------------------------------------------------------------- mesh failures
def _glb_with_a_bad_accessor() -> bytes:
    gltf = {"asset": {"version": "2.0"}, "buffers": [{"byteLength": 12}],
            "bufferViews": [{"buffer": 0, "byteLength": 12}],
            "accessors": [{"bufferView": 0, "componentType": 5126, "count": 1000, "type": "VEC3"}],  # 12 bytes hold 1
            "meshes": [{"primitives": [{"attributes": {"POSITION": 0}}]}], "nodes": [{"mesh": 0}],
            "scenes": [{"nodes": [0]}], "scene": 0}
    j = json.dumps(gltf).encode()
    j += b" " * (-len(j) % 4)
    b = b"\0" * 12
    return (struct.pack("<4sII", b"glTF", 2, 12 + 8 + len(j) + 8 + len(b)) + struct.pack("<I4s", len(j), b"JSON") + j
            + struct.pack("<I4s", len(b), b"BIN\0") + b)


BAD_MESHES = [
    ("corrupt.stl", _binary_stl_header(1000, b"\1" * 100), "corrupt.stl: "),
    ("accessor.glb", _glb_with_a_bad_accessor(), "accessor.glb: not a mesh trimesh can read (ValueError: "),
    ("noext", b"solid x\nendsolid x\n", "noext: no file extension: the format is told by the extension; formats: "),
    ("table.foo", b"hello", "table.foo: unknown mesh format '.foo'"),
    ("short.obj", b"v 1 2\nf 1 2 3\n", "short.obj: not a mesh trimesh can read (IndexError: "),
    ("half.ply", b"ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nend_header\n1\n",
     "half.ply: not a mesh trimesh can read (KeyError: "),
    ("empty.ply", b"", "empty.ply: not a mesh trimesh can read (ValueError: "),
    ("junk.zip", b"PK not really", "junk.zip: not a zip archive"),
]


@pytest.mark.parametrize("name,data,start", BAD_MESHES, ids=[b[0] for b in BAD_MESHES])
def test_every_mesh_failure_is_one_line_naming_the_file(name, data, start, tmp_path):
    (tmp_path / name).write_bytes(data)
    with pytest.raises(ParseError) as err:
        load_mesh(tmp_path / name)
    text = str(err.value)
    assert text.startswith(start) and "\n" not in text and len(text) < 300
    assert str(tmp_path) not in text  # the file's name, not this machine's folders
    with pytest.raises(ConfigError) as cfg_err:  # and through the pipeline's key
        obstacle_from_config({"mesh": name}, tmp_path, 2)
    assert cfg_err.value.key == "obstacles[2].mesh"
    assert str(cfg_err.value).startswith(f"obstacles[2].mesh: cannot load {name}: ")


def test_any_exception_of_the_reader_is_caught(tmp_path, monkeypatch):
    trimesh.creation.box().export(tmp_path / "box.obj")

    class Odd(Exception):
        pass

    def boom(*a, **kw):
        raise Odd("reader fell over\non two lines")

    monkeypatch.setattr(trimesh, "load", boom)
    with pytest.raises(ParseError) as err:
        load_mesh(tmp_path / "box.obj")
    assert str(err.value) == "box.obj: not a mesh trimesh can read (Odd: reader fell over on two lines)"


def test_a_bad_mesh_is_a_pipeline_error_before_any_clip(tmp_path):
    (tmp_path / "t.glb").write_bytes(_glb_with_a_bad_accessor())
    with pytest.raises(ConfigError) as err:
        config_from_dict({"obstacles": [{"mesh": "t.glb"}]}, tmp_path, tmp_path / "job.toml")
    assert str(err.value).startswith("job.toml: obstacles[0].mesh: cannot load t.glb: not a mesh trimesh can read")


def test_good_meshes_still_load():
    ball = load_mesh(ROOT / "data" / "obstacles" / "ball.stl")
    table = load_mesh(ROOT / "data" / "obstacles" / "table.obj")
    assert len(ball.faces) > 0 and len(table.faces) > 0 and len(ball.faces) <= MAX_FACES
    assert np.isfinite(ball.vertices).all()


# ---------------------------------------------------------------------------- target CSV
def test_a_target_csv_that_is_not_utf8_is_one_line(tmp_path):
    (tmp_path / "t.csv").write_bytes(b"frame,x,y,z\n0,0.1,0.2,0.3\n1,0.1,0.2,\xff\xfe0.3\n")
    with pytest.raises(ConfigError) as err:
        config_from_dict({"contacts": [{"effector": "lhand", "start": "lclavicle", "target_file": "t.csv"}]},
                         tmp_path, tmp_path / "job.toml")
    assert err.value.key == "contacts[0].target_file"
    assert str(err.value) == ("job.toml: contacts[0].target_file: t.csv:3: not UTF-8 text (byte 0xff), "
                              "expected a CSV of frame,x,y,z rows")
