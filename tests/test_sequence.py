"""The pairs of an experiment from patterns, folders, list files and double-frame TIFFs."""

import numpy as np
import pytest
import tifffile

from pairs_cl.errors import InputError
from pairs_cl.sequence import (
    file_hash,
    from_folder,
    from_list,
    from_paths,
    from_patterns,
    read_frame,
    sequence_from_args,
)


def _write(path, value=0, shape=(8, 8)):
    tifffile.imwrite(path, np.full(shape, value, np.uint16))
    return path


def _names(seq):
    return [(p.index, p.a.path.name, p.b.path.name) for p in seq]


def test_two_numbered_patterns_pair_by_number_not_by_text(tmp_path):
    for n in (1, 2, 9, 10):  # 9 before 10: numbers, not text order
        _write(tmp_path / f"A{n:03d}.tif")
        _write(tmp_path / f"B{n:03d}.tif")
    for pat_a, pat_b in ((f"{tmp_path}/A%03d.tif", f"{tmp_path}/B%03d.tif"),
                         (f"{tmp_path}/A###.tif", f"{tmp_path}/B###.tif"),
                         (f"{tmp_path}/A{{:03d}}.tif", f"{tmp_path}/B{{:03d}}.tif"),
                         (f"{tmp_path}/A*.tif", f"{tmp_path}/B*.tif")):
        seq = from_patterns(pat_a, pat_b)
        assert _names(seq) == [(0, "A001.tif", "B001.tif"), (1, "A002.tif", "B002.tif"),
                               (2, "A009.tif", "B009.tif"), (3, "A010.tif", "B010.tif")]


def test_glob_patterns_pair_by_the_number_their_wildcards_match(tmp_path):
    """OpenPIV's test2 naming, 2image_N0.tif (A) and 2image_N1.tif (B): the number of a
    frame is the one its pattern's wildcard matched (N), not the name's last number (N0,
    N1: no A frame would have its B frame)."""
    for n in (1, 2, 3):
        _write(tmp_path / f"2image_{n}0.tif")
        _write(tmp_path / f"2image_{n}1.tif")
    want = [(k, f"2image_{n}0.tif", f"2image_{n}1.tif") for k, n in enumerate((1, 2, 3))]
    for wild in ("?", "*"):
        assert _names(from_patterns(f"{tmp_path}/2image_{wild}0.tif",
                                    f"{tmp_path}/2image_{wild}1.tif")) == want
    for n in (1, 2):  # a wildcard in the folder: run1/frame_a.tif ...
        (tmp_path / f"run{n}").mkdir()
        _write(tmp_path / f"run{n}" / "frame_a.tif")
        _write(tmp_path / f"run{n}" / "frame_b.tif")
    seq = from_patterns(f"{tmp_path}/run*/frame_a.tif", f"{tmp_path}/run*/frame_b.tif")
    assert [(p.a.path.parent.name, p.b.path.parent.name) for p in seq] == [("run1", "run1"),
                                                                          ("run2", "run2")]
    (tmp_path / "2image_31.tif").unlink()  # the control: a missing B frame is still named
    with pytest.raises(InputError, match=r"A frames without a B frame: .*2image_30\.tif"):
        from_patterns(f"{tmp_path}/2image_?0.tif", f"{tmp_path}/2image_?1.tif")


def test_unpaired_frames_are_named(tmp_path):
    for n in (1, 2, 3):
        _write(tmp_path / f"A{n}.tif")
    for n in (1, 3, 4):
        _write(tmp_path / f"B{n}.tif")
    with pytest.raises(InputError, match=r"A2\.tif.*B4\.tif"):
        from_patterns(f"{tmp_path}/A*.tif", f"{tmp_path}/B*.tif")


def test_one_run_paired_both_ways(tmp_path):
    for n in range(1, 7):
        _write(tmp_path / f"img_{n}.tif")
    seq = from_patterns(f"{tmp_path}/img_*.tif")
    assert _names(seq) == [(0, "img_1.tif", "img_2.tif"), (1, "img_3.tif", "img_4.tif"),
                           (2, "img_5.tif", "img_6.tif")]
    tr = from_patterns(f"{tmp_path}/img_*.tif", pairing="1-2/2-3")
    assert [(a, b) for _, a, b in _names(tr)] == [(f"img_{n}.tif", f"img_{n + 1}.tif")
                                                  for n in range(1, 6)]
    with pytest.raises(InputError, match="pairing must be one of"):
        from_patterns(f"{tmp_path}/img_*.tif", pairing="1-3")


def test_odd_run_and_gaps_are_refused_with_names(tmp_path):
    for n in (1, 2, 3):
        _write(tmp_path / f"f{n}.tif")
    with pytest.raises(InputError, match=r"odd number of frames \(3\).*f3\.tif"):
        from_patterns(f"{tmp_path}/f*.tif")
    (tmp_path / "f2.tif").unlink()
    _write(tmp_path / "f4.tif")
    with pytest.raises(InputError, match=r"frame number\(s\) 2 missing"):
        from_patterns(f"{tmp_path}/f*.tif", pairing="1-2/2-3")


