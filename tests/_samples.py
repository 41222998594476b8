"""Real sample images and an independent outlier count, for tests and benchmarks.

The ``openpiv`` wheel on PyPI ships sample recordings under ``openpiv/data/``.
:func:`fetch_wheel` downloads it once with ``pip download --no-deps openpiv==0.26.1`` and
keeps it under ``~/.cache/pairs-cl/samples/openpiv-0.26.1`` (``PAIRS_CL_SAMPLES`` overrides
the folder); :func:`openpiv_member` extracts any member beside it and :func:`openpiv_pair`
reads one of the pairs of :data:`PAIRS` (name -> the two members).  Nothing is committed;
each returns None, with the reason, when PyPI cannot be reached.

What the pairs are (looked at, 2026-12-22; all 8-bit grey, all real recordings):

* ``exp1_001`` (test1, BMP 369x511): a turbulent flow, dense seeding;
* ``2image_0`` .. ``2image_5`` (test2, TIFF 1012x1008): six pairs of a dark, faintly and
  densely seeded flow with a bright glare line along a wall and a thin body at the
  right, the lower right corner (behind the wall) without particles;
* ``pair_4`` (test3, JPEG 1280x1024): sparse bright particles over the left half only,
  the right half black (a mostly-empty frame, JPEG blocks);
* ``Camera1-0101`` (test4, TIFF 1720x2304, 4 MPx): a stirred tank with the impeller (a
  bright reflecting cage and shaft) in view, uneven illumination;
* ``Pattern_1`` .. ``Pattern_10`` (test5, TIFF 1024x1024): a tank with a bright sphere and
  the tank's walls in view, seeded only inside; consecutive frames of one sequence
  (``Pattern_N_B`` is byte for byte ``Pattern_{N+1}_A``);
* ``Pattern_0001`` .. ``Pattern_0005`` (test6): the test5 pairs 1..5 again, byte for byte
  (``Pattern_000N_A`` = ``Pattern_N_A``, ``Pattern_100N_B`` = ``Pattern_N_B``): listed for
  completeness, :data:`DISTINCT` leaves them out.

:func:`median_outliers` is the normalized median test of Westerweel & Scarano (2005),
written here from the paper and independent of the engine's ``validation`` module: a
vector fails when ``sqrt(r_u^2 + r_v^2) > threshold`` with ``r = |U0 - Um| / (rm + eps)``,
``Um`` the median of its 3x3 neighbours (the vector itself left out) and ``rm`` the median
of the neighbours' own residuals ``|Ui - Um|``.  Used by ``bench/robustness.py`` too.
"""

from __future__ import annotations

import functools
import os
import subprocess
import sys
import tempfile
import zipfile
from pathlib import Path

import numpy as np

from pairs_cl.fileio import atomic_write_bytes
from pairs_cl.images import read_image

__all__ = ["OPENPIV_VERSION", "PAIRS", "DISTINCT", "SOLIDS", "sample_dir", "fetch_wheel",
           "openpiv_member", "openpiv_pair", "openpiv_exp1", "solid_mask", "median_outliers"]

OPENPIV_VERSION = "0.26.1"
_DATA = "openpiv/data/"


def _pairs() -> dict[str, tuple[str, str]]:
    out = {"exp1_001": ("test1/exp1_001_a.bmp", "test1/exp1_001_b.bmp")}
    out.update({f"2image_{n}": (f"test2/2image_{n}0.tif", f"test2/2image_{n}1.tif")
                for n in range(6)})
    out["pair_4"] = ("test3/pair_4_frame_0.jpg", "test3/pair_4_frame_1.jpg")
    out["Camera1-0101"] = ("test4/Camera1-0101.tif", "test4/Camera1-0102.tif")
    out.update({f"Pattern_{n}": (f"test5/Pattern_{n}_A.tif", f"test5/Pattern_{n}_B.tif")
                for n in range(1, 11)})
    out.update({f"Pattern_000{n}": (f"test6/Pattern_000{n}_A.tif",
                                    f"test6/Pattern_100{n}_B.tif") for n in range(1, 6)})
    return out


#: Every pair the wheel ships: name -> (frame A, frame B), members under ``openpiv/data/``.
PAIRS: dict[str, tuple[str, str]] = _pairs()
#: The pairs that are not byte-for-byte copies of another (test6 repeats test5's 1..5).
DISTINCT: tuple[str, ...] = tuple(k for k in PAIRS if not k.startswith("Pattern_000"))


#: The moving solids in view, by pair: (first row, last row + 1, first column, last
#: column + 1) rectangles, drawn by eye on frame A (2026-12-22, bench/outlier_crops.py):
#: Camera1-0101's impeller, its cage (rows 940-1330, columns 1110 to the right edge, a
#: margin of 10 px) and its shaft above it.  A user masks these (``mask=``); the bench
#: counts the outliers outside them (bench/real_samples.py --mask-solids).
SOLIDS: dict[str, tuple[tuple[int, int, int, int], ...]] = {
    "Camera1-0101": ((930, 1345, 1110, 1720), (0, 930, 1385, 1475)),
}


