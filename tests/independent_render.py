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

* **scenes of real recordings** (``bench/rehearsal.py``): flows :class:`Jet`,
  :class:`CylinderWake`, :class:`WakeDeficit`, sums of them with :class:`Vortices`
  (:class:`Superpose`), and :class:`Perspective` (an object-plane flow imaged by a camera
  tilted about its y axis: the exact homography, so the magnification changes across the
  frame); :class:`Optics` (position-dependent seeding density, sheet intensity and
  particle-image blur per axis: elongated, defocused images) and :class:`Body` (a circular
  body in the sheet, stationary in both frames, dark or with a bright reflecting rim and a
  surface texture, that casts a shadow - no lit particles - away from a light source).
  :meth:`RenderedPair.excluded` says which points lie on the body or in its shadow.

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
           "Superpose", "Vortices", "Jet", "CylinderWake", "WakeDeficit", "Perspective",
           "Camera", "Seeding", "Background", "Optics", "Body", "Scene", "RenderedPair",
           "render_pair"]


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


@dataclass(frozen=True)
class Superpose(Flow):
    """The sum of the velocities of ``flows``."""

    flows: tuple = ()

    def velocity(self, x, y):
        u = np.zeros(np.shape(x))
        v = np.zeros(np.shape(x))
        for f in self.flows:
            a, b = f.velocity(x, y)
            u, v = u + a, v + b
        return u, v


@dataclass(frozen=True)
class Vortices(Flow):
    """Lamb-Oseen vortices: ``items`` of (x, y, core, peak) (peak azimuthal speed px at
    r = 1.12 core; positive: +x towards +y); each decays like 1/r far away."""

    items: tuple = ()

    def velocity(self, x, y):
        x = np.asarray(x, np.float64)
        y = np.asarray(y, np.float64)
        u = np.zeros(x.shape)
        v = np.zeros(x.shape)
        for (cx, cy, core, peak) in self.items:
            a, b = Burgers(centre=(cx, cy), core=core, peak=peak).velocity(x, y)
            u, v = u + a, v + b
        return u, v


def _top_hat(y, half, delta):
    """0.5 (tanh((y + half) / delta) - tanh((y - half) / delta)): 1 inside |y| < half."""
    return 0.5 * (np.tanh((y + half) / delta) - np.tanh((y - half) / delta))


@dataclass(frozen=True)
class Jet(Flow):
    """A planar jet along +x from a nozzle at x = ``x0``: a top-hat core of speed ``uc``
    (half-width ``half`` px about row ``y0``) over an ambient ``ua``, its two tanh shear
    layers of thickness ``delta0 + spread (x - x0)`` (thin upstream); v = 0."""

    y0: float = 256.0
    half: float = 60.0
    uc: float = 8.0
    ua: float = 0.2
    x0: float = -40.0
    delta0: float = 3.0
    spread: float = 0.04

    def delta(self, x):
        return self.delta0 + self.spread * np.maximum(np.asarray(x, np.float64) - self.x0, 0.0)

    def velocity(self, x, y):
        y = np.asarray(y, np.float64)
        g = _top_hat(y - self.y0, self.half, self.delta(x))
        return self.ua + (self.uc - self.ua) * g, np.zeros_like(y)


@dataclass(frozen=True)
class CylinderWake(Flow):
    """The potential flow of a free stream ``U`` along +x past a circular cylinder
    (centre, ``radius``), with a wake deficit behind it (``deficit`` of U at the centre
    line, Gaussian of half-width ``radius (0.6 + 0.01 (x - cx))``, ramped in over one
    radius behind the body); zero inside the body."""

    centre: tuple[float, float] = (128.0, 256.0)
    radius: float = 30.0
    U: float = 6.0
    deficit: float = 0.5

    def velocity(self, x, y):
        dx = np.asarray(x, np.float64) - self.centre[0]
        dy = np.asarray(y, np.float64) - self.centre[1]
        z = dx + 1j * dy
        r2 = np.maximum(dx * dx + dy * dy, 1e-12)
        w = self.U * (1.0 - self.radius ** 2 / np.where(r2 > 1e-12, z, 1.0) ** 2)
        u, v = w.real, -w.imag
        s = self.radius * (0.6 + 0.01 * np.maximum(dx, 0.0))
        ramp = 0.5 * (1.0 + np.tanh((dx - self.radius) / self.radius))
        u = u - self.U * self.deficit * ramp * np.exp(-0.5 * (dy / s) ** 2) * \
            np.sqrt(0.6 * self.radius / s)
        inside = r2 < self.radius ** 2
        return np.where(inside, 0.0, u), np.where(inside, 0.0, v)


