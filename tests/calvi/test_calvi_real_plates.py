"""CalVi on rendered plates with the conditions of real calibration images (issue 15):
staggered two-level plate, dot-sized square and triangle marks, textured and shaded dots,
border cuts, specks, uneven light, blur, noise, 16 bit; a nearly frontal camera and a
Scheimpflug camera at 30 degrees. Every test checks the centre error, the world index of
every found point against the truth, and the reprojection RMS."""

from __future__ import annotations

import numpy as np
import pytest
from calvi_plates import DEPTH, PITCH, ZS, camera, plate

from pairs_cl.calvi import CalibrationError, TargetNotFoundError, calibrate, detect


def _check(r, det):
    """Match detections to the truth by position; return the centre errors (px)."""
    d = np.linalg.norm(det.image_xy[:, None] - r.image_xy[None], axis=2)
    m = np.argmin(d, axis=1)
    assert np.all(d[np.arange(len(m)), m] < 1.0)  # nothing found off a true dot
    assert len(set(m.tolist())) == len(m)
    # every complete dot found, also those next to the border (cut dots are no truth)
    assert len(det) == len(r.image_xy)
    # the world point of every dot, both levels: no wrong index, no wrong level
    np.testing.assert_array_equal(det.world_xyz, r.world_xyz[m])
    np.testing.assert_array_equal(det.level, r.level[m])
    return det.image_xy - r.image_xy[m]


@pytest.fixture(scope="module", params=[0.0, 30.0], ids=["frontal", "scheimpflug30"])
def views(request):
    angle = request.param
    out = []
    for z in ZS:
        r = plate(angle, z)
        # frontal: the parallax is too small to read the pattern, the user names it
        det = detect(r.image, pitch=PITCH, z=z, depth=DEPTH, alternate="staggered",
                     fiducial="square")
        out.append((r, det))
    return angle, out


@pytest.mark.slow
def test_staggered_plate_every_dot_labelled_and_centres_unbiased(views):
    angle, pairs = views
    err = np.concatenate([_check(r, det) for r, det in pairs])
    rms = float(np.sqrt(np.mean(np.sum(err**2, axis=1))))
    # texture and glint shading move an intensity centroid by 0.2-0.6 px (the renderer's
    # test); the edge ellipse alone gave 0.058 (frontal), 0.063 px (30 degrees), the 2-D
    # model fit 0.043, 0.042 px (including the perspective offset of the ellipse centre,
    # 0.01 px; issue 15's goal: 0.05 px)
    assert rms < 0.05
    assert np.all(np.abs(err.mean(axis=0)) < 0.02)  # no bias
    # the reported per-dot std is the size of the error (within 30 %; measured 0.8)
    std = np.concatenate([det.centre_std for _, det in pairs])
    assert 0.7 < np.sqrt(2 * np.mean(std**2)) / rms < 1.3
    dets = [det for _, det in pairs]
    # goals of issue 15: Soloff <= 0.06 / 0.08 px, pinhole <= 0.08 / 0.12 (frontal / tilted)
    soloff = calibrate(dets, model="soloff")
    pin = calibrate(dets, model="pinhole")
    # the perspective correction (ellipse centre -> image of the circle's centre) moved
    # the points towards the truth: the mean error drops (30 deg: 0.012 -> 0.003 px in u)
    corr = np.concatenate([v.image_xy for v in pin.views])
    truth = np.concatenate([r.image_xy[np.argmin(np.linalg.norm(
        det.image_xy[:, None] - r.image_xy[None], axis=2), axis=1)] for r, det in pairs])
    assert np.linalg.norm((corr - truth).mean(axis=0)) <= np.linalg.norm(err.mean(axis=0))
    assert np.all(np.abs((corr - truth).mean(axis=0)) < 0.008)
    # measured: Soloff 0.040 / 0.040, pinhole 0.042 / 0.041 px
    assert soloff.rms <= (0.06 if angle == 0 else 0.08)
    assert pin.rms <= (0.08 if angle == 0 else 0.12)
    # fit on the outer planes, predict the middle one (issue 15: within 0.2 / 0.3 px)
    for model in ("soloff", "pinhole"):
        held = calibrate([dets[0], dets[2]], model=model)
        e = held.model.project(dets[1].world_xyz) - dets[1].image_xy
        assert np.sqrt(np.mean(np.sum(e**2, axis=1))) < (0.2 if angle == 0 else 0.3)
    # the fitted models against the true camera, between the nodes and levels
    cam = camera(angle)
    g = np.mgrid[-45:46:7.5, -45:46:7.5].reshape(2, -1).T
    w = np.column_stack((g, np.full(len(g), -0.5)))
    uv = cam.project(w)
    inside = np.all((uv > 40) & (uv < 600), axis=1)
    for cal, bound in ((soloff, 0.1), (pin, 0.1)):
        e = cal.model.project(w[inside]) - uv[inside]
        assert np.sqrt(np.mean(np.sum(e**2, axis=1))) < bound


