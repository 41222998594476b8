"""Synthetic calibration images rendered from a known camera model (the tests' oracle).

Each pixel's intensity is the exact area fraction of the pixel covered by target dots,
estimated by supersampling: ``s x s`` sample points per pixel are back-projected through the
true camera onto the target plane and tested against the circles there. The *true centre*
reported for a dot is the projection of the circle's centre. Under perspective this is not
the centroid of the imaged ellipse; :class:`RenderedTarget` also returns the area centroid
of each imaged dot (from the same samples) so a test can check that the difference is
negligible for the dot size used (it grows as dot radius² / viewing distance).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy import ndimage

__all__ = [
    "RenderedPlate",
    "RenderedTarget",
    "ScheimpflugCamera",
    "render_plate",
    "scheimpflug_camera",
    "render_chessboard",
    "render_dot_target",
    "grid_points",
    "look_at",
]


@dataclass(frozen=True, eq=False)
class RenderedTarget:
    """A rendered target image and the truth about every dot fully inside it.

    Attributes
    ----------
    image : ndarray, shape (height, width), uint16 (or float64 when ``bits=None``)
    grid_ij : ndarray of int, shape (n, 2)
        Grid indices of the visible dots (the marker dot, if any, is at its ``marker`` index).
    world_xyz : ndarray, shape (n, 3)
    image_xy : ndarray, shape (n, 2)
        Projections of the dot centres (the calibration truth).
    area_centroid_xy : ndarray, shape (n, 2)
        Area centroids of the imaged dots (what a perfect intensity centroid measures).
    """

    image: np.ndarray
    grid_ij: np.ndarray
    world_xyz: np.ndarray
    image_xy: np.ndarray
    area_centroid_xy: np.ndarray


def grid_points(
    i_range: range, j_range: range, pitch: float, z: float
) -> tuple[np.ndarray, np.ndarray]:
    """Grid indices (n, 2) and world points (n, 3) ``(i pitch, j pitch, z)`` of a dot grid."""
    ij = np.array([(i, j) for j in j_range for i in i_range], dtype=int)
    return ij, np.column_stack((ij * pitch, np.full(len(ij), float(z))))


def render_dot_target(
    model: Any,
    *,
    shape: tuple[int, int],
    pitch: float,
    dot_diameter: float,
    i_range: range,
    j_range: range,
    z: float = 0.0,
    marker: tuple[int, int] | None = (0, 0),
    marker_scale: float = 1.6,
    marker_shape: str = "dot",
    missing: tuple[int, int] | None = None,
    background: float = 0.15,
    foreground: float = 0.8,
    illumination: Callable[[np.ndarray, np.ndarray], np.ndarray] | None = None,
    blur_sigma: float = 0.0,
    noise_sigma: float = 0.0,
    supersample: int = 8,
    bits: int | None = 16,
    seed: int = 0,
    margin: float = 0.0,
    depth: float = 0.0,
    alternate: str = "rows",
) -> RenderedTarget:
    """Render bright circular dots on the world plane ``Z = z`` seen by ``model``.

    With ``depth > 0`` a two-level plate: the dots of every other row (``alternate="rows"``:
    odd ``j``) or column (``"columns"``: odd ``i``) lie on the plane ``Z = z - depth``
    (the groove floor); the walls of the grooves are not drawn (no occlusion).

    Parameters
    ----------
    model : camera model with ``project`` and ``back_project``
    shape : (height, width)
    pitch, dot_diameter : float
        Grid spacing and dot diameter (mm); dot ``(i, j)`` is centred at
        ``(i pitch, j pitch, z)``.
    marker : (i, j) or None
        Index of the fiducial dot, drawn ``marker_scale`` times larger.
    marker_shape : {'dot', 'square', 'triangle'}
        The fiducial's shape: a dot of diameter ``marker_scale * dot_diameter``, a square of
        that side (edges along X and Y), or an isosceles triangle of that base (along Y) and
        twice that height, apex towards +X, its centroid on the node.
    missing : (i, j) or None
        Index of a dot left out (the "missing dot" fiducial).
    illumination : callable ``(u, v) -> gain`` or None
        Multiplies background and dots (uneven light).
    blur_sigma, noise_sigma : float
        Gaussian blur (px) and additive Gaussian noise (fraction of full scale).
    supersample : int
        Samples per pixel along each axis.
    bits : int or None
        Quantise to unsigned integers of this many bits (16: a 16-bit TIFF-like image).
    seed : int
        Seed of the noise.
    """
    h, w = shape
    ij, world = grid_points(i_range, j_range, pitch, z)
    keep = np.ones(len(ij), bool)
    if missing is not None:
        keep &= ~np.all(ij == missing, axis=1)
    ij, world = ij[keep], world[keep]
    if depth:
        if alternate not in ("rows", "columns"):
            raise ValueError(f"alternate must be 'rows' or 'columns'; got {alternate!r}")
        odd = ij[:, 1 if alternate == "rows" else 0] % 2 == 1
        world[odd, 2] -= depth
    radii = np.full(len(ij), dot_diameter / 2.0)
    if marker is not None:
        radii[np.all(ij == marker, axis=1)] *= marker_scale
    ang = np.linspace(0.0, 2.0 * np.pi, 48, endpoint=False)
    coverage = np.zeros((h, w))
    centres = model.project(world)
    area_centroids = np.full((len(ij), 2), np.nan)
    visible = np.zeros(len(ij), bool)
    offsets = (np.arange(supersample) + 0.5) / supersample - 0.5
    is_marker = (
        np.all(ij == marker, axis=1) if marker is not None else np.zeros(len(ij), bool)
    )
    if marker_shape not in ("dot", "square", "triangle"):
        raise ValueError(f"marker_shape must be 'dot', 'square' or 'triangle': {marker_shape!r}")
    for n, (c, r) in enumerate(zip(world, radii, strict=True)):
        shape_n = marker_shape if is_marker[n] else "dot"
        size = 2.0 * r  # the square's side or the triangle's base
        bound = {"dot": r, "square": size / np.sqrt(2), "triangle": 4.0 * size / 3.0}[shape_n]
        ring = c + np.column_stack(
            (bound * np.cos(ang), bound * np.sin(ang), np.zeros_like(ang))
        )
        uv = model.project(ring)
        lo = np.floor(uv.min(axis=0) - 1.0).astype(int)
        hi = np.ceil(uv.max(axis=0) + 1.0).astype(int)
        if not np.all(np.isfinite(uv)):
            continue
        # complete dots (the whole outline inside the image, ``margin`` px from its edge)
        # are the truth; dots cut by the border are drawn, not reported
        visible[n] = np.all(
            (uv.min(axis=0) >= margin) & (uv.max(axis=0) <= np.array([w, h]) - 1 - margin)
        )
        lo, hi = np.maximum(lo, 0), np.minimum(hi, (w - 1, h - 1))
        if np.any(hi < lo):
            continue
        us = np.arange(lo[0], hi[0] + 1)
        vs = np.arange(lo[1], hi[1] + 1)
        su = (us[:, None] + offsets[None, :]).ravel()
        sv = (vs[:, None] + offsets[None, :]).ravel()
        gu, gv = np.meshgrid(su, sv)
        samples = np.column_stack((gu.ravel(), gv.ravel()))
        xyz = model.back_project(samples, c[2])
        dx, dy = xyz[:, 0] - c[0], xyz[:, 1] - c[1]
        if shape_n == "dot":
            inside = dx * dx + dy * dy <= r * r
        elif shape_n == "square":
            inside = (np.abs(dx) <= size / 2) & (np.abs(dy) <= size / 2)
        else:  # base at dx = -2 size/3, apex at dx = +4 size/3
            inside = (dx >= -2 * size / 3) & (np.abs(dy) <= (4 * size / 3 - dx) / 4)
        inside &= np.isfinite(xyz[:, 0])
        counts = inside.reshape(len(vs), supersample, len(us), supersample).sum(axis=(1, 3))
        coverage[lo[1] : hi[1] + 1, lo[0] : hi[0] + 1] += counts / supersample**2
        if inside.any():
            area_centroids[n] = samples[inside].mean(axis=0)
    coverage = np.clip(coverage, 0.0, 1.0)
    image = _finish(
        coverage, background, foreground, illumination, blur_sigma, noise_sigma, bits, seed
    )
    return RenderedTarget(
        image, ij[visible], world[visible], centres[visible], area_centroids[visible]
    )


def _finish(
    coverage: np.ndarray,
    background: float,
    foreground: float,
    illumination: Callable[[np.ndarray, np.ndarray], np.ndarray] | None,
    blur_sigma: float,
    noise_sigma: float,
    bits: int | None,
    seed: int,
) -> np.ndarray:
    """Coverage -> grey levels: light field, blur, noise, quantisation."""
    h, w = coverage.shape
    image = background + (foreground - background) * coverage
    if illumination is not None:
        vv, uu = np.mgrid[0:h, 0:w].astype(float)
        image = image * illumination(uu, vv)
    if blur_sigma > 0:
        image = ndimage.gaussian_filter(image, blur_sigma, mode="nearest")
    if noise_sigma > 0:
        image = image + np.random.default_rng(seed).normal(0.0, noise_sigma, image.shape)
    if bits is not None:
        full = 2**bits - 1
        dtype = np.uint16 if bits > 8 else np.uint8
        image = np.round(np.clip(image, 0.0, 1.0) * full).astype(dtype)
    return image


def render_chessboard(
    model: Any,
    *,
    shape: tuple[int, int],
    square: float,
    i_range: range,
    j_range: range,
    z: float = 0.0,
    dark: float = 0.1,
    light: float = 0.85,
    illumination: Callable[[np.ndarray, np.ndarray], np.ndarray] | None = None,
    blur_sigma: float = 0.0,
    noise_sigma: float = 0.0,
    samples: int = 144,
    bits: int | None = 16,
    seed: int = 0,
    margin: float = 4.0,
) -> RenderedTarget:
    """Render a chessboard on the world plane ``Z = z`` seen by ``model``.

    Square ``(a, b)`` covers ``[a s, (a+1) s] x [b s, (b+1) s]`` (``s = square``) for ``a`` in
    ``i_range`` and ``b`` in ``j_range``; it is dark when ``a + b`` is even, so the square on the
    +X+Y side of the corner (0, 0) is dark. Around the board the plate is light (a white
    margin). The truth is the projection of every *inner* corner ``(i s, j s, z)`` whose image
    lies at least ``margin`` px inside the image: a corner is a point, so, unlike a dot, its
    projection is exactly what the image shows (no perspective bias).

    Pixels whose four corners back-project into the same square (or all outside the board) are
    uniform; only the others (those crossed by an edge) are sampled, at ``samples`` points of
    a Fibonacci lattice (a Fibonacci number: 89, 144, 233, ...). Unlike an ``s x s`` grid,
    whose samples line up with the nearly axis-parallel edges and so quantise their position
    coherently to ``1/s`` px (0.04 px of corner error at 8 x 8), the lattice has ``samples``
    distinct offsets along every direction.
    """
    h, w = shape
    a0, a1 = i_range.start, i_range.stop
    b0, b1 = j_range.start, j_range.stop

    def cell(uv: np.ndarray) -> np.ndarray:
        xyz = model.back_project(uv, z)
        a = np.floor(xyz[:, 0] / square)
        b = np.floor(xyz[:, 1] / square)
        inside = (a >= a0) & (a < a1) & (b >= b0) & (b < b1) & np.isfinite(xyz[:, 0])
        # code: -1 outside the board, else a unique cell number
        return np.where(inside, (a - a0) * (b1 - b0 + 1) + (b - b0), -1).astype(np.int64)

    def is_dark(code: np.ndarray) -> np.ndarray:
        a = code // (b1 - b0 + 1) + a0
        b = code % (b1 - b0 + 1) + b0
        return (code >= 0) & ((a + b) % 2 == 0)

    cu, cv = np.meshgrid(np.arange(w + 1) - 0.5, np.arange(h + 1) - 0.5)
    corners = cell(np.column_stack((cu.ravel(), cv.ravel()))).reshape(h + 1, w + 1)
    c00, c01, c10, c11 = corners[:-1, :-1], corners[:-1, 1:], corners[1:, :-1], corners[1:, 1:]
    uniform = (c00 == c01) & (c00 == c10) & (c00 == c11)
    coverage = np.where(uniform & is_dark(c00), 0.0, 1.0)  # 1 = light
    rows, cols = np.nonzero(~uniform)
    fib = [1, 2]
    while fib[-1] < samples:
        fib.append(fib[-1] + fib[-2])
    if fib[-1] != samples:
        raise ValueError(f"samples must be a Fibonacci number (89, 144, 233, ...); got {samples}")
    n_s = np.arange(samples)
    ou = (n_s + 0.5) / samples - 0.5
    ov = np.mod(n_s * fib[-2] / samples + 0.5 / samples, 1.0) - 0.5
    chunk = max(1, 200_000 // samples)
    for k in range(0, len(rows), chunk):
        r, c = rows[k : k + chunk], cols[k : k + chunk]
        su = (c[:, None] + ou[None, :]).ravel()
        sv = (r[:, None] + ov[None, :]).ravel()
        d = is_dark(cell(np.column_stack((su, sv)))).reshape(len(r), -1)
        coverage[r, c] = 1.0 - d.mean(axis=1)
    i = np.arange(a0 + 1, a1)
    j = np.arange(b0 + 1, b1)
    ij = np.array([(ii, jj) for jj in j for ii in i], dtype=int).reshape(-1, 2)
    world = np.column_stack((ij * float(square), np.full(len(ij), float(z))))
    uv = model.project(world)
    visible = np.all(
        np.isfinite(uv) & (uv >= margin) & (uv <= np.array([w, h]) - 1 - margin), axis=1
    )
    image = _finish(coverage, dark, light, illumination, blur_sigma, noise_sigma, bits, seed)
    return RenderedTarget(image, ij[visible], world[visible], uv[visible], uv[visible])


def look_at(
    center: np.ndarray, target: np.ndarray, up: np.ndarray = (0.0, 1.0, 0.0)
) -> tuple[np.ndarray, np.ndarray]:
    """World-to-camera ``(rvec, tvec)`` of a camera at ``center`` looking at ``target`` with
    the world direction ``up`` appearing upwards (towards -v) in the image."""
    from ._geometry import rotation_vector

    center = np.asarray(center, dtype=float)
    zc = np.asarray(target, dtype=float) - center
    zc /= np.linalg.norm(zc)
    yc = -np.asarray(up, dtype=float)
    xc = np.cross(yc, zc)
    xc /= np.linalg.norm(xc)
    yc = np.cross(zc, xc)
    rot = np.vstack((xc, yc, zc))
    return rotation_vector(rot), -rot @ center


# --------------------------------------------------------------------------------------
# Real-target conditions: staggered two-level plates, dot-sized marks, textured dots,
# border cuts, specks and dust, a Scheimpflug camera
# --------------------------------------------------------------------------------------
class ScheimpflugCamera:
    """A lens (pinhole with distortion, principal point at 0) imaging onto a sensor tilted by
    ``tilt`` rad about the sensor's y axis (Scheimpflug mount), principal point ``(cx, cy)``.

    The lens maps a world point to a point ``p`` (px) of the untilted sensor plane at the
    focal distance ``f`` (px); the ray through ``(p, f)`` meets the tilted sensor at ``q``,
    whose in-plane coordinates plus ``(cx, cy)`` are the pixel. Without distortion this is
    still a central projection (a pinhole of focal ``f cos(tilt)``, turned by the tilt); with
    distortion it is not exactly a pinhole model, as with a real Scheimpflug camera.
    """

    def __init__(self, lens: Any, tilt: float, principal_point: tuple[float, float]):
        self.lens = lens
        self.f = float(lens.camera_matrix[0, 0])
        c, s = np.cos(tilt), np.sin(tilt)
        self.e1 = np.array([c, 0.0, -s])
        self.e2 = np.array([0.0, 1.0, 0.0])
        self.n = np.array([s, 0.0, c])
        self.c0 = np.array([0.0, 0.0, self.f])
        self.pp = np.asarray(principal_point, dtype=float)

    def project(self, world_xyz: np.ndarray) -> np.ndarray:
        p = self.lens.project(world_xyz)
        d = np.column_stack((p, np.full(len(p), self.f)))
        q = d * ((self.n @ self.c0) / (d @ self.n))[:, None] - self.c0
        return np.column_stack((q @ self.e1, q @ self.e2)) + self.pp

    def back_project(self, image_xy: np.ndarray, z: float) -> np.ndarray:
        uv = np.asarray(image_xy, dtype=float) - self.pp
        q = self.c0 + uv[:, :1] * self.e1 + uv[:, 1:2] * self.e2
        p = self.f * q[:, :2] / q[:, 2:3]
        return self.lens.back_project(p, z)


def scheimpflug_camera(
    angle_deg: float,
    *,
    distance: float = 600.0,
    focal_mm: float = 60.0,
    pixel_mm: float = 0.0065,
    shape: tuple[int, int] = (768, 768),
    distortion: Sequence[float] = (0.02, 0.0, 0.0, 0.0, 0.0),
    roll_deg: float = 0.0,
) -> ScheimpflugCamera:
    """A camera ``distance`` mm from the world origin, its axis ``angle_deg`` from the target
    normal (about the world Y axis), its sensor tilted by the Scheimpflug condition
    ``tan(tilt) = M tan(angle)`` (``M = f / (distance - f)``) so the target plane is in focus.
    """
    a = np.deg2rad(angle_deg)
    up = (np.sin(np.deg2rad(roll_deg)), np.cos(np.deg2rad(roll_deg)), 0.0)
    rvec, tvec = look_at([distance * np.sin(a), 0.0, distance * np.cos(a)], [0.0, 0.0, 0.0],
                         up=up)
    from .pinhole import PinholeModel

    f = focal_mm / pixel_mm
    lens = PinholeModel([[f, 0.0, 0.0], [0.0, f, 0.0], [0.0, 0.0, 1.0]], list(distortion),
                        rvec, tvec)
    tilt = np.arctan(focal_mm / (distance - focal_mm) * np.tan(a))
    h, w = shape
    return ScheimpflugCamera(lens, -tilt, ((w - 1) / 2 + 3.7, (h - 1) / 2 - 2.9))


@dataclass(frozen=True, eq=False)
class RenderedPlate:
    """A rendered plate image and its truth.

    Attributes
    ----------
    image : ndarray (height, width)
    grid_ij : ndarray of int (n, 2)
        Front level: dot ``(i, j)`` at ``(i p, j p, z)``; back level of a staggered plate:
        ``((i + 1/2) p, (j + 1/2) p, z - depth)``.
    level : ndarray of int (n,)
        0 front, 1 back.
    world_xyz, image_xy : ndarray (n, 3), (n, 2)
        World points and their projections (the calibration truth) of the *complete* dots
        (the whole outline inside the image).
    cut_xy : ndarray (m, 2)
        Projections of the dots cut by the image border (drawn, no truth).
    mark_xy : dict of str -> ndarray (2,)
        Projected centres of the marks by shape.
    speck_xy : ndarray (k, 2)
        Image positions of the specks.
    """

    image: np.ndarray
    grid_ij: np.ndarray
    level: np.ndarray
    world_xyz: np.ndarray
    image_xy: np.ndarray
    cut_xy: np.ndarray
    mark_xy: dict
    speck_xy: np.ndarray


def _texture(rng: np.random.Generator, r: float, amplitude: float, speckles: int):
    """A random grey texture on a dot of radius ``r`` (mm), a function of the offsets from
    the dot's centre: a shading across the dot (a glint on the dot's finish, mostly along +Y
    of the plate, as on real plates), sinusoids of wavelengths 0.3-1.5 r and a few dark
    speckles."""
    k = 6
    phi = np.pi / 2 + rng.normal(0.0, 0.6)
    gx, gy = 0.6 * amplitude * np.cos(phi) / r, 0.6 * amplitude * np.sin(phi) / r
    lam = rng.uniform(0.3, 1.5, k) * r
    th = rng.uniform(0, 2 * np.pi, k)
    ph = rng.uniform(0, 2 * np.pi, k)
    amp = 0.3 * amplitude * rng.uniform(0.5, 1.0, k) / np.sqrt(k)  # fine grain
    kx, ky = 2 * np.pi / lam * np.cos(th), 2 * np.pi / lam * np.sin(th)
    spots = rng.uniform(-0.7, 0.7, (speckles, 2)) * r
    spot_r = rng.uniform(0.08, 0.16, speckles) * r
    spot_depth = rng.uniform(0.3, 0.6, speckles)

    def t(dx: np.ndarray, dy: np.ndarray) -> np.ndarray:
        phase = np.multiply.outer(dx, kx) + np.multiply.outer(dy, ky) + ph
        out = 1.0 + gx * dx + gy * dy + np.sum(amp * np.cos(phase), axis=-1)
        for (sx, sy), sr, sd in zip(spots, spot_r, spot_depth, strict=True):
            out = out * np.where((dx - sx) ** 2 + (dy - sy) ** 2 < sr * sr, 1.0 - sd, 1.0)
        return np.clip(out, 0.0, None)

    return t


def _inside_mark(shape: str, dx: np.ndarray, dy: np.ndarray, size: float) -> np.ndarray:
    """Pixels of a mark of about ``size`` mm (a dot's diameter) centred on its node."""
    if shape == "square":
        return (np.abs(dx) <= 0.45 * size) & (np.abs(dy) <= 0.45 * size)
    if shape == "triangle":  # equilateral, side 1.1 size, centroid on the node, apex +X
        s = 1.1 * size
        hgt = s * np.sqrt(3) / 2
        return (dx >= -hgt / 3) & (np.abs(dy) <= (2 * hgt / 3 - dx) / np.sqrt(3))
    if shape == "cross":
        a, b = 0.6 * size, 0.15 * size
        return ((np.abs(dx) <= a) & (np.abs(dy) <= b)) | ((np.abs(dy) <= a) & (np.abs(dx) <= b))
    raise ValueError(f"mark shape must be 'square', 'triangle' or 'cross'; got {shape!r}")


def render_plate(
    model: Any,
    *,
    shape: tuple[int, int],
    pitch: float,
    dot_diameter: float,
    i_range: range,
    j_range: range,
    z: float = 0.0,
    layout: str = "square",
    depth: float = 0.0,
    marks: dict[tuple[int, int], str] | None = None,
    texture: float = 0.0,
    speckles: int = 0,
    specks: int = 0,
    background: float = 0.12,
    foreground: float = 0.75,
    illumination: Callable[[np.ndarray, np.ndarray], np.ndarray] | None = None,
    blur_sigma: float = 0.0,
    noise_sigma: float = 0.0,
    supersample: int = 6,
    bits: int | None = 16,
    seed: int = 0,
    missing: Sequence[tuple[int, int]] = (),
) -> RenderedPlate:
    """Render a dot plate as real targets look.

    Parameters
    ----------
    layout : {'square', 'staggered'}
        ``'staggered'``: a two-level plate, front dots on the square lattice of ``pitch``,
        back dots ``depth`` mm behind at the centres of the squares (no occlusion drawn).
    marks : dict (i, j) -> {'square', 'triangle', 'cross'}
        Dot-sized marks replacing the front dots at these nodes; a key with a fractional
        part (e.g. ``(0.5, 0.5)``: the centre of a square; ``(0.5, 0)``: between two front
        dots) puts the mark there, on the front level, and no dot is left out.
    texture : float
        Relative amplitude of a random grey texture on each dot (0: smooth discs).
    speckles : int
        Dark speckles per dot.
    specks : int
        Specks and dust (1-5 px, bright or dark) scattered over the image, also on dots.
    missing : nodes of front dots left out
    """
    if layout not in ("square", "staggered"):
        raise ValueError(f"layout must be 'square' or 'staggered'; got {layout!r}")
    rng = np.random.default_rng(seed)
    h, w = shape
    marks = dict(marks or {})
    items = []  # (ij, level, world centre, shape)
    for j in j_range:
        for i in i_range:
            if (i, j) in missing:
                continue
            items.append(((i, j), 0, (i * pitch, j * pitch, z), marks.get((i, j), "dot")))
    for key, kind in marks.items():  # a mark between the nodes (no dot in its place)
        if not all(float(k).is_integer() for k in key):
            items.append((key, 0, (key[0] * pitch, key[1] * pitch, z), kind))
    if layout == "staggered":
        for j in j_range[:-1]:
            for i in i_range[:-1]:
                items.append(((i, j), 1, ((i + 0.5) * pitch, (j + 0.5) * pitch, z - depth),
                              "dot"))
    r = dot_diameter / 2.0
    signal = np.zeros((h, w))
    offsets = (np.arange(supersample) + 0.5) / supersample - 0.5
    ang = np.linspace(0.0, 2.0 * np.pi, 64, endpoint=False)
    truth, cut, mark_xy = [], [], {}
    for ij, level, c, kind in items:
        c = np.asarray(c, dtype=float)
        bound = 0.9 * dot_diameter if kind != "dot" else r
        ring = c + np.column_stack((bound * np.cos(ang), bound * np.sin(ang), np.zeros(64)))
        uv = model.project(ring)
        centre = model.project(c[None])[0]
        if not np.all(np.isfinite(uv)):
            continue
        lo = np.floor(uv.min(axis=0) - 1.0).astype(int)
        hi = np.ceil(uv.max(axis=0) + 1.0).astype(int)
        complete = bool(np.all(uv.min(axis=0) >= 0.0) and np.all(uv.max(axis=0) <= (w - 1, h - 1)))
        lo, hi = np.maximum(lo, 0), np.minimum(hi, (w - 1, h - 1))
        if np.any(hi < lo):
            continue
        us, vs = np.arange(lo[0], hi[0] + 1), np.arange(lo[1], hi[1] + 1)
        su = (us[:, None] + offsets[None, :]).ravel()
        sv = (vs[:, None] + offsets[None, :]).ravel()
        gu, gv = np.meshgrid(su, sv)
        xyz = model.back_project(np.column_stack((gu.ravel(), gv.ravel())), c[2])
        dx, dy = xyz[:, 0] - c[0], xyz[:, 1] - c[1]
        if kind == "dot":
            inside = dx * dx + dy * dy <= r * r
        else:
            inside = _inside_mark(kind, dx, dy, dot_diameter)
        inside &= np.isfinite(dx)
        value = inside.astype(float)
        if texture > 0 or speckles > 0:
            value *= _texture(rng, r, texture, speckles)(np.nan_to_num(dx), np.nan_to_num(dy))
        s = value.reshape(len(vs), supersample, len(us), supersample).mean(axis=(1, 3))
        signal[lo[1] : hi[1] + 1, lo[0] : hi[0] + 1] += s
        if kind != "dot":
            mark_xy[kind] = centre
        elif complete:
            truth.append((ij, level, c, centre))
        elif inside.any():
            cut.append(centre)
    image = background + (foreground - background) * np.clip(signal, 0.0, None)
    speck_xy = rng.uniform((0, 0), (w - 1, h - 1), size=(specks, 2))
    if specks:
        vv, uu = np.mgrid[0:h, 0:w]
        for (su_, sv_), d in zip(speck_xy, rng.uniform(1.0, 5.0, specks), strict=True):
            box = (slice(max(int(sv_ - d), 0), int(sv_ + d) + 2),
                   slice(max(int(su_ - d), 0), int(su_ + d) + 2))
            disc = (uu[box] - su_) ** 2 + (vv[box] - sv_) ** 2 <= (d / 2) ** 2 + 0.25
            level_ = rng.choice([background * 0.3, foreground * 1.1, background + 0.5 * (
                foreground - background)])
            image[box][disc] = level_
    # _finish with coverage = image level already in grey values: background 0, span 1
    image = _finish(image, 0.0, 1.0, illumination, blur_sigma, noise_sigma, bits, seed + 1)
    if truth:
        ij = np.array([t[0] for t in truth], dtype=int)
        lev = np.array([t[1] for t in truth], dtype=int)
        world = np.array([t[2] for t in truth])
        xy = np.array([t[3] for t in truth])
    else:
        ij, lev, world, xy = (np.zeros((0, 2), int), np.zeros(0, int), np.zeros((0, 3)),
                              np.zeros((0, 2)))
    return RenderedPlate(image, ij, lev, world, xy, np.array(cut).reshape(-1, 2), mark_xy,
                         speck_xy)
