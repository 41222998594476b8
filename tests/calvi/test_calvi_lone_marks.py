"""A textured, speckled dot whose shape is misread as a mark goes back to the lattice when
the plate's real marks (a square and a triangle side by side) are found: it is neither lost
nor taken for the origin, and its centre is a dot's. Every complete dot is found, also one
whose blob touches the image border."""

import importlib

import numpy as np
import pytest

from pairs_cl import calvi
from pairs_cl.calvi._render import render_plate, scheimpflug_camera

detect_module = importlib.import_module("pairs_cl.calvi.detect")

SHAPE = (512, 512)


def _plate(seed):
    def light(u, v):
        return 0.55 + 0.5 * u / SHAPE[1] + 0.3 * np.exp(-((u - 320) ** 2 + (v - 200) ** 2) / 4e4)

    cam = scheimpflug_camera(30.0, distance=600.0, focal_mm=22.0, shape=SHAPE,
                             distortion=(0.05, 0, 0, 0, 0))
    return render_plate(cam, shape=SHAPE, pitch=15.0, dot_diameter=3.0, i_range=range(-4, 5),
                        j_range=range(-4, 5), z=0.0, layout="staggered", depth=3.0,
                        marks={(0, 0): "square", (1, 0): "triangle"}, texture=0.35,
                        speckles=3, specks=25, illumination=light, blur_sigma=1.0,
                        noise_sigma=0.01, supersample=4, seed=seed)


@pytest.mark.parametrize("seed", [11, 14])   # two of eight seeds that misread a dot
def test_a_dot_misread_as_a_mark_is_kept_on_the_lattice(seed, monkeypatch):
    fiducial = "square"  # at (0, 0); the triangle on +X at (1, 0)
    r = _plate(seed)
    det = calvi.detect(r.image, pitch=15.0, depth=3.0, alternate="staggered",
                       fiducial=fiducial)
    # every complete dot found (78 of 78: the corner dot whose outline ends 0.2 px from the
    # top border, whose blob touches it, included; the dot cut 0.3 px by the bottom border
    # not), each at its world point, and the misread dot's centre from its edge, not from
    # the mark's intensity centroid (which was 1.1-1.3 px off)
    d = np.linalg.norm(det.image_xy[:, None] - r.image_xy[None], axis=2)
    m = np.argmin(d, axis=1)
    assert len(det) == len(r.image_xy) == len(set(m.tolist()))
    np.testing.assert_array_equal(det.world_xyz, r.world_xyz[m])   # no wrong index
    err = det.image_xy - r.image_xy[m]
    assert np.abs(err).max() < 0.2
    assert np.sqrt(np.mean(np.sum(err**2, axis=1))) < 0.06
    # control: without the rule the misread dot is a second mark and the origin ambiguous
    monkeypatch.setattr(detect_module, "_drop_lone_marks", lambda m, s, p: m)
    with pytest.raises(calvi.TargetNotFoundError, match=f"2 {fiducial}"):
        calvi.detect(r.image, pitch=15.0, depth=3.0, alternate="staggered", fiducial=fiducial)
