"""pipeline.rerender: a finished run's previews drawn again, from its folder alone."""

from __future__ import annotations

import json

import numpy as np
import pytest

from retarget.acclaim import write_amc
from retarget.errors import RetargetError
from retarget.pipeline import rerender
from tests.conftest import cmu_path
from tests.test_render_cli import _finished_run


@pytest.fixture(scope="module")
def clip12(sk02, walk, tmp_path_factory):
    path = tmp_path_factory.mktemp("clip") / "walk12.amc"
    write_amc(walk.take(np.arange(12)), sk02, path)
    return path


def test_a_folder_without_clip_folders_is_one_error_naming_it(tmp_path):
    (tmp_path / "stray").mkdir()  # a folder without report.json and pipeline.toml is no clip of a run
    with pytest.raises(rerender.NoClipFolders) as e:
        rerender.rerender_run(tmp_path)
    assert isinstance(e.value, RetargetError) and e.value.out == str(tmp_path)
    assert str(e.value) == f"{tmp_path}: no clip folders (OUT/<clip>/ with <clip>.amc, report.json and pipeline.toml)"


def test_clip_sources_reads_the_clip_folder(clip12, tmp_path):
    d = _finished_run(tmp_path / "out", clip12, skeleton_in_report=True)
    assert rerender.clip_dirs(tmp_path / "out") == [d] and rerender.motion_file(d) == d / "walk12.amc"
    src = rerender.clip_sources(d)
    assert src.skeleton == cmu_path("02.asf") and src.input == clip12 and src.fps == 120.0
    assert src.status == tuple("rolled_back" if i == 4 else "ok" for i in range(12))
    assert src.config["render"] == {"every": 4, "size": [96, 64], "video": False}
    # a retargeted clip's input is on another skeleton: no ghost
    (d / "pipeline.toml").write_text((d / "pipeline.toml").read_text() + '[retarget]\nskeleton = "t.asf"\n')
    assert rerender.clip_sources(d).input is None


@pytest.mark.render
def test_rerender_run_draws_every_clip_then_the_page(clip12, tmp_path):
    from retarget.render import configure_backend

    configure_backend()
    d = _finished_run(tmp_path / "out", clip12, skeleton_in_report=True)
    seen = []
    index = rerender.rerender_run(tmp_path / "out", every=6, on_clip=lambda c, paths: seen.append((c, paths)))
    assert index == tmp_path / "out" / "index.html" and index.is_file()
    ((clip_dir, paths),) = seen
    assert clip_dir == d and sorted(p.name for p in paths) == ["contact_sheet.png", "frame_00000.png",
                                                               "frame_00006.png"]
    assert all(p.parent == d / "preview" and p.is_file() for p in paths)
    (tmp_path / "out" / "summary.json").unlink()  # no summary: the previews, but no page
    (tmp_path / "out" / "index.html").unlink()
    assert rerender.rerender_run(tmp_path / "out", every=12) is None
    assert not (tmp_path / "out" / "index.html").exists()
    assert json.loads((d / "report.json").read_text())["clip"] == "walk12"  # the run's files are only read
