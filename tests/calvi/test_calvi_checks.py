"""No silent wrong calibration: implausible fits refused, uncertainties that mean something."""

from __future__ import annotations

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
def test_parallax_beyond_the_labelling_limit_is_refused_not_silent():
    # 45 degrees, 3 mm deep staggered plate: the back dots shift by more than a quarter of
    # the step, the lattice cannot be labelled from the points (see docs/calvi.md); the
    # labels come out wrong and both fits must refuse rather than write a model
    from calvi_plates import light

    from pairs_cl.calvi._render import render_plate, scheimpflug_camera

    cam = scheimpflug_camera(45.0, distance=600.0, focal_mm=22.0, shape=(640, 640),
                             distortion=(0.05, 0.0, 0.0, 0.0, 0.0))
    dets = []
    for z in (-1.0, 1.0):
        r = render_plate(cam, shape=(640, 640), pitch=PITCH, dot_diameter=3.0,
                         i_range=range(-5, 6), j_range=range(-5, 6), z=z, layout="staggered",
                         depth=DEPTH, marks={(0, 0): "square"}, texture=0.35, speckles=3,
                         illumination=light, blur_sigma=1.0, noise_sigma=0.01, supersample=3,
                         seed=11)
        dets.append(detect(r.image, pitch=PITCH, z=z, depth=DEPTH, alternate="staggered"))
    for model in ("soloff", "pinhole"):
        with pytest.raises(ImplausibleFitError):
            calibrate(dets, model=model)
