"""Image pre-processing: background, geometry, intensity capping, high-pass filter, masks.

One frame goes through, in this order (:func:`apply`):

1. subtraction of a background image (negative results clipped to 0);
2. rotation by ``rotate`` degrees counter-clockwise *as displayed* (row 0 at the top),
   exactly as :func:`numpy.rot90` with ``k = rotate // 90``, then the ``flip``;
3. the region of interest ``roi`` (cut from the rotated/flipped image);
4. intensity capping (Shavit, Lowe & Steinbuck 2007): pixels brighter than
   ``mean + cap * std`` of the frame are set to that level;
5. a high-pass filter: a Gaussian-smoothed copy (sigma ``highpass`` px) is subtracted and
   negative values are clipped to 0.

Backgrounds (:func:`background`, :func:`background_pair`) are the per-pixel historical
minimum or mean of a sequence, computed while streaming over it, with dark or empty frames
left out.  Masks are boolean arrays, ``True`` where a pixel is masked (not fluid); they
are given on the *raw* camera image (a binary image file, or polygons in
:attr:`PreprocessConfig.mask_polygons`) and go through the same rotation, flip and region
of interest as the frames (:func:`frame_mask`).  :func:`window_mask_fraction` says how
much of each interrogation window is masked.

Conventions: row index = y (downwards), column index = x (right), the centre of pixel
(0, 0) is at (0.0, 0.0); every output image is float32.
"""

from __future__ import annotations

import bisect
import logging
import os
import warnings
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from .config import (
    FLIPS,
    ROTATIONS,
    PreprocessConfig,
    check_choice,
    check_int,
    check_number,
    check_polygons,
)
from .errors import ConfigError, InputError
from .images import as_frame, read_image

__all__ = [
    "ROTATIONS",
    "FLIPS",
    "BACKGROUND_KINDS",
    "PreprocessConfig",
    "apply",
    "apply_pair",
    "geometry",
    "output_shape",
    "BackgroundReport",
    "background",
    "background_pair",
    "polygon_mask",
    "load_mask",
    "combine_masks",
    "frame_mask",
    "window_mask_fraction",
]

logger = logging.getLogger(__name__)

#: Background kinds: per-pixel historical minimum or mean.
BACKGROUND_KINDS = ("min", "mean")

# progress is logged every this many frames while a background is computed
_LOG_EVERY = 100


def _config(config: PreprocessConfig | Mapping | None) -> PreprocessConfig:
    if config is None:
        return PreprocessConfig()
    if isinstance(config, Mapping):
        return PreprocessConfig.from_dict(config)
    if not isinstance(config, PreprocessConfig):
        raise ConfigError(f"config must be a PreprocessConfig (or a dict of its fields); got "
                          f"{type(config).__name__}")
    return config


# --------------------------------------------------------------------------------------
# per-frame processing


def _rotated_shape(shape: tuple[int, int], config: PreprocessConfig) -> tuple[int, int]:
    h, w = int(shape[0]), int(shape[1])
    return (w, h) if config.rotate in (90, 270) else (h, w)


def _check_roi(shape: tuple[int, int], config: PreprocessConfig, what: str | None = None
               ) -> None:
    if config.roi is None:
        return
    y0, x0, rh, rw = config.roi
    h, w = shape
    if y0 + rh > h or x0 + rw > w:
        notes = [what] if what else []
        if config.rotate or config.flip != "none":
            notes.append("after rotate/flip")
        where = f" ({', '.join(notes)})" if notes else ""
        raise InputError(
            f"ROI (y0={y0}, x0={x0}, {rh}x{rw}) extends beyond the image {h}x{w} px{where}; "
            f"PreprocessConfig.roi needs y0 + height <= {h} and x0 + width <= {w}"
        )


def output_shape(image_shape: tuple[int, int], config: PreprocessConfig | None = None
                 ) -> tuple[int, int]:
    """(height, width) of a frame of ``image_shape`` after :func:`apply` (InputError when
    the ROI does not fit)."""
    config = _config(config)
    shape = _rotated_shape(image_shape, config)
    _check_roi(shape, config)
    return shape if config.roi is None else (config.roi[2], config.roi[3])


