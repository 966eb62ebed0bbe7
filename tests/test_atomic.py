"""Atomic writes: whole files or none, temp files named so the run's sweep finds exactly them."""

from __future__ import annotations

import errno
import os
import stat
import tempfile

import pytest

from retarget.atomic import (TEMP_RE, atomic_write_bytes, atomic_write_text, new_file_mode, temp_prefix, temp_token,
                             temp_token_of)
from retarget.pipeline.outdir import LOCK_NAME, sweep_temporaries


def _temp(prefix: str, suffix: str, folder) -> str:
    fd, name = tempfile.mkstemp(prefix=prefix, suffix=suffix, dir=folder)  # as the writers make them
    os.close(fd)
    return name


def test_every_temp_name_matches_the_sweep_pattern(tmp_path):
    token = "0123456789ab"
    with temp_token_of(token):
        assert temp_token() == token
        names = [_temp(temp_prefix("walk.amc"), ".tmp", tmp_path), _temp(temp_prefix("preview"), ".mp4", tmp_path)]
    # the lock's own temp file carries the lock's token, whatever the thread's is
    names.append(_temp(temp_prefix(LOCK_NAME, token), ".tmp", tmp_path))
    got = [TEMP_RE.match(os.path.basename(n)) for n in names]
    assert [(m["name"], m["token"]) for m in got] == [("walk.amc", token), ("preview", token), (LOCK_NAME, token)]
    (tmp_path / ".walk.amc.fedcba987654-abc.tmp").write_bytes(b"")  # another run's: left alone
    (tmp_path / "walk.amc").write_bytes(b"")  # the user's: left alone
    swept = sweep_temporaries(tmp_path, {token})
    assert sorted(p.name for p in swept) == sorted(os.path.basename(n) for n in names)
    assert sorted(p.name for p in tmp_path.iterdir()) == [".walk.amc.fedcba987654-abc.tmp", "walk.amc"]


def test_a_token_is_twelve_hex_digits():
    with pytest.raises(ValueError, match="12 hex digits"):
        with temp_token_of("not-a-token"):
            pass


def test_written_whole_with_the_plain_open_mode(tmp_path):
    path = tmp_path / "sub" / "report.json"  # the folder is made
    atomic_write_text(path, "{}\n")
    assert path.read_text() == "{}\n" and stat.S_IMODE(path.stat().st_mode) == new_file_mode()
    assert sorted(p.name for p in path.parent.iterdir()) == ["report.json"]


def test_a_failed_rename_keeps_the_old_file_names_it_and_leaves_no_temp(tmp_path, monkeypatch):
    path = tmp_path / "clip.amc"
    path.write_bytes(b"old")

    def full(src, dst):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), src)

    monkeypatch.setattr(os, "replace", full)
    with pytest.raises(OSError) as e:
        atomic_write_bytes(path, b"new")
    assert e.value.errno == errno.ENOSPC and e.value.filename == str(path)  # the file, not the temp
    assert path.read_bytes() == b"old" and [p.name for p in tmp_path.iterdir()] == ["clip.amc"]


def test_chunks_are_written_in_turn_and_a_failing_producer_leaves_the_old_file(tmp_path):
    from retarget.atomic import atomic_write_chunks

    path = tmp_path / "clip.amc"
    atomic_write_chunks(path, (part for part in (b"a", b"bc", b"")))
    assert path.read_bytes() == b"abc"

    def broken():
        yield b"half a file"
        raise ValueError("the producer failed")

    with pytest.raises(ValueError, match="producer failed"):
        atomic_write_chunks(path, broken())
    assert path.read_bytes() == b"abc" and [p.name for p in tmp_path.iterdir()] == ["clip.amc"]
