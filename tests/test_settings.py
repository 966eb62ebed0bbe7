"""One validator for every configuration record (retarget.settings): fields declared with
their rules, one unknown-key check, ConfigError.at, one path resolver, one up axis.

The message table pins the full text of one error per rule kind and record, recorded
from the hand-written validators this mechanism replaced: a user sees the same words."""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path

import numpy as np
import pytest

from retarget import contacts, feet, settings, stability, transfer
from retarget.errors import ConfigError
from retarget.ik import config as ik_config
from retarget.obstacles import config as obstacles_config
from retarget.pipeline import config as pipeline_config
from retarget.pipeline import load_pipeline
from retarget.pipeline.config import validate_for_skeletons
from retarget.skeleton import AXES, UP_AXIS
from tests.conftest import ROOT, cmu_path

RECORD_MODULES = (pipeline_config, ik_config, stability, feet, transfer, contacts, obstacles_config)
#: the aggregate of the records, built by config_from_dict, not read from one table
AGGREGATES = {"PipelineConfig"}


def records():
    """Every configuration record (a dataclass named *Config) and table declaration (a
    class named *Table) defined in the modules that read pipeline tables."""
    found = {}
    for mod in RECORD_MODULES:
        for name, obj in vars(mod).items():
            if (isinstance(obj, type) and obj.__module__ == mod.__name__ and name not in AGGREGATES
                    and name.endswith(("Config", "Table"))):
                found[name] = obj
    return found


def fields_of(cls) -> list:
    """(name, dataclasses.Field) of a record or of a table declaration (its annotated names)."""
    if dataclasses.is_dataclass(cls):
        return [(f.name, f) for f in dataclasses.fields(cls) if f.init]
    names = [k for c in reversed(cls.__mro__) for k in vars(c).get("__annotations__", {})]
    return [(k, getattr(cls, k, None)) for k in names]


def test_the_records_found_are_the_ones_the_pipeline_file_has():
    assert set(records()) == {
        "InputConfig", "OutputConfig", "RenderConfig", "SolverConfig", "StabilityConfig", "FeetConfig",
        "RetargetConfig", "ContactTable", "ObstacleTable", "MeshTable", "SphereTable", "BoxTable", "CapsuleTable",
        "PlaneTable"}


@pytest.mark.parametrize("name", sorted(records()))
def test_every_field_of_every_record_is_declared_through_settings(name):
    cls = records()[name]
    assert dataclasses.is_dataclass(cls) == name.endswith("Config")
    undeclared = [k for k, f in fields_of(cls)
                  if not (isinstance(f, dataclasses.Field) and settings.SETTING in f.metadata)]
    assert undeclared == [], f"{name}: fields without settings.setting(): {undeclared}"
    assert list(settings.declared(cls)) == list(settings.keys_of(cls)) == [k for k, _ in fields_of(cls)]


@pytest.mark.parametrize("name", sorted(records()))
def test_every_default_passes_its_own_rules(name):
    cls = records()[name]
    for k, f in fields_of(cls):
        s = f.metadata[settings.SETTING]
        if f.default is None and name.endswith("Table"):
            continue  # a table declaration's None: the key is absent (a key given as None is checked)
        if f.default is not dataclasses.MISSING:
            s.checked(f"{name}.{k}", f.default)
        elif f.default_factory is not dataclasses.MISSING:
            s.checked(f"{name}.{k}", f.default_factory())
        else:
            assert s.missing, f"{name}.{k} is required but says nothing when missing"


def test_a_record_section_is_its_table_in_the_pipeline_file():
    for name, cls in records().items():
        if name.endswith("Config"):
            assert cls.SECTION in pipeline_config.SECTIONS, name
            assert cls.SECTION == name[: -len("Config")].lower(), name


# ------------------------------------------------------------------- ConfigError.at
def test_at_keeps_key_message_value_and_choices_and_names_the_file():
    err = ConfigError("solver.method", "unknown value 'x'; choices: pinv, dls", value="x", choices=("pinv", "dls"))
    got = err.at(Path("/jobs/run.toml"))
    assert (got.key, got.message, got.value, got.choices) == (err.key, err.message, err.value, err.choices)
    assert got.path == "/jobs/run.toml" and str(got) == "run.toml: solver.method: unknown value 'x'; choices: pinv, dls"
    assert err.path is None and str(err) == "solver.method: unknown value 'x'; choices: pinv, dls"  # not changed
    assert got.at(None).path is None and str(got.at("")) == str(err)


