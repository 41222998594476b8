"""Synthetic stereo recordings with an exactly known three-component displacement.

Two (or more) pinhole cameras with lens distortion look at a laser sheet from either side
(half-angle ``theta`` about the world Y axis); particles fill a volume around the sheet,
lit by its Gaussian profile (e^-2 full thickness ``thickness``), and are imaged with the
same pixel-integrated Gaussian particle model as the 2C generator
(:func:`pairs_cl.synthetic.render_particles`). A particle belongs to its position ``P`` at
mid-time: it is at ``P - d(P)/2`` in frame A and ``P + d(P)/2`` in frame B, so the measured
displacement at a point is the field there.

World frame: the pinhole rig's cameras sit at ``Z < 0`` and look towards +Z, X to the
right and Y downwards in their images; the Scheimpflug rig's (the target renderer's
cameras) sit at ``Z > 0``, Y upwards in their images. The target plane at the reference
position is ``Z = 0``; the sheet is the plane ``Z = offset + tan(tilt_x) X + tan(tilt_y) Y``.
Every particle is rendered in focus (no depth-of-field blur).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from ..calvi import PinholeModel
from ..errors import InputError
from ..synthetic import render_particles
from .geometry import camera_scale

__all__ = ["LaserSheet", "StereoRig", "make_rig", "Uniform3C", "Vortex3C", "ShearW",
           "StereoRecording", "make_recording"]

Field3C = Callable[[np.ndarray, np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray, np.ndarray]]


@dataclass(frozen=True)
class LaserSheet:
    """A Gaussian light sheet: e^-2 full ``thickness`` (mm) about the plane
    ``Z = offset + tan(tilt_x) X + tan(tilt_y) Y`` (angles in degrees), bent by
    ``bow * (X^2 + Y^2)`` (mm; a curved sheet: a diverging or misaligned sheet optic)."""

    thickness: float = 1.0
    offset: float = 0.0
    tilt_x: float = 0.0
    tilt_y: float = 0.0
    bow: float = 0.0

    def __post_init__(self):
        if not self.thickness > 0:
            raise InputError(f"LaserSheet.thickness must be > 0 mm; got {self.thickness}")

    def z(self, x, y):
        x, y = np.asarray(x), np.asarray(y)
        return (self.offset + math.tan(math.radians(self.tilt_x)) * x
                + math.tan(math.radians(self.tilt_y)) * y + self.bow * (x * x + y * y))

    def plane(self) -> tuple[float, float, float]:
        """``(a, b, c)`` of ``Z = a + b X + c Y`` (without the bow)."""
        return (self.offset, math.tan(math.radians(self.tilt_x)),
                math.tan(math.radians(self.tilt_y)))


@dataclass(frozen=True)
class StereoRig:
    """Calibrated cameras (their exact models) and the image shape (height, width)."""

    cameras: tuple  # PinholeModel, or the renderer's Scheimpflug cameras
    image_shape: tuple[int, int]

    @property
    def image_size(self) -> tuple[int, int]:
        return (self.image_shape[1], self.image_shape[0])


def _camera(theta_deg: float, side: int, distance: float, focal: float,
            shape: tuple[int, int], k1: float, *, pixel_aspect: float = 1.0,
            aim: tuple[float, float] = (0.0, 0.0), roll: float = 0.0,
            principal_offset: tuple[float, float] = (0.0, 0.0)) -> PinholeModel:
    th = math.radians(theta_deg)
    c, s = math.cos(math.radians(roll)), math.sin(math.radians(roll))
    rz = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    target = np.array([aim[0], aim[1], 0.0])
    centre = target + rz @ np.array([-side * distance * math.sin(th), 0.0,
                                     -distance * math.cos(th)])
    z_c = (target - centre) / np.linalg.norm(target - centre)
    y_c = rz @ np.array([0.0, 1.0, 0.0])
    y_c = y_c - np.dot(y_c, z_c) * z_c
    y_c /= np.linalg.norm(y_c)
    x_c = np.cross(y_c, z_c)
    rot = np.vstack([x_c, y_c, z_c])
    h, w = shape
    k = [[focal, 0.0, (w - 1) / 2 + principal_offset[0]],
         [0.0, focal * pixel_aspect, (h - 1) / 2 + principal_offset[1]], [0.0, 0.0, 1.0]]
    return PinholeModel(k, [k1, 0, 0, 0, 0], Rotation.from_matrix(rot).as_rotvec(),
                        -rot @ centre, (w, h))


def make_rig(half_angle: float = 30.0, *, image_shape: tuple[int, int] = (512, 512),
             magnification: float = 10.0, distance: float = 500.0, k1: float = -0.02,
             asymmetry: float = 0.0, scheimpflug: bool = False, pixel_aspect: float = 1.0,
             aim: tuple[float, float] = (0.0, 0.0), roll: float = 0.0,
             principal_offset: tuple[float, float] = (0.0, 0.0)) -> StereoRig:
    """Two cameras at ``-half_angle`` and ``+half_angle`` (+ ``asymmetry`` for the second)
    about the Y axis, ``distance`` mm from the origin, ``magnification`` px/mm at the
    origin along the optical axis, radial distortion ``k1``.

    Away from the idealisations (pinhole rig only): ``pixel_aspect`` = fy / fx (non-square
    pixels); ``aim`` = the world point (X, Y) mm of Z = 0 the optical axes go through (the
    world origin then is not at the images' centre); ``roll`` (degrees) turns the rig about
    the world Z axis (the cameras' plane of symmetry is not the world X-Z plane);
    ``principal_offset`` (px) moves the principal points off the images' centre.

    ``scheimpflug=True``: cameras whose sensor is tilted by the Scheimpflug condition (the
    target renderer's :func:`pairs_cl.calvi._render.scheimpflug_camera`, on the +Z side,
    6.5 µm pixels, the focal length giving ``magnification``), which no pinhole model
    describes: calibrate them with the polynomial (Soloff) or rational models."""
    if not 0 < half_angle < 80:
        raise InputError(f"half_angle must be between 0 and 80 degrees; got {half_angle}")
    if scheimpflug:
        from ..calvi._render import scheimpflug_camera

        pixel = 0.0065
        focal_mm = magnification * pixel * distance / (1 + magnification * pixel)
        cams = tuple(scheimpflug_camera(a, distance=distance, focal_mm=focal_mm,
                                        pixel_mm=pixel, shape=tuple(image_shape),
                                        distortion=(k1, 0.0, 0.0, 0.0, 0.0))
                     for a in (-half_angle, half_angle + asymmetry))
        return StereoRig(cams, (int(image_shape[0]), int(image_shape[1])))
    focal = magnification * distance
    shape = (int(image_shape[0]), int(image_shape[1]))
    extra = dict(pixel_aspect=pixel_aspect, aim=aim, roll=roll,
                 principal_offset=principal_offset)
    cams = (_camera(half_angle, -1, distance, focal, shape, k1, **extra),
            _camera(half_angle + asymmetry, 1, distance, focal, shape, k1, **extra))
    return StereoRig(cams, shape)


@dataclass(frozen=True)
class Uniform3C:
    """A uniform displacement (mm)."""

    u: float = 0.0
    v: float = 0.0
    w: float = 0.0

    def __call__(self, x, y, z):
        x = np.asarray(x, float)
        return np.full_like(x, self.u), np.full_like(x, self.v), np.full_like(x, self.w)


@dataclass(frozen=True)
class Vortex3C:
    """A Lamb-Oseen vortex in the X-Y plane (``peak`` mm of in-plane displacement at the
    core radius) with an out-of-plane jet ``w = w_peak exp(-r^2 / core^2)`` (mm)."""

    centre: tuple[float, float] = (0.0, 0.0)
    core_radius: float = 8.0
    peak: float = 0.3
    w_peak: float = 0.3

    def __call__(self, x, y, z):
        dx = np.asarray(x, float) - self.centre[0]
        dy = np.asarray(y, float) - self.centre[1]
        r2 = dx * dx + dy * dy
        rc2 = self.core_radius**2
        # tangential speed of Lamb-Oseen, normalised to ``peak`` at r = 1.1209 rc
        with np.errstate(invalid="ignore", divide="ignore"):
            ut = np.where(r2 > 0, (1 - np.exp(-r2 / rc2)) / np.sqrt(r2), 0.0)
        ut = ut * self.peak / 0.6382 * self.core_radius
        r = np.sqrt(r2)
        with np.errstate(invalid="ignore", divide="ignore"):
            u = np.where(r > 0, -ut * dy / np.where(r > 0, r, 1), 0.0)
            v = np.where(r > 0, ut * dx / np.where(r > 0, r, 1), 0.0)
        return u, v, self.w_peak * np.exp(-r2 / rc2)


@dataclass(frozen=True)
class ShearW:
    """Out-of-plane shear: ``w = w0 + rate * X`` (mm), no in-plane motion."""

    rate: float = 0.02
    w0: float = 0.0

    def __call__(self, x, y, z):
        x = np.asarray(x, float)
        return np.zeros_like(x), np.zeros_like(x), self.w0 + self.rate * x


@dataclass(frozen=True)
class StereoRecording:
    """Frames ``frames[camera] = (frame_a, frame_b)`` and their truth."""

    frames: tuple[tuple[np.ndarray, np.ndarray], ...]
    rig: StereoRig
    field: Field3C
    sheet: LaserSheet

    def truth(self, x, y):
        """``(u, v, w)`` mm of the field on the sheet at world ``(X, Y)`` positions."""
        x = np.asarray(x, float)
        y = np.asarray(y, float)
        return self.field(x, y, self.sheet.z(x, y))


def _quantise(img: np.ndarray, bit_depth: int) -> np.ndarray:
    img = np.clip(img, 0.0, 1.0)
    if bit_depth == 0:
        return img.astype(np.float32)
    full = (1 << bit_depth) - 1
    return np.round(img * full).astype(np.uint8 if bit_depth == 8 else np.uint16)


def make_recording(rig: StereoRig, field: Field3C | None = None,
                   sheet: LaserSheet | None = None, *, density: float = 0.05,
                   diameter: float = 2.5, peak_intensity: float = 0.6, noise: float = 0.005,
                   background: float = 0.02, bit_depth: int = 16, n_pairs: int = 1,
                   seed: int = 0, intensity_change: bool = True) -> list[StereoRecording]:
    """Render ``n_pairs`` stereo pairs (new particles each) of ``field`` seen by ``rig``.

    ``density`` is the number of particles inside the sheet's e^-2 thickness per pixel of
    a camera image (the 2C generator's particles per pixel). ``intensity_change=False`` is
    a control that no real recording has: each particle keeps its mid-time brightness in
    both frames (no loss of pairs through the out-of-plane motion)."""
    field = field or Uniform3C()
    sheet = sheet or LaserSheet()
    if not density > 0:
        raise InputError(f"density must be > 0 particles/px; got {density}")
    rng = np.random.default_rng(seed)
    h, w = rig.image_shape
    # the volume seen by any camera, on the sheet, with a margin
    corners = np.array([[0, 0], [w - 1, 0], [w - 1, h - 1], [0, h - 1]], float)
    foot = np.concatenate([cam.back_project(corners, sheet.z(0, 0)) for cam in rig.cameras])
    lo = foot[:, :2].min(axis=0) - 3.0
    hi = foot[:, :2].max(axis=0) + 3.0
    scale = camera_scale(rig.cameras[0], np.zeros((1, 3)))
    depth = 3.0 * sheet.thickness          # +-1.5 thickness: beyond it exp(-18) of the light
    area = float(np.prod(hi - lo))
    n_mean = density * scale**2 * area * depth / sheet.thickness
    out = []
    for _ in range(n_pairs):
        n = rng.poisson(n_mean)
        px = rng.uniform(lo[0], hi[0], n)
        py = rng.uniform(lo[1], hi[1], n)
        pz = sheet.z(px, py) + rng.uniform(-0.5 * depth, 0.5 * depth, n)
        du, dv, dw = field(px, py, pz)
        frames = []
        for cam in rig.cameras:
            pair = []
            for sign in (-0.5, 0.5):
                x, y, z = px + sign * du, py + sign * dv, pz + sign * dw
                lx, ly, lz = (x, y, z) if intensity_change else (px, py, pz)
                amp = peak_intensity * np.exp(-8.0 * (lz - sheet.z(lx, ly)) ** 2
                                              / sheet.thickness**2)
                lit = amp > 1e-4 * peak_intensity
                uv = cam.project(np.column_stack((x[lit], y[lit], z[lit])))
                img = render_particles((h, w), uv[:, 0], uv[:, 1], amp[lit], diameter)
                img += background
                if noise > 0:
                    img += noise * rng.standard_normal(img.shape)
                pair.append(_quantise(img, bit_depth))
            frames.append(tuple(pair))
        out.append(StereoRecording(tuple(frames), rig, field, sheet))
    return out

