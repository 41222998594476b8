"""The four kept-aside recordings of issue 13, rebuilt in the independent renderer.

A jet, a cylinder wake with the body in view, a large wake and a stereo camera view, each
with what such a recording has (see ``bench/rehearsal.py``, which prints the table, and
``tests/test_rehearsal.py``, which holds ``accurate`` to bounds on them).  Only
``independent_render`` (no code of ``pairs_cl``).
"""

from __future__ import annotations

from dataclasses import replace

import independent_render as ir
import numpy as np

__all__ = ["SCENES", "scene", "jet", "cylinder", "cylinder_dark", "wake", "stereo"]


def _photons_for(snr: float, d: float, fill: float, cam: ir.Camera) -> float:
    """The photons of a median particle for an image SNR (the renderer's definition:
    peak-pixel e- over sqrt(dark + read^2))."""
    from scipy.special import erf

    g = erf(0.5 * np.sqrt(fill) / (np.sqrt(2) * d / 4))
    return snr * np.sqrt(cam.dark + cam.read_noise ** 2) / (cam.qe * g * g)


def _layer_vortices(jet: ir.Jet, width: int, rng) -> tuple:
    """Lamb-Oseen vortices along both shear layers, of the layer's sign: the upper layer
    (y < y0, u growing with y) turns -x towards +y (negative), the lower one positive."""
    items = []
    for side, sign in ((-1.0, -1.0), (1.0, 1.0)):
        x = rng.uniform(10, 50)
        while x < width + 40:
            dl = float(jet.delta(x))
            core = 0.8 * dl + 4.0
            y = jet.y0 + side * jet.half + rng.normal(0, 0.3 * dl)
            items.append((x, y, core, sign * rng.uniform(0.8, 1.6)))
            x += 2.2 * core + rng.uniform(10, 30)
    return tuple(items)


def jet(size: int = 512, seed: int = 0, reverse: bool = False) -> ir.Scene:
    """The planar jet; ``reverse``: the ambient seeded 4x denser than the jet fluid."""
    rng = np.random.default_rng(100 + seed)
    j = ir.Jet(y0=0.5 * size + 0.4, half=0.14 * size, uc=8.0, ua=0.2, x0=-40.0,
               delta0=3.0, spread=0.05)
    flow = ir.Superpose((j, ir.Vortices(_layer_vortices(j, size, rng))))

    def density(x, y):  # jet fluid 4x denser than the ambient (or the reverse)
        g = ir._top_hat(np.asarray(y) - j.y0, j.half, 1.5 * j.delta(x))
        return 1.0 - 0.75 * g if reverse else 0.25 + 0.75 * g

    cam = ir.Camera()
    cam = replace(cam, photons=_photons_for(25, 2.4, cam.fill_factor, cam))
    return ir.Scene(flow, shape=(size, size),
                    seeding=ir.Seeding(density=0.05, diameter=2.4, w=0.1),
                    camera=cam, optics=ir.Optics(density=density))


def cylinder(size: int = 512, seed: int = 0) -> ir.Scene:
    r = 0.078 * size
    cx, cy = 0.3 * size, 0.5 * size + 0.3
    wake = ir.CylinderWake(centre=(cx, cy), radius=r, U=6.0, deficit=0.6)
    # a Karman-like row: alternating vortices 2 r apart, rows 0.6 r either side, the upper
    # row (y < cy: u falling with y there) positive
    items = tuple((cx + 2.2 * r + k * 2.0 * r, cy + (-0.6 if k % 2 == 0 else 0.6) * r,
                   0.45 * r, (2.0 if k % 2 == 0 else -2.0) * (1 - 0.05 * k))
                  for k in range(int((size - cx) / (2.0 * r)) + 2))
    flow = ir.Superpose((wake, ir.Vortices(items)))
    cam = ir.Camera()
    cam = replace(cam, photons=_photons_for(25, 2.6, cam.fill_factor, cam))
    body = ir.Body(centre=(cx, cy), radius=r, surface=400.0, rim=9000.0, rim_width=2.5,
                   light_source=(cx - 0.6 * size, cy + 2.5 * size))
    return ir.Scene(flow, shape=(size, size), seeding=ir.Seeding(density=0.035, w=0.1),
                    camera=cam, body=body)