def test_at_keeps_the_subclass():
    class Special(ConfigError):
        pass

    assert type(Special("k", "m").at("a.toml")) is Special


def test_errors_of_a_pipeline_file_name_it_once(tmp_path):
    job = tmp_path / "job.toml"
    job.write_text('[feet]\nheight_m = -1\n')
    with pytest.raises(ConfigError) as e:
        load_pipeline(job)
    assert e.value.path == str(job) and str(e.value) == "job.toml: feet.height_m: must be > 0, got -1"


# ------------------------------------------------------------------- rules
def test_rules_run_in_order_and_the_first_failure_names_the_key():
    s = settings.Setting((settings.real(), settings.above(0), settings.at_most(2.0, " [m]")))
    assert s.checked("k", 1.5) == 1.5
    for value, text in [("x", "must be a number, got 'x'"), (float("nan"), "must be a number, got nan"),
                        (0, "must be > 0, got 0"), (3, "must be at most 2 [m], got 3")]:
        with pytest.raises(ConfigError) as e:
            s.checked("a.k", value)
        assert (e.value.key, e.value.message, e.value.value) == ("a.k", text, value)


def test_a_test_that_cannot_compare_the_value_fails_the_rule_instead_of_crashing():
    with pytest.raises(ConfigError, match=r"render.every: must be an integer >= 1, got 'x'"):
        pipeline_config.RenderConfig(every="x")
    with pytest.raises(ConfigError, match=r"input.fps: must be a number > 0, got \[1\]"):
        pipeline_config.InputConfig(fps=[1])


def test_each_keys_every_item_and_convert_feeds_the_later_rules():
    each = settings.Each(settings.finite())
    with pytest.raises(ConfigError) as e:
        each.check("o.center", [0, "x", 1])
    assert e.value.key == "o.center[1]" and e.value.message == "must be a finite number, got 'x'"
    s = settings.Setting((settings.finite(), settings.Convert(), settings.at_least(0)))
    with pytest.raises(ConfigError, match=r"must be >= 0, got -1.0$"):
        s.checked("k", -1)
    assert type(s.checked("k", 2)) is float


def test_one_of_lists_the_choices_as_a_field():
    with pytest.raises(ConfigError) as e:
        stability.StabilityConfig(rollback="never")
    assert e.value.choices == stability.ROLLBACKS
    assert e.value.message == "unknown value 'never'; choices: continuous, original, previous"


def test_records_store_converted_values():
    f = feet.FeetConfig(feet=["a", "b"], start=["c", "d"], height_m=1, ground_m=0)
    assert f.feet == ("a", "b") and type(f.height_m) is float and type(f.ground_m) is float
    r = transfer.RetargetConfig("t.asf", scale=2)
    assert r.skeleton == Path("t.asf") and type(r.scale) is float and r.map == {}


# ------------------------------------------------------------------- tables
def test_check_table_checks_only_the_keys_given_and_missing_ones_first():
    assert settings.check_table(obstacles_config.SphereTable, {"center": [0, 1, 2], "radius": 1}, "s")["radius"] == 1.0
    with pytest.raises(ConfigError) as e:
        settings.check_table(obstacles_config.SphereTable, {"center": "bad"}, "s")
    assert (e.value.key, e.value.message) == ("s.radius", "missing; sphere needs center, radius")
    with pytest.raises(ConfigError) as e:
        settings.check_table(obstacles_config.SphereTable, {"centre": 1}, "s")
    assert e.value.message == "unknown key 'centre'; valid keys: center, radius" and e.value.value == "centre"


def test_a_key_given_as_none_is_checked_unless_none_means_not_given():
    with pytest.raises(ConfigError, match="contacts\\[0\\].frames: must be \\[first, last\\]"):
        contacts.validate_contacts([{"effector": "lhand", "start": "lclavicle", "pin": True, "frames": None}])
    spec, = contacts.validate_contacts([{"effector": "lhand", "start": "lclavicle", "pin": True, "clips": None}])
    assert spec.clips is None


