"""Nothing is written or deleted outside --out, nothing is written through a symlink out
of it (checked before the first clip: exit 2, one line), and no file of the user's in it
is deleted; clip names and pipeline keys with '..' stay inside, symlinked inputs are read."""

from __future__ import annotations

import hashlib
import json
import os
import shutil
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from retarget import report_html
from retarget.cli.app import app
from retarget.errors import ConfigError
from retarget.pipeline import outdir, prepare, run_job
from retarget.pipeline.progress import NoProgress
from retarget.pipeline.outputs import inside
from conftest import cmu_path, make_clip_job

RENDER = "[render]\nenabled = true\nevery = 80\nsize = [64, 48]\n"


def make_job(root: Path, body: str = "", clips=("02_03.amc",)) -> Path:
    return make_clip_job(root, clips, body)


def run(*args):
    return CliRunner().invoke(app, ["run", *map(str, args)])


def tree(root: Path) -> dict:
    """Every path under ``root`` (links not followed) -> its bytes' sha256, or its link target, or "dir"."""
    found = {}
    for dirpath, dirs, files in os.walk(root):
        for name in dirs + files:
            p = Path(dirpath) / name
            if p.is_symlink():
                found[p] = "-> " + os.readlink(p)
            elif p.is_dir():
                found[p] = "dir"
            else:
                found[p] = hashlib.sha256(p.read_bytes()).hexdigest()
    return found


# ------------------------------------------------------------------- the user's files stay
USER_FILES = (".backup.tmp", "notes.txt", "02_03/.draft.tmp", "02_03/preview/holiday.png", "02_03/plots/mine.png",
              "02_03/extra.amc", "02_03/.notes.txt.12345678.tmp", "02_03/preview/.frame.tmp")


def plant_user_files(out: Path) -> dict:
    content = {}
    for i, rel in enumerate(USER_FILES):
        p = out / rel
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_bytes(f"the user's own file {i}\n".encode())
        content[rel] = p.read_bytes()
    return content


def test_a_run_leaves_the_users_files_in_out_alone(tmp_path):
    job = make_job(tmp_path, RENDER)
    out = tmp_path / "out"
    mine = plant_user_files(out)
    res = run(job, "--out", out, "--workers", 1)
    assert res.exit_code == 0, res.output
    assert {rel: (out / rel).read_bytes() for rel in USER_FILES} == mine
    assert (out / "02_03" / "preview" / "preview.mp4").is_file()
    assert (out / "02_03" / "plots" / report_html.ERROR_PLOT).is_file()
    res = run(job, "--out", out, "--workers", 1, "--no-resume")  # a rerun: old previews go, the user's files stay
    assert res.exit_code == 0, res.output
    assert {rel: (out / rel).read_bytes() for rel in USER_FILES} == mine
    # the run's own temp files are gone: only the user's names match *.tmp
    assert sorted(str(p.relative_to(out)) for p in out.rglob("*.tmp")) == sorted(
        r for r in USER_FILES if r.endswith(".tmp"))


def test_a_clip_that_now_fails_removes_only_our_outputs(tmp_path):
    job = make_job(tmp_path, RENDER)
    out = tmp_path / "out"
    assert run(job, "--out", out, "--workers", 1).exit_code == 0
    mine = plant_user_files(out)
    broken = tmp_path / "clips" / "02_03.amc"
    lines = cmu_path("02_03.amc").read_bytes().split(b"\n")
    lines[200] = b"lfemur 1.0 oops 2.0\r"
    broken.unlink()
    broken.write_bytes(b"\n".join(lines))
    res = run(job, "--out", out, "--workers", 1)
    assert res.exit_code == 1, res.output
    assert {rel: (out / rel).read_bytes() for rel in USER_FILES} == mine
    left = {str(p.relative_to(out / "02_03")) for p in (out / "02_03").rglob("*") if p.is_file()}
    assert left == {rel.split("/", 1)[1] for rel in USER_FILES if rel.startswith("02_03/")}


# ------------------------------------------------------------------- links out are refused
LINKS = [  # (where the link is planted, relative to OUT; whether it stands for a folder)
    ("summary.json", False), ("index.html", False), ("02_03", True), ("02_03/plots", True),
    ("02_03/preview", True), ("02_03/report.json", False), ("02_03/02_03.amc", False),
    ("02_03/preview/frame_00000.png", False), (f"02_03/plots/{report_html.ERROR_PLOT}", False),
    ("02_03/.done.json", False),
]


@pytest.mark.parametrize("where,folder", LINKS)
def test_a_symlink_out_of_out_is_refused_before_the_first_clip(tmp_path, where, folder):
    job = make_job(tmp_path, RENDER)
    out = tmp_path / "out"
    victim = tmp_path / "victim"
    victim.mkdir()
    (victim / "keep.txt").write_text("not yours\n")
    link = out / where
    link.parent.mkdir(parents=True, exist_ok=True)
    link.symlink_to(victim if folder else victim / "keep.txt")
    before, outside = tree(out), tree(victim)
    res = run(job, "--out", out, "--workers", 1)
    assert res.exit_code == 2, res.output
    line = res.output.strip()
    assert "\n" not in line and line.startswith("error: --out: refusing to write") and str(link) in line
    assert tree(victim) == outside
    assert tree(out) == before  # checked before the first clip: nothing written, nothing deleted


