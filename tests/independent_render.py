"""An independent particle-image renderer (its own physics; no code of ``pairs_cl``).

Used by ``bench/independent_images.py`` and ``tests/test_independent_images.py`` to check
the engine on images that were *not* made by the generator it was tuned on
(``pairs_cl.synthetic``: additive Gaussian noise, particles of one diameter +- a normal
spread, pair loss by re-drawing particles, point-sampled Gaussian spots).  Here:

* **particles** fill a 3-D slab ``|z| <= depth`` around a laser sheet (Gaussian profile
  ``exp(-8 z^2 / thickness^2)``: ``thickness`` is the 1/e^2 full width; or a top-hat of
  that width).  A particle's *mid-time* position (x, y, z) is drawn uniformly; its
  positions at frames A and B come from integrating the steady in-plane velocity field
  back and forward by half the pulse separation (classical RK4), and z moves by
  ``-w/2`` and ``+w/2``.  So pairs are lost only because particles leave the sheet.
* **the exact truth** at any point is the Lagrangian displacement of a particle that is
  there at mid-time, ``X(+1/2) - X(-1/2)`` (the same RK4, :meth:`Flow.truth`): the chord,
  which is what a central-difference PIV measures.
* **particle images**: diameters (1/e^2, ``4 sigma``) lognormal of a median and a log-std;
  each particle scatters ``(d / d_median)^2`` (geometric scattering) times the sheet's
  intensity at its z, so the peak irradiance hardly depends on d.
* **image formation**: each spot is a 2-D Gaussian integrated exactly (erf) over the
  light-sensitive square of each pixel, of area ``fill_factor`` (< 1) centred in the pixel.
* **camera**: photo-electrons = QE x photons, Poisson (shot noise) on their mean, plus
  Poisson dark electrons, plus Gaussian read noise (e-); full-well clipping; gain (DN/e-);
  a pedestal (DN); rounding to integers; saturation at ``2^bits - 1``.  ``bits`` 8 (uint8),
  10/12/14 (in uint16), 16 (uint16); ``output='float'`` gives the DN divided by
  ``2^bits - 1`` (float32 0..1); ``output='subtracted'`` subtracts the pedestal and clips
  at zero (as a background-subtracted recording).
* **background** (in photons, before the noise, so it has shot noise): an off-centre
  smooth glow, a bright reflection band (a Gaussian stripe along x at a given row,
  stationary between frames), hot pixels (fixed pixels with a large dark charge, the same
  in both frames).

Rendering is vectorised: each particle fills a (2r+1)^2 patch from the outer product of
its per-axis erf integrals, accumulated with ``np.bincount``: ~1-2 s for a 1024^2 pair
at 0.05 particles/px.

Conventions (as the package): row = y down, column = x right, pixel (0, 0)'s centre at
(0, 0); (u, v) in px from frame A to frame B.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np
from scipy.special import erf

__all__ = ["Flow", "Uniform", "Rankine", "Burgers", "ShearLayer", "Sinusoid",
           "Camera", "Seeding", "Background", "Scene", "RenderedPair", "render_pair"]


# ---------------------------------------------------------------------------------------
# flows: steady in-plane velocity fields in px per pulse separation


class Flow:
    """A steady velocity field (px per pulse separation) with exact Lagrangian truth."""

    #: RK4 steps over each half of the pulse separation
    steps = 8

    def velocity(self, x, y):  # pragma: no cover - abstract
        raise NotImplementedError

    def half_paths(self, x, y):
        """Positions at -1/2 and +1/2 of the pulse separation of points at (x, y) at
        mid-time: ((xa, ya), (xb, yb))."""
        out = []
        for sign in (-1.0, 1.0):
            px, py = np.array(x, np.float64), np.array(y, np.float64)
            h = sign * 0.5 / self.steps
            for _ in range(self.steps):
                k1 = self.velocity(px, py)
                k2 = self.velocity(px + 0.5 * h * k1[0], py + 0.5 * h * k1[1])
                k3 = self.velocity(px + 0.5 * h * k2[0], py + 0.5 * h * k2[1])
                k4 = self.velocity(px + h * k3[0], py + h * k3[1])
                px = px + h / 6.0 * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0])
                py = py + h / 6.0 * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1])
            out.append((px, py))
        return out[0], out[1]

    def truth(self, x, y):
        """The displacement (u, v) of a particle at (x, y) at mid-time, px."""
        (xa, ya), (xb, yb) = self.half_paths(x, y)
        return xb - xa, yb - ya

    def speed_bound(self, shape) -> float:
        """An upper bound of |velocity| over the image (sampled), px."""
        h, w = shape
        yy, xx = np.mgrid[-8:h + 8:8.0, -8:w + 8:8.0]
        u, v = self.velocity(xx, yy)
        return float(np.max(np.hypot(u, v)))


@dataclass(frozen=True)
class Uniform(Flow):
    """A uniform translation (use fractional u, v for a peak-locking check)."""

    u: float = 3.3
    v: float = -1.7

    def velocity(self, x, y):
        x = np.asarray(x, np.float64)
        return np.full_like(x, self.u), np.full_like(x, self.v)


def _rotation(x, y, centre, omega):
    """The velocity (u, v) of a rotation about ``centre`` whose angular speed is
    ``omega(r^2)`` (positive: +x towards +y)."""
    dx = np.asarray(x, np.float64) - centre[0]
    dy = np.asarray(y, np.float64) - centre[1]
    w = omega(dx * dx + dy * dy)
    return -w * dy, w * dx


@dataclass(frozen=True)
class Rankine(Flow):
    """A Rankine vortex: solid-body rotation inside ``radius``, potential outside; the
    peak azimuthal speed ``peak`` px at r = radius (positive: +x towards +y)."""

    centre: tuple[float, float] = (256.0, 256.0)
    radius: float = 50.0
    peak: float = 6.0

    def velocity(self, x, y):
        def omega(r2):  # u_theta / r: peak / a inside, peak a / r^2 outside
            return np.where(r2 <= self.radius ** 2, self.peak / self.radius,
                            self.peak * self.radius / np.maximum(r2, 1e-300))
        return _rotation(x, y, self.centre, omega)


@dataclass(frozen=True)
class Burgers(Flow):
    """The in-plane part of a Burgers vortex (a Lamb-Oseen profile, u_theta = G/r (1 -
    exp(-r^2/rc^2))), scaled to the peak speed ``peak`` px; its axial strain is left out
    (the slab would be stretched)."""

    centre: tuple[float, float] = (256.0, 256.0)
    core: float = 40.0
    peak: float = 6.0

    def velocity(self, x, y):
        # max of (1 - exp(-q)) / sqrt(q) is 0.63817 at q = 1.2564
        g = self.peak / 0.6381726863389515 * self.core

        def omega(r2):
            r2 = np.maximum(r2, 1e-300)
            q = r2 / self.core ** 2
            return np.where(q > 1e-8, g * -np.expm1(-q) / r2, g / self.core ** 2)
        return _rotation(x, y, self.centre, omega)


@dataclass(frozen=True)
class ShearLayer(Flow):
    """u = du tanh((y - y0) / delta) + u0, v = v0 (a tanh mixing layer)."""

    y0: float = 256.0
    du: float = 4.0
    delta: float = 10.0
    u0: float = 0.0
    v0: float = 0.4

    def velocity(self, x, y):
        y = np.asarray(y, np.float64)
        return self.du * np.tanh((y - self.y0) / self.delta) + self.u0, np.full_like(y, self.v0)


@dataclass(frozen=True)
class Sinusoid(Flow):
    """v = amplitude sin(2 pi x / wavelength), u = u0 (constant): particles move along y
    at a speed that depends on x only, and along x uniformly (exact)."""

    amplitude: float = 2.0
    wavelength: float = 96.0
    u0: float = 0.3

    def velocity(self, x, y):
        x = np.asarray(x, np.float64)
        # v depends on x, which moves uniformly: the RK4 integral is exact to ~1e-10
        return np.full_like(x, self.u0), self.amplitude * np.sin(2 * np.pi * x / self.wavelength)


# ---------------------------------------------------------------------------------------
# scene


@dataclass(frozen=True)
class Seeding:
    """Particles and sheet.

    density: particle images per px counted in the sheet's 1/e^2 width (the slab holds
    ``depth / (thickness/2)`` times more); diameter: median image diameter (1/e^2, px);
    log_spread: std of ln(d); thickness: the sheet's 1/e^2 full width (arbitrary units of
    z; w in the same); profile 'gaussian' or 'tophat'; w: out-of-plane displacement."""

    density: float = 0.03
    diameter: float = 2.6
    log_spread: float = 0.25
    thickness: float = 1.0
    profile: str = "gaussian"
    w: float = 0.05
    d_min: float = 0.6
    d_max: float = 8.0


@dataclass(frozen=True)
class Camera:
    """The sensor: ``photons`` is the photon count of a particle image of the median
    diameter at the sheet's centre (its total, over all pixels); ``qe`` quantum
    efficiency; ``read_noise`` e- rms; ``dark`` e- per pixel (mean, Poisson); ``full_well``
    e-; ``gain`` DN/e-; ``pedestal`` DN; ``bits``; ``output`` 'int', 'float' (0..1) or
    'subtracted' (pedestal removed, clipped at 0, integer); ``fill_factor`` the pixel's
    light-sensitive share of its area."""

    photons: float = 20000.0
    qe: float = 0.6
    read_noise: float = 3.0
    dark: float = 2.0
    full_well: float = 30000.0
    gain: float = 0.5
    pedestal: float = 100.0
    bits: int = 12
    output: str = "int"
    fill_factor: float = 0.6


@dataclass(frozen=True)
class Background:
    """Light that is the same in both frames, photons per pixel: ``glow`` the peak of a
    wide off-centre Gaussian glow (sigma 0.35 of the image side); ``band`` the peak of a
    reflection band along x at row ``band_row`` (share of the height), 1/e^2 half-width
    ``band_width`` px; ``hot_pixels`` per px, each with ``hot_level`` dark electrons."""

    glow: float = 0.0
    band: float = 0.0
    band_row: float = 0.7
    band_width: float = 4.0
    hot_pixels: float = 0.0
    hot_level: float = 3000.0


@dataclass(frozen=True)
class Scene:
    flow: Flow
    shape: tuple[int, int] = (512, 512)
    seeding: Seeding = field(default_factory=Seeding)
    camera: Camera = field(default_factory=Camera)
    background: Background = field(default_factory=Background)

    def replace(self, **kw) -> Scene:
        return replace(self, **kw)


@dataclass(frozen=True)
class RenderedPair:
    frame_a: np.ndarray
    frame_b: np.ndarray
    scene: Scene
    #: measured on the particles: share of A's in-sheet particles (intensity > e^-2 of the
    #: sheet's peak) that are out of it in B
    loss: float
    #: in-sheet particles per px in frame A
    ppp: float
    #: peak-pixel signal (DN above the pedestal) of a median in-focus particle, over the
    #: background's noise std (DN): the image's SNR
    snr: float

    def truth(self, x, y):
        return self.scene.flow.truth(x, y)


def _sheet(z, seeding: Seeding):
    t = seeding.thickness
    if seeding.profile == "tophat":
        return (np.abs(z) <= 0.5 * t).astype(np.float64)
    return np.exp(-8.0 * z * z / (t * t))


def _spots(shape, x, y, energy, sigma, fill: float, radius: int) -> np.ndarray:
    """Sum of Gaussian spots (total ``energy`` each, std ``sigma``) integrated over the
    light-sensitive square (side sqrt(fill)) of every pixel."""
    h, w = shape
    out = np.zeros(h * w)
    if x.size == 0:
        return out.reshape(h, w)
    half = 0.5 * np.sqrt(fill)
    offs = np.arange(-radius, radius + 1)
    cx, cy = np.rint(x).astype(np.int64), np.rint(y).astype(np.int64)
    s2 = np.sqrt(2.0) * sigma[:, None]

    def axis(c, p):
        pix = c[:, None] + offs[None, :]
        d = pix - p[:, None]
        # the share of a 1-D Gaussian in [d - half, d + half], over the sensitive width:
        # the spot's irradiance integrated over the sensitive area (energy per pixel)
        return pix, 0.5 * (erf((d + half) / s2) - erf((d - half) / s2))

    px, gx = axis(cx, x)
    py, gy = axis(cy, y)
    chunk = max(1, 2_000_000 // (offs.size ** 2))
    for i in range(0, x.size, chunk):
        sl = slice(i, i + chunk)
        val = energy[sl, None, None] * gy[sl, :, None] * gx[sl, None, :]
        rr = np.broadcast_to(py[sl, :, None], val.shape)
        cc = np.broadcast_to(px[sl, None, :], val.shape)
        ok = (rr >= 0) & (rr < h) & (cc >= 0) & (cc < w)
        out += np.bincount((rr[ok] * w + cc[ok]), weights=val[ok], minlength=h * w)
    return out.reshape(h, w)


def _static_light(shape, bg: Background, rng) -> tuple[np.ndarray, np.ndarray]:
    """(photons per pixel, hot-pixel dark electrons per pixel), the same in both frames."""
    h, w = shape
    light = np.zeros(shape)
    yy = np.arange(h, dtype=np.float64)[:, None]
    xx = np.arange(w, dtype=np.float64)[None, :]
    if bg.glow > 0:
        s = 0.35 * max(h, w)
        light += bg.glow * np.exp(-0.5 * (((xx - 0.3 * w) / s) ** 2 + ((yy - 0.25 * h) / s) ** 2))
    if bg.band > 0:
        # along x with a slow waviness of its row and brightness, like a reflection off a
        # curved surface
        row = bg.band_row * h + 3.0 * np.sin(2 * np.pi * xx / (0.8 * w))
        bright = 0.8 + 0.2 * np.cos(2 * np.pi * xx / (0.6 * w))
        light += bg.band * bright * np.exp(-2.0 * ((yy - row) / bg.band_width) ** 2)
    hot = np.zeros(shape)
    if bg.hot_pixels > 0:
        n = rng.poisson(bg.hot_pixels * h * w)
        idx = rng.choice(h * w, size=n, replace=False)
        hot.flat[idx] = bg.hot_level * rng.uniform(0.3, 1.0, n)
    return light, hot


def _expose(photons: np.ndarray, hot: np.ndarray, cam: Camera, rng) -> np.ndarray:
    electrons = rng.poisson(cam.qe * photons).astype(np.float64)
    electrons += rng.poisson(cam.dark + hot)
    electrons += cam.read_noise * rng.standard_normal(photons.shape)
    electrons = np.minimum(electrons, cam.full_well)
    full = (1 << cam.bits) - 1
    dn = np.clip(np.rint(cam.pedestal + cam.gain * electrons), 0, full)
    if cam.output == "float":
        return (dn / full).astype(np.float32)
    if cam.output == "subtracted":
        dn = np.clip(dn - cam.pedestal, 0, None)
    return dn.astype(np.uint8 if cam.bits <= 8 else np.uint16)


def render_pair(scene: Scene, seed: int = 0) -> RenderedPair:
    """Render frames A and B of ``scene`` (see the module's docstring)."""
    rng = np.random.default_rng(seed)
    h, w = scene.shape
    sd, cam = scene.seeding, scene.camera
    if not 0 < cam.fill_factor <= 1:
        raise ValueError("fill_factor must be in (0, 1]")
    # slab: the sheet's e^-2 width holds the density; the slab reaches 1 width out
    depth = sd.thickness + abs(sd.w)
    margin = int(np.ceil(scene.flow.speed_bound(scene.shape))) + 8
    area = (h + 2 * margin) * (w + 2 * margin)
    n = rng.poisson(sd.density * area * (2 * depth) / sd.thickness)
    xm = rng.uniform(-margin, w + margin, n)
    ym = rng.uniform(-margin, h + margin, n)
    zm = rng.uniform(-depth, depth, n)
    d = np.clip(sd.diameter * np.exp(sd.log_spread * rng.standard_normal(n)), sd.d_min, sd.d_max)
    sigma = d / 4.0
    scatter = cam.photons * (d / sd.diameter) ** 2
    radius = int(np.ceil(3.0 * float(np.quantile(sigma, 0.999)) + 1)) if n else 1
    (xa, ya), (xb, yb) = scene.flow.half_paths(xm, ym)
    za, zb = zm - 0.5 * sd.w, zm + 0.5 * sd.w
    ia, ib = _sheet(za, sd), _sheet(zb, sd)
    light, hot = _static_light(scene.shape, scene.background, rng)
    frames = []
    for (px, py, inten) in ((xa, ya, ia), (xb, yb, ib)):
        lit = inten > 1e-4
        img = _spots(scene.shape, px[lit], py[lit], scatter[lit] * inten[lit], sigma[lit],
                     cam.fill_factor, radius)
        frames.append(_expose(img + light, hot, cam, rng))
    e2 = np.exp(-2.0)
    in_a = (ia > e2) & (xa >= 0) & (xa <= w - 1) & (ya >= 0) & (ya <= h - 1)
    loss = float(np.mean(ib[in_a] <= e2)) if in_a.any() else float("nan")
    # the image SNR: a median in-focus particle centred on a pixel, its peak pixel
    g = 0.5 * (erf(0.5 * np.sqrt(cam.fill_factor) / (np.sqrt(2) * sd.diameter / 4)) * 2)
    peak_e = cam.qe * cam.photons * g * g
    bg_e = cam.dark + cam.read_noise ** 2
    return RenderedPair(frames[0], frames[1], scene, loss, float(in_a.sum()) / (h * w),
                        float(peak_e / np.sqrt(bg_e + cam.qe * float(np.median(light)))))
