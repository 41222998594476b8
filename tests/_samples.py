"""Real sample images and an independent outlier count, for tests and benchmarks.

:func:`openpiv_exp1` fetches OpenPIV's sample pair ``exp1_001`` (``openpiv/data/test1/
exp1_001_{a,b}.bmp`` in the ``openpiv`` wheel, 369x511 8-bit, a turbulent flow) with
``pip download --no-deps openpiv==0.26.1`` once and caches the two images under
``~/.cache/pairs-cl/samples/openpiv-0.26.1`` (``PAIRS_CL_SAMPLES`` overrides the folder);
the images are never committed.  It returns None, with the reason, when PyPI cannot be
reached.

:func:`median_outliers` is the normalized median test of Westerweel & Scarano (2005),
written here from the paper and independent of the engine's ``validation`` module: a
vector fails when ``sqrt(r_u^2 + r_v^2) > threshold`` with ``r = |U0 - Um| / (rm + eps)``,
``Um`` the median of its 3x3 neighbours (the vector itself left out) and ``rm`` the median
of the neighbours' own residuals ``|Ui - Um|``.  Used by ``bench/robustness.py`` too.
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import zipfile
from pathlib import Path

import numpy as np

from pairs_cl.fileio import atomic_write_bytes
from pairs_cl.images import read_image

__all__ = ["OPENPIV_VERSION", "sample_dir", "openpiv_exp1", "median_outliers"]

OPENPIV_VERSION = "0.26.1"
_MEMBERS = ("openpiv/data/test1/exp1_001_a.bmp", "openpiv/data/test1/exp1_001_b.bmp")


def sample_dir() -> Path:
    """Where the samples are cached."""
    env = os.environ.get("PAIRS_CL_SAMPLES")
    return Path(env) if env else Path.home() / ".cache" / "pairs-cl" / "samples"


def openpiv_exp1(*, timeout: float = 180.0) -> tuple[tuple[np.ndarray, np.ndarray] | None, str]:
    """``((frame_a, frame_b), '')`` of OpenPIV's exp1_001 pair, or ``(None, reason)``."""
    folder = sample_dir() / f"openpiv-{OPENPIV_VERSION}"
    paths = [folder / Path(m).name for m in _MEMBERS]
    if not all(p.is_file() for p in paths):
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
            with zipfile.ZipFile(wheels[0]) as z:
                for member, path in zip(_MEMBERS, paths, strict=True):
                    atomic_write_bytes(path, z.read(member))
    a, b = (read_image(p) for p in paths)
    return (a, b), ""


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
