"""The result of a PIV run as labelled data (xarray) and its netCDF file."""

from __future__ import annotations

import json
from pathlib import Path

import xarray as xr

from .config import PIVConfig
from .fileio import atomic_path
from .result_data import CONVENTIONS, make_result_data
from .windows import Grid

__all__ = ["make_dataset", "write_result", "write_netcdf", "read_result", "result_config",
           "CONVENTIONS"]


def make_dataset(grid: Grid, u, v, flags, peak_ratio, peak_height, config: PIVConfig, *,
                 offset=(0, 0), **attrs) -> xr.Dataset:
    """Assemble the result Dataset of a run on ``grid``; ``offset`` (x, y) px is added to
    the coordinates (the corner of a region of interest)."""
    return make_result_data(grid, u, v, flags, peak_ratio, peak_height, config,
                            offset=offset, **attrs).to_dataset()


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
