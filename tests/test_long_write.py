"""Long clips are written a chunk of frames at a time, with the same bytes as in one piece."""

from __future__ import annotations

import numpy as np
import pytest

from retarget import acclaim
from retarget.acclaim import amc_chunks, read_amc, write_amc
from retarget.atomic import atomic_write_chunks
from tests.conftest import cmu_path


def _whole(motion, sk, monkeypatch) -> bytes:
    """The file as one chunk (a chunk longer than the clip)."""
    with monkeypatch.context() as m:
        m.setattr(acclaim, "WRITE_CHUNK_FRAMES", 10**9)
        return b"".join(amc_chunks(motion, sk))


def _variants(walk):
    """Unchanged, a few values changed (regular text edited), and frames of another
    motion (no source text: written fresh from the arrays)."""
    angles = walk.angles.copy()
    angles[5:60:7, 3, 0] += 0.01
    angles.flags.writeable = False
    return {"unchanged": walk, "changed": acclaim.representable(walk.with_changes(angles=angles)),
            "fresh": walk.take(np.arange(3, 120))}


@pytest.mark.parametrize("kind", ["unchanged", "changed", "fresh"])
def test_chunks_join_to_the_one_piece_file(kind, walk, sk02, monkeypatch, tmp_path):
    motion = _variants(walk)[kind]
    whole = _whole(motion, sk02, monkeypatch)
    monkeypatch.setattr(acclaim, "WRITE_CHUNK_FRAMES", 7)
    pieces = list(amc_chunks(motion, sk02))
    if kind != "unchanged":  # the header, then one piece per 7 frames
        assert len(pieces) == 1 + -(-motion.n_frames // 7)
    assert b"".join(pieces) == whole
    write_amc(motion, sk02, tmp_path / "x.amc")
    assert (tmp_path / "x.amc").read_bytes() == whole
    if kind == "unchanged":
        assert whole == cmu_path("02_01.amc").read_bytes()
    back = read_amc(tmp_path / "x.amc", sk02)
    assert np.array_equal(back.angles, motion.angles) and np.array_equal(back.root, motion.root)


def test_a_failure_while_chunks_are_made_keeps_the_old_file(tmp_path):
    path = tmp_path / "clip.amc"
    path.write_bytes(b"old")

    def chunks():
        yield b"new part"
        raise RuntimeError("made up")

    with pytest.raises(RuntimeError, match="made up"):
        atomic_write_chunks(path, chunks())
    assert path.read_bytes() == b"old"
    assert [p.name for p in tmp_path.iterdir()] == ["clip.amc"]  # no temp file left


def test_a_non_finite_motion_is_refused_before_any_file(walk, sk02, tmp_path):
    angles = walk.angles.copy()
    angles[10, 3, 0] = np.nan
    with pytest.raises(ValueError, match="NaN or inf"):
        amc_chunks(walk.with_changes(angles=angles), sk02)  # eagerly, not at the first chunk
    with pytest.raises(ValueError, match="NaN or inf"):
        write_amc(walk.with_changes(angles=angles), sk02, tmp_path / "x.amc")
    assert not list(tmp_path.iterdir())
