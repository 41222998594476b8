"""Reading and checking input frames: the one image reader and the one frame check.

:func:`read_image` reads every image file the package takes (TIFF, PNG, BMP, JPEG and
numpy ``.npy``) for the CLI, the daemon and CalVi; :func:`check_frame` /
:func:`check_pair` are the one frame check (the engine, the daemon's wire frames), with
the one dtype policy :data:`FRAME_DTYPES`.

Frames become 2-D float32 arrays on the device.  Colour images (H, W, 3|4) are converted
to grey by the mean of their colour channels, with a warning that says so; anything else
that is not 2-D, holds NaN/inf, or is empty is refused with an
:class:`~pairs_cl.errors.InputError`.
"""

from __future__ import annotations

import io
import warnings
from pathlib import Path

import numpy as np

from .errors import InputError

__all__ = ["as_frame", "check_frame", "check_pair", "check_texture", "decode_image",
           "read_image", "IMAGE_SUFFIXES", "FRAME_DTYPES", "MIN_FRAME_SIDE"]

IMAGE_SUFFIXES = (".tif", ".tiff", ".png", ".bmp", ".jpg", ".jpeg", ".npy")
#: The dtypes a frame may have (every real numeric dtype the daemon's wire format carries,
#: docs/protocol.md, plus float16); each is converted to float32 once, on the way to the
#: device.
FRAME_DTYPES = ("bool", "uint8", "int8", "uint16", "int16", "uint32", "int32", "uint64",
                "int64", "float16", "float32", "float64")
#: The smallest frame side that holds an interrogation window (8 px).
MIN_FRAME_SIDE = 8


def check_frame(image, name: str = "frame") -> np.ndarray:
    """``image`` as a checked 2-D numeric array, not converted (a view where it can be: no
    copy of a grey frame is made), or an InputError saying what is wrong.  Colour images
    become grey float32 (with a warning)."""
    try:
        arr = np.asarray(image)
    except Exception as exc:  # pragma: no cover - exotic array-likes
        raise InputError(f"{name} cannot be read as an array: {exc}") from None
    if arr.dtype.name not in FRAME_DTYPES:
        raise InputError(f"{name} has dtype {arr.dtype}; a frame must be a real numeric image, "
                         f"one of {', '.join(FRAME_DTYPES)}")
    if arr.ndim == 3 and arr.shape[2] in (3, 4):
        warnings.warn(
            f"{name} is a colour image {arr.shape}; converted to grey (mean of the colour "
            f"channels)",
            UserWarning,
            stacklevel=3,
        )
        arr = arr[..., :3].astype(np.float32).mean(axis=2)
    if arr.ndim == 3 and arr.shape[2] == 1:
        arr = arr[..., 0]
    if arr.ndim != 2:
        raise InputError(
            f"{name} must be a 2-D grey image (height, width); got an array of shape {arr.shape}"
        )
    if arr.size == 0:
        raise InputError(f"{name} is empty (shape {arr.shape})")
    # integer images cannot hold NaN or inf: only float inputs need the (full-frame) check,
    # first by their extremes (NaN propagates through min/max; no temporary the size of the
    # frame), exactly (a temporary mask) only if one of them is not a finite float32
    if np.issubdtype(arr.dtype, np.floating):
        big = float(np.finfo(np.float32).max)
        lo, hi = float(arr.min()), float(arr.max())
        if not (-big <= lo and hi <= big):  # False for NaN too
            with np.errstate(over="ignore", invalid="ignore"):
                bad = int(np.count_nonzero(~np.isfinite(arr.astype(np.float32))))
            raise InputError(
                f"{name} holds {bad} NaN, infinite or out-of-float32-range pixel(s); "
                f"replace them (e.g. with 0) or mask them before processing"
            )
    return arr


def as_frame(image, name: str = "frame") -> np.ndarray:
    """``image`` as a 2-D float32 array (a copy), or an InputError saying what is wrong."""
    arr = check_frame(image, name)
    return arr.astype(np.float32)


def check_pair(frame_a, frame_b, *, convert: bool = True,
               what: str | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Both frames as 2-D arrays of equal shape: float32 copies, or with ``convert=False``
    the checked arrays as they are (any numeric dtype; see :func:`check_frame`).
    ``what`` prefixes the messages (e.g. the daemon's ``frames[3]``)."""
    if what is not None:
        try:
            return check_pair(frame_a, frame_b, convert=convert)
        except InputError as exc:
            raise InputError(f"{what}: {exc}") from None
    check = as_frame if convert else check_frame
    a = check(frame_a, "frame A")
    b = check(frame_b, "frame B")
    if a.shape != b.shape:
        raise InputError(
            f"frames A and B have different shapes, {a.shape} and {b.shape}; both frames of a "
            f"pair must have the same size"
        )
    return a, b


def check_texture(frame: np.ndarray, name: str = "frame") -> None:
    """An InputError when ``frame`` is blank or constant (every pixel the same value): it
    holds no particle image, so nothing can be correlated (a constant frame would
    otherwise give a field of no peaks, not a measurement)."""
    lo, hi = frame.min(), frame.max()
    if lo == hi:
        raise InputError(f"{name} is blank: every pixel is {lo.item():g}, so it holds no "
                         f"particle image to correlate (check the file, the exposure or "
                         f"the region of interest)")


def decode_image(data: bytes, suffix: str, name: str) -> np.ndarray:
    """Decode the bytes of an image file of type ``suffix`` (``.tif``, ``.png``, ``.npy``,
    ...) into a checked 2-D array, as :func:`read_image` does; ``name`` labels the
    messages. The daemon reads bytes through its own path checks and decodes them here."""
    suffix = suffix.lower()
    try:
        if suffix in (".tif", ".tiff"):
            import tifffile

            img = np.asarray(tifffile.imread(io.BytesIO(data)))
        elif suffix == ".npy":
            img = np.load(io.BytesIO(data), allow_pickle=False)
        else:
            import imageio.config
            import imageio.v3 as iio

            if suffix and suffix not in imageio.config.known_extensions:
                raise InputError(f"cannot read image {name}: {suffix} is not an image format "
                                 f"(TIFF, PNG, BMP, JPEG, .npy ...)")
            with warnings.catch_warnings():  # its plugins' deprecations are not the user's
                warnings.simplefilter("ignore", DeprecationWarning)
                img = np.asarray(iio.imread(data, extension=suffix))
    except InputError:
        raise
    except Exception as exc:
        what = f"its content is not a {suffix} image" if suffix else "not an image"
        raise InputError(f"cannot read image {name}: {what} ({exc})") from None
    return check_frame(img, f"image {name}")


def read_image(path) -> np.ndarray:
    """Read an image file as a checked 2-D array (:func:`check_frame`: grey kept in its
    dtype, colour converted to grey float32 with a warning): TIFF 8/16-bit/float, PNG,
    BMP, JPEG, or a numpy ``.npy`` array.  Raises :class:`~pairs_cl.errors.InputError`
    naming the file when it is missing or cannot be decoded."""
    path = Path(path)
    if not path.is_file():
        raise InputError(f"image file {str(path)!r} does not exist or is not a file")
    try:
        data = path.read_bytes()   # our own read: a decoder never holds the file open
    except OSError as exc:
        raise InputError(f"cannot read image {str(path)!r}: {exc.strerror or exc}") from None
    return decode_image(data, path.suffix, repr(str(path)))