@dataclass(frozen=True)
class WakeDeficit(Flow):
    """A wide wake: u = U (1 - D (s0 / s) exp(-(y - y0)^2 / (2 s^2))), s = s0 + k (x -
    x0), v = 0 (a far wake's self-similar deficit)."""

    y0: float = 512.0
    U: float = 5.0
    D: float = 0.45
    s0: float = 90.0
    k: float = 0.08
    x0: float = 0.0

    def velocity(self, x, y):
        y = np.asarray(y, np.float64)
        s = self.s0 + self.k * (np.asarray(x, np.float64) - self.x0)
        return self.U * (1.0 - self.D * self.s0 / s * np.exp(-0.5 * ((y - self.y0) / s) ** 2)), \
            np.zeros_like(y)


@dataclass(frozen=True)
class Perspective(Flow):
    """An object-plane flow ``inner`` (px of the magnification at the image centre, object
    origin at the image point ``centre``) seen by a camera tilted by ``angle`` degrees
    about its y axis at ``distance`` px: x' = X cos(a) D / (D + X sin(a)), y' = Y D / (D +
    X sin(a)) (the exact homography).  Particles move in the object plane; the truth is
    the image of their chord."""

    inner: Flow = field(default_factory=Uniform)
    centre: tuple[float, float] = (256.0, 256.0)
    angle: float = 35.0
    distance: float = 2000.0

    def _cs(self):
        a = np.deg2rad(self.angle)
        return np.cos(a), np.sin(a)

    def to_object(self, x, y):
        c, s = self._cs()
        d = self.distance
        xi = np.asarray(x, np.float64) - self.centre[0]
        yi = np.asarray(y, np.float64) - self.centre[1]
        big_x = xi * d / (c * d - xi * s)
        return big_x, yi * (d + big_x * s) / d

    def to_image(self, big_x, big_y):
        c, s = self._cs()
        d = self.distance
        k = d / (d + big_x * s)
        return big_x * c * k + self.centre[0], big_y * k + self.centre[1]

    def magnification(self, x, y):
        """Image px per object px (the square root of the Jacobian's determinant)."""
        big_x, big_y = self.to_object(x, y)
        c, s = self._cs()
        d = self.distance
        k = d / (d + big_x * s)
        # d(x', y')/d(X, Y) = [[c k^2, 0], [-Y s k^2 / d, k]]
        return np.sqrt(c * k ** 3)

    def half_paths(self, x, y):
        big_x, big_y = self.to_object(x, y)
        (xa, ya), (xb, yb) = self.inner.half_paths(big_x, big_y)
        return self.to_image(xa, ya), self.to_image(xb, yb)

    def velocity(self, x, y):
        return self.truth(x, y)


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
class Optics:
    """Position-dependent seeding and imaging, callables of image (x, y) arrays (None: 1):
    ``density`` the relative seeding density (0..1; particles are kept with that
    probability at their mid-time position), ``light`` the relative sheet intensity at a
    particle's position in each frame, ``blur`` -> (fx, fy) the factors on the particle
    image's std along x and along y (defocus, astigmatism: elongated images; the energy
    is kept, so the peak drops)."""

    density: object = None
    light: object = None
    blur: object = None


@dataclass(frozen=True)
class Body:
    """A circular body in the sheet's plane, stationary in both frames: no particles in
    it; its image is ``surface`` photons per px times a fixed smooth random texture (0.5
    .. 1.5) plus, for ``rim`` > 0, a bright reflection of the sheet on its rim (``rim``
    photons, 1/e^2 half-width ``rim_width`` px, brightest facing the light); the sheet,
    coming from the point ``light_source``, is blocked behind it: no particle is lit in
    the wedge the body shadows (``shadow`` True)."""

    centre: tuple[float, float] = (128.0, 256.0)
    radius: float = 30.0
    surface: float = 300.0
    rim: float = 0.0
    rim_width: float = 2.0
    light_source: tuple[float, float] = (-2000.0, 256.0)
    shadow: bool = True

    def inside(self, x, y, grow: float = 0.0):
        return np.hypot(np.asarray(x, np.float64) - self.centre[0],
                        np.asarray(y, np.float64) - self.centre[1]) < self.radius + grow

    def in_shadow(self, x, y, grow: float = 0.0):
        """Points whose ray from the light source crosses the body (and lie beyond its
        centre): the sheet does not reach them; ``grow`` px widens the wedge."""
        if not self.shadow:
            return np.zeros(np.shape(x), bool)
        sx, sy = self.light_source
        cx, cy = self.centre
        px = np.asarray(x, np.float64) - sx
        py = np.asarray(y, np.float64) - sy
        ax, ay = cx - sx, cy - sy
        dist = np.hypot(ax, ay)
        along = (px * ax + py * ay) / dist
        across = np.abs(px * ay - py * ax) / dist
        # the wedge's half-width grows linearly from the radius at the centre
        half = (self.radius + grow) * along / dist
        return (along > dist) & (across < half)

    def image(self, shape, rng) -> np.ndarray:
        """Photons per pixel of the body (0 outside it)."""
        from scipy.ndimage import gaussian_filter

        h, w = shape
        yy, xx = np.mgrid[0:h, 0:w].astype(np.float64)
        r = np.hypot(xx - self.centre[0], yy - self.centre[1])
        tex = gaussian_filter(rng.standard_normal(shape), 2.0)
        tex = 1.0 + 0.5 * np.clip(tex / (tex.std() + 1e-12), -2, 2) / 2
        out = np.where(r < self.radius, self.surface * tex, 0.0)
        if self.rim > 0:
            # brightest facing the light source
            lx, ly = self.light_source[0] - self.centre[0], self.light_source[1] - self.centre[1]
            cosang = ((xx - self.centre[0]) * lx + (yy - self.centre[1]) * ly) / (
                np.maximum(r, 1e-9) * np.hypot(lx, ly))
            out += self.rim * (0.3 + 0.7 * np.clip(cosang, 0, 1)) * \
                np.exp(-2.0 * ((r - self.radius) / self.rim_width) ** 2)
        return out


