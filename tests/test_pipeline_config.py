"""The pipeline file: keys, types, paths and skeleton checks, all before any clip runs."""

from __future__ import annotations

import shutil
import tomllib
from pathlib import Path

import pytest

from retarget.errors import ConfigError
from retarget.pipeline import dumps_toml, load_pipeline, prepare
from retarget.pipeline.discovery import discover_clips
from tests.conftest import cmu_path

ROOT = Path(__file__).resolve().parents[1]


def write(tmp_path: Path, text: str, name: str = "job.toml") -> Path:
    p = tmp_path / name
    p.write_text(text)
    return p


@pytest.fixture
def clips(tmp_path):
    d = tmp_path / "clips"
    d.mkdir()
    for f in ("02.asf", "02_03.amc"):
        (d / f).symlink_to(cmu_path(f))
    return d


def test_defaults_and_relative_paths(tmp_path, clips):
    cfg = load_pipeline(write(tmp_path, '[input]\nclips = "clips"\n'))
    assert cfg.input.clips == str(clips)
    assert cfg.input.fps == 120.0 and cfg.input.skeleton is None
    assert cfg.solver.method == "dls" and cfg.stability.rollback == "continuous"
    assert cfg.render.enabled is False and cfg.contacts == () and cfg.feet is None


def test_paths_resolve_against_the_pipeline_folder_not_the_cwd(tmp_path, clips, monkeypatch):
    sub = tmp_path / "elsewhere"
    sub.mkdir()
    monkeypatch.chdir(sub)
    cfg = load_pipeline(write(tmp_path, '[input]\nclips = "clips"\nskeleton = "clips/02.asf"\n'))
    assert cfg.input.skeleton == str(clips / "02.asf")


def test_clips_override(tmp_path, clips, monkeypatch):
    monkeypatch.chdir(tmp_path)
    cfg = load_pipeline(write(tmp_path, '[input]\nclips = "nowhere"\n'), clips_override="clips/02_03.amc")
    assert cfg.input.clips == str(clips / "02_03.amc")
    assert [t.name for t in discover_clips(cfg)] == ["02_03"]


@pytest.mark.parametrize("text, key, words", [
    ('[input]\nclip = "x"\n', "input.clip", "valid keys: clips, skeleton, fps, metres_per_unit"),
    ('[solvr]\n', "solvr", "valid keys: input, solver, stability, contacts, feet, obstacles, retarget, render"),
    ('[solver]\nmethod = "newton"\n', "solver.method", "choices: pinv, dls"),
    ('[solver]\nmax_iterations = "ten"\n', "solver.max_iterations", "must be an integer"),
    ('[solver]\nmax_iterations = 2.5\n', "solver.max_iterations", "must be an integer"),
    ('[solver]\nepsilon = true\n', "solver.epsilon", "must be a number"),
    ('[stability]\nrollback = "never"\n', "stability.rollback", "choices: continuous, original, previous"),
    ('[render]\nsize = [640]\n', "render.size", "[width, height]"),
    ('[render]\nvideo = "yes"\n', "render.video", "true or false"),
    ('[input]\nfps = 0\n', "input.fps", "> 0"),
    ('[input]\nskeleton = "missing.asf"\n', "input.skeleton", "no such file"),
    ('solver = 3\n', "solver", "must be a table"),
    ('[[input]]\n', "input", "must be a table"),
    ('contacts = 1\n', "contacts", "array of tables"),
])
def test_bad_pipelines_name_the_key_and_choices(tmp_path, clips, text, key, words):
    if text.startswith("[["):
        pass
    elif not text.startswith("["):  # top-level keys come before any table
        text = text + '[input]\nclips = "clips"\n'
    elif not text.startswith("[input]"):
        text = '[input]\nclips = "clips"\n' + text
    with pytest.raises(ConfigError) as e:
        load_pipeline(write(tmp_path, text))
    assert e.value.key == key
    assert words in str(e.value)
    assert "\n" not in str(e.value)


def test_invalid_toml_is_a_config_error(tmp_path):
    with pytest.raises(ConfigError, match="invalid TOML"):
        load_pipeline(write(tmp_path, "[input\n"))


def test_missing_pipeline_file(tmp_path):
    with pytest.raises(ConfigError, match="no such pipeline file"):
        load_pipeline(tmp_path / "none.toml")


def test_pairing_rules(tmp_path):
    d = tmp_path / "c"
    d.mkdir()
    (d / "02_03.amc").symlink_to(cmu_path("02_03.amc"))
    (d / "02.asf").symlink_to(cmu_path("02.asf"))
    (d / "walk.amc").symlink_to(cmu_path("02_01.amc"))  # no SS.asf: the only .asf in the folder
    tasks = discover_clips(load_pipeline(write(tmp_path, '[input]\nclips = "c"\n')))
    assert [(t.name, Path(t.asf).name) for t in tasks] == [("02_03", "02.asf"), ("walk", "02.asf")]
    (d / "03.asf").symlink_to(cmu_path("03.asf"))
    with pytest.raises(ConfigError, match="no skeleton for walk.amc"):
        discover_clips(load_pipeline(write(tmp_path, '[input]\nclips = "c"\n')))
    # An explicit skeleton serves every clip.
    cfg = load_pipeline(write(tmp_path, '[input]\nclips = "c"\nskeleton = "c/03.asf"\n'))
    assert {Path(t.asf).name for t in discover_clips(cfg)} == {"03.asf"}


def test_clip_names_are_sanitized_and_unique(tmp_path):
    d = tmp_path / "c"
    d.mkdir()
    shutil.copy(cmu_path("02.asf"), d / "02.asf")
    for name in ("02 a.amc", "02_a.amc", "..evil.amc", "summary.json.amc"):
        (d / name).symlink_to(cmu_path("02_03.amc"))
    cfg = load_pipeline(write(tmp_path, '[input]\nclips = "c"\nskeleton = "c/02.asf"\n'))
    names = [t.name for t in discover_clips(cfg)]
    assert len(set(names)) == 4
    for n in names:
        assert "/" not in n and not n.startswith(".") and " " not in n
    assert "summary.json" not in names


def test_no_amc_in_folder(tmp_path):
    (tmp_path / "empty").mkdir()
    with pytest.raises(ConfigError, match="no .amc or .bvh files"):
        prepare(write(tmp_path, '[input]\nclips = "empty"\n'))


def test_toml_writer_round_trips():
    data = {
        "input": {"clips": 'a "quoted"\\path\n', "fps": 120.0, "metres_per_unit": None, "n": 3},
        "solver": {"epsilon": 1e-3, "limits": float("inf"), "flag": True, "size": (640, 480)},
        "contacts": [{"effector": "lhand", "frames": [1, 2], "target": [0.1, -2.5e-7, 3.0]},
                     {"effector": "rhand", "sphere": {"center": [0.0, 1.0, 0.0], "radius": 0.1}}],
        "odd key": {"ünï": "cödé\t"},
    }
    back = tomllib.loads(dumps_toml(data))
    assert back["input"] == {"clips": 'a "quoted"\\path\n', "fps": 120.0, "n": 3}
    assert back["solver"] == {"epsilon": 1e-3, "limits": float("inf"), "flag": True, "size": [640, 480]}
    assert back["contacts"] == [dict(data["contacts"][0]), dict(data["contacts"][1])]
    assert back["odd key"] == {"ünï": "cödé\t"}
