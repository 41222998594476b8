"""``pairs-cl calibrate`` on rendered real-condition plates: staggered plate with marks,
axes by clicks, readable one-line errors that name the image, the per-plane report."""

from __future__ import annotations

import numpy as np
import tifffile
from calvi_plates import DEPTH, PITCH, plate

from pairs_cl.calvi import load
from pairs_cl.cli import main


def _write(tmp_path, zs):
    paths = []
    for z in zs:
        paths.append(str(tmp_path / f"plane{z:+g}.tif"))
        tifffile.imwrite(paths[-1], plate(30.0, z).image)
    return paths


def test_staggered_plate_with_axis_clicks_and_per_plane_report(tmp_path, capsys):
    zs = (-1.0, 1.0)
    paths = _write(tmp_path, zs)
    r = plate(30.0, 0.0)
    # clicks: the origin on the front dot (2, 1), +X towards (1, 1): the frame turned 180°
    at = {tuple(c): xy for c, xy, lv in zip(r.grid_ij, r.image_xy, r.level, strict=True)
          if lv == 0}
    o, x = at[(2, 1)], at[(1, 1)]
    out, rep = tmp_path / "cam.json", tmp_path / "report.png"
    argv = ["calibrate", *paths, "--pitch", str(PITCH), "--z=-1,1", "--depth", str(DEPTH),
            "--alternate", "staggered", "--origin", f"{o[0]:.1f},{o[1]:.1f}",
            "--x-axis", f"{x[0]:.1f},{x[1]:.1f}", "--model", "soloff", "-o", str(out),
            "--report", str(rep)]
    assert main(argv) == 0
    table = capsys.readouterr().out
    rms = float([ln.split() for ln in table.splitlines() if ln.startswith("all ")][0][3])
    assert rms < 0.08
    model = load(out)
    # the written model maps the world frame set by the clicks: X and Y reversed about
    # the clicked origin (right-handed, +Z still towards the camera)
    w = np.array([[0.0, 0.0, 0.0], [15.0, 7.5, -1.5], [-30.0, -15.0, 0.5]])
    true_w = np.column_stack((2 * PITCH - w[:, 0], PITCH - w[:, 1], w[:, 2]))
    from calvi_plates import camera
    err = model.project(w) - camera(30.0).project(true_w)
    assert np.abs(err).max() < 0.15
    assert rep.stat().st_size > 10_000
    assert not [p for p in tmp_path.iterdir() if p.name.endswith(".part")]


def test_bad_inputs_give_one_line_naming_the_image(tmp_path, capsys):
    txt = tmp_path / "notes.tif"
    txt.write_text("this is not an image\n")
    assert main(["calibrate", str(txt), "--pitch", "15"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "notes.tif" in err and "Traceback" not in err
    noise = tmp_path / "noise.tif"
    rng = np.random.default_rng(0)
    tifffile.imwrite(noise, rng.integers(0, 65535, (256, 256)).astype(np.uint16))
    assert main(["calibrate", str(noise), "--pitch", "15"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "noise.tif" in err
    # a staggered plate without the origin: the hint is in the command line's spelling
    paths = _write(tmp_path, (0.0,))
    img = plate(30.0, 0.0, marks=False).image
    tifffile.imwrite(paths[0], img)
    assert main(["calibrate", paths[0], "--pitch", "15", "--depth", "3"]) == 2
    err = capsys.readouterr().err.strip()
    assert "plane+0.tif" in err and "--origin U,V" in err and "origin=(u, v)" not in err
