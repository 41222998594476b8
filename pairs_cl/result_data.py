"""A PIV result as plain arrays: what :class:`~pairs_cl.engine.Engine` measured, before
xarray sees it.

xarray (with pandas, and dask and ``dask.distributed``, which xarray imports whenever
they are installed) costs a fresh process 1-1.5 s on 2 busy cores, more than computing a
1 MPx ``fast`` pair.  So the engine assembles its result here (numpy only);
``Engine.process`` returns :meth:`ResultData.to_dataset`, and ``pairs-cl piv`` on one
pair writes the netCDF file straight from here with :meth:`ResultData.write_netcdf`
(h5netcdf only): the file xarray's ``to_netcdf(engine="h5netcdf")`` writes of the same
Dataset, object for object, attribute for attribute (``tests/test_result_data.py``
compares the two files in HDF5 terms and through xarray).
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping
from pathlib import Path

import numpy as np

__all__ = ["ResultData", "make_result_data", "CONVENTIONS"]

CONVENTIONS = (
    "image row = y downwards, column = x right, centre of pixel (0, 0) at (0.0, 0.0); "
    "u along +x and v along +y, in px from frame A to frame B"
)

#: a variable: (dimension names, data, attributes), as xarray's ``(dims, data, attrs)``
Variable = tuple[tuple[str, ...], np.ndarray, dict]


class ResultData:
    """Data variables and coordinates, each ``(dims, numpy array, attrs)``, and the global
    attributes of a result; the order of the variables is xarray's (the data variables
    given first, the coordinates, then the data variables added later) in
    :meth:`to_dataset` and in the file."""

    def __init__(self, data_vars: Mapping[str, Variable], coords: Mapping[str, Variable],
                 attrs: Mapping | None = None):
        self._first: dict[str, Variable] = {k: _variable(v) for k, v in data_vars.items()}
        self._later: dict[str, Variable] = {}
        self.coords: dict[str, Variable] = {k: _variable(v) for k, v in coords.items()}
        self.attrs: dict = dict(attrs or {})

    # -- access ----------------------------------------------------------------------
    @property
    def data_vars(self) -> dict[str, Variable]:
        return {**self._first, **self._later}

    def __contains__(self, name: str) -> bool:
        return name in self._first or name in self._later or name in self.coords

    def __getitem__(self, name: str) -> np.ndarray:
        """The data of a variable or coordinate (the array itself, not a copy)."""
        for group in (self._first, self._later, self.coords):
            if name in group:
                return group[name][1]
        raise KeyError(name)

    def __setitem__(self, name: str, variable: Variable) -> None:
        """Add (or replace) a data variable, as ``ds[name] = (dims, data, attrs)``."""
        if name in self.coords:
            raise KeyError(f"{name!r} is a coordinate")
        if name in self._first:
            self._first[name] = _variable(variable)
        else:
            self._later[name] = _variable(variable)

    def variables(self) -> Iterator[tuple[str, Variable]]:
        """Every variable, coordinates included, in xarray's order."""
        yield from self._first.items()
        yield from self.coords.items()
        yield from self._later.items()

    def sizes(self) -> dict[str, int]:
        """Dimension name -> length, in the order the variables name them."""
        sizes: dict[str, int] = {}
        for name, (dims, data, _) in self.variables():
            for dim, n in zip(dims, data.shape, strict=True):
                if sizes.setdefault(dim, n) != n:
                    raise ValueError(f"dimension {dim!r} is {sizes[dim]} long elsewhere but "
                                     f"{n} in {name!r}")
        return sizes

    def copy(self) -> ResultData:
        """A copy whose variables and attributes can change apart (arrays shared)."""
        out = ResultData(self._first, self.coords, self.attrs)
        out._later = dict(self._later)
        return out

    # -- conversions -------------------------------------------------------------------
    def to_dataset(self):
        """The xarray Dataset (the arrays are shared, not copied)."""
        import xarray as xr

        ds = xr.Dataset(dict(self._first), coords=dict(self.coords), attrs=dict(self.attrs))
        for name, variable in self._later.items():
            ds[name] = variable
        return ds

    def write_netcdf(self, path: str | Path) -> None:
        """Write the netCDF-4 file ``path`` (not atomically: use
        :func:`pairs_cl.fileio.atomic_path` around it) with h5netcdf, making the calls
        xarray's ``to_netcdf(engine="h5netcdf")`` makes: the global attributes, the
        dimensions, then each variable with its attributes (floating-point variables with
        a NaN ``_FillValue``, as xarray's default encoding gives them)."""
        import h5netcdf

        kwargs = {"invalid_netcdf": None, "decode_vlen_strings": True, "driver": None}
        try:
            f = h5netcdf.File(path, "w", format="NETCDF4", **kwargs)
        except TypeError:  # h5netcdf <= 1.6.4 has no format argument (nor does xarray pass it)
            f = h5netcdf.File(path, "w", **kwargs)
        with f:
            for key, value in self.attrs.items():
                f.attrs[key] = value
            for dim, n in self.sizes().items():
                f.dimensions[dim] = n
            for name, (dims, data, attrs) in self.variables():
                fill = data.dtype.type(np.nan) if data.dtype.kind == "f" else None
                var = f.create_variable(name, dimensions=dims, dtype=data.dtype,
                                        fillvalue=fill)
                for key, value in attrs.items():
                    var.attrs[key] = value
                var[...] = data


def make_result_data(grid, u, v, flags, peak_ratio, peak_height, config, *, offset=(0, 0),
                     **attrs) -> ResultData:
    """The result of a run on ``grid`` (:class:`~pairs_cl.windows.Grid`) with ``config``;
    ``offset`` (x, y) px is added to the coordinates (the corner of a region of
    interest).  :func:`pairs_cl.result.make_dataset` is its Dataset."""
    from . import __version__
    from .validation import FLAG_MEANINGS

    dims = ("y", "x")
    return ResultData(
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


def _variable(variable) -> Variable:
    dims, data, *rest = variable
    dims = (dims,) if isinstance(dims, str) else tuple(dims)
    data = np.asarray(data)
    if data.ndim != len(dims):
        raise ValueError(f"{data.ndim}-D data with dimensions {dims}")
    return dims, data, dict(rest[0]) if rest else {}
