"""Rendered plates with the conditions of real calibration images (issue 15), shared by the
CalVi tests: a staggered two-level plate (15 mm pitch, back dots 3 mm behind at the square
centres), dot-sized square and triangle marks near the origin, textured and speckled dots,
dots cut by the border, specks and dust, uneven light, blur, noise, 16 bit; a nearly frontal
camera and a Scheimpflug camera at 30 degrees."""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from pairs_cl.calvi._render import render_plate, scheimpflug_camera

SHAPE = (640, 640)
PITCH = 15.0
DEPTH = 3.0
DOT = 3.0
MARKS = {(0, 0): "square", (1, 0): "triangle"}
ZS = (-1.0, 0.0, 1.0)


def light(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Uneven light: a ramp of factor ~2 and a hot spot."""
    return 0.55 + 0.5 * u / SHAPE[1] + 0.3 * np.exp(-((u - 420) ** 2 + (v - 250) ** 2) / 6e4)


@lru_cache(maxsize=4)
def camera(angle: float):
    return scheimpflug_camera(angle, distance=600.0, focal_mm=22.0, shape=SHAPE,
                              distortion=(0.05, 0.0, 0.0, 0.0, 0.0))


@lru_cache(maxsize=16)
def plate(angle: float, z: float = 0.0, seed: int = 3, marks: bool = True, **kw):
    """A rendered staggered plate at ``z`` seen by the camera at ``angle`` degrees."""
    opts = dict(shape=SHAPE, pitch=PITCH, dot_diameter=DOT, i_range=range(-4, 5),
                j_range=range(-4, 5), z=z, layout="staggered", depth=DEPTH,
                marks=MARKS if marks else None, texture=0.35, speckles=3, specks=25,
                illumination=light, blur_sigma=1.0, noise_sigma=0.01, supersample=5,
                seed=seed)
    opts.update(kw)
    return render_plate(camera(angle), **opts)