def test_the_valid_keys_are_the_declared_fields():
    assert contacts.CONTACT_KEYS == ("effector", "start", "frames", "target", "target_file", "pin", "blend_frames",
                                     "name", "clips")
    assert settings.keys_of(obstacles_config.MeshTable)[:4] == settings.keys_of(obstacles_config.ObstacleTable)


def test_from_table_checks_toml_types_and_not_a_table():
    with pytest.raises(ConfigError) as e:
        settings.from_table(ik_config.SolverConfig, {"max_iterations": "ten"}, "job.toml")
    assert str(e.value) == "job.toml: solver.max_iterations: must be an integer, got a string 'ten'"
    with pytest.raises(ConfigError, match=r"^solver: must be a table \(\[solver\]\), got an integer$"):
        settings.from_table(ik_config.SolverConfig, 3)
    with pytest.raises(ConfigError, match=r"^feet: must be a table, got 3$"):
        feet.FeetConfig.from_table(3)
    assert settings.from_table(ik_config.SolverConfig, {"step": 1}).step == 1.0  # TOML integer -> float field


@pytest.mark.parametrize("build, entry, what", [
    (lambda: obstacles_config.Sphere([0, 0, 0], 0), {"sphere": {"center": [0, 0, 0], "radius": 0}}, "sphere radius"),
    (lambda: obstacles_config.Box([0, 0, 0], [1, -1, 1]), {"box": {"center": [0, 0, 0], "size": [1, -1, 1]}},
     "box size"),
    (lambda: obstacles_config.Sphere([0, 0, 0], 1, threshold=-1),
     {"sphere": {"center": [0, 0, 0], "radius": 1}, "threshold": -1}, "obstacle 'sphere': threshold"),
])
def test_an_obstacle_rule_is_written_once_for_the_object_and_the_file(build, entry, what):
    with pytest.raises(ValueError) as obj:
        build()
    with pytest.raises(ConfigError) as cfg:
        obstacles_config.obstacle_from_config(entry, Path("."), 0)
    assert str(obj.value) == f"{what} {cfg.value.message}"


# ------------------------------------------------------------------- paths
def test_resolve_path_is_relative_to_the_folder_absolute_and_normalised(tmp_path, monkeypatch):
    monkeypatch.setenv("HOME", str(tmp_path))
    assert settings.resolve_path(tmp_path / "a", "b/../c.csv") == tmp_path / "a" / "c.csv"
    assert settings.resolve_path(tmp_path / "a", str(tmp_path / "x.obj")) == tmp_path / "x.obj"
    assert settings.resolve_path("/elsewhere", "~/m.obj") == tmp_path / "m.obj"
    monkeypatch.chdir(tmp_path)
    assert settings.resolve_path(".", "j.toml") == tmp_path / "j.toml" and os.path.isabs(settings.resolve_path("a", "b"))


def test_every_table_resolves_a_relative_path_the_same_way(tmp_path):
    (tmp_path / "sub").mkdir()
    csv = tmp_path / "sub" / "t.csv"
    csv.write_text("0,0.1,0.2,0.3\n")
    (tmp_path / "sub" / "m.obj").write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\nf 1 2 3\nf 1 2 4\nf 1 3 4\nf 2 3 4\n")
    base = tmp_path / "sub" / ".." / "sub"
    spec, = contacts.validate_contacts([{"effector": "lhand", "start": "lclavicle", "target_file": "t.csv"}], None, base)
    assert spec.path == str(csv)
    mesh = obstacles_config.obstacle_from_config({"mesh": "m.obj"}, base, 0)
    assert mesh.source == str(tmp_path / "sub" / "m.obj")
    asf = tmp_path / "sub" / "02.asf"
    asf.symlink_to(cmu_path("02.asf"))
    assert transfer.RetargetConfig.from_table({"skeleton": "02.asf"}, base).skeleton == asf


