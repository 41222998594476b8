"""Synthetic particle-image pairs with an exactly known displacement field.

Particles are Gaussian spots whose intensity is integrated exactly over each pixel (with
``erf``), so sub-pixel positions are rendered without aliasing.  A particle of the pair
belongs to a point ``m``: it is drawn at ``m - d(m)/2`` in frame A and at ``m + d(m)/2``
in frame B, so the displacement a PIV method measures at a vector position is the field
``d`` at that position.

Hard conditions (:data:`CONDITIONS`, :func:`condition_pair`) are named, seeded test cases
for robustness work: noise at several SNRs, loss of particle pairs, seeding densities,
particle diameters, 8-bit saturation, strong gradients, glare and reflections near a wall,
uneven illumination and static specks, each with its exact displacement field.

Conventions: row index = y (downwards), column index = x (right), the centre of pixel
(0, 0) is at (0.0, 0.0); displacements (u, v) in px from frame A to frame B.

Example
-------
>>> from pairs_cl import synthetic
>>> field = synthetic.LambOseenVortex(centre=(256, 256), core_radius=60, peak=8.0)
>>> pair = synthetic.make_pair((512, 512), field, seed=1)
>>> pair.frame_a.shape, pair.frame_a.dtype
((512, 512), dtype('uint16'))
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from scipy.special import erf

from .errors import InputError

__all__ = [
    "Uniform",
    "Sinusoidal",
    "LambOseenVortex",
    "ShearLayer",
    "BoundaryLayer",
    "ParticleImageSpec",
    "Condition",
    "CONDITIONS",
    "condition_names",
    "condition_pair",
    "SyntheticPair",
    "make_pair",
    "render_particles",
]

Field = Callable[[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]]


@dataclass(frozen=True)
class Uniform:
    """Uniform displacement (u, v) in px."""

    u: float = 0.0
    v: float = 0.0

    def __call__(self, x, y):
        x = np.asarray(x, dtype=np.float64)
        return np.full_like(x, self.u), np.full_like(x, self.v)


@dataclass(frozen=True)
class Sinusoidal:
    """``v = amplitude * sin(2 pi x / wavelength + phase)`` (``axis='x'``), u = 0;
    or, with ``axis='y'``, ``u = amplitude * sin(2 pi y / wavelength + phase)``, v = 0."""

    amplitude: float = 2.0
    wavelength: float = 64.0
    phase: float = 0.0
    axis: str = "x"

    def __call__(self, x, y):
        x = np.asarray(x, dtype=np.float64)
        y = np.asarray(y, dtype=np.float64)
        if self.axis == "x":
            v = self.amplitude * np.sin(2 * np.pi * x / self.wavelength + self.phase)
            return np.zeros_like(v), v
        u = self.amplitude * np.sin(2 * np.pi * y / self.wavelength + self.phase)
        return u, np.zeros_like(u)


# max over r of (1 - exp(-r^2)) / r, reached at r = 1.1209...
_LAMB_OSEEN_MAX = 0.6381726863389515


@dataclass(frozen=True)
class LambOseenVortex:
    """Lamb-Oseen vortex: azimuthal displacement ``K/r (1 - exp(-r^2/rc^2))``, scaled so that
    its maximum (at r = 1.1209 rc) is ``peak`` px.  For ``peak > 0`` the rotation goes from
    +x towards +y, which is clockwise on screen since y points down."""

    centre: tuple[float, float] = (512.0, 512.0)  # (x, y)
    core_radius: float = 60.0
    peak: float = 8.0

    def __call__(self, x, y):
        dx = np.asarray(x, dtype=np.float64) - self.centre[0]
        dy = np.asarray(y, dtype=np.float64) - self.centre[1]
        r2 = dx * dx + dy * dy
        rc2 = self.core_radius**2
        k = self.peak * self.core_radius / _LAMB_OSEEN_MAX
        with np.errstate(invalid="ignore", divide="ignore"):
            f = np.where(r2 > 0, k * (1.0 - np.exp(-r2 / rc2)) / r2, k / rc2)
        return -f * dy, f * dx


@dataclass(frozen=True)
class ShearLayer:
    """Shear layer ``u = u_mean + delta_u/2 * tanh((y - y0)/thickness)``, v = 0."""

    y0: float = 512.0
    thickness: float = 20.0
    delta_u: float = 4.0
    u_mean: float = 0.0

    def __call__(self, x, y):
        y = np.asarray(y, dtype=np.float64)
        u = self.u_mean + 0.5 * self.delta_u * np.tanh((y - self.y0) / self.thickness)
        return u, np.zeros_like(u)


@dataclass(frozen=True)
class BoundaryLayer:
    """Flow along a wall at row ``y_wall`` (the solid is ``y > y_wall``):
    ``u = u_max * tanh((y_wall - y) / thickness)`` in the fluid, 0 in the solid, v = 0."""

    y_wall: float = 460.0
    thickness: float = 30.0
    u_max: float = 6.0

    def __call__(self, x, y):
        y = np.asarray(y, dtype=np.float64)
        u = self.u_max * np.tanh(np.clip(self.y_wall - y, 0.0, None) / self.thickness)
        return u, np.zeros_like(u)


@dataclass(frozen=True)
class ParticleImageSpec:
    """How the particle images look.

    Parameters
    ----------
    density : float
        Seeding density in particles per pixel.
    diameter : float
        Particle image diameter in px (the e^-2 diameter of the Gaussian: sigma = d/4).
    diameter_spread : float
        Standard deviation of the diameter, px.
    peak_intensity : float
        Peak intensity of an in-focus particle as a fraction of full scale.
    noise : float
        Standard deviation of additive Gaussian noise, fraction of full scale.
    background : float
        Constant background, fraction of full scale.
    bit_depth : int
        8 or 16 gives uint8/uint16 images; 0 gives float32 images in [0, 1] unquantised.
    sheet_thickness : float
        e^-2 thickness of the Gaussian laser sheet (same length unit as ``w``); 0 means
        every particle is fully lit and there is no out-of-plane loss.
    w : float
        Out-of-plane displacement between the frames (particles at z - w/2 and z + w/2).
    pair_loss : float
        Share of the particles of each frame that have no partner in the other (0 to 1):
        a lost particle of frame A is replaced in frame B by one at a random place, so
        both frames keep the seeding density.  The loss of pairs of out-of-plane motion,
        exact: the zero-noise frames' correlation coefficient is ``1 - pair_loss``.
    intensity_spread : float
        Peak intensities uniform in ``peak_intensity * [1 - s, 1 + s]`` (0 <= s < 1); with
        ``peak_intensity`` near full scale and 8 bits, the brightest particles saturate.
    illumination : float
        Depth of an uneven illumination (0 to 1): the particle intensity is multiplied by
        ``1 - illumination + illumination * exp(-2 ((y - yc) / (h / 2))^2)``, a beam
        profile across the rows whose centre ``yc`` is at 0.4 h in frame A and 0.6 h in
        frame B (two laser pulses not quite aligned).
    wall_y : float, optional
        Row of a wall: the rows below it (``y > wall_y``) are a solid with no particles.
    glare : float
        Glare of the wall, fraction of full scale: the solid is lit at ``glare``, the
        fluid next to it glows with ``glare * exp(-(wall_y - y) / 12 px)`` (modulated
        along x), and the wall itself is a saturated reflection line; static in both
        frames.  Needs ``wall_y``.
    specks : float
        Static bright specks (dust, hot pixels) per px, identical in both frames, Gaussian
        spots of diameter 3 px and peak ``speck_intensity``.
    speck_intensity : float
        Peak of a speck, fraction of full scale.
    """

    density: float = 0.05
    diameter: float = 2.5
    diameter_spread: float = 0.0
    peak_intensity: float = 0.6
    noise: float = 0.005
    background: float = 0.02
    bit_depth: int = 16
    sheet_thickness: float = 0.0
    w: float = 0.0
    pair_loss: float = 0.0
    intensity_spread: float = 0.0
    illumination: float = 0.0
    wall_y: float | None = None
    glare: float = 0.0
    specks: float = 0.0
    speck_intensity: float = 0.8

    def __post_init__(self):
        checks = [
            ("pair_loss", 0.0 <= self.pair_loss <= 1.0),
            ("intensity_spread", 0.0 <= self.intensity_spread < 1.0),
            ("illumination", 0.0 <= self.illumination <= 1.0),
            ("glare", self.glare >= 0 and (self.glare == 0 or self.wall_y is not None)),
            ("specks", self.specks >= 0),
            ("density", self.density > 0),
            ("diameter", self.diameter > 0),
            ("diameter_spread", self.diameter_spread >= 0),
            ("noise", self.noise >= 0),
            ("bit_depth", self.bit_depth in (0, 8, 16)),
            ("sheet_thickness", self.sheet_thickness >= 0),
        ]
        for name, ok in checks:
            if not ok:
                raise InputError(
                    f"ParticleImageSpec.{name} is out of range: {getattr(self, name)!r}")

    @property
    def snr(self) -> float:
        """Signal-to-noise ratio: the in-focus particle peak over the noise's standard
        deviation (inf without noise)."""
        return self.peak_intensity / self.noise if self.noise > 0 else math.inf


@dataclass(frozen=True)
class SyntheticPair:
    """A rendered pair and its truth: ``field(x, y) -> (u, v)`` in px."""

    frame_a: np.ndarray
    frame_b: np.ndarray
    field: Field
    spec: ParticleImageSpec
    fluid: np.ndarray | None = None

    def fluid_at(self, x, y) -> np.ndarray:
        """True where positions (x, y) px lie in the fluid (everywhere without a wall)."""
        xx, yy = np.broadcast_arrays(np.asarray(x, float), np.asarray(y, float))
        if self.spec.wall_y is None:
            return np.ones(xx.shape, bool)
        return yy <= self.spec.wall_y

    def truth(self, x, y) -> tuple[np.ndarray, np.ndarray]:
        """The exact displacement at positions (x, y) in px (broadcast together)."""
        xx, yy = np.broadcast_arrays(np.asarray(x, float), np.asarray(y, float))
        return self.field(xx, yy)


def _pixel_integrals(pos: np.ndarray, sigma: np.ndarray, offsets: np.ndarray, n: int):
    """Integrals of a unit-peak 1-D Gaussian over the pixels near each position.

    Returns (index, weight) arrays of shape (N, K)."""
    base = np.floor(pos).astype(np.int64)
    idx = base[:, None] + offsets[None, :]
    s2 = (np.sqrt(2.0) * sigma)[:, None]
    lo = (idx - 0.5 - pos[:, None]) / s2
    hi = (idx + 0.5 - pos[:, None]) / s2
    w = 0.5 * (erf(hi) - erf(lo)) * (np.sqrt(2.0 * np.pi) * sigma)[:, None]
    valid = (idx >= 0) & (idx < n)
    return np.clip(idx, 0, n - 1), np.where(valid, w, 0.0)


def render_particles(shape, x, y, intensity, diameter) -> np.ndarray:
    """Render Gaussian particles exactly integrated over pixels into a float64 image.

    ``intensity`` is the peak value of each (un-integrated) Gaussian; a pixel receives the
    mean of the Gaussian over its area."""
    h, w = shape
    x = np.asarray(x, float)
    y = np.asarray(y, float)
    intensity = np.broadcast_to(np.asarray(intensity, float), x.shape)
    sigma = np.broadcast_to(np.asarray(diameter, float) / 4.0, x.shape)
    reach = int(math.ceil(3.5 * float(np.max(sigma, initial=0.5)))) + 1
    offsets = np.arange(-reach, reach + 1)
    ix, wx = _pixel_integrals(x, sigma, offsets, w)
    iy, wy = _pixel_integrals(y, sigma, offsets, h)
    img = np.zeros(h * w)
    # chunks keep the (N, K, K) temporaries small
    for s in range(0, x.size, 65536):
        sl = slice(s, s + 65536)
        val = intensity[sl, None, None] * wy[sl, :, None] * wx[sl, None, :]
        flat = iy[sl, :, None] * w + ix[sl, None, :]
        img += np.bincount(flat.ravel(), weights=val.ravel(), minlength=h * w)
    return img.reshape(h, w)


def make_pair(shape=(1024, 1024), field: Field | None = None, spec: ParticleImageSpec | None = None,
              *, seed: int = 0) -> SyntheticPair:
    """Render a synthetic image pair.

    Parameters
    ----------
    shape : (int, int)
        Image (height, width) in px.
    field : callable, optional
        ``field(x, y) -> (u, v)`` in px, e.g. :class:`Uniform`, :class:`Sinusoidal`,
        :class:`LambOseenVortex`, :class:`ShearLayer`.  Default: no motion.
    spec : ParticleImageSpec, optional
        Particle and camera properties.
    seed : int
        Seed of the random generator: equal seeds give equal pairs.

    Returns
    -------
    SyntheticPair
        With ``fluid`` the (H, W) bool image of the fluid pixels when ``spec.wall_y`` is
        set (else None).
    """
    field = field or Uniform()
    spec = spec or ParticleImageSpec()
    h, w = (int(shape[0]), int(shape[1]))
    rng = np.random.default_rng(seed)
    # particles are seeded over a margin so that those that move in are present
    probe_x = np.linspace(0, w - 1, 9)
    probe_y = np.linspace(0, h - 1, 9)
    pu, pv = field(*np.meshgrid(probe_x, probe_y))
    margin = int(np.ceil(max(np.max(np.abs(pu)), np.max(np.abs(pv)), 0.0))) + 4
    area = (h + 2 * margin) * (w + 2 * margin)
    n = rng.poisson(spec.density * area)
    mx = rng.uniform(-margin - 0.5, w - 0.5 + margin, n)
    my = rng.uniform(-margin - 0.5, h - 0.5 + margin, n)
    diam = spec.diameter + spec.diameter_spread * rng.standard_normal(n)
    diam = np.clip(diam, 0.5, None)
    u, v = field(mx, my)
    if spec.sheet_thickness > 0:
        z = rng.uniform(-spec.sheet_thickness, spec.sheet_thickness, n)
        t2 = spec.sheet_thickness**2
        amp_a = spec.peak_intensity * np.exp(-8.0 * (z - spec.w / 2) ** 2 / t2)
        amp_b = spec.peak_intensity * np.exp(-8.0 * (z + spec.w / 2) ** 2 / t2)
    else:
        amp_a = amp_b = np.full(n, spec.peak_intensity)
    # the options below draw from the generator only when they are on, so that the pairs
    # of the plain specification stay what they were
    if spec.intensity_spread > 0:
        k = rng.uniform(1.0 - spec.intensity_spread, 1.0 + spec.intensity_spread, n)
        amp_a, amp_b = amp_a * k, amp_b * k
    pos = [(mx - 0.5 * u, my - 0.5 * v), (mx + 0.5 * u, my + 0.5 * v)]
    if spec.pair_loss > 0:
        lost = rng.random(n) < spec.pair_loss
        nl = int(lost.sum())
        bx, by = pos[1][0].copy(), pos[1][1].copy()
        bx[lost] = rng.uniform(-margin - 0.5, w - 0.5 + margin, nl)
        by[lost] = rng.uniform(-margin - 0.5, h - 0.5 + margin, nl)
        pos[1] = (bx, by)
    amps = [amp_a, amp_b]
    if spec.illumination > 0:
        for i, yc in enumerate((0.4 * h, 0.6 * h)):
            prof = np.exp(-2.0 * ((pos[i][1] - yc) / (0.5 * h)) ** 2)
            amps[i] = amps[i] * (1.0 - spec.illumination + spec.illumination * prof)
    if spec.wall_y is not None:  # no particles in the solid
        for i in range(2):
            amps[i] = np.where(pos[i][1] > spec.wall_y, 0.0, amps[i])
    static = _static_light((h, w), spec, rng)
    frames = []
    for (px, py), amp in zip(pos, amps, strict=True):
        img = render_particles((h, w), px, py, amp, diam)
        img += spec.background
        if static is not None:
            img += static
        if spec.noise > 0:
            img += spec.noise * rng.standard_normal(img.shape)
        frames.append(_quantise(img, spec.bit_depth))
    fluid = None
    if spec.wall_y is not None:
        fluid = np.broadcast_to((np.arange(h) <= spec.wall_y)[:, None], (h, w)).copy()
    return SyntheticPair(frames[0], frames[1], field, spec, fluid)


def _static_light(shape, spec: ParticleImageSpec, rng) -> np.ndarray | None:
    """The light that is the same in both frames: glare of a wall, specks; or None."""
    h, w = shape
    out = None
    if spec.wall_y is not None and spec.glare > 0:
        yy = np.arange(h, dtype=np.float64)[:, None]
        xx = np.arange(w, dtype=np.float64)[None, :]
        dist = spec.wall_y - yy
        along = 0.75 + 0.25 * np.sin(2.0 * np.pi * xx / (0.7 * w))
        glow = np.where(dist >= 0, spec.glare * np.exp(-np.clip(dist, 0, None) / 12.0) * along,
                        spec.glare)
        line = np.exp(-0.5 * (dist / 1.0) ** 2)  # the reflection on the wall: saturated
        out = glow + line
    if spec.specks > 0:
        ns = rng.poisson(spec.specks * h * w)
        sx = rng.uniform(-0.5, w - 0.5, ns)
        sy = rng.uniform(-0.5, h - 0.5, ns)
        img = render_particles((h, w), sx, sy, spec.speck_intensity, 3.0)
        out = img if out is None else out + img
    return out


def _quantise(img: np.ndarray, bit_depth: int) -> np.ndarray:
    img = np.clip(img, 0.0, 1.0)
    if bit_depth == 0:
        return img.astype(np.float32)
    full = (1 << bit_depth) - 1
    dtype = np.uint8 if bit_depth == 8 else np.uint16
    return np.round(img * full).astype(dtype)


# ---------------------------------------------------------------------------------------
# named hard conditions


def _vortex(shape) -> Field:
    # the benchmark's vortex (bench/preset_table.py): 8 px peak, 60 px core, centred
    return LambOseenVortex(((shape[1] - 1) / 2.0, (shape[0] - 1) / 2.0), 60.0, 8.0)


def _tight_vortex(shape) -> Field:
    # the same peak on a 20 px core: displacement gradients up to ~0.4 px/px
    return LambOseenVortex(((shape[1] - 1) / 2.0, (shape[0] - 1) / 2.0), 20.0, 8.0)


def _wall_flow(shape) -> Field:
    return BoundaryLayer(y_wall=_wall_row(shape), thickness=30.0, u_max=6.0)


def _wall_row(shape) -> float:
    return float(round(0.85 * shape[0])) + 0.5


@dataclass(frozen=True)
class Condition:
    """A named, seeded test case: a displacement field and how the images look.

    ``field(shape)`` gives the field for an image of (height, width) ``shape``;
    ``spec(shape)`` the :class:`ParticleImageSpec`."""

    name: str
    description: str
    make_field: Callable[[tuple[int, int]], Field]
    spec_options: tuple = ()
    wall: bool = False

    def spec(self, shape=(512, 512)) -> ParticleImageSpec:
        """The particle-image specification of this condition for ``shape``."""
        opts = dict(self.spec_options)
        if self.wall:
            opts["wall_y"] = _wall_row(shape)
        return ParticleImageSpec(**opts)

    def field(self, shape=(512, 512)) -> Field:
        """The exact displacement field for an image of ``shape``."""
        return self.make_field((int(shape[0]), int(shape[1])))

    def pair(self, shape=(512, 512), *, seed: int = 0) -> SyntheticPair:
        """Render this condition's pair (see :func:`make_pair`)."""
        return make_pair(shape, self.field(shape), self.spec(shape), seed=seed)


