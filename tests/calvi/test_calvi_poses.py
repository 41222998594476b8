"""Unknown target poses: the plane constants optimised with the camera (target moved by
hand), estimated a posteriori (positioning errors), and shared by several cameras."""

from __future__ import annotations

import numpy as np
import pytest
from calvi_cameras import plane_views, stereo_camera

from pairs_cl.calvi import ImplausibleFitError, calibrate, calibrate_cameras
from pairs_cl.calvi._geometry import apply_pose

ZS = (-4.0, -2.0, 0.0, 2.0, 4.0)


def _moved_by_hand(rng, n):
    """View 0 is the reference (it fixes the world frame); the others are off by random
    rotations of ~2° and translations of ~1 mm."""
    poses = np.zeros((n, 6))
    poses[1:, :3] = rng.normal(0.0, np.deg2rad(2.0), (n - 1, 3))
    poses[1:, 3:] = rng.normal(0.0, 1.0, (n - 1, 3))
    return poses


@pytest.mark.slow
def test_target_moved_by_hand_calibrates_like_known_poses(camera, rng):
    nominal = plane_views(camera, ZS)
    poses = _moved_by_hand(rng, len(ZS))
    true_w = [apply_pose(p, w) for p, (_, w) in zip(poses, nominal, strict=True)]
    obs = [camera.project(w) + rng.normal(0.0, 0.05, (len(w), 2)) for w in true_w]
    known = calibrate(list(zip(obs, true_w, strict=True)))
    by_hand = [(uv, w) for uv, (_, w) in zip(obs, nominal, strict=True)]
    # nominal coordinates taken as exact: the fit is refused (the focal length is not
    # determined by points that contradict each other); forced, it leaves large residuals
    with pytest.raises(ImplausibleFitError):
        calibrate(by_hand)
    ignored = calibrate(by_hand, check=False)
    est = calibrate(by_hand, poses="estimate")
    # acceptance: RMS within 10 % of the calibration with the true (stage) positions
    assert abs(est.rms / known.rms - 1.0) <= 0.10
    # ignoring the motion leaves large residuals (measured 7.9 px): the test can fail
    assert ignored.rms > 10 * known.rms
    # the plane constants found are the true motions, within 3 of their own std
    for v in range(1, len(ZS)):
        for k, name in enumerate(("rx", "ry", "rz", "tx", "ty", "tz")):
            err = est.plane_constants[v, k] - poses[v, k]
            assert abs(err) <= 3 * est.std(f"view{v}.{name}") + 1e-9
    # nearly parallel planes at unknown depths fix the focal length only weakly (its std is
    # ~20x that with known poses), but the estimate is consistent with its own std
    assert abs(est.model.camera_matrix[0, 0] - 2400.0) <= 3 * est.std("fx")
    assert abs(known.model.camera_matrix[0, 0] / 2400.0 - 1) < 1e-3  # 0.1 % with stages


def test_a_posteriori_plane_constants_reveal_a_misplaced_target(camera):
    views = plane_views(camera, ZS)
    # view 3 was really at z + 0.5 mm and turned 0.3° about X, but is given at nominal z
    shift = np.array([np.deg2rad(0.3), 0.0, 0.0, 0.0, 0.0, 0.5])
    uv3 = camera.project(apply_pose(shift, views[3][1]))
    given = [v if i != 3 else (uv3, v[1]) for i, v in enumerate(views)]
    cal = calibrate(given)
    pc = cal.plane_constants
    # the camera fit absorbs part of the error, but the misplaced view stands out: the
    # largest tz and rx, and the largest residuals
    assert np.argmax(np.abs(pc[:, 5])) == 3 and np.argmax(np.abs(pc[:, 0])) == 3
    assert np.argmax(cal.view_rms) == 3


@pytest.mark.slow
def test_stereo_pair_shares_the_plane_constants(rng):
    left, right = stereo_camera(-35.0), stereo_camera(35.0)
    poses = _moved_by_hand(rng, 4)
    zs = ZS[:4]
    cams_views = []
    for cam in (left, right):
        nominal = plane_views(cam, zs)
        cams_views.append([
            (cam.project(apply_pose(p, w)) + rng.normal(0, 0.05, (len(w), 2)), w)
            for p, (_, w) in zip(poses, nominal, strict=True)
        ])
    cal_l, cal_r = calibrate_cameras(cams_views, poses="estimate")
    # one set of plane constants for both cameras
    np.testing.assert_array_equal(cal_l.plane_constants, cal_r.plane_constants)
    # both cameras reach the noise level (0.05 px per axis: RMS ~0.07 px)
    assert cal_l.rms < 0.08 and cal_r.rms < 0.08
    # target motions recovered within 3 of their std (in-plane ~0.01 mm, depth ~0.05 mm)
    for v in range(1, 4):
        for k, name in enumerate(("tx", "ty", "tz"), start=3):
            err = cal_l.plane_constants[v, k] - poses[v, k]
            assert abs(err) <= 3 * cal_l.std(f"view{v}.{name}")
    # the two cameras end up in one world frame: the baseline length is right to 0.1 %;
    # its direction to 2 mm in 574 mm (depth is weakly fixed by near-parallel planes at
    # unknown z: measured 1.05 mm)
    base, true_base = cal_r.model.center - cal_l.model.center, right.center - left.center
    assert abs(np.linalg.norm(base) / np.linalg.norm(true_base) - 1) < 1e-3
    np.testing.assert_allclose(base, true_base, atol=2.0)