def test_the_unknown_key_check_and_the_file_re_raise_are_written_once():
    import re

    sources = {p.relative_to(ROOT).as_posix(): p.read_text() for p in (ROOT / "retarget").rglob("*.py")}
    assert [p for p, text in sources.items() if re.search(r"[\"']unknown key", text)] == ["retarget/settings.py"]
    assert [p for p, text in sources.items() if "e.key, e.message" in text or "err.key, err.message" in text] == []


# ------------------------------------------------------------------- the up axis
def test_one_up_axis():
    from retarget.render import geometry

    assert AXES[UP_AXIS] == "y"  # the ASF/AMC world: what [feet] up_axis defaults to
    assert feet.FeetConfig().up_axis == "y" and feet.FeetConfig().up == UP_AXIS
    assert transfer.UP_AXIS is UP_AXIS
    assert np.array_equal(geometry.UP, np.eye(3)[UP_AXIS])


# ------------------------------------------------------------------- messages
#: pipeline body -> the error's full text, as the hand-written validators worded it
MESSAGES = [
    ('[solver]\nstep = 0\n', "job.toml: solver.step: must be > 0, got 0.0"),
    ('[solver]\nstep = 2.5\n', "job.toml: solver.step: must be at most 2, got 2.5"),
    ('[solver]\nstep = 1e-5\n', "job.toml: solver.step: must be at least 0.001, got 1e-05"),
    ('[solver]\ndamping = 1e-7\n', "job.toml: solver.damping: must be at least 1e-06 [m] (or 0), got 1e-07"),
    ('[solver]\ndamping = -1.0\n', "job.toml: solver.damping: must be >= 0, got -1.0"),
    ('[solver]\nepsilon = 11.0\n', "job.toml: solver.epsilon: must be at most 10 [m], got 11.0"),
    ('[solver]\nmethod = "x"\n', "job.toml: solver.method: unknown value 'x'; choices: pinv, dls"),
    ('[solver]\nstep = nan\n', "job.toml: solver.step: must be a number, got nan"),
    ('[solver]\nmax_iterations = "x"\n', "job.toml: solver.max_iterations: must be an integer, got a string 'x'"),
    ('[solver]\nstep = true\n', "job.toml: solver.step: must be a number, got a boolean True"),
    ('[render]\nsize = [1]\n', "job.toml: render.size: must be [width, height], integers 16..8192, got [1]"),
    ('[render]\nsize = [640.0, 480]\n', "job.toml: render.size: must be an integer, got a number 640.0"),
    ('[render]\nevery = 0\n', "job.toml: render.every: must be an integer >= 1, got 0"),
    ('[render]\nvideo = "x"\n', "job.toml: render.video: must be true or false, got a string 'x'"),
    ('[input]\nfps = 0\n', "job.toml: input.fps: must be a number > 0, got 0.0"),
    ('[input]\nfps = 1e6\n', "job.toml: input.fps: must be 0.1 to 100000 [frames/s], got 1000000.0"),
    ('[input]\nmetres_per_unit = 1e6\n',
     "job.toml: input.metres_per_unit: must be 1e-06 to 10000 [m per file unit], got 1000000.0"),
    ('[input]\nbogus = 1\n',
     "job.toml: input.bogus: unknown key; valid keys: clips, skeleton, fps, metres_per_unit, bvh_metres_per_unit"),
    ('bogus = 1\n', "job.toml: bogus: unknown key; valid keys: input, solver, stability, contacts, feet, obstacles, "
                    "retarget, render, output"),
    ('[output]\nformat = "x"\n', "job.toml: output.format: unknown value 'x'; choices: same, amc, bvh"),
    ('[stability]\nmax_jump_deg = -1\n', "job.toml: stability.max_jump_deg: must be a number > 0, got -1.0"),
    ('[feet]\nfloor_window_s = -1\n', "job.toml: feet.floor_window_s: must be >= 0, got -1.0"),
    ('[feet]\nground_percentile = 150\n', "job.toml: feet.ground_percentile: must be in [0, 100], got 150.0"),
    ('[feet]\nblend_frames = 100001\n', "job.toml: feet.blend_frames: must be at most 100,000 frames, got 100001"),
    ('[feet]\nmin_frames = 0\n', "job.toml: feet.min_frames: must be a whole number >= 1, got 0"),
    ('[feet]\nfeet = []\n', "job.toml: feet.feet: must be a list of bone names, got []"),
    ('[feet]\nankles = ["ltoes"]\n',
     "job.toml: feet.ankles: needs one ankle bone per foot (2: ltoes, rtoes) or none, got 1"),
    ('[feet]\nbogus = 1\n', "job.toml: feet.bogus: unknown key 'bogus'; valid keys: enabled, feet, start, ankles, "
                            "height_m, ankle_height_m, speed_mps, floor_window_s, max_spread_m, min_frames, gap_frames, "
                            "blend_frames, ground_m, ground_percentile, up_axis, pin, floor"),
    ('[feet]\nup_axis = "w"\n', "job.toml: feet.up_axis: unknown value 'w'; choices: x, y, z"),
    ('[feet]\nheight_m = "x"\n', "job.toml: feet.height_m: must be a finite number, got 'x'"),
    ('[retarget]\nskeleton = "c/02.asf"\nscale = 0\n', "job.toml: retarget.scale: must be a positive number, got 0"),
    ('[retarget]\nskeleton = "c/02.asf"\nrest_pose = "x"\n',
     "job.toml: retarget.rest_pose: must be one of auto, align, keep, got 'x'"),
    ('[retarget]\nskeleton = "c/02.asf"\nbogus = 1\n',
     "job.toml: retarget.bogus: unknown key; keys: skeleton, map, scale, rest_pose, metres_per_unit"),
    ('[retarget]\nskeleton = "c/02.asf"\nmap = { a = "b", c = "b" }\n',
     "job.toml: retarget.map.c: target bone 'b' is already the target of 'a'"),
    ('[retarget]\nscale = 1\n', "job.toml: retarget.skeleton: missing: the target skeleton (.asf or .bvh) to retarget onto"),
    ('[[contacts]]\neffector = "lhand"\nstart = "lclavicle"\npin = true\nframes = [10, 0]\n',
     "job.toml: contacts[0].frames: needs 0 <= first <= last (inclusive, 0-based), got [10, 0]"),
    ('[[contacts]]\neffector = "lhand"\nstart = "lclavicle"\npin = true\nblend_frames = 100001\n',
     "job.toml: contacts[0].blend_frames: must be at most 100,000 frames, got 100001"),
    ('[[contacts]]\neffector = "lhand"\nstart = "lclavicle"\npin = true\nbogus = 1\n',
     "job.toml: contacts[0].bogus: unknown key 'bogus'; valid keys: effector, start, frames, target, target_file, "
     "pin, blend_frames, name, clips"),
    ('[[contacts]]\neffector = "lhand"\nstart = "lclavicle"\ntarget = [1, 2]\n',
     "job.toml: contacts[0].target: must be [x, y, z] in metres, got [1, 2]"),
    ('[[contacts]]\neffector = "lhand"\nstart = "lclavicle"\npin = true\nclips = []\n',
     'job.toml: contacts[0].clips: must be a list of clip names or patterns (e.g. ["90_02", "02_*"]), got []'),
    ('[[contacts]]\neffector = "lhand"\nstart = "lclavicle"\n',
     "job.toml: contacts[0]: needs exactly one of target, target_file, pin = true; got none"),
    ('[[contacts]]\neffector = 3\nstart = "lclavicle"\npin = true\n',
     "job.toml: contacts[0].effector: must be a bone name (a string), got 3"),
    ('[[contacts]]\nstart = "lclavicle"\npin = true\n', "job.toml: contacts[0].effector: missing; a contact needs effector"),
    ('[[obstacles]]\nsphere = { center = [0, 1, 0], radius = 0.1 }\nthreshold = -1\n',
     "job.toml: obstacles[0].threshold: must be >= 0 [m], got -1"),
    ('[[obstacles]]\nsphere = { center = [0, 1, 0], radius = 0.1 }\nrepulsion = "x"\n',
     "job.toml: obstacles[0].repulsion: unknown value 'x'; choices: bone, seed"),
    ('[[obstacles]]\nsphere = { center = [0, 1, 0], radius = 0.1 }\nbogus = 1\n',
     "job.toml: obstacles[0].bogus: unknown key 'bogus'; valid keys: sphere, threshold, repulsion, name, clips"),
    ('[[obstacles]]\nsphere = { center = [0, 1, 0], radius = 0 }\n',
     "job.toml: obstacles[0].sphere.radius: must be > 0 [m], got 0"),
    ('[[obstacles]]\nsphere = { center = [0, 1], radius = 1 }\n',
     "job.toml: obstacles[0].sphere.center: must be a list of 3 numbers, got [0, 1]"),
    ('[[obstacles]]\nsphere = { center = [0, "x", 1], radius = 1 }\n',
     "job.toml: obstacles[0].sphere.center[1]: must be a finite number, got 'x'"),
    ('[[obstacles]]\nsphere = { center = [0, 1, 0] }\n',
     "job.toml: obstacles[0].sphere.radius: missing; sphere needs center, radius"),
    ('[[obstacles]]\nsphere = { center = [0, 1, 0], radius = 1, r = 2 }\n',
     "job.toml: obstacles[0].sphere.r: unknown key 'r'; valid keys: center, radius"),
    ('[[obstacles]]\nbox = { center = [0, 1, 0], size = [-1, 1, 1] }\n',
     "job.toml: obstacles[0].box.size: must be > 0 on every axis [m], got [-1, 1, 1]"),
    ('[[obstacles]]\nplane = { point = [0, 0, 0], normal = [0, 0, 0] }\n',
     "job.toml: obstacles[0].plane.normal: must be non-zero"),
    ('[[obstacles]]\nsphere = 3\n',
     "job.toml: obstacles[0].sphere: must be an inline table like { center, radius = ... }, got 3"),
    ('[[obstacles]]\nname = "x"\n', "job.toml: obstacles[0]: needs exactly one of mesh, sphere, box, capsule, plane; got none"),
    ('[[obstacles]]\nmesh = "m.obj"\nscale = -1\n', "job.toml: obstacles[0].scale: must be > 0 (a number or 3 numbers), got -1"),
    ('[[obstacles]]\nmesh = "m.obj"\nscale = [1, 2]\n', "job.toml: obstacles[0].scale: must be a list of 3 numbers, got [1, 2]"),
    ('[[obstacles]]\nmesh = "m.obj"\nengine = "x"\n',
     "job.toml: obstacles[0].engine: unknown value 'x'; choices: auto, igl, numpy, trimesh"),
]


