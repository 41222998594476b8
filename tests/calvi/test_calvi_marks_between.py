"""Dot-sized fiducial marks between the lattice nodes (issue 15): at the centre of a square
or halfway between two neighbours; the origin is the node whose +X+Y cell holds the mark.
Every test checks the world point of every dot, the centre error and a fit against the true
camera."""

from __future__ import annotations

from functools import lru_cache

import numpy as np
import pytest

from pairs_cl.calvi import TargetNotFoundError, calibrate, detect
from pairs_cl.calvi._render import render_plate, scheimpflug_camera

SHAPE = (400, 400)
PITCH = 10.0


@lru_cache(maxsize=2)
def _camera(angle=30.0):
    return scheimpflug_camera(angle, distance=600.0, focal_mm=22.0, shape=SHAPE,
                              distortion=(0.05, 0, 0, 0, 0))


@lru_cache(maxsize=8)
def _plate(mark, shape="square", z=0.0, layout="square", seed=5):
    return render_plate(_camera(), shape=SHAPE, pitch=PITCH, dot_diameter=2.5,
                        i_range=range(-4, 5), j_range=range(-4, 5), z=z, layout=layout,
                        depth=2.0 if layout == "staggered" else 0.0, marks={mark: shape},
                        texture=0.35, speckles=3, specks=10, blur_sigma=1.0,
                        noise_sigma=0.01, supersample=4, seed=seed)


def _check(r, det, shift=(0.0, 0.0)):
    d = np.linalg.norm(det.image_xy[:, None] - r.image_xy[None], axis=2)
    m = np.argmin(d, axis=1)
    assert len(det) == len(r.image_xy) == len(set(m.tolist()))  # every complete dot
    want = r.world_xyz[m].copy()
    want[:, :2] -= np.asarray(shift) * PITCH
    np.testing.assert_array_equal(det.world_xyz, want)  # no wrong index
    err = det.image_xy - r.image_xy[m]
    assert np.sqrt(np.mean(np.sum(err**2, axis=1))) < 0.05
    return err


@pytest.mark.parametrize("mark, shift", [((0.5, 0.5), (0, 0)), ((0.5, 0.0), (0, 0)),
                                         ((0.0, -0.5), (0, -1)), ((-0.5, 0.5), (-1, 0))])
def test_mark_between_nodes_fixes_the_origin(mark, shift):
    r = _plate(mark)
    det = detect(r.image, pitch=PITCH, fiducial="square")
    assert set(det.marks) == {"square"}
    _check(r, det, shift)


def test_calibration_with_a_mark_between_nodes_matches_the_true_camera():
    dets = []
    for z in (-2.0, 0.0, 2.0):
        r = _plate((0.5, 0.5), "cross", z)
        det = detect(r.image, pitch=PITCH, z=z, fiducial="cross")
        _check(r, det)
        dets.append(det)
    cal = calibrate(dets, model="pinhole")
    assert cal.rms < 0.06
    g = np.mgrid[-35:36:5.0, -35:36:5.0].reshape(2, -1).T
    w = np.column_stack((g, np.full(len(g), 1.0)))
    uv = _camera().project(w)
    inside = np.all((uv > 30) & (uv < 370), axis=1)
    e = cal.model.project(w[inside]) - uv[inside]
    assert np.sqrt(np.mean(np.sum(e**2, axis=1))) < 0.1


def test_mark_off_the_half_positions_or_on_a_two_level_plate_is_refused():
    # a quarter of the way: no node and no halfway place; the message asks for the origin
    r = _plate((0.25, 0.5))
    with pytest.raises(TargetNotFoundError, match="halfway between nodes"):
        detect(r.image, pitch=PITCH, fiducial="square", name="q.tif")
    # control: the same plate with the mark halfway is accepted (above); on a staggered
    # plate a halfway place is as near the back dots as the front ones: refused
    r = _plate((0.5, 0.0), layout="staggered")
    with pytest.raises(TargetNotFoundError, match="which level is the front"):
        detect(r.image, pitch=PITCH, fiducial="square", depth=2.0, alternate="staggered")