def solid_mask(name: str, shape) -> np.ndarray | None:
    """Bool (shape): True on the moving solids of :data:`SOLIDS` for pair ``name``
    (None when it has none)."""
    if name not in SOLIDS:
        return None
    m = np.zeros(tuple(shape), bool)
    for r0, r1, c0, c1 in SOLIDS[name]:
        m[r0:r1, c0:c1] = True
    return m


def sample_dir() -> Path:
    """Where the samples are cached."""
    env = os.environ.get("PAIRS_CL_SAMPLES")
    return Path(env) if env else Path.home() / ".cache" / "pairs-cl" / "samples"


def _folder() -> Path:
    return sample_dir() / f"openpiv-{OPENPIV_VERSION}"


def fetch_wheel(*, timeout: float = 180.0) -> tuple[Path | None, str]:
    """``(path, '')`` of the cached ``openpiv`` wheel (downloaded once), or
    ``(None, reason)`` when pip cannot fetch it."""
    folder = _folder()
    cached = sorted(folder.glob(f"openpiv-{OPENPIV_VERSION}-*.whl"))
    if cached:
        return cached[0], ""
    return _download(folder, timeout)


@functools.cache
def _download(folder: Path, timeout: float) -> tuple[Path | None, str]:
    # once per process and folder: a session without PyPI asks (and waits) once
    with tempfile.TemporaryDirectory(prefix="pairs-cl-openpiv-") as tmp:
        cmd = [sys.executable, "-m", "pip", "download", "--no-deps", "--quiet",
               "--disable-pip-version-check", f"openpiv=={OPENPIV_VERSION}", "-d", tmp]
        try:
            run = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout,
                                 check=False)
        except (OSError, subprocess.TimeoutExpired) as exc:
            return None, f"pip download of openpiv=={OPENPIV_VERSION} failed: {exc}"
        wheels = sorted(Path(tmp).glob("*.whl"))
        if run.returncode != 0 or not wheels:
            last = (run.stderr.strip().splitlines() or ["no wheel"])[-1]
            return None, (f"PyPI unreachable? pip download openpiv=={OPENPIV_VERSION} "
                          f"gave {run.returncode}: {last}")
        folder.mkdir(parents=True, exist_ok=True)
        return atomic_write_bytes(folder / wheels[0].name, wheels[0].read_bytes()), ""


def openpiv_member(member: str, *, timeout: float = 180.0) -> tuple[Path | None, str]:
    """``(path, '')`` of the wheel's ``openpiv/data/<member>`` extracted into the cache
    (e.g. ``'test3/pair_4_frame_0.jpg'``), or ``(None, reason)``."""
    path = _folder() / member
    if path.is_file():
        return path, ""
    wheel, why = fetch_wheel(timeout=timeout)
    if wheel is None:
        return None, why
    with zipfile.ZipFile(wheel) as z:
        try:
            data = z.read(_DATA + member)
        except KeyError:
            return None, f"the openpiv {OPENPIV_VERSION} wheel has no {_DATA + member}"
    path.parent.mkdir(parents=True, exist_ok=True)
    return atomic_write_bytes(path, data), ""


def openpiv_pair(name: str, *, timeout: float = 180.0
                 ) -> tuple[tuple[np.ndarray, np.ndarray] | None, str]:
    """``((frame_a, frame_b), '')`` of the sample pair ``name`` (a key of :data:`PAIRS`),
    read with :func:`pairs_cl.images.read_image`, or ``(None, reason)``."""
    paths = []
    for member in PAIRS[name]:
        path, why = openpiv_member(member, timeout=timeout)
        if path is None:
            return None, why
        paths.append(path)
    a, b = (read_image(p) for p in paths)
    return (a, b), ""


def openpiv_exp1(*, timeout: float = 180.0) -> tuple[tuple[np.ndarray, np.ndarray] | None, str]:
    """``((frame_a, frame_b), '')`` of OpenPIV's exp1_001 pair, or ``(None, reason)``."""
    return openpiv_pair("exp1_001", timeout=timeout)


def _neighbour_stack(f: np.ndarray) -> np.ndarray:
    """(8, ny, nx): the 3x3 neighbours of every vector (NaN beyond the edges)."""
    pad = np.pad(f.astype(np.float64), 1, constant_values=np.nan)
    ny, nx = f.shape
    out = [pad[1 + dy:1 + dy + ny, 1 + dx:1 + dx + nx]
           for dy in (-1, 0, 1) for dx in (-1, 0, 1) if (dy, dx) != (0, 0)]
    return np.stack(out)


def _normalised_residual(f: np.ndarray, eps: float) -> np.ndarray:
    nb = _neighbour_stack(f)
    med = np.nanmedian(nb, axis=0)
    rm = np.nanmedian(np.abs(nb - med[None]), axis=0)
    return np.abs(f - med) / (rm + eps)


def median_outliers(u, v, *, eps: float = 0.1, threshold: float = 2.0) -> np.ndarray:
    """Bool (ny, nx): the vectors failing the normalized median test (3x3, see above).

    NaN vectors count as failing; NaN neighbours are left out."""
    u = np.asarray(u, np.float64)
    v = np.asarray(v, np.float64)
    r = np.hypot(_normalised_residual(u, eps), _normalised_residual(v, eps))
    return ~(r <= threshold)