@pytest.fixture
def job_dir(tmp_path):
    (tmp_path / "c").mkdir()
    for f in ("02.asf", "02_03.amc"):
        (tmp_path / "c" / f).symlink_to(cmu_path(f))
    (tmp_path / "m.obj").write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\nf 1 2 3\nf 1 2 4\nf 1 3 4\nf 2 3 4\n")
    return tmp_path


@pytest.mark.parametrize("body, text", MESSAGES)
def test_messages_are_worded_as_before(job_dir, body, text):
    job = job_dir / "job.toml"
    if body.startswith("[input]\n"):
        job.write_text('[input]\nclips = "c"\n' + body[len("[input]\n"):])
    elif body.startswith("["):
        job.write_text('[input]\nclips = "c"\n' + body)
    else:  # a top-level key comes before any table
        job.write_text(body + '[input]\nclips = "c"\n')
    with pytest.raises(ConfigError) as e:
        load_pipeline(job)
    assert str(e.value) == text


@pytest.mark.parametrize("contact, text", [
    ('effector = "rhand"\nstart = "lclavicle"',
     "job.toml: contacts[0].start: start 'lclavicle' is not an ancestor of effector 'rhand'; valid starts: rhand, "
     "rwrist, rradius, rhumerus, rclavicle, thorax, upperback, lowerback, root"),
    ('effector = "lhnd"\nstart = "lclavicle"', "job.toml: contacts[0].effector: unknown bone 'lhnd'; bones: "),
])
def test_skeleton_checks_are_worded_as_before(job_dir, sk02, contact, text):
    job = job_dir / "job.toml"
    job.write_text(f'[input]\nclips = "c"\n[[contacts]]\n{contact}\npin = true\n')
    with pytest.raises(ConfigError) as e:
        validate_for_skeletons(load_pipeline(job), [sk02])
    assert str(e.value).startswith(text) and e.value.path == str(job)
