"""Golden outputs: every file four jobs write over the shared CMU clips, byte for byte.

The guard for refactors that must not change behaviour (issue 19): each job runs into a
fresh folder and every file it writes is digested (JSON with its timings and this
machine's paths taken out; the rest as written). ``tests/golden/cmu.json`` holds the
digests recorded from the code before the refactor. A deliberate change of output
records them again:

    python tests/test_golden.py --record

and the commit says why the outputs changed.
"""

from __future__ import annotations

import hashlib
import json
import re
import sys
from pathlib import Path

import pytest

if __name__ == "__main__":  # --record: run from a checkout without installing tests/
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from tests.conftest import CMU, cmu_path  # noqa: E402

GOLDEN = Path(__file__).with_name("golden") / "cmu.json"

FEET = '[feet]\nenabled = true\nfeet = ["ltoes", "rtoes"]\nstart = ["lfemur", "rfemur"]\n'

#: job name -> (clip files linked into its folder, pipeline body after [input] clips)
JOBS = {
    # Every CMU clip, foot plants pinned: the discovery, the feet stage, AMC text edits.
    "feet": (("01.asf", "01_01.amc", "02.asf", "02_01.amc", "02_03.amc", "02_04.amc", "02_05.amc",
              "02_06.amc", "03.asf", "03_01.amc"), FEET),
    # Hand windows (one partly out of reach) and a ball across the walk's forearm:
    # the warm-started passes, the obstacle terms, the continuous fallback, verdicts.
    "reach": (("02.asf", "02_01.amc", "02_05.amc"), """
[solver]
method = "dls"
epsilon = 0.001
max_iterations = 100

[[contacts]]
name = "walk_hand"
effector = "lhand"
start = "lclavicle"
frames = [100, 170]
target = [0.76, 0.95, -0.40]
blend_frames = 5
clips = ["02_01"]

[[contacts]]
name = "punch_hand"
effector = "rhand"
start = "rclavicle"
frames = [900, 960]
target = [0.40, 1.30, 0.23]
blend_frames = 5
clips = ["02_05"]

[[obstacles]]
name = "ball"
sphere = { center = [0.78, 1.00, -0.47], radius = 0.04 }
threshold = 0.03
repulsion = "bone"
clips = ["02_01"]
"""),
    # The walk onto subject 01's proportions, written as BVH, feet pinned after.
    "retarget": (("02.asf", "02_01.amc"), '[retarget]\nskeleton = "skel/01.asf"\n\n[output]\nformat = "bvh"\n\n'
                 + FEET),
    # The CMU BVH release's take of 01_01, feet pinned by the name map's defaults.
    "bvh": (("../bvh/01_01.bvh",), "[feet]\nenabled = true\n"),
}


#: JSON keys that differ between two runs of the same code: timings, the worker's pid, and
#: the digests of files that hold timings or paths (those files are compared scrubbed).
VARIES = ("seconds", "timings", "worker", "outputs", "config_sha256")


def _scrub(value, roots: dict):
    """``value`` without timings and with this machine's folders named by placeholders."""
    if isinstance(value, dict):
        return {k: _scrub(v, roots) for k, v in value.items() if k not in VARIES}
    if isinstance(value, list):
        return [_scrub(v, roots) for v in value]
    if isinstance(value, str):
        for root, name in roots.items():
            value = value.replace(root, name)
    return value


def digest(path: Path, roots: dict) -> str:
    data = path.read_bytes()
    if path.suffix == ".json":
        data = json.dumps(_scrub(json.loads(data), roots), sort_keys=True).encode()
    elif path.suffix in (".toml", ".html"):
        text = data.decode()
        for root, name in roots.items():
            text = text.replace(root, name)
        if path.suffix == ".html":  # the clip table's last column is the clip's seconds
            text = re.sub(r"<td>[0-9.]+</td></tr>", "<td>(seconds)</td></tr>", text)
        data = text.encode()
    return hashlib.sha256(data).hexdigest()


def run_one(name: str, root: Path) -> dict:
    """Run job ``name`` in ``root``; the digest of every file it wrote, by relative path."""
    from typer.testing import CliRunner

    from retarget.cli.app import app

    files, body = JOBS[name]
    clips = root / "clips"
    clips.mkdir(parents=True)
    (root / "skel").mkdir()
    (root / "skel" / "01.asf").symlink_to(cmu_path("01.asf"))
    for f in files:
        (clips / Path(f).name).symlink_to((CMU / f).resolve())
    job = root / "job.toml"
    job.write_text('[input]\nclips = "clips"\n' + body)
    out = root / "out"
    res = CliRunner().invoke(app, ["run", str(job), "--out", str(out), "--workers", "1"])
    assert res.exit_code in (0, 1), res.output
    roots = {str(root.resolve()): "<job>", str(CMU.resolve()): "<cmu>", str(CMU.resolve().parent): "<data>"}
    wrote = sorted(p for p in out.rglob("*") if p.is_file() and not p.name.startswith(".retarget.lock"))
    return {str(p.relative_to(out)): digest(p, roots) for p in wrote}


@pytest.mark.parametrize("name", sorted(JOBS))
def test_outputs_match_the_recorded_digests(name, tmp_path):
    want = json.loads(GOLDEN.read_text())[name]
    got = run_one(name, tmp_path)
    assert sorted(got) == sorted(want), "the set of files written changed"
    changed = [f for f in want if got[f] != want[f]]
    assert not changed, f"outputs differ from the recorded ones: {changed}"


def record() -> None:
    import tempfile

    got = {}
    for name in sorted(JOBS):
        with tempfile.TemporaryDirectory() as d:
            got[name] = run_one(name, Path(d))
            print(name, len(got[name]), "files")
    GOLDEN.parent.mkdir(exist_ok=True)
    GOLDEN.write_text(json.dumps(got, indent=1, sort_keys=True) + "\n")


if __name__ == "__main__":
    if sys.argv[1:] != ["--record"]:
        sys.exit("usage: python tests/test_golden.py --record")
    record()
