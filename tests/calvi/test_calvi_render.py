"""The renderer of real-target conditions is itself right: the Scheimpflug camera, the
staggered plate's truth, border cuts, texture."""

from __future__ import annotations

import numpy as np
from calvi_plates import DEPTH, PITCH, SHAPE, camera

from pairs_cl.calvi import calibrate
from pairs_cl.calvi._render import render_plate, scheimpflug_camera


def test_scheimpflug_camera_round_trip_and_is_central_without_distortion():
    cam = scheimpflug_camera(35.0, distortion=(0.0,) * 5)
    rng = np.random.default_rng(1)
    w = np.column_stack((rng.uniform(-40, 40, (200, 2)), rng.choice([-2.0, 0.0, 2.0], 200)))
    uv = cam.project(w)
    back = cam.back_project(uv, 0.0)
    on0 = w[:, 2] == 0.0
    np.testing.assert_allclose(back[on0], w[on0], atol=1e-9)
    # a tilted sensor behind a distortion-free lens is still a central projection: a
    # pinhole (with free skew) reproduces it exactly; a wrong tilt model would not
    cal = calibrate([(uv, w)], model="pinhole", fix=())
    assert cal.rms < 1e-6
    # control: with distortion it is not exactly a pinhole any more
    cam_d = scheimpflug_camera(35.0, distortion=(0.3, 0.0, 0.0, 0.0, 0.0))
    assert calibrate([(cam_d.project(w), w)], model="pinhole", fix=("distortion",)).rms > 0.05


def test_staggered_truth_levels_and_border_cuts():
    cam = camera(30.0)
    r = render_plate(cam, shape=(256, 256), pitch=PITCH, dot_diameter=3.0,
                     i_range=range(-2, 3), j_range=range(-2, 3), layout="staggered",
                     depth=DEPTH, supersample=3)
    front, back = r.level == 0, r.level == 1
    np.testing.assert_array_equal(r.world_xyz[front, :2], r.grid_ij[front] * PITCH)
    np.testing.assert_array_equal(r.world_xyz[back, :2], (r.grid_ij[back] + 0.5) * PITCH)
    assert set(r.world_xyz[back, 2]) == {-DEPTH} and set(r.world_xyz[front, 2]) == {0.0}
    np.testing.assert_allclose(r.image_xy, cam.project(r.world_xyz))
    # the plate is wider than the image: some dots are cut and are not in the truth
    assert len(r.cut_xy) > 0
    assert np.all((r.image_xy > 0) & (r.image_xy < 255))


def test_texture_moves_the_intensity_centroid():
    cam = camera(0.0)
    kw = dict(shape=SHAPE, pitch=PITCH, dot_diameter=3.0, i_range=range(0, 1),
              j_range=range(0, 1), bits=None, supersample=8)
    cam_c = cam.project(np.zeros((1, 3)))[0]
    cen = []
    for tex in (0.0, 0.4):
        img = render_plate(cam, texture=tex, speckles=3 if tex else 0, seed=5, **kw).image
        s = img - img.min()
        vv, uu = np.mgrid[0 : SHAPE[0], 0 : SHAPE[1]]
        cen.append(np.array([np.sum(s * uu), np.sum(s * vv)]) / s.sum())
    # smooth dot: centroid on the centre (no light gradient); textured: visibly off
    assert np.linalg.norm(cen[0] - cam_c) < 0.01
    assert np.linalg.norm(cen[1] - cam_c) > 0.2  # the real plates: 0.2-0.6 px