def test_folder_naming_is_recognised(tmp_path):
    ab = tmp_path / "ab"
    ab.mkdir()
    for n in (1, 2, 10):
        _write(ab / f"run{n}_a.tif")
        _write(ab / f"run{n}_b.tif")
    assert _names(from_folder(ab)) == [(0, "run1_a.tif", "run1_b.tif"),
                                       (1, "run2_a.tif", "run2_b.tif"),
                                       (2, "run10_a.tif", "run10_b.tif")]
    _write(ab / "run11_a.tif")
    with pytest.raises(InputError, match=r"without a partner: .*run11_a\.tif"):
        from_folder(ab)
    num = tmp_path / "num"
    num.mkdir()
    for n in range(4):
        _write(num / f"cam_{n:05d}.png".replace(".png", ".tif"))
    assert [(a, b) for _, a, b in _names(from_folder(num, pairing="1-2/2-3"))] == [
        ("cam_00000.tif", "cam_00001.tif"), ("cam_00001.tif", "cam_00002.tif"),
        ("cam_00002.tif", "cam_00003.tif")]
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(InputError, match="holds no image files"):
        from_folder(empty)


def test_double_frame_tiffs(tmp_path):
    for name, value in (("x.tif", 1), ("y.tif", 5)):
        tifffile.imwrite(tmp_path / name, np.stack([np.full((4, 6), value, np.uint16),
                                                    np.full((4, 6), value + 1, np.uint16)]))
    seq = from_folder(tmp_path)
    assert [(p.a.name.endswith("x.tif[0]"), p.b.name.endswith("x.tif[1]")) for p in seq][0] \
        == (True, True)
    assert float(read_frame(seq[1].a).mean()) == 5 and float(read_frame(seq[1].b).mean()) == 6
    assert read_frame(seq[0].b).shape == (4, 6)
    # one file of many pages is a run of its pages
    tifffile.imwrite(tmp_path / "many.tif", np.arange(4, dtype=np.uint16)[:, None, None]
                     * np.ones((4, 3, 3), np.uint16), photometric="minisblack")
    run = from_paths([str(tmp_path / "many.tif")], pairing="1-2/2-3")
    assert len(run) == 3 and float(read_frame(run[2].b).max()) == 3


def test_list_file_pairs_and_runs(tmp_path):
    for n in range(4):
        _write(tmp_path / f"p{n}.tif", n)
    (tmp_path / "pairs.txt").write_text("# A B\np0.tif p1.tif\n\np2.tif\tp3.tif  # last\n")
    assert _names(from_list(tmp_path / "pairs.txt")) == [(0, "p0.tif", "p1.tif"),
                                                        (1, "p2.tif", "p3.tif")]
    (tmp_path / "run.lst").write_text("p0.tif\np1.tif\np2.tif\n")
    assert len(from_paths([str(tmp_path / "run.lst")], pairing="1-2/2-3")) == 2
    (tmp_path / "mixed.txt").write_text("p0.tif p1.tif\np2.tif\n")
    with pytest.raises(InputError, match="mixes lines"):
        from_list(tmp_path / "mixed.txt")


def test_first_count_step_keep_the_pair_index(tmp_path):
    for n in range(20):
        _write(tmp_path / f"i{n}.tif")
    seq = sequence_from_args([f"{tmp_path}/i*.tif"], first=1, count=3, step=2)
    assert [p.index for p in seq] == [1, 3, 5] and seq.total == 10
    assert seq[0].a.path.name == "i2.tif"
    with pytest.raises(InputError, match="--first must be in 0..9"):
        sequence_from_args([f"{tmp_path}/i*.tif"], first=10)
    with pytest.raises(InputError, match="--step must be 1 or more"):
        sequence_from_args([f"{tmp_path}/i*.tif"], step=0)


def test_missing_and_unreadable_files_are_named(tmp_path):
    _write(tmp_path / "a.tif")
    with pytest.raises(InputError, match=r"nothere\.tif' does not exist"):
        sequence_from_args([str(tmp_path / "a.tif"), str(tmp_path / "nothere.tif")])
    with pytest.raises(InputError, match="does not exist"):
        from_paths([str(tmp_path / "nope")])
    with pytest.raises(InputError, match="no file matches"):
        from_paths([f"{tmp_path}/zz*.tif", f"{tmp_path}/yy*.tif"])
    (tmp_path / "junk.tif").write_bytes(b"not a tiff")
    with pytest.raises(InputError, match=r"junk\.tif"):
        read_frame(from_paths([str(tmp_path / "a.tif"), str(tmp_path / "junk.tif")])[0].b)


def test_file_hash_follows_the_content(tmp_path):
    a = _write(tmp_path / "a.tif", 1)
    b = _write(tmp_path / "b.tif", 1)
    c = _write(tmp_path / "c.tif", 2)
    assert file_hash(a) == file_hash(b) != file_hash(c)
    assert file_hash(a).startswith("sha256:") and len(file_hash(a)) == 7 + 64


def test_time_resolved_pairing_of_given_pairs_is_refused(tmp_path):
    for n in (1, 2):
        _write(tmp_path / f"r{n}_a.tif")
        _write(tmp_path / f"r{n}_b.tif")
    with pytest.raises(InputError, match="time-resolved pairing 1-2/2-3 applies to a single run"):
        from_patterns(f"{tmp_path}/r*_a.tif", f"{tmp_path}/r*_b.tif", pairing="1-2/2-3")
    with pytest.raises(InputError, match="time-resolved pairing"):
        from_folder(tmp_path, pairing="1-2/2-3")
    assert len(from_folder(tmp_path)) == 2