def _geometry(img: np.ndarray, config: PreprocessConfig, what: str | None = None
              ) -> np.ndarray:
    """Rotate, flip and cut the ROI (any dtype, views where possible)."""
    if config.rotate:
        img = np.rot90(img, config.rotate // 90)
    if config.flip == "horizontal":
        img = img[:, ::-1]
    elif config.flip == "vertical":
        img = img[::-1, :]
    _check_roi(img.shape, config, what)
    if config.roi is not None:
        y0, x0, rh, rw = config.roi
        img = img[y0:y0 + rh, x0:x0 + rw]
    return img


def geometry(frame, config: PreprocessConfig | None = None) -> np.ndarray:
    """The raw ``frame`` rotated, flipped and cut to the region of interest only (steps 2-3
    of :func:`apply`), in its own dtype (a view where possible): the frame as recorded, on
    the grid of :func:`apply`'s output."""
    return _geometry(np.asarray(frame), _config(config))


def _cap(img: np.ndarray, k: float) -> np.ndarray:
    mean = float(img.mean(dtype=np.float64))
    std = float(img.std(dtype=np.float64))
    level = np.float32(mean + k * std)
    np.minimum(img, level, out=img)
    return img


def _highpass(img: np.ndarray, sigma: float) -> np.ndarray:
    # odd reflection (2*edge - mirror) continues a linear gradient across the border, so a
    from scipy import ndimage  # deferred: ~0.3-0.8 s to import

    # gradient is removed right up to the edges of the image
    truncate = 4.0
    pad = int(truncate * sigma + 0.5)
    padded = np.pad(img, pad, mode="reflect", reflect_type="odd")
    smooth = ndimage.gaussian_filter(padded, sigma, truncate=truncate, mode="nearest")
    img -= smooth[pad:pad + img.shape[0], pad:pad + img.shape[1]]
    np.maximum(img, 0.0, out=img)
    return img


def apply(frame, config: PreprocessConfig | None = None, *, background=None,
          name: str = "frame") -> np.ndarray:
    """Pre-process one frame.

    Parameters
    ----------
    frame : array_like (H, W)
        The raw camera image (any numeric dtype).
    config : PreprocessConfig, optional
        What to do; default nothing but the float32 conversion.
    background : array_like (H, W), optional
        Background image of the raw frame (see :func:`background`), subtracted first;
        negative results are clipped to 0.
    name : str
        How the frame is called in error messages.

    Returns
    -------
    ndarray, float32, shape :func:`output_shape`
    """
    config = _config(config)
    img = as_frame(frame, name)
    if background is not None:
        bg = as_frame(background, f"background of {name}")
        if bg.shape != img.shape:
            raise InputError(
                f"background of {name} is {bg.shape[0]}x{bg.shape[1]} px but the frame is "
                f"{img.shape[0]}x{img.shape[1]} px; compute the background from frames of the "
                f"same camera and size"
            )
        img -= bg
        np.maximum(img, 0.0, out=img)
    img = np.ascontiguousarray(_geometry(img, config, name), dtype=np.float32)
    if config.cap is not None:
        img = _cap(img, config.cap)
    if config.highpass is not None:
        img = _highpass(img, config.highpass)
    return img


def apply_pair(frame_a, frame_b, config: PreprocessConfig | None = None, *,
               backgrounds=None) -> tuple[np.ndarray, np.ndarray]:
    """Pre-process both frames of a pair (see :func:`apply`).

    ``backgrounds`` is None or a pair ``(background_a, background_b)`` (either may be
    None), e.g. the images of :func:`background_pair`.
    """
    if backgrounds is None:
        backgrounds = (None, None)
    if (isinstance(backgrounds, np.ndarray) and backgrounds.ndim != 3) or \
            not isinstance(backgrounds, (list, tuple, np.ndarray)) or len(backgrounds) != 2:
        raise InputError(
            "backgrounds must be a pair (background_a, background_b); for one background of "
            "both frames pass (bg, bg)"
        )
    config = _config(config)
    a = apply(frame_a, config, background=backgrounds[0], name="frame A")
    b = apply(frame_b, config, background=backgrounds[1], name="frame B")
    if a.shape != b.shape:
        raise InputError(f"frames A and B have different shapes, {a.shape} and {b.shape}; both "
                         f"frames of a pair must have the same size")
    return a, b


# --------------------------------------------------------------------------------------
# background over a sequence


@dataclass(frozen=True)
class BackgroundReport:
    """What :func:`background` did.

    Attributes
    ----------
    kind : {'min', 'mean'}
    shape : (int, int)
        (height, width) of the frames and of the background.
    n_frames : int
        Frames read.
    n_used : int
        Frames that went into the background.
    rejected : tuple of int
        Indices (0-based, in the order read) of the frames left out.
    reasons : tuple of str
        Why each of ``rejected`` was left out ('dark' or 'nearly constant' with numbers).
    frame_means, frame_stds : tuple of float
        Mean and standard deviation of every frame read.
    unsettled : tuple of int
        Frames whose verdict would differ under the median of the whole sequence (the
        decision uses the running median of the frames seen so far); empty when the
        background is exactly what the whole-sequence rule would give.
    """

    kind: str
    shape: tuple[int, int]
    n_frames: int
    n_used: int
    rejected: tuple[int, ...]
    reasons: tuple[str, ...]
    frame_means: tuple[float, ...]
    frame_stds: tuple[float, ...]
    unsettled: tuple[int, ...] = ()

    def to_dict(self) -> dict[str, Any]:
        return {"kind": self.kind, "shape": list(self.shape), "n_frames": self.n_frames,
                "n_used": self.n_used, "rejected": list(self.rejected),
                "reasons": list(self.reasons), "frame_means": list(self.frame_means),
                "frame_stds": list(self.frame_stds), "unsettled": list(self.unsettled)}


def _load(item, index: int, label: str) -> np.ndarray:
    if isinstance(item, (str, os.PathLike)):
        return as_frame(read_image(item), f"{label} frame {index} ({os.fspath(item)!r})")
    return as_frame(item, f"{label} frame {index}")


class _Median:
    """Running median of a growing list of numbers."""

    def __init__(self):
        self._v: list[float] = []

    def add(self, x: float) -> None:
        bisect.insort(self._v, x)

    def value(self) -> float:
        v, n = self._v, len(self._v)
        return v[n // 2] if n % 2 else 0.5 * (v[n // 2 - 1] + v[n // 2])


def _verdict(mean: float, std: float, med_mean: float, med_std: float,
             dark_fraction: float, flat_fraction: float) -> str | None:
    if mean < dark_fraction * med_mean:
        return (f"dark (mean {mean:.4g} < {dark_fraction:g} x median frame mean "
                f"{med_mean:.4g})")
    if std < flat_fraction * med_std:
        return (f"nearly constant (std {std:.4g} < {flat_fraction:g} x median frame std "
                f"{med_std:.4g})")
    return None


def background(frames: Iterable, kind: str = "min", *, reject_dark: bool = True,
               dark_fraction: float = 0.5, flat_fraction: float = 0.1, warmup: int = 8,
               label: str = "background") -> tuple[np.ndarray, BackgroundReport]:
    """Per-pixel historical minimum or mean of a sequence of frames.

    The frames are read one at a time: only the accumulator and, at the start, the first
    ``warmup`` frames are held in memory, so sequences of any length can be used.

    Parameters
    ----------
    frames : iterable
        Frames as 2-D arrays or image file paths (read with
        :func:`pairs_cl.images.read_image`), all of the same shape; a generator is fine.
    kind : {'min', 'mean'}
        Historical minimum (the usual PIV background: the light reflected by walls and
        the steady glare, without the particles) or mean.
    reject_dark : bool
        Leave out dark frames (mean below ``dark_fraction`` times the median frame mean,
        e.g. a laser misfire) and empty ones (standard deviation below ``flat_fraction``
        times the median frame standard deviation, nearly constant).  The median is the
        running median of the frames read so far; the first ``warmup`` frames are judged
        together once ``warmup`` frames (or all, if fewer) are read.
    dark_fraction, flat_fraction : float
        Thresholds of the rejection, see above.
    warmup : int
        Frames held at the start before the first verdict.
    label : str
        Name of the sequence in log messages and errors (e.g. 'frames A').

    Returns
    -------
    image : ndarray (H, W) float32
        The background, in the raw frame geometry (subtract it with
        ``apply(frame, config, background=image)``).
    report : BackgroundReport
        Frames read, used and rejected (indices and reasons).
    """
    o = "background"
    kind = check_choice(o, "kind", kind, BACKGROUND_KINDS)
    dark_fraction = check_number(o, "dark_fraction", dark_fraction, lo=0.0, hi=1.0)
    flat_fraction = check_number(o, "flat_fraction", flat_fraction, lo=0.0, hi=1.0)
    warmup = check_int(o, "warmup", warmup, lo=1)
    if isinstance(frames, np.ndarray) and frames.ndim == 2:
        raise InputError(f"{label}: frames must be a sequence of images, not a single 2-D "
                         f"image; pass [image] for one frame")
    try:
        iterator = iter(frames)
    except TypeError:
        raise InputError(f"{label}: frames must be an iterable of images or image paths; "
                         f"got {type(frames).__name__}") from None

    acc: np.ndarray | None = None
    shape: tuple[int, int] | None = None
    n_used = 0
    means: list[float] = []
    stds: list[float] = []
    med_mean, med_std = _Median(), _Median()
    rejected: dict[int, str] = {}
    held: list[tuple[int, np.ndarray]] = []

    def accumulate(frame: np.ndarray) -> None:
        nonlocal acc, n_used
        if acc is None:
            acc = frame.astype(np.float64) if kind == "mean" else frame.copy()
        elif kind == "mean":
            acc += frame
        else:
            np.minimum(acc, frame, out=acc)
        n_used += 1

    def judge(index: int, frame: np.ndarray) -> None:
        why = _verdict(means[index], stds[index], med_mean.value(), med_std.value(),
                       dark_fraction, flat_fraction)
        if why is None:
            accumulate(frame)
        else:
            rejected[index] = why
            logger.info("%s: frame %d left out: %s", label, index, why)

    for i, item in enumerate(iterator):
        frame = _load(item, i, label)
        if shape is None:
            shape = frame.shape
        elif frame.shape != shape:
            raise InputError(
                f"{label} frame {i} is {frame.shape[0]}x{frame.shape[1]} px but the first "
                f"frame is {shape[0]}x{shape[1]} px; all frames of a sequence must have the "
                f"same size"
            )
        m = float(frame.mean(dtype=np.float64))
        s = float(frame.std(dtype=np.float64))
        means.append(m)
        stds.append(s)
        if not reject_dark:
            accumulate(frame)
        else:
            med_mean.add(m)
            med_std.add(s)
            if i < warmup:
                held.append((i, frame))
                if len(held) == warmup:
                    for j, f in held:
                        judge(j, f)
                    held = []
            else:
                judge(i, frame)
        if (i + 1) % _LOG_EVERY == 0:
            logger.info("%s: %d frames read, %d left out", label, i + 1, len(rejected))
    for j, f in held:
        judge(j, f)
    held = []

    if shape is None:
        raise InputError(f"{label}: no frames were given; a background needs at least one")
    if n_used == 0:
        raise InputError(
            f"{label}: all {len(means)} frames were left out as dark or empty; check the "
            f"sequence, or pass reject_dark=False"
        )
    unsettled: tuple[int, ...] = ()
    if reject_dark:
        final_m, final_s = float(np.median(means)), float(np.median(stds))
        unsettled = tuple(
            i for i in range(len(means))
            if (_verdict(means[i], stds[i], final_m, final_s, dark_fraction, flat_fraction)
                is None) == (i in rejected)
        )
        if unsettled:
            warnings.warn(
                f"{label}: frames {list(unsettled)} would be judged differently against the "
                f"median of the whole sequence than against the running median used while "
                f"streaming; check them (BackgroundReport.unsettled)",
                UserWarning, stacklevel=2,
            )
    assert acc is not None
    image = (acc / n_used).astype(np.float32) if kind == "mean" else acc.astype(np.float32)
    order = sorted(rejected)
    report = BackgroundReport(
        kind=kind, shape=(int(shape[0]), int(shape[1])), n_frames=len(means), n_used=n_used,
        rejected=tuple(order), reasons=tuple(rejected[i] for i in order),
        frame_means=tuple(means), frame_stds=tuple(stds), unsettled=unsettled,
    )
    logger.info("%s (%s): %d frames read, %d used, %d left out", label, kind,
                report.n_frames, n_used, len(order))
    return image, report


def background_pair(frames_a: Iterable, frames_b: Iterable, kind: str = "min", **options
                    ) -> tuple[tuple[np.ndarray, np.ndarray],
                               tuple[BackgroundReport, BackgroundReport]]:
    """Backgrounds of the A and of the B frames, separately (their illumination differs).

    Returns ``((background_a, background_b), (report_a, report_b))``; the options are
    those of :func:`background`.
    """
    bg_a, rep_a = background(frames_a, kind, label="frames A", **options)
    bg_b, rep_b = background(frames_b, kind, label="frames B", **options)
    if bg_a.shape != bg_b.shape:
        raise InputError(f"frames A are {bg_a.shape[0]}x{bg_a.shape[1]} px but frames B are "
                         f"{bg_b.shape[0]}x{bg_b.shape[1]} px; both must have the same size")
    return (bg_a, bg_b), (rep_a, rep_b)


# --------------------------------------------------------------------------------------
# masks


def polygon_mask(shape: tuple[int, int], polygons: Sequence) -> np.ndarray:
    """Pixels whose centres lie inside any of the polygons (``True`` = masked).

    Parameters
    ----------
    shape : (int, int)
        (height, width) of the image, px.
    polygons : list of polygons
        Each a list of at least three ``(x, y)`` vertices in px (x = column, y = row
        downwards, centre of pixel (0, 0) at (0.0, 0.0)); closed automatically.

    Each polygon is filled by the even-odd rule (a hole can be cut by a polygon that goes
    round it and back); the polygons are united.  A pixel centre on an edge belongs to
    the polygon where the polygon lies to its right or below (half-open, like a
    slice): the square with corners (2, 2) and (6, 6) masks columns and rows 2 to 5,
    16 pixels, and squares that share an edge never mask a pixel twice.
    """
    h, w = int(shape[0]), int(shape[1])
    if h < 1 or w < 1:
        raise InputError(f"mask shape must be (height, width) >= 1; got {tuple(shape)}")
    polys = check_polygons("polygon_mask", polygons, "polygons")
    out = np.zeros((h, w), dtype=bool)
    rows = np.arange(h, dtype=np.float64)[:, None]
    for poly in polys:
        v = np.asarray(poly, dtype=np.float64)
        x1, y1 = v[:, 0], v[:, 1]
        x2, y2 = np.roll(x1, -1), np.roll(y1, -1)
        # scanline crossings of every edge with every row (h, n_edges); an edge crosses row
        # y when exactly one end lies below it, which counts shared vertices once
        cross = (y1 > rows) != (y2 > rows)
        if not cross.any():
            continue
        with np.errstate(divide="ignore", invalid="ignore"):
            xi = x1 + (rows - y1) * (x2 - x1) / (y2 - y1)
        r, e = np.nonzero(cross)
        # a pixel x is inside when an odd number of crossings lie at or left of it: toggle
        # the parity at the first column >= the crossing and accumulate along the row
        col = np.clip(np.ceil(xi[r, e]), 0, w).astype(np.int64)
        toggles = np.bincount(r * (w + 1) + col, minlength=h * (w + 1)).reshape(h, w + 1)
        out |= (np.cumsum(toggles[:, :w], axis=1) & 1).astype(bool)
    return out


def load_mask(path, *, shape: tuple[int, int] | None = None) -> np.ndarray:
    """A mask from a binary image file: non-zero pixels are masked (``True``).

    Colour images count a pixel as masked when any colour channel is non-zero (an alpha
    channel is ignored).  With ``shape``, the mask must have that (height, width).
    """
    arr = read_image(path)
    if arr.ndim == 3 and arr.shape[2] in (3, 4):
        mask = np.any(arr[..., :3] != 0, axis=2)
    elif arr.ndim == 3 and arr.shape[2] == 1:
        mask = arr[..., 0] != 0
    elif arr.ndim == 2:
        mask = arr != 0
    else:
        raise InputError(f"mask image {str(path)!r} must be a 2-D image; got an array of "
                         f"shape {arr.shape}")
    if shape is not None and mask.shape != tuple(shape):
        raise InputError(
            f"mask image {str(path)!r} is {mask.shape[0]}x{mask.shape[1]} px but the frames "
            f"are {shape[0]}x{shape[1]} px; draw the mask on a raw frame of the camera"
        )
    return mask


def combine_masks(*masks, shape: tuple[int, int] | None = None) -> np.ndarray | None:
    """The union (logical or) of masks of equal shape; None entries are skipped.

    Returns None when no mask is given, unless ``shape`` is: then an all-False mask of
    that shape.
    """
    out = None if shape is None else np.zeros(tuple(shape), dtype=bool)
    for i, m in enumerate(masks):
        if m is None:
            continue
        m = np.asarray(m)
        if m.ndim != 2:
            raise InputError(f"mask {i} must be a 2-D array (height, width); got shape "
                             f"{m.shape}")
        if out is None:
            out = m != 0
            continue
        if m.shape != out.shape:
            raise InputError(f"mask {i} is {m.shape[0]}x{m.shape[1]} px but the masks before "
                             f"it are {out.shape[0]}x{out.shape[1]} px; masks must share a "
                             f"shape")
        out = out | (m != 0)
    return out


def frame_mask(image_shape: tuple[int, int], config: PreprocessConfig | None = None, *,
               mask=None) -> np.ndarray | None:
    """The mask of the pre-processed frames (the geometry of :func:`apply`'s output).

    ``mask`` (e.g. from :func:`load_mask`) and ``config.mask_polygons`` are given on the
    raw camera image of ``image_shape``; their union goes through the same rotation, flip
    and ROI as the frames.  None when there is no mask at all.
    """
    config = _config(config)
    shape = (int(image_shape[0]), int(image_shape[1]))
    if mask is not None:
        m = np.asarray(mask)
        if m.shape != shape:
            raise InputError(f"mask is {m.shape[0]}x{m.shape[1]} px but the frames are "
                             f"{shape[0]}x{shape[1]} px; draw the mask on a raw frame")
    poly = polygon_mask(shape, config.mask_polygons) if config.mask_polygons else None
    raw = combine_masks(mask, poly)
    if raw is None:
        output_shape(shape, config)  # the ROI must still fit
        return None
    return np.ascontiguousarray(_geometry(raw, config, "mask"))


def window_mask_fraction(mask, grid) -> np.ndarray:
    """Fraction of masked pixels in each interrogation window of ``grid``.

    Parameters
    ----------
    mask : array_like (H, W) of bool
        ``True`` = masked, of the shape ``grid.image_shape``.
    grid : pairs_cl.windows.Grid

    Returns
    -------
    ndarray (grid.ny, grid.nx) float32, in [0, 1]
        Computed from an integral image, O(H W + number of windows).
    """
    m = np.asarray(mask)
    shape = tuple(int(s) for s in grid.image_shape)
    if m.ndim != 2 or m.shape != shape:
        raise InputError(f"mask of shape {m.shape} does not match the grid's image "
                         f"{shape[0]}x{shape[1]} px")
    integral = np.zeros((shape[0] + 1, shape[1] + 1), dtype=np.int64)
    np.cumsum(np.cumsum(m != 0, axis=0, dtype=np.int64), axis=1, out=integral[1:, 1:])
    oy, ox = (o.astype(np.int64) for o in grid.origins())
    wh, ww = int(grid.window[0]), int(grid.window[1])
    counts = (integral[oy + wh, ox + ww] - integral[oy, ox + ww] - integral[oy + wh, ox]
              + integral[oy, ox])
    frac = counts.astype(np.float64) / float(wh * ww)
    return frac.reshape(grid.ny, grid.nx).astype(np.float32)
