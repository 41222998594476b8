"""``image_request``: a downsampled preview of an image file the daemon can read, for a
front end on another machine (whose own file system does not hold the daemon's paths).

The path follows the daemon's rules for job paths (absolute, resolved inside an allowed
directory, a readable regular file: ``handlers.check_path``); the file is then opened
without following any symlink (:func:`pairs_cl.daemon.paths.open_file`), its size checked
against ``Limits.max_array_bytes`` before a byte is read, and decoded as a job's frame is
(``pairs_cl.images.decode_image``: grey kept, colour made grey).  The preview is the block
mean of ``factor x factor`` pixels, ``factor = ceil(max(h, w) / max_size)`` (1: the image
itself, as float32); rows and columns beyond the last whole block are averaged over what
they have, so the preview covers the whole image.
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable, Iterable, Mapping
from pathlib import Path
from typing import Any

import numpy as np

from pairs_cl.errors import PairsError
from pairs_cl.images import decode_image

from .errors import ContentError, LimitError, PathError
from .paths import check_decoded_size, check_inside, open_file
from .protocol import Limits, pack_array, short_repr

__all__ = ["MAX_SIZE", "DEFAULT_SIZE", "check_image_request", "downsample", "preview_reply"]

MIN_SIZE, DEFAULT_SIZE, MAX_SIZE = 16, 1024, 4096


def check_image_request(content: Mapping, check_path: Callable[[Any], str]) -> tuple[str, int]:
    """``(resolved path, max_size)`` of an ``image_request``, or the error it deserves."""
    unknown = sorted(set(content) - {"path", "max_size"})
    if unknown:
        raise ContentError(f"image_request takes 'path' and 'max_size'; got {unknown[:5]}")
    size = content.get("max_size", DEFAULT_SIZE)
    if isinstance(size, bool) or not isinstance(size, int):
        raise ContentError(f"max_size must be an integer; got {short_repr(size)}")
    if not MIN_SIZE <= size <= MAX_SIZE:
        raise LimitError(f"max_size must be {MIN_SIZE} to {MAX_SIZE} px; got {size}")
    return check_path(content.get("path")), size


def downsample(img: np.ndarray, max_size: int) -> tuple[np.ndarray, int]:
    """``(block-mean preview as float32, factor)``; its longer side is at most
    ``max_size``."""
    h, w = img.shape[:2]
    k = max(1, math.ceil(max(h, w) / max_size))
    a = np.asarray(img, np.float32)
    if k == 1:
        return a.copy(), 1
    ph, pw = -(-h // k), -(-w // k)
    # sums over whole blocks, then the partial last row/column of blocks by their counts
    rows = np.add.reduceat(a, np.arange(0, h, k), axis=0)
    sums = np.add.reduceat(rows, np.arange(0, w, k), axis=1)
    nh = np.minimum(k, h - np.arange(ph) * k).astype(np.float32)
    nw = np.minimum(k, w - np.arange(pw) * k).astype(np.float32)
    return (sums / np.outer(nh, nw)).astype(np.float32), k


def preview_reply(path: str, max_size: int, roots: Iterable[Path], *,
                  limits: Limits | None = None) -> tuple[dict, list]:
    """The reply content and buffers of an ``image_request`` for ``path`` (checked)."""
    limits = limits or Limits()
    p = check_inside(path, roots, what="path")
    fd = open_file(p, what="path")
    with os.fdopen(fd, "rb") as f:
        size = os.fstat(f.fileno()).st_size
        if size > limits.max_array_bytes:
            raise LimitError(f"path {short_repr(str(p), 300)} is {size} bytes, over the "
                             f"limit of {limits.max_array_bytes} (max_array_bytes)")
        data = f.read(limits.max_array_bytes + 1)
    check_decoded_size(data, p.suffix, limits.max_array_bytes,
                       f"path {short_repr(str(p), 300)}")
    try:
        img = decode_image(data, p.suffix, short_repr(str(p), 300))
    except PairsError as exc:
        raise ContentError(f"{exc}") from None
    if not isinstance(img, np.ndarray) or img.ndim != 2:
        raise PathError(f"path {short_repr(str(p), 300)} is not a 2-D image")
    small, k = downsample(img, max_size)
    buffers: list = []
    return ({"shape": [int(n) for n in img.shape], "dtype": str(img.dtype), "factor": k,
             "min": float(np.min(img)), "max": float(np.max(img)),
             "preview": pack_array(small, buffers)}, buffers)