@dataclass(frozen=True)
class Scene:
    flow: Flow
    shape: tuple[int, int] = (512, 512)
    seeding: Seeding = field(default_factory=Seeding)
    camera: Camera = field(default_factory=Camera)
    background: Background = field(default_factory=Background)
    optics: Optics | None = None
    body: Body | None = None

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

    def excluded(self, x, y, grow: float = 0.0):
        """Bool: the points on the body or in its shadow (widened by ``grow`` px)."""
        body = self.scene.body
        if body is None:
            return np.zeros(np.shape(x), bool)
        return body.inside(x, y, grow) | body.in_shadow(x, y, grow)


def _sheet(z, seeding: Seeding):
    t = seeding.thickness
    if seeding.profile == "tophat":
        return (np.abs(z) <= 0.5 * t).astype(np.float64)
    return np.exp(-8.0 * z * z / (t * t))


def _spots(shape, x, y, energy, sigma, fill: float, radius: int, sigma_y=None) -> np.ndarray:
    """Sum of Gaussian spots (total ``energy`` each, std ``sigma``; along y ``sigma_y``
    where given) integrated over the light-sensitive square (side sqrt(fill)) of every
    pixel."""
    h, w = shape
    out = np.zeros(h * w)
    if x.size == 0:
        return out.reshape(h, w)
    half = 0.5 * np.sqrt(fill)
    offs = np.arange(-radius, radius + 1)
    cx, cy = np.rint(x).astype(np.int64), np.rint(y).astype(np.int64)
    s2x = np.sqrt(2.0) * sigma[:, None]
    s2y = s2x if sigma_y is None else np.sqrt(2.0) * sigma_y[:, None]

    def axis(c, p, s2):
        pix = c[:, None] + offs[None, :]
        d = pix - p[:, None]
        # the share of a 1-D Gaussian in [d - half, d + half], over the sensitive width:
        # the spot's irradiance integrated over the sensitive area (energy per pixel)
        return pix, 0.5 * (erf((d + half) / s2) - erf((d - half) / s2))

    px, gx = axis(cx, x, s2x)
    py, gy = axis(cy, y, s2y)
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
    opt, body = scene.optics, scene.body
    if opt is not None and opt.density is not None:
        keep = rng.uniform(size=n) < np.asarray(opt.density(xm, ym), np.float64)
        xm, ym, zm, d = xm[keep], ym[keep], zm[keep], d[keep]
        n = xm.size
    sigma = d / 4.0
    sigma_y = None
    if opt is not None and opt.blur is not None:
        fx, fy = opt.blur(xm, ym)
        sigma, sigma_y = sigma * np.asarray(fx), sigma * np.asarray(fy)
    scatter = cam.photons * (d / sd.diameter) ** 2
    widest = sigma if sigma_y is None else np.maximum(sigma, sigma_y)
    radius = int(np.ceil(3.0 * float(np.quantile(widest, 0.999)) + 1)) if n else 1
    (xa, ya), (xb, yb) = scene.flow.half_paths(xm, ym)
    za, zb = zm - 0.5 * sd.w, zm + 0.5 * sd.w
    ia, ib = _sheet(za, sd), _sheet(zb, sd)
    for (px, py, inten) in ((xa, ya, ia), (xb, yb, ib)):
        if opt is not None and opt.light is not None:
            inten *= np.asarray(opt.light(px, py), np.float64)
        if body is not None:
            inten[body.inside(px, py) | body.in_shadow(px, py)] = 0.0
    light, hot = _static_light(scene.shape, scene.background, rng)
    if body is not None:
        # its own stream: the particles and the noise stay those of the scene without it
        light = light + body.image(scene.shape, np.random.default_rng(seed + 7919))
    frames = []
    for (px, py, inten) in ((xa, ya, ia), (xb, yb, ib)):
        lit = inten > 1e-4
        img = _spots(scene.shape, px[lit], py[lit], scatter[lit] * inten[lit], sigma[lit],
                     cam.fill_factor, radius, None if sigma_y is None else sigma_y[lit])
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
