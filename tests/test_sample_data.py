"""data/ is the output of data/make_sample.py: rerunning the script reproduces it."""

from __future__ import annotations

import importlib.util

import numpy as np

from retarget.acclaim import read_amc, read_asf
from retarget.kinematics import motion_fk
from tests.conftest import ROOT


def _generator():
    spec = importlib.util.spec_from_file_location("make_sample", ROOT / "data" / "make_sample.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_generator_reproduces_the_committed_files(tmp_path):
    _generator().main(tmp_path)
    for rel in ("clips/90.asf", "clips/90_01.amc", "clips/90_02.amc", "skeletons/tall.asf", "targets/lhand.csv",
                "obstacles/ball.stl", "obstacles/table.obj"):
        assert (tmp_path / rel).read_bytes() == (ROOT / "data" / rel).read_bytes(), rel


def test_sample_clips_are_plausible():
    sk = read_asf(ROOT / "data" / "clips" / "90.asf")
    tall = read_asf(ROOT / "data" / "skeletons" / "tall.asf")
    assert sk.names == tall.names and sk.n_bones == 31
    femur = sk.bone("lfemur")
    assert tall.length[femur] == np.float64(round(sk.length[femur] * 1.2, 5)) or \
        abs(tall.length[femur] / sk.length[femur] - 1.2) < 1e-5
    for clip in ("90_01", "90_02"):
        m = read_amc(ROOT / "data" / "clips" / f"{clip}.amc", sk)
        assert m.n_frames == 240
        toes = motion_fk(sk, m).end[:, [sk.bone("ltoes"), sk.bone("rtoes")]] * sk.metres_per_unit
        assert toes[..., 1].min() > -0.001  # feet never below the floor (y = 0)
        assert toes[..., 1].min() < 0.02  # and on it
