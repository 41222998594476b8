"""The result of a PIV run as labelled data (xarray) and its netCDF file."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import xarray as xr

from . import __version__
from .config import PIVConfig
from .fileio import atomic_path
from .validation import FLAG_MEANINGS
from .windows import Grid

__all__ = ["make_dataset", "write_result", "write_netcdf", "read_result", "result_config",
           "CONVENTIONS"]

CONVENTIONS = (
    "image row = y downwards, column = x right, centre of pixel (0, 0) at (0.0, 0.0); "
    "u along +x and v along +y, in px from frame A to frame B"
)


def make_dataset(grid: Grid, u, v, flags, peak_ratio, peak_height, config: PIVConfig, *,
                 offset=(0, 0), **attrs) -> xr.Dataset:
    """Assemble the result Dataset of a run on ``grid``; ``offset`` (x, y) px is added to
    the coordinates (the corner of a region of interest)."""
    dims = ("y", "x")
    ds = xr.Dataset(
        {
            "u": (dims, np.asarray(u, np.float32),
                  {"units": "px", "long_name": "displacement along x"}),
            "v": (dims, np.asarray(v, np.float32),
                  {"units": "px", "long_name": "displacement along y"}),
            "flags": (dims, np.asarray(flags, np.uint8), {
                "long_name": "validation flags (bit mask)",
                "flag_masks": np.array(list(FLAG_MEANINGS), np.uint8),
                "flag_meanings": " ".join(FLAG_MEANINGS.values()),
            }),
            "peak_ratio": (dims, np.asarray(peak_ratio, np.float32), {
                "units": "1", "long_name": "first to second correlation peak ratio"}),
            "peak_height": (dims, np.asarray(peak_height, np.float32), {
                "units": "1", "long_name": "normalised correlation peak height"}),
        },
        coords={
            "x": ("x", grid.x.astype(np.float64) + offset[0],
                  {"units": "px", "long_name": "x (column)"}),
            "y": ("y", grid.y.astype(np.float64) + offset[1],
                  {"units": "px", "long_name": "y (row, downwards)"}),
        },
        attrs={
            "title": "pairs-cl 2C PIV result",
            "pairs_cl_version": __version__,
            "config": config.to_json(),
            "conventions": CONVENTIONS,
            "image_height": int(grid.image_shape[0]),
            "image_width": int(grid.image_shape[1]),
            "window": list(grid.window),
            "step": list(grid.step),
            **attrs,
        },
    )
    return ds


def write_result(ds: xr.Dataset, path) -> Path:
    """Write a result Dataset to a netCDF-4 file, atomically (:mod:`pairs_cl.fileio`: a
    hidden temporary file beside ``path``, flushed, then renamed over it)."""
    path = Path(path)
    with atomic_path(path) as tmp:
        write_netcdf(ds, tmp)
    return path


def write_netcdf(ds: xr.Dataset, path) -> None:
    """Write ``ds`` to the netCDF-4 file ``path`` as it is (not atomically: use
    :func:`write_result`, or :func:`pairs_cl.fileio.atomic_path` around this)."""
    ds.to_netcdf(path, engine="h5netcdf")


def read_result(path) -> xr.Dataset:
    """Open a result file written by :func:`write_result` (loaded into memory)."""
    with xr.open_dataset(path, engine="h5netcdf") as ds:
        return ds.load()


def result_config(ds: xr.Dataset) -> PIVConfig:
    """The configuration a result was computed with."""
    return PIVConfig.from_dict(json.loads(ds.attrs["config"]))
