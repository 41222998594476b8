"""No silent wrong calibration: implausible fits refused, uncertainties that mean something."""

from __future__ import annotations

import importlib

import numpy as np
import pytest
from calvi_cameras import plane_views, stereo_camera
from calvi_plates import DEPTH, PITCH, plate

from pairs_cl.calvi import ImplausibleFitError, calibrate, detect
from pairs_cl.calvi._views import View


def _noisy(cam, zs, sigma, rng, half=(8, 6)):
    return [(uv + rng.normal(0, sigma, uv.shape), w) for uv, w in plane_views(cam, zs, half=half)]


def test_estimated_poses_on_parallel_planes_refused_not_reported_exact(rng):
    # frontal parallel planes moved along the axis: with free poses the distance and the
    # focal length trade off; the fit must say so instead of returning a focal length
    views = _noisy(stereo_camera(0.0), (-2.0, 0.0, 2.0), 0.05, rng, half=(5, 4))
    with pytest.raises(ImplausibleFitError, match="collapsed|do not determine the focal"):
        calibrate(views, model="pinhole", poses="estimate", image_size=(800, 600))
    # control: the same views with known poses are fine (fx within its std of the truth)
    cal = calibrate(views, model="pinhole", image_size=(800, 600))
    assert abs(cal.model.camera_matrix[0, 0] - 2400.0) < 4 * cal.std("fx")


def test_focal_length_outside_what_the_image_allows_is_refused(rng):
    views = _noisy(stereo_camera(35.0), (-2.0, 0.0, 2.0), 0.01, rng)
    # the same points claimed to come from a 16 px sensor: f = 2400 px is 150 image widths
    with pytest.raises(ImplausibleFitError, match="no real lens"):
        calibrate(views, model="pinhole", image_size=(16, 12))
    assert calibrate(views, model="pinhole", image_size=(16, 12), check=False).rms < 0.05


@pytest.mark.slow
def test_wrong_levels_give_an_error_not_a_model():
    # a two-level plate with the levels' depth given wrongly (3 mm read as 30 mm): the
    # pinhole fit cannot explain the points; refused because the RMS is far above the
    # detection noise (the issue's --depth 3 case: RMS 353 px, exit 0)
    r = plate(30.0, 0.0)
    det = detect(r.image, pitch=PITCH, depth=DEPTH, alternate="staggered")
    wrong = det.world_xyz.copy()
    wrong[det.level == 1, 2] = -30.0
    bad = type(det)(det.image_xy, det.grid_ij, wrong, det.image_shape, det.rejected_xy,
                    "plane.tif", det.level, det.centre_std, det.axes_px)
    with pytest.raises(ImplausibleFitError):
        calibrate([bad], model="pinhole")
    assert calibrate([det], model="pinhole").rms < 0.1  # control


@pytest.mark.slow
def test_parameter_std_matches_monte_carlo_spread():
    # 40 noisy repetitions of a 3-plane calibration: the std predicted from the covariance
    # (scaled by the residual variance) is within 30 % of the spread of the estimates
    cam = stereo_camera(35.0)
    rng = np.random.default_rng(5)
    names = ("fx", "cx", "cy", "k1", "tz")
    est, pred = [], []
    for _ in range(40):
        views = _noisy(cam, (-3.0, 0.0, 3.0), 0.1, rng, half=(5, 4))
        cal = calibrate([View(uv, w) for uv, w in views], model="pinhole")
        est.append([cal.parameters[cal.parameter_names.index(n)] for n in names])
        pred.append([cal.std(n) for n in names])
    spread = np.std(est, axis=0, ddof=1)
    predicted = np.mean(pred, axis=0)
    # 40 samples: the spread itself is known to ~11 %, so 30 % is a real test
    np.testing.assert_allclose(predicted / spread, 1.0, atol=0.3)


@pytest.mark.slow
def test_deep_staggered_plate_at_45_degrees_is_labelled_level_by_level(monkeypatch):
    # 45 degrees, 3 mm deep staggered plate: the back dots shift by more than a quarter of
    # the diagonal step, which scrambles the diagonal growth; each level grown as a lattice
    # of its own (``_order_sublattices``) labels every dot right
    from calvi_plates import light

    from pairs_cl.calvi._render import render_plate, scheimpflug_camera

    detect_module = importlib.import_module("pairs_cl.calvi.detect")
    cam = scheimpflug_camera(45.0, distance=600.0, focal_mm=22.0, shape=(640, 640),
                             distortion=(0.05, 0.0, 0.0, 0.0, 0.0))
    plates = [render_plate(cam, shape=(640, 640), pitch=PITCH, dot_diameter=3.0,
                           i_range=range(-5, 6), j_range=range(-5, 6), z=z, layout="staggered",
                           depth=DEPTH, marks={(0, 0): "square"}, texture=0.35, speckles=3,
                           illumination=light, blur_sigma=1.0, noise_sigma=0.01, supersample=3,
                           seed=11) for z in (-1.0, 1.0)]
    dets = []
    for r, z in zip(plates, (-1.0, 1.0), strict=True):
        det = detect(r.image, pitch=PITCH, z=z, depth=DEPTH, alternate="staggered")
        d = np.linalg.norm(det.image_xy[:, None] - r.image_xy[None], axis=2)
        m = np.argmin(d, axis=1)
        assert len(det) == len(r.image_xy) == len(set(m.tolist()))  # 139 and 145 dots
        np.testing.assert_array_equal(det.world_xyz, r.world_xyz[m])  # no wrong index
        np.testing.assert_array_equal(det.level, r.level[m])
        err = det.image_xy - r.image_xy[m]
        assert np.sqrt(np.mean(np.sum(err**2, axis=1))) < 0.06  # measured 0.052, 0.050
        dets.append(det)
    # measured (3 planes): Soloff 0.054, pinhole 0.047 px; goals for a tilted camera
    assert calibrate(dets, model="soloff").rms < 0.08
    pin = calibrate(dets, model="pinhole")
    assert pin.rms < 0.12
    g = np.mgrid[-45:46:7.5, -45:46:7.5].reshape(2, -1).T
    w = np.column_stack((g, np.full(len(g), -0.5)))
    uv = cam.project(w)
    inside = np.all((uv > 40) & (uv < 600), axis=1)
    e = pin.model.project(w[inside]) - uv[inside]
    assert np.sqrt(np.mean(np.sum(e**2, axis=1))) < 0.1
    # control: the diagonal growth alone mislabels; then both fits refuse (not silent)
    monkeypatch.setattr(detect_module, "_order_sublattices", lambda pts, seed: {})
    bad = [detect(r.image, pitch=PITCH, z=z, depth=DEPTH, alternate="staggered")
           for r, z in zip(plates, (-1.0, 1.0), strict=True)]
    for model in ("soloff", "pinhole"):
        with pytest.raises(ImplausibleFitError):
            calibrate(bad, model=model)
