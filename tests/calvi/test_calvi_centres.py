"""Dot centres on rendered real-condition plates (issue 15): the 2-D model fit
(``dot_centre``) against the renderer's truth, with the edge ellipse alone as the control."""

from __future__ import annotations

import numpy as np
from calvi_plates import DOT, camera, plate
from scipy import ndimage

from pairs_cl.calvi._centres import dot_centre, edge_centre, perspective_offset


def _errors(angle, **kw):
    r = plate(angle, 0.0, 3, True, **kw)
    cam = camera(angle)
    img = r.image.astype(float)
    smooth = ndimage.gaussian_filter(img, 0.7)
    # the truth of an ellipse fit: the imaged ellipse's centre (the perspective offset to
    # the projected dot centre is the calibration's correction, tested elsewhere)
    ell = r.image_xy - perspective_offset(cam, r.world_xyz, DOT / 2)
    rng = np.random.default_rng(1)
    model, edge, std = [], [], []
    for k in range(len(ell)):
        start = ell[k] + rng.uniform(-0.5, 0.5, 2)  # as a blob's pixel mean
        m = dot_centre(img, smooth, start, 9.5)
        e = edge_centre(smooth, start, 9.5)
        assert m is not None and e is not None
        model.append(m[0] - ell[k])
        edge.append(e[0] - ell[k])
        std.append(m[1])
    return np.array(model), np.array(edge), np.array(std)


def _rms(e):
    return float(np.sqrt(np.mean(np.sum(e**2, axis=1))))


def test_model_fit_beats_the_edge_ellipse_on_textured_tilted_dots():
    model, edge, std = _errors(30.0)
    # measured: model 0.041 px, edge ellipse 0.062 px (texture, glint, speckles, blur 1 px,
    # noise 1 % of full scale)
    assert _rms(model) < 0.05
    assert _rms(edge) > 0.055  # control: the former estimator misses the goal here
    assert np.all(np.abs(model.mean(axis=0)) < 0.01)  # no bias
    # the reported std is the observed spread within 30 % (measured ratio 0.85)
    ratio = np.sqrt(2 * np.mean(std**2)) / _rms(model)
    assert 0.7 < ratio < 1.3


def test_model_fit_on_smooth_dots_is_at_the_noise_level():
    model, edge, std = _errors(45.0, texture=0.0, speckles=0)
    # measured: 0.025 px (edge ellipse 0.038 px); blur 1 px, noise 1 %
    assert _rms(model) < 0.035
    assert _rms(model) < _rms(edge)
    ratio = np.sqrt(2 * np.mean(std**2)) / _rms(model)
    assert 0.7 < ratio < 1.5