def cylinder_dark(size: int = 512, seed: int = 0) -> ir.Scene:
    """:func:`cylinder` with a dark body (its textured surface, no bright rim)."""
    s = cylinder(size, seed)
    return replace(s, body=replace(s.body, rim=0.0))


def wake(size: int = 1024, seed: int = 0) -> ir.Scene:
    rng = np.random.default_rng(200 + seed)
    wd = ir.WakeDeficit(y0=0.5 * size - 0.7, U=5.0, D=0.45, s0=0.1 * size, k=0.08)
    n = max(4, int(12 * (size / 1024) ** 2))
    items = tuple((rng.uniform(0, size), wd.y0 + rng.normal(0, 0.12 * size),
                   rng.uniform(0.025, 0.04) * size, rng.choice([-1, 1]) * rng.uniform(0.5, 1.0))
                  for _ in range(n))
    flow = ir.Superpose((wd, ir.Vortices(items)))
    cam = ir.Camera(fill_factor=0.4, read_noise=4.0)
    cam = replace(cam, photons=_photons_for(12, 1.2, cam.fill_factor, cam))
    return ir.Scene(flow, shape=(size, size),
                    seeding=ir.Seeding(density=0.015, diameter=1.2, log_spread=0.2, w=0.1),
                    camera=cam)


def stereo(size: int = 512, seed: int = 0) -> ir.Scene:
    c = 0.5 * (size - 1)
    inner = ir.Superpose((ir.Uniform(3.0, 0.8),
                          ir.Burgers(centre=(0.06 * size, -0.04 * size), core=0.1 * size,
                                     peak=4.0)))
    persp = ir.Perspective(inner, centre=(c, c), angle=40.0, distance=3.2 * size)
    m0 = float(persp.magnification(size - 1.0, c))

    def density(x, y):  # uniform on the plane: per image px as 1 / magnification^2
        return (m0 / persp.magnification(x, y)) ** 2

    def blur(x, y):  # sharp on the left, elongated along x and defocused to the right
        t = np.clip((np.asarray(x, np.float64) - 0.2 * size) / (0.8 * size), 0, 1) ** 1.5
        return 1.0 + 1.5 * t, 1.0 + 0.6 * t

    def light(x, y):  # brighter at the top-left than at the bottom-right (3x)
        x = np.asarray(x, np.float64) / size
        y = np.asarray(y, np.float64) / size
        return np.clip(1.0 - 0.35 * x - 0.35 * y, 0.3, 1.0)

    cam = ir.Camera()
    cam = replace(cam, photons=_photons_for(40, 2.4, cam.fill_factor, cam))
    return ir.Scene(persp, shape=(size, size),
                    seeding=ir.Seeding(density=0.035, diameter=2.4, w=0.1), camera=cam,
                    optics=ir.Optics(density=density, light=light, blur=blur))


#: name -> (description, factory(size, seed), default size)
SCENES = {
    "jet": ("planar jet 8 px, shear layers 3 -> 30 px, layer vortices, jet fluid 4x denser",
            jet, 512),
    "jet-reverse": ("the jet with the ambient seeded 4x denser than the jet fluid",
                    lambda size, seed: jet(size, seed, reverse=True), 512),
    "cylinder": ("cylinder r 40 px in view (textured, bright rim), shadow wedge, Karman "
                 "row, free stream 6 px", cylinder, 512),
    "cylinder-dark": ("the cylinder with a dark textured body (no bright rim)",
                      cylinder_dark, 512),
    "wake": ("1024^2, d 1.2 px fill 0.4, 0.015 ppp, SNR 12, wide wake deficit + vortices",
             wake, 1024),
    "stereo": ("plane at 40 deg: x-magnification 1.69x across, blur x2.5 / x1.6 to one side, "
               "light 3x uneven", stereo, 512),
}


def scene(name: str, size: int | None = None, seed: int = 0) -> ir.Scene:
    """The scene ``name`` of :data:`SCENES` at ``size`` px (None: its own size)."""
    _, make, default = SCENES[name]
    return make(size or default, seed)