def test_pattern_is_read_from_the_points_and_contradictions_refused():
    r = plate(30.0, 0.0)
    det = detect(r.image, pitch=PITCH, depth=DEPTH)  # alternate by the pattern, auto mark
    _check(r, det)
    # the 15 mm pitch is the front lattice: front neighbours 15 mm apart, not 21.2 mm
    front = det.world_xyz[det.level == 0]
    d = np.linalg.norm(front[:, None, :2] - front[None, :, :2], axis=2)
    assert np.isclose(np.min(d[d > 0]), PITCH)
    with pytest.raises(CalibrationError, match="does not fit the plate"):
        detect(r.image, pitch=PITCH, depth=DEPTH, alternate="rows", name="cam1.tif")


def test_origin_click_anywhere_and_marks_never_neighbours():
    r = plate(30.0, 0.0)
    # a click on the dot at front (2, 1): it becomes the origin
    k = np.flatnonzero(np.all(r.grid_ij == (2, 1), axis=1) & (r.level == 0))[0]
    det = detect(r.image, pitch=PITCH, depth=DEPTH, origin=r.image_xy[k] + 0.8)
    shifted = r.world_xyz.copy()
    shifted[:, :2] -= (2 * PITCH, PITCH)
    d = np.linalg.norm(det.image_xy[:, None] - r.image_xy[None], axis=2)
    np.testing.assert_array_equal(det.world_xyz, shifted[np.argmin(d, axis=1)])
    # the marks were seen as marks, not as dots
    assert set(det.marks) == {"square", "triangle"}
    # the square's node is empty in the grid (the mark is no lattice point)
    assert not np.any(np.all(det.world_xyz[:, :2] == (-2 * PITCH, -PITCH), axis=1))


def test_lost_dot_is_not_taken_as_the_missing_dot_fiducial():
    # no marks, one dot lost to dust (a dark blob over it): "auto" must not take the hole
    # as the origin; it asks for the origin
    r = plate(30.0, 0.0, marks=False, specks=0)
    img = r.image.copy()
    u, v = r.image_xy[40]
    img[int(v) - 2 : int(v) + 3, int(u) - 9 : int(u) + 10] = img.min()  # a dark scratch
    with pytest.raises(TargetNotFoundError, match="origin"):
        detect(img, pitch=PITCH, depth=DEPTH, alternate="staggered", name="plane3.tif")


def test_noise_image_gives_one_readable_error():
    img = np.random.default_rng(0).integers(0, 65535, (256, 256)).astype(np.uint16)
    with pytest.raises(TargetNotFoundError):
        detect(img, pitch=PITCH, name="noise.tif")


def test_speck_touching_a_dot_neither_vetoes_nor_pulls_it():
    r = plate(30.0, 0.0, specks=0)
    img = r.image.copy()
    k = 50
    u, v = r.image_xy[k]
    # bright and dark specks (2-4 px) just outside the dot's edge (radius ~9.5 px)
    for du, dv, val in ((11.5, 0.0, img.max()), (0.0, -11.5, img.max()), (-8.5, 8.5, 0)):
        img[int(v + dv) - 1 : int(v + dv) + 2, int(u + du) - 1 : int(u + du) + 2] = val
    det = detect(img, pitch=PITCH, depth=DEPTH, alternate="staggered", fiducial="square")
    err = _check(r, det)
    d = np.linalg.norm(det.image_xy - r.image_xy[k], axis=1)
    assert d.min() < 0.15  # found, and its edge fit ignored the specks
    assert np.sqrt(np.mean(np.sum(err**2, axis=1))) < 0.07
