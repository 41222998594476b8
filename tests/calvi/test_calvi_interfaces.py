"""Public surface, model files, report and the ``calibrate`` command line."""

from __future__ import annotations

import argparse
import json

import numpy as np
import pytest
import tifffile
from calvi_cameras import plane_views, stereo_camera

import pairs_cl.calvi as calvi
from pairs_cl.calvi import ModelFileError, calibrate, load, save
from pairs_cl.calvi._render import look_at, render_dot_target
from pairs_cl.calvi.cli import register
from pairs_cl.calvi.refraction import Cylinder, CylinderModel

ZS = (-4.0, -2.0, 0.0, 2.0, 4.0)


def test_public_names_are_pinned():
    assert sorted(calvi.__all__) == sorted([
        "MODELS", "Calibration", "CalibrationError", "ChessboardNotFoundError", "Cylinder",
        "CylinderModel", "DegenerateGeometryError", "Detection", "ImplausibleFitError",
        "ModelFileError",
        "PinholeModel", "PolynomialModel", "RationalModel", "TargetNotFoundError",
        "TooFewPointsError", "View", "calibrate", "calibrate_cameras", "detect",
        "detect_chessboard", "estimate_plane_constants", "load",
        "plot_residuals", "residual_table", "save",
    ])
    assert all(issubclass(getattr(calvi, n), ValueError) for n in calvi.__all__
               if n.endswith("Error"))


@pytest.mark.parametrize("kind", ["pinhole", "soloff", "rational", "cylinder"])
def test_model_file_round_trip(tmp_path, camera, kind):
    views = plane_views(camera, ZS)
    w = np.concatenate([v[1] for v in views])
    if kind == "cylinder":
        model = CylinderModel(camera, Cylinder([1, 0, 0], [0, 1, 0], 25.0, 28.0))
        w = w[w[:, 0] ** 2 + w[:, 2] ** 2 < 22**2]
    else:
        model = calibrate(views, model=kind).model
    path = tmp_path / "cam.json"
    save(model, path)
    back = load(path)
    assert type(back) is type(model)
    # JSON keeps float64 exactly (repr round trip): identical projections
    np.testing.assert_array_equal(back.project(w), model.project(w))


def test_calibration_file_keeps_residual_summary(tmp_path, camera):
    cals = [calibrate(plane_views(c, ZS)) for c in (camera, stereo_camera(-35.0))]
    save(cals, tmp_path / "stereo.json")
    doc = json.loads((tmp_path / "stereo.json").read_text())
    assert doc["schema_version"] == 1 and len(doc["cameras"]) == 2
    assert doc["calibration"][1]["rms"] == cals[1].rms
    assert len(load(tmp_path / "stereo.json")) == 2


def test_bad_model_files(tmp_path):
    (tmp_path / "a.json").write_text("{not json")
    with pytest.raises(ModelFileError, match="not valid JSON"):
        load(tmp_path / "a.json")
    (tmp_path / "b.json").write_text(json.dumps({"schema": "pairs_cl.calvi.cameras",
                                                 "schema_version": 99, "cameras": []}))
    with pytest.raises(ModelFileError, match="Update pairs-cl"):
        load(tmp_path / "b.json")


def test_report_table_and_png(tmp_path, camera):
    cal = calibrate(plane_views(camera, ZS))
    table = calvi.residual_table(cal)
    assert len(table.splitlines()) >= len(ZS) + 2 and "fx" in table
    calvi.plot_residuals(cal, tmp_path / "r.png")
    assert (tmp_path / "r.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def _cli(argv):
    parser = argparse.ArgumentParser(prog="pairs-cl")
    register(parser.add_subparsers(dest="command"))
    args = parser.parse_args(argv)
    return args.func(args)


def test_cli_points_file(tmp_path, camera, capsys):
    rows = ["view,X,Y,Z,u,v"]
    for k, (uv, w) in enumerate(plane_views(camera, ZS)):
        rows += [
            f"z{k},{a},{b},{c},{float(u)!r},{float(v)!r}"
            for (a, b, c), (u, v) in zip(w, uv, strict=True)
        ]
    (tmp_path / "pts.csv").write_text("\n".join(rows) + "\n")
    rc = _cli(["calibrate", str(tmp_path / "pts.csv"), "--model", "soloff",
               "-o", str(tmp_path / "m.json"), "--report", str(tmp_path / "m.png")])
    assert rc == 0
    out = capsys.readouterr().out
    assert "z4" in out and "all" in out
    assert isinstance(load(tmp_path / "m.json"), calvi.PolynomialModel)
    assert (tmp_path / "m.png").exists()


@pytest.mark.slow
def test_cli_images_end_to_end(tmp_path, capsys):
    # three 16-bit TIFFs of a target at z = -5, 0, 5 seen at 30°: detect, calibrate, save
    a = np.deg2rad(30.0)
    rvec, tvec = look_at([400.0 * np.sin(a), 0.0, 400.0 * np.cos(a)], [0.0, 0.0, 0.0])
    cam = calvi.PinholeModel([[1600.0, 0, 322.0], [0, 1600.0, 238.0], [0, 0, 1]],
                             [-0.05, 0.0, 0, 0, 0], rvec, tvec)
    paths = []
    for k, z in enumerate((-5.0, 0.0, 5.0)):
        r = render_dot_target(cam, shape=(480, 640), pitch=10.0, dot_diameter=2.5, z=z,
                              i_range=range(-9, 10), j_range=range(-7, 8), blur_sigma=0.7,
                              noise_sigma=0.005, seed=k, supersample=6)
        paths.append(str(tmp_path / f"t{k}.tif"))
        tifffile.imwrite(paths[-1], r.image)
    rc = _cli(["calibrate", *paths, "--pitch", "10", "--z=-5,0,5", "-o",
               str(tmp_path / "cam.json")])
    assert rc == 0
    model = load(tmp_path / "cam.json")
    # detections good to ~0.02 px give the focal length to 0.1 % (acceptance level)
    assert abs(model.camera_matrix[0, 0] / 1600.0 - 1) < 1e-3
    assert "t2.tif" in capsys.readouterr().out


def test_cli_user_errors_exit_2_with_one_line(tmp_path, capsys):
    assert _cli(["calibrate", str(tmp_path / "missing.tif"), "--pitch", "5"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "does not exist" in err
    assert _cli(["calibrate", str(tmp_path / "x.tif")]) == 2
    assert "--pitch" in capsys.readouterr().err
    flat = np.full((64, 64), 100, np.uint16)
    tifffile.imwrite(tmp_path / "flat.tif", flat)
    assert _cli(["calibrate", str(tmp_path / "flat.tif"), "--pitch", "5"]) == 2
    assert "no dots" in capsys.readouterr().err