def test_a_symlink_inside_out_to_a_file_is_refused_too(tmp_path):
    # a write would go to the link's target: another file of OUT
    job = make_job(tmp_path)
    out = tmp_path / "out"
    (out / "02_03").mkdir(parents=True)
    (out / "notes.txt").write_text("mine\n")
    (out / "02_03" / "report.json").symlink_to(out / "notes.txt")
    res = run(job, "--out", out, "--workers", 1)
    assert res.exit_code == 2 and "symbolic link" in res.output
    assert (out / "notes.txt").read_text() == "mine\n"


def test_a_folder_link_that_stays_inside_out_is_followed(tmp_path):
    job = make_job(tmp_path)
    out = tmp_path / "out"
    (out / "02_03").mkdir(parents=True)
    (out / "all_plots").mkdir()
    (out / "02_03" / "plots").symlink_to(out / "all_plots")
    res = run(job, "--out", out, "--workers", 1)
    assert res.exit_code == 0, res.output
    assert (out / "all_plots" / report_html.ERROR_PLOT).is_file()


def test_a_symlinked_out_root_is_followed(tmp_path):
    job = make_job(tmp_path)
    real = tmp_path / "disk" / "results"
    real.mkdir(parents=True)
    (tmp_path / "out").symlink_to(real)
    res = run(job, "--out", tmp_path / "out", "--workers", 1)
    assert res.exit_code == 0, res.output
    assert (real / "02_03" / "02_03.amc").is_file() and (real / "summary.json").is_file()
    assert (tmp_path / "out").is_symlink()  # the link itself is left as it was


def test_a_link_planted_while_the_job_runs_fails_that_clip_only(tmp_path):
    job = prepare(make_job(tmp_path, clips=("02_01.amc", "02_03.amc")), None)
    out = tmp_path / "out"
    victim = tmp_path / "victim"
    victim.mkdir()

    class Planter(NoProgress):
        def update(self, s):
            super().update(s)
            if s.clip == "02_01":  # the larger clip runs first: plant a link for the next one
                (out / "02_03").mkdir()
                (out / "02_03" / "plots").symlink_to(victim)

    result = run_job(job, out, workers=1, progress=Planter)
    status = {c.clip: (c.status, c.reason) for c in result.clips}
    assert status["02_01"][0] != "failed"
    assert status["02_03"][0] == "failed" and "outside the output folder" in status["02_03"][1]
    assert list(victim.iterdir()) == []


def test_a_summary_link_planted_while_the_job_runs_is_not_written_through(tmp_path):
    job = prepare(make_job(tmp_path), None)
    out = tmp_path / "out"
    victim = tmp_path / "victim.json"
    victim.write_text("not yours\n")

    class Planter(NoProgress):
        def update(self, s):
            super().update(s)
            (out / "summary.json").symlink_to(victim)

    with pytest.raises(ConfigError, match="refusing to write .*summary.json"):
        run_job(job, out, workers=1, progress=Planter)
    assert victim.read_text() == "not yours\n"
    assert not (out / outdir.LOCK_NAME).exists()


def test_write_plots_refuses_a_plots_link_out_planted_mid_run(tmp_path):
    clip = tmp_path / "out" / "02_03"
    clip.mkdir(parents=True)
    victim = tmp_path / "victim"
    victim.mkdir()
    (clip / "plots").symlink_to(victim)
    report = {"clip": "02_03", "summary": {}, "frames": [
        {"frame": i, "status": "ok", "error_m": 0.001 * i, "min_clearance_m": None} for i in range(5)]}
    with pytest.raises(ConfigError, match="outside the output folder"):
        report_html.write_plots(clip, report)
    assert list(victim.iterdir()) == []


def test_inside_follows_folders_but_never_a_link_to_a_file(tmp_path):
    (tmp_path / "a").mkdir()
    (tmp_path / "f").write_text("x")
    (tmp_path / "to_a").symlink_to(tmp_path / "a")
    (tmp_path / "to_f").symlink_to(tmp_path / "f")
    (tmp_path / "dangling").symlink_to(tmp_path / "missing")
    assert inside(tmp_path, tmp_path / "to_a") == tmp_path / "a"
    assert inside(tmp_path, tmp_path / "new.json") == tmp_path / "new.json"
    for bad in ("to_f", "dangling"):
        with pytest.raises(ConfigError, match="symbolic link"):
            inside(tmp_path, tmp_path / bad)
    with pytest.raises(ConfigError, match="outside the output folder"):
        inside(tmp_path / "a", tmp_path / "a" / ".." / "f")