_PEAK = ParticleImageSpec().peak_intensity


def _snr(value: float) -> Condition:
    # a camera's dark offset: the background sits ~3 noise std above zero (at most 0.3 of
    # full scale), so the noise is hardly clipped and the SNR is what it says
    noise = _PEAK / value
    return Condition(f"snr-{value:g}", f"Gaussian noise, SNR {value:g} (particle peak / noise "
                     "std) on a background of min(3 std, 0.3)", _vortex,
                     (("noise", noise), ("background", min(0.3, 3.0 * noise))))


def _loss(pct: int) -> Condition:
    return Condition(f"loss-{pct}", f"{pct} % of the particles lose their partner "
                     "(out-of-plane motion)", _vortex, (("pair_loss", pct / 100.0),))


def _density(ppp: float) -> Condition:
    return Condition(f"density-{ppp:g}", f"seeding {ppp:g} particles/px", _vortex,
                     (("density", ppp),))


def _diameter(d: float) -> Condition:
    return Condition(f"diameter-{d:g}", f"particle images of {d:g} px (e^-2 diameter)", _vortex,
                     (("diameter", d),))


#: The named conditions (name -> :class:`Condition`); every one is a Lamb-Oseen vortex of
#: 8 px peak and 60 px core at the image centre unless its description says otherwise.
CONDITIONS: dict[str, Condition] = {c.name: c for c in [
    Condition("clean", "clean images: 0.05 particles/px, d 2.5 px, SNR 120, 16-bit", _vortex),
    *(_snr(v) for v in (20, 10, 5)),
    *(_loss(p) for p in (10, 25, 40)),
    *(_density(v) for v in (0.005, 0.01, 0.02, 0.15)),
    *(_diameter(d) for d in (1.0, 1.2, 1.6, 3.5, 5.0)),
    Condition("saturated-8bit", "8-bit images, peak intensities 0.5-1.5 of full scale: "
              "about half the particles saturate", _vortex,
              (("bit_depth", 8), ("peak_intensity", 1.0), ("intensity_spread", 0.5))),
    Condition("gradient", "strong gradients: a vortex of 8 px peak on a 20 px core",
              _tight_vortex),
    Condition("wall-glare", "boundary layer (6 px, 30 px thick) along a wall at 0.85 h with "
              "glare (0.3 of full scale) and a saturated reflection line", _wall_flow,
              (("glare", 0.3),), wall=True),
    Condition("uneven-illumination", "beam profile 0.3-1 across the rows, centred 0.2 h "
              "apart in the two frames", _vortex, (("illumination", 0.7),)),
    Condition("specks", "static bright specks (dust, hot pixels): 0.002 per px, peak 0.8",
              _vortex, (("specks", 0.002),)),
]}


def condition_names() -> tuple[str, ...]:
    """The names of the hard conditions, in a stable order."""
    return tuple(CONDITIONS)


def condition_pair(name: str, shape=(512, 512), *, seed: int = 0) -> SyntheticPair:
    """Render the named condition (see :data:`CONDITIONS`) at ``shape`` with ``seed``."""
    try:
        cond = CONDITIONS[name]
    except KeyError:
        raise InputError(f"unknown synthetic condition {name!r}; known: "
                         f"{', '.join(CONDITIONS)}") from None
    return cond.pair(shape, seed=seed)
