"""The README's promises: its Python example runs, its commands exist, its links resolve."""

from __future__ import annotations

import re

from typer.testing import CliRunner

from retarget.cli.app import app
from tests.conftest import ROOT, cmu_path

README = (ROOT / "README.md").read_text()


def test_library_example_runs():
    code = re.search(r"```python\n(import numpy as np\nfrom retarget import.*?)```", README, re.S).group(1)
    code = code.replace('"02.asf"', repr(str(cmu_path("02.asf")))).replace('"02_01.amc"', repr(str(cmu_path("02_01.amc"))))
    ns: dict = {}
    exec(compile(code, "README.md", "exec"), ns)
    assert (ns["final"].status[100:161] != "free").all()
    assert ns["solution"].error_m[100:161].max() < 0.001


def test_every_listed_command_exists():
    block = re.search(r"```sh\nretarget inspect.*?```", README, re.S).group(0)
    listed = sorted({m for m in re.findall(r"^retarget (\w+)", block, re.M)})
    out = CliRunner().invoke(app, ["--help"]).output
    for name in listed:
        assert re.search(rf"\b{name}\b", out), name
    assert listed == ["export", "fk", "inspect", "render", "run"]


def test_local_links_resolve():
    for target in re.findall(r"\]\(((?:docs|pipelines|data)/[^)#]+)\)", README):
        assert (ROOT / target).exists(), target
