"""The input model: patterns, numbered sequences, pairings, missing/unreadable files."""

from __future__ import annotations

import pytest
import tifffile

from pairs_cl.errors import ConfigError, InputError
from pairs_cl.gui_tk.inputs import InputSpec, detect_pattern


def _seq(folder, n, shape=(32, 32)):
    folder.mkdir(parents=True, exist_ok=True)
    import numpy as np

    for i in range(n):
        tifffile.imwrite(folder / f"img_{i:05d}.tif", np.zeros(shape, np.uint16))
    return folder


def test_pattern_pairs_sorted_with_first_step_count(image_dir, tmp_path, frames):
    from _gui_helpers import write_pairs

    d = write_pairs(tmp_path / "many", frames, n=6)
    spec = InputSpec(folder=str(d), pattern_a="*_a.tif", pattern_b="*_b.tif")
    pairs = spec.pairs(check=True)
    assert [(e.a.name, e.b.name) for e in pairs][:2] == [("run_000_a.tif", "run_000_b.tif"),
                                                        ("run_001_a.tif", "run_001_b.tif")]
    assert all(e.ok and e.shape == (128, 128) for e in pairs)
    spec.first, spec.step, spec.count = 1, 2, 2
    assert [e.a.name for e in spec.pairs()] == ["run_001_a.tif", "run_003_a.tif"]


def test_sequence_pairings(tmp_path):
    d = _seq(tmp_path / "seq", 6)
    spec = InputSpec(folder=str(d), mode="sequence", template="img_{:05d}.tif")
    assert [(e.a.name[-6:-4], e.b.name[-6:-4]) for e in spec.pairs()] == \
        [("00", "01"), ("02", "03"), ("04", "05")]
    spec.pairing = "time-resolved"
    assert [(int(e.a.stem[-5:]), int(e.b.stem[-5:])) for e in spec.pairs()] == \
        [(0, 1), (1, 2), (2, 3), (3, 4), (4, 5)]
    spec.first, spec.step, spec.count = 1, 2, 3  # frames 1, 3, 5
    assert [(int(e.a.stem[-5:]), int(e.b.stem[-5:])) for e in spec.pairs()] == \
        [(1, 3), (3, 5)]


def test_missing_unreadable_and_other_size_are_marked(tmp_path):
    import numpy as np

    d = _seq(tmp_path / "seq", 6)
    (d / "img_00003.tif").unlink()
    (d / "img_00004.tif").write_bytes(b"not a tiff")
    tifffile.imwrite(d / "img_00007.tif", np.zeros((16, 16), np.uint16))
    tifffile.imwrite(d / "img_00006.tif", np.zeros((16, 16), np.uint16))
    spec = InputSpec(folder=str(d), mode="sequence", template="img_{:05d}.tif", count=8)
    pairs = spec.pairs(check=True)
    assert pairs[0].ok
    assert "frame B img_00003.tif missing" in pairs[1].problem
    assert "frame A unreadable" in pairs[2].problem
    assert "differs from the first pair's (32, 32)" in pairs[3].problem
    assert [e.ok for e in pairs] == [True, False, False, False]


def test_bad_inputs_say_what_to_do(tmp_path):
    empty = tmp_path / "empty"
    empty.mkdir()
    (empty / "notes.txt").write_text("x")
    with pytest.raises(InputError, match="holds no images"):
        InputSpec(folder=str(empty)).pairs()
    d = _seq(tmp_path / "seq", 2)
    with pytest.raises(InputError, match=r"pattern '\*_a.tif' matches no file .*img_00000"):
        InputSpec(folder=str(d)).pairs()
    with pytest.raises(InputError, match="no input folder chosen"):
        InputSpec().pairs()
    with pytest.raises(InputError, match="does not exist"):
        InputSpec(folder=str(tmp_path / "nope")).pairs()
    with pytest.raises(InputError, match="matches nothing"):
        InputSpec(folder=str(d), mode="sequence", template="x_{}.tif").pairs()
    with pytest.raises(ConfigError, match="must hold one"):
        InputSpec(mode="sequence", template="img.tif")
    with pytest.raises(ConfigError, match="step must be an integer >= 1"):
        InputSpec(step=0)
    with pytest.raises(ConfigError, match="pairing must be"):
        InputSpec(pairing="1-3")


def test_detect_pattern(image_dir, tmp_path):
    assert detect_pattern(image_dir) == {"mode": "pattern", "pattern_a": "*_a.tif",
                                         "pattern_b": "*_b.tif"}
    d = _seq(tmp_path / "seq", 4)
    got = detect_pattern(d)
    assert got["mode"] == "sequence" and got["template"] == "img_{:05d}.tif"
    assert InputSpec(folder=str(d), **got).pairs()[1].a.name == "img_00002.tif"
