"""The pairs-cl command line: the demo, piv on image files, and one-line user errors."""

import subprocess
import sys

import numpy as np
import pytest
import tifffile

import pairs_cl
from pairs_cl import synthetic
from pairs_cl.cli import main


@pytest.mark.slow
def test_demo_runs_as_installed_and_prints_its_error(tmp_path):
    # the installed console script, in a fresh process (as a user would run it)
    out = subprocess.run(
        [sys.executable, "-m", "pairs_cl", "demo", "-o", str(tmp_path)],
        capture_output=True, text=True, timeout=300,
    )
    assert out.returncode == 0, out.stderr
    assert "RMS" in out.stdout and "px" in out.stdout
    rms = float(out.stdout.split("RMS ")[1].split(" px")[0])
    assert rms < 0.05  # 512 px vortex (core 32 px), accurate preset: ~0.02 px
    ds = pairs_cl.read_result(tmp_path / "demo.nc")
    assert set(ds.data_vars) >= {"u", "v", "flags"}
    assert (tmp_path / "demo.png").stat().st_size > 10_000


def test_piv_on_tiff_files(tmp_path, capsys):
    pair = synthetic.make_pair((192, 256), synthetic.Uniform(2.25, -1.5), seed=3)
    tifffile.imwrite(tmp_path / "a.tif", pair.frame_a)
    tifffile.imwrite(tmp_path / "b.tif", pair.frame_b)
    rc = main(["piv", str(tmp_path / "a.tif"), str(tmp_path / "b.tif"), "--preset", "fast",
               "-o", str(tmp_path / "r.nc"), "--plot", str(tmp_path / "r.png"), "-q"])
    assert rc == 0
    ds = pairs_cl.read_result(tmp_path / "r.nc")
    inner = ds.isel(x=slice(2, -2), y=slice(2, -2))
    # 16-bit TIFF in, the known shift out; the bilinear 'fast' preset keeps bilinear
    # interpolation's bias at quarter-pixel half-shifts (0.05-0.06 px measured)
    assert abs(float(inner.u.mean()) - 2.25) < 0.08 and abs(float(inner.v.mean()) + 1.5) < 0.08
    assert (tmp_path / "r.png").exists()


@pytest.mark.parametrize("args,words", [
    (["piv", "missing_a.tif", "missing_b.tif", "-o", "r.nc"], "does not exist"),
    (["piv", "A", "B", "-o", "r.nc", "--config", "nope.toml"], "cannot read configuration"),
    # an image (binary) where a text file is due: was a UnicodeDecodeError's traceback
    (["piv", "a.tif", "a.tif", "-o", "r.nc", "--config", "j.bmp"], "is not a text file"),
    (["piv", "a.tif", "a.tif", "-o", "r.nc", "--calibration", "j.bmp", "--dt", "1"],
     "is not a CalVi camera file"),
    (["stereo", "j.bmp", "--cam1", "a.tif", "a.tif", "--cam2", "a.tif", "a.tif", "-o",
      "s.nc"], "is not a CalVi camera file"),
    # a text file where an image is due: was imageio's plugin deprecation line and jargon
    (["piv", "a.tif", "notes.txt", "-o", "r.nc"], ".txt is not an image format"),
    (["piv", "a.tif", "notes.png", "-o", "r.nc"], "its content is not a .png image"),
])
def test_user_errors_are_one_line_with_exit_2(tmp_path, capsys, monkeypatch, args, words):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "A").write_bytes(b"x")
    (tmp_path / "j.bmp").write_bytes(b"BM\xe6\x00\xff" * 20)
    (tmp_path / "notes.txt").write_text("not an image\n")
    (tmp_path / "notes.png").write_text("not an image\n")
    pair = synthetic.make_pair((64, 64), synthetic.Uniform(1.0, 0.0), seed=1)
    tifffile.imwrite(tmp_path / "a.tif", pair.frame_a)
    assert main(args) == 2
    err = capsys.readouterr().err.strip()
    assert words in err and len(err.splitlines()) == 1 and "Traceback" not in err, err
    assert not (tmp_path / "r.nc").exists() and not (tmp_path / "s.nc").exists()


def test_frames_of_different_sizes(tmp_path, capsys):
    tifffile.imwrite(tmp_path / "a.tif", np.zeros((64, 64), np.uint16))
    tifffile.imwrite(tmp_path / "b.tif", np.zeros((64, 32), np.uint16))
    assert main(["piv", str(tmp_path / "a.tif"), str(tmp_path / "b.tif"), "-o",
                 str(tmp_path / "r.nc")]) == 2
    assert "different shapes" in capsys.readouterr().err


def test_background_and_mask_options(tmp_path):
    pair = synthetic.make_pair((128, 128), synthetic.Uniform(1.5, 0.5), seed=4)
    bg = np.full((128, 128), 500, np.uint16)
    for i, f in enumerate((pair.frame_a, pair.frame_b)):
        tifffile.imwrite(tmp_path / f"f{i}.tif",
                         np.clip(f.astype(np.int64) + bg, 0, 65535).astype(np.uint16))
    tifffile.imwrite(tmp_path / "bg.tif", bg)
    mask = np.zeros((128, 128), np.uint8)
    mask[:, :40] = 255
    tifffile.imwrite(tmp_path / "mask.tif", mask)
    rc = main(["piv", str(tmp_path / "f0.tif"), str(tmp_path / "f1.tif"), "--preset", "fast",
               "--background", str(tmp_path / "bg.tif"), str(tmp_path / "bg.tif"),
               "--mask", str(tmp_path / "mask.tif"), "-o", str(tmp_path / "r.nc"), "-q"])
    assert rc == 0
    ds = pairs_cl.read_result(tmp_path / "r.nc")
    left = ds.where(ds.x < 20, drop=True)
    assert np.all(np.isnan(left.u.values))  # windows inside the mask give no vector
    assert main(["background", str(tmp_path / "f0.tif"), str(tmp_path / "f1.tif"),
                 "-o", str(tmp_path / "min.tif")]) == 0
    assert tifffile.imread(tmp_path / "min.tif").min() >= 500