# ------------------------------------------------------------------- names and inputs
def test_dotted_clip_names_and_pipeline_keys_stay_inside_out(tmp_path):
    d = tmp_path / "in" / "clips"
    d.mkdir(parents=True)
    (d / "02.asf").symlink_to(cmu_path("02.asf"))
    names = ["..amc", "...amc", ".._.._escape.amc", "a..b.amc", "summary.json.amc", ".retarget.lock.amc",
             "..%2F..%2Fup.amc"]
    for n in names:
        (d / n).symlink_to(cmu_path("02_03.amc"))
    job = tmp_path / "in" / "job.toml"
    job.write_text('[input]\nclips = "clips"\nskeleton = "clips/02.asf"\n'
                   '[[contacts]]\nname = "../../../evil"\neffector = "lhand"\nstart = "lclavicle"\n'
                   'frames = [40, 50]\npin = true\nclips = ["a..b"]\n'
                   '[[obstacles]]\nname = "../../x"\nsphere = { center = [9.0, 9.0, 9.0], radius = 0.1 }\n'
                   'clips = ["a..b"]\n')
    out = tmp_path / "in" / "out"
    before = tree(tmp_path)
    res = run(job, "--out", out, "--workers", 1)
    assert res.exit_code == 0, res.output
    after = tree(tmp_path)
    changed = {p for p in after if before.get(p) != after[p]}
    assert changed and all(p == out or out in p.parents for p in changed)
    assert all(before[p] == after[p] for p in before)  # the inputs (and everything else) untouched
    folders = sorted(p.name for p in out.iterdir() if p.is_dir())
    assert len(folders) == len(names) and all(not f.startswith(".") and "/" not in f for f in folders)
    assert "summary.json" not in folders and (out / "summary.json").is_file()


def test_symlinked_clip_files_are_read_not_written(tmp_path):
    # a clip (and its skeleton) that are links to files elsewhere: read through, never written to
    store = tmp_path / "store"
    store.mkdir()
    for f in ("02.asf", "02_03.amc"):
        shutil.copy(cmu_path(f), store / f)
    d = tmp_path / "clips"
    d.mkdir()
    (d / "02.asf").symlink_to(store / "02.asf")
    (d / "02_07.amc").symlink_to(store / "02_03.amc")
    job = tmp_path / "job.toml"
    job.write_text('[input]\nclips = "clips"\n')
    before = tree(store), tree(d)
    res = run(job, "--out", tmp_path / "out", "--workers", 1)
    assert res.exit_code == 0, res.output
    assert (tree(store), tree(d)) == before
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert [c["clip"] for c in summary["clips"]] == ["02_07"] and summary["clips"][0]["status"] != "failed"
    assert (tmp_path / "out" / "02_07" / "02_07.amc").is_file()


# ------------------------------------------------------------------- our names only
def test_remove_preview_and_plots_take_only_our_names(tmp_path):
    prev, plots = tmp_path / "preview", tmp_path / "plots"
    for folder, ours, theirs in ((prev, ["frame_00000.png", "frame_00120.png", "preview.mp4", "contact_sheet.png"],
                                  ["holiday.png", "frame_1.png", "frame_00001.jpg", "preview.mp4.bak"]),
                                 (plots, list(outdir.PLOT_FILES), ["mine.png", "error.pdf"])):
        folder.mkdir()
        for n in ours + theirs:
            (folder / n).write_text(n)
    outdir.remove_preview(prev, rmdir=True)
    outdir.remove_plots(plots, rmdir=True)
    assert sorted(p.name for p in prev.iterdir()) == ["frame_00001.jpg", "frame_1.png", "holiday.png",
                                                       "preview.mp4.bak"]
    assert sorted(p.name for p in plots.iterdir()) == ["error.pdf", "mine.png"]
    for p in list(prev.iterdir()) + list(plots.iterdir()):
        p.unlink()
    (prev / "frame_00000.png").write_text("x")
    outdir.remove_preview(prev, rmdir=True)
    outdir.remove_plots(plots, rmdir=True)
    assert not prev.exists() and not plots.exists()  # emptied of ours: the folders go too


def test_sweep_takes_only_the_given_tokens_and_never_follows_links(tmp_path):
    out = tmp_path / "out"
    (out / "c" / "preview").mkdir(parents=True)
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    tok, other = "00112233aabb", "ffeeddcc0011"
    gone = [out / f".summary.json.{tok}-abc_1234.tmp", out / "c" / "preview" / f".preview.{tok}-q1w2e3r4.mp4"]
    stay = [out / f".summary.json.{other}-abc_1234.tmp", out / ".summary.json.abc_1234.tmp", out / "c" / "x.tmp",
            elsewhere / f".a.{tok}-abcdefgh.tmp"]
    for p in gone + stay:
        p.write_text("x")
    (out / "d").symlink_to(elsewhere)  # a folder link is not swept through
    removed = outdir.sweep_temporaries(out, {tok})
    assert sorted(removed) == sorted(gone)
    assert all(p.exists() for p in stay) and not any(p.exists() for p in gone)
    assert np.array_equal(sorted(outdir.sweep_temporaries(out, set())), [])
