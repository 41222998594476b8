"""``list_request`` (1.5) through a real daemon on loopback: the regular files of an
allowed directory with their sizes and mtimes, an fnmatch pattern, and the path rules (not
a directory, outside the allowed dirs, relative, ``..``, a symlinked directory, a symlink
in the folder not listed), the entry bound and bad fields, each with the right error."""

from __future__ import annotations

import os

import pytest

from pairs_cl.daemon import RemoteError
from pairs_cl.daemon.listing import list_reply


def test_lists_regular_files_with_sizes(client, data_dir):
    (data_dir / "sub").mkdir()
    (data_dir / "notes.txt").write_bytes(b"x" * 7)
    files = client.list_dir(data_dir)
    want = sorted(p.name for p in data_dir.iterdir() if p.is_file())
    assert [f["name"] for f in files] == want == ["a0.tif", "a1.tif", "b0.tif", "b1.tif",
                                                  "notes.txt"]
    by = {f["name"]: f for f in files}
    assert by["notes.txt"]["size"] == 7
    st = os.stat(data_dir / "a0.tif")
    assert by["a0.tif"]["size"] == st.st_size
    assert by["a0.tif"]["mtime"] == pytest.approx(st.st_mtime, abs=1e-3)


def test_a_name_that_is_not_utf8_is_left_out_and_counted(client, data_dir):
    """A file named by bytes that are not UTF-8 (a Windows zip's caf\xe9.tif) cannot be
    sent: it is left out and counted, and the daemon's shell answers the next request."""
    bad = os.path.join(os.fsencode(data_dir), b"caf\xe9.tif")
    with open(bad, "wb") as f:
        f.write(b"x")
    reply = client.request("list", {"dir": str(data_dir)}).content
    assert reply["skipped"] == 1
    assert [f["name"] for f in reply["files"]] == ["a0.tif", "a1.tif", "b0.tif", "b1.tif"]
    assert client.list_dir(data_dir)  # the shell still answers


def test_pattern(client, data_dir):
    assert [f["name"] for f in client.list_dir(data_dir, pattern="a*.tif")] == ["a0.tif",
                                                                                "a1.tif"]
    assert client.list_dir(data_dir, pattern="*.png") == []


def test_symlink_in_the_folder_is_not_listed(client, tmp_path, data_dir):
    outside = tmp_path / "secret.tif"
    outside.write_bytes(b"secret")
    (data_dir / "link.tif").symlink_to(outside)
    assert "link.tif" not in [f["name"] for f in client.list_dir(data_dir)]


@pytest.mark.parametrize("what", ["outside", "relative", "dotdot", "missing", "file",
                                  "symlinked_dir"])
def test_path_rules(client, tmp_path, data_dir, what):
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    (elsewhere / "x.tif").write_bytes(b"x")
    d = {"outside": elsewhere, "relative": "data", "dotdot": f"{data_dir}/../elsewhere",
         "missing": data_dir / "nope", "file": data_dir / "a0.tif"}.get(what)
    if what == "symlinked_dir":
        d = data_dir / "link"
        d.symlink_to(elsewhere, target_is_directory=True)
    with pytest.raises(RemoteError) as e:
        client.list_dir(d)
    assert e.value.ename == "PathError", e.value
    assert "x.tif" not in str(e.value)


@pytest.mark.parametrize("content", [{}, {"dir": 3}, {"dir": "/tmp", "pattern": 5},
                                     {"dir": "/tmp", "extra": 1}])
def test_bad_fields(client, content):
    with pytest.raises(RemoteError) as e:
        client.request("list", content)
    assert e.value.ename == "ContentError", e.value


def test_the_entry_bound(tmp_path):
    d = tmp_path / "many"
    d.mkdir()
    for i in range(12):
        (d / f"f{i:02d}").write_bytes(b"")
    assert len(list_reply(str(d), None, [tmp_path], max_entries=12)["files"]) == 12
    with pytest.raises(Exception) as e:
        list_reply(str(d), None, [tmp_path], max_entries=11)
    assert type(e.value).__name__ == "LimitError"
    # a pattern does not lift the bound: entries are counted before it
    with pytest.raises(Exception) as e:
        list_reply(str(d), "f00", [tmp_path], max_entries=11)
    assert type(e.value).__name__ == "LimitError"
