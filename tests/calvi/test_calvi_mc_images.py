"""The reported parameter std against the spread over re-rendered target images (issue 15):
the same plate and camera rendered with different seeds (texture, speckles, specks and
noise all drawn anew), detected and calibrated each time. The Monte-Carlo of
``test_calvi_checks`` perturbs projected points; this one goes through the images and the
detection, so the per-dot errors are the centre estimator's."""

from __future__ import annotations

import numpy as np
import pytest

from pairs_cl.calvi import calibrate, detect
from pairs_cl.calvi._render import render_plate, scheimpflug_camera

SHAPE = (320, 320)
SEEDS = 10


def _calibration(seed, cam):
    dets = []
    for z in (-1.0, 1.0):
        r = render_plate(cam, shape=SHAPE, pitch=12.0, dot_diameter=3.0, i_range=range(-3, 4),
                         j_range=range(-3, 4), z=z, layout="staggered", depth=2.0,
                         marks={(0, 0): "square", (1, 0): "triangle"}, texture=0.35,
                         speckles=3, specks=6,
                         blur_sigma=1.0, noise_sigma=0.01, supersample=4, seed=100 + seed)
        det = detect(r.image, pitch=12.0, z=z, depth=2.0, alternate="staggered",
                     fiducial="square")
        d = np.linalg.norm(det.image_xy[:, None] - r.image_xy[None], axis=2)
        m = np.argmin(d, axis=1)
        assert len(det) == len(r.image_xy)
        np.testing.assert_array_equal(det.world_xyz, r.world_xyz[m])  # no wrong index
        err = det.image_xy - r.image_xy[m]
        assert np.sqrt(np.mean(np.sum(err**2, axis=1))) < 0.06
        dets.append(det)
    return calibrate(dets, model="pinhole", fix=("skew", "k2", "k3", "p1", "p2"))


@pytest.mark.slow
def test_reported_std_matches_the_spread_over_rendered_images():
    # frontal: the Scheimpflug camera at 0 degrees is a pinhole with k1 (the model is exact,
    # so the residual is the detection's alone)
    cam = scheimpflug_camera(0.0, distance=600.0, focal_mm=22.0, shape=SHAPE,
                             distortion=(0.05, 0, 0, 0, 0))
    cals = [_calibration(s, cam) for s in range(SEEDS)]
    names = cals[0].parameter_names
    p = np.array([c.parameters for c in cals])
    s = np.array([c.parameter_std for c in cals])
    lens = cam.lens  # at 0 degrees the camera is exactly this pinhole, principal point moved
    truth = {"fx": lens.camera_matrix[0, 0], "fy": lens.camera_matrix[1, 1], "cx": cam.pp[0],
             "cy": cam.pp[1], "k1": 0.05, "tz": lens.tvec[2]}
    ratios, z = {}, []
    for n, t in truth.items():
        k = names.index(n)
        ratios[n] = np.sqrt(np.mean(s[:, k] ** 2)) / p[:, k].std(ddof=1)
        z.append((p[:, k] - t) / s[:, k])
    z = np.concatenate(z)
    print(ratios, np.sqrt(np.mean(z**2)))
    # reported std over the spread, geometric mean of the six parameters: within 30 %
    # (measured 0.91; per parameter 0.6-1.55: with 10 samples each spread is known to 24 %)
    assert 0.7 < np.exp(np.mean(np.log(list(ratios.values())))) < 1.3
    # the errors against the true camera in units of the reported std: rms within 30 % of 1
    # (60 values; bias included), and none beyond 4
    assert 0.7 < np.sqrt(np.mean(z**2)) < 1.3
    assert np.all(np.abs(z) < 4.0)
