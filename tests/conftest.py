"""Shared fixtures: real CMU clips from ../shared/data/cmu and a tiny synthetic skeleton."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

from retarget.acclaim import parse_asf, read_amc, read_asf

ROOT = Path(__file__).resolve().parents[1]
CMU = Path(os.environ.get("RETARGET_CMU", ROOT.parent / "shared" / "data" / "cmu"))
REFERENCE = CMU.parent / "reference"

TINY_ASF = """\
# a three-bone arm with unusual axes and dof orders
:version 1.10
:name tiny
:units
  mass 1.0
  length 1.0
  angle deg
:root
  order TX TY TZ RZ RX RY
  axis ZXY
  position 0 0 0
  orientation 10 -20 30
:bonedata
  begin
    id 1
    name upper
    direction 0 1 0
    length 2
    axis 15 0 -40 ZXY
    dof rz rx ry
    limits (-90 90)
           (-45 45) (-120 10)
  end
  begin
    id 2
    name lower
    direction 0.6 0.8 0
    length 1.5
    axis 0 30 0 XYZ
    dof ry rx
    limits (-10 150) (-60 60)
  end
  begin
    id 3
    name hand
    direction 0 0 1
    length 0.5
    axis 20 10 5 YZX
    dof rz
    limits (-inf inf)
  end
:hierarchy
  begin
    root upper
    upper lower
    lower hand
  end
"""


def cmu_path(name: str) -> Path:
    p = CMU / name
    if not p.exists():
        pytest.fail(f"CMU data missing: {p} (set RETARGET_CMU to the folder holding the clips)")
    return p


def make_clip_job(root: Path, clips=("02_03.amc",), body: str = "") -> Path:
    """A pipeline file ``root/job.toml`` over ``root/clips`` (links to CMU clips and 02.asf)."""
    d = root / "clips"
    d.mkdir(exist_ok=True)
    for f in ("02.asf",) + tuple(clips):
        (d / f).symlink_to(cmu_path(f))
    job = root / "job.toml"
    job.write_text('[input]\nclips = "clips"\n' + body)
    return job


@pytest.fixture(scope="session")
def cmu_dir() -> Path:
    return cmu_path("")


@pytest.fixture(scope="session")
def sk02():
    return read_asf(cmu_path("02.asf"))


@pytest.fixture(scope="session")
def walk(sk02):
    """02_01.amc, a 343-frame walk on skeleton 02."""
    return read_amc(cmu_path("02_01.amc"), sk02)


@pytest.fixture(scope="session")
def tiny():
    return parse_asf(TINY_ASF, "tiny.asf")


@pytest.fixture
def rng():
    return np.random.default_rng(1234)
