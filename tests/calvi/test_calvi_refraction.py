"""Pinhole + cylindrical wall (Paolillo & Astarita 2020): ray tracing and calibration."""

from __future__ import annotations

import numpy as np
import pytest
from calvi_cameras import stereo_camera

from pairs_cl.calvi import CalibrationError, ImplausibleFitError, PinholeModel, calibrate
from pairs_cl.calvi._render import grid_points, look_at
from pairs_cl.calvi.refraction import Cylinder, CylinderModel

# a water-filled acrylic pipe, inner radius 25 mm, wall 3 mm, axis slightly off and tilted
PIPE = Cylinder([0.3, 0.0, -0.5], [0.01, 1.0, 0.005], 25.0, 28.0, n_wall=1.49, n_fluid=1.333)


def _views(model):
    views = []
    for z in (-6.0, 0.0, 6.0):
        _, w = grid_points(range(-3, 4), range(-4, 5), 6.0, z)
        w = w[w[:, 0] ** 2 + w[:, 2] ** 2 < 22.0**2]  # target inside the pipe
        views.append((model.project(w), w))
    return views


def _set_up_guess():
    # the approximate camera of the set-up: 1° and ~10 mm off, focal length 4 % short
    a = np.deg2rad(26.0)
    rvec, tvec = look_at([500.0 * np.sin(a), 10.0, 490.0 * np.cos(a)], [0.0, 0.0, 0.0])
    return PinholeModel([[2300.0, 0, 400], [0, 2300.0, 300], [0, 0, 1]], np.zeros(5), rvec, tvec)


def test_snell_law_at_every_interface():
    model = CylinderModel(stereo_camera(25.0, distortion=False), PIPE)
    uv = np.array([[300.0, 250.0], [420.0, 310.0]])
    from pairs_cl.calvi.refraction import trace

    origin, d = model.pinhole.rays(uv)
    starts, dirs, lengths = trace(PIPE, origin, d)
    a = PIPE.axis_direction
    media = [1.0, 1.49, 1.333]
    for k in range(2):  # air -> wall -> water
        hit = starts[k + 1]
        q = hit - PIPE.axis_point
        normal = q - (q @ a)[:, None] * a
        normal /= np.linalg.norm(normal, axis=1, keepdims=True)
        sin_in = np.linalg.norm(np.cross(dirs[k], normal), axis=1)
        sin_out = np.linalg.norm(np.cross(dirs[k + 1], normal), axis=1)
        # n1 sin(theta1) = n2 sin(theta2) to rounding
        np.testing.assert_allclose(media[k] * sin_in, media[k + 1] * sin_out, rtol=1e-12)


def test_project_and_back_project_are_inverse():
    model = CylinderModel(stereo_camera(25.0, distortion=False), PIPE)
    uv, w = _views(model)[1]
    # Newton's projection and the ray trace agree to 1e-9 mm
    np.testing.assert_allclose(model.back_project(uv, w[:, 2]), w, atol=1e-9)


@pytest.mark.slow
def test_cylinder_model_fits_where_pinhole_cannot():
    cam = stereo_camera(25.0, distortion=False)
    views = _views(CylinderModel(cam, PIPE))
    # the wall acts as a cylindrical lens: a plain pinhole is refused (fx/fy ~1.6, no real
    # lens); forced, it leaves systematic residuals
    with pytest.raises(ImplausibleFitError, match="no real lens"):
        calibrate(views)
    plain = calibrate(views, check=False)
    assert plain.rms > 0.5  # acceptance: > 0.5 px for the plain pinhole (measured 3.6 px)
    start = Cylinder([0.4, 0.0, -0.4], [0.0, 1.0, 0.0], 25.1, 28.1, n_wall=1.49, n_fluid=1.333)
    cal = calibrate(views, model="pinhole-cylinder", cylinder=start, initial=_set_up_guess(),
                    fix=("skew", "distortion"), fit_cylinder=("axis", "radius"))
    assert cal.rms <= 0.05  # acceptance: <= 0.05 px (noise-free points: measured 6e-13)
    # the wall is found: axis to 1 µm and 1e-6 rad, radius to 1 µm (exact data)
    c = cal.model.cylinder
    d = c.axis_direction - PIPE.axis_direction
    assert np.linalg.norm(d) < 1e-6
    gap = c.axis_point - PIPE.axis_point
    off = gap - (gap @ c.axis_direction) * c.axis_direction  # distance between the axes
    assert np.linalg.norm(off) < 1e-3
    assert abs(c.inner_radius - 25.0) < 1e-3
    assert abs(cal.model.pinhole.camera_matrix[0, 0] / 2400.0 - 1) < 1e-3  # 0.1 %


def test_cylinder_needs_start_values():
    cam = stereo_camera(25.0, distortion=False)
    views = _views(CylinderModel(cam, PIPE))
    with pytest.raises(CalibrationError, match="cylinder=Cylinder"):
        calibrate(views, model="pinhole-cylinder", initial=_set_up_guess())
    with pytest.raises(CalibrationError, match="inner_radius < outer_radius"):
        Cylinder([0, 0, 0], [0, 1, 0], 30.0, 28.0)
