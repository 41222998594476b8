"""Rendered calibration targets for the CalVi and stereo tests: the two Scheimpflug cameras
of :func:`pairs_cl.stereo.synthetic.make_rig` (which no pinhole model describes) seeing a
dot plate at three z, with the pixel positions a user would click (origin, +X, +Y dots)."""

from __future__ import annotations

import numpy as np

PITCH = 5.0
ZS = (-1.0, 0.0, 1.0)


def rig(shape=(256, 256)):
    from pairs_cl.stereo.synthetic import make_rig

    return make_rig(30.0, scheimpflug=True, magnification=6.0, image_shape=shape)


def clicks(cam, z, i=0, j=0):
    """Pixel positions of the dots (i, j), (i+1, j) and (i, j+1) of the plate at z."""
    p = np.array([[i, j, 0], [i + 1, j, 0], [i, j + 1, 0]], float) * [PITCH, PITCH, 1]
    p[:, 2] = z
    return [tuple(float(c) for c in uv) for uv in cam.project(p)]


def write_targets(folder, the_rig, *, seed=0):
    """One TIFF per camera and plane; returns [(path, camera, z, (origin, x, y))]."""
    import tifffile

    from pairs_cl.calvi._render import render_plate

    folder.mkdir(parents=True, exist_ok=True)
    out = []
    for c, cam in enumerate(the_rig.cameras):
        for k, z in enumerate(ZS):
            r = render_plate(cam, shape=the_rig.image_shape, pitch=PITCH, dot_diameter=1.3,
                             i_range=range(-4, 5), j_range=range(-4, 5), z=z,
                             blur_sigma=0.8, noise_sigma=0.01, supersample=3,
                             seed=seed + 10 * c + k)
            path = folder / f"cam{c + 1}_z{z:+.0f}.tif"
            tifffile.imwrite(path, (np.clip(r.image, 0, 1) * 65535).astype(np.uint16)
                             if r.image.dtype.kind == "f" else r.image)
            out.append((path, c, z, clicks(cam, z)))
    return out
