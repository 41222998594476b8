"""The one atomic-write helper: complete file or none, temporary files recognised."""

import os

import pytest

from pairs_cl.fileio import (
    atomic_path,
    atomic_write_bytes,
    atomic_write_text,
    is_partial,
    remove_partials,
)


def test_write_replaces_whole_file_and_leaves_no_temporary(tmp_path):
    target = tmp_path / "a.json"
    target.write_text("old")
    atomic_write_text(target, "new")
    assert target.read_text() == "new"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.json"]


def test_exception_keeps_old_file_and_removes_temporary(tmp_path):
    target = tmp_path / "r.nc"
    target.write_bytes(b"complete")
    with pytest.raises(RuntimeError):
        with atomic_path(target) as tmp:
            tmp.write_bytes(b"half")
            assert is_partial(tmp)
            raise RuntimeError("crash mid-write")
    assert target.read_bytes() == b"complete"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r.nc"]


def test_mode_is_applied(tmp_path):
    p = atomic_write_bytes(tmp_path / "secret", b"k", mode=0o600)
    assert (os.stat(p).st_mode & 0o777) == 0o600


def test_remove_partials_removes_only_leftovers(tmp_path):
    leftover = tmp_path / ".pair_00001.nc.0123abcd.part"
    leftover.write_bytes(b"x")
    user = tmp_path / "notes.part"          # a user's file: not of our naming
    user.write_bytes(b"y")
    done = tmp_path / "pair_00000.nc"
    done.write_bytes(b"z")
    assert remove_partials(tmp_path) == [leftover]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["notes.part", "pair_00000.nc"]
    assert remove_partials(tmp_path / "missing") == []
