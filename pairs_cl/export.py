"""Exports of results to the formats other tools read, and readers of other tools' results.

Formats (``pairs-cl export RESULT --format F -o OUT``):

``tecplot``
    Tecplot ASCII, an ordered zone ``I = nx, J = ny, F = POINT`` per pair (``SOLUTIONTIME``
    is the pair index), x varying fastest.
``pivlab``
    MATLAB .mat in the layout of PIVlab's "save MAT file" (``x``, ``y``, ``u_original``,
    ``v_original``, ``typevector_original``, ``u_filtered``, ``v_filtered``,
    ``typevector_filtered``, ``u_smoothed``, ``v_smoothed``, ``calxy``, ``calu``, ``calv``,
    ``units``, ``information``): a (n, 1) cell array per variable for a sequence, plain
    matrices for one pair. Pixel coordinates are MATLAB's, 1-based (x_pivlab = x + 1); v is
    positive downwards as in PIVlab. Typevector 1 measured, 2 replaced, 0 masked;
    ``u_original`` is NaN where the vector was rejected or replaced (the valid vectors are
    those of :func:`pairs_cl.validation.rejected`'s complement, in every format: a
    second-peak substitute is valid, a window without signal is not).
``pairs``
    MATLAB .mat as PaIRS-UniNa writes a pair (``x``, ``y``, ``U``, ``V``, ``CC``, ``Info``,
    ``SN``; one file per pair, ``OUT_00000.mat``...). PaIRS's coordinates are pixel-edge
    ones (the centre of pixel (0, 0) is at (0.5, 0.5)), v positive downwards, ``Info`` 1 for
    a good vector and 0 for a corrected one; ``CC`` is written as NaN (pairs-cl keeps the
    peak ratio, written to ``SN``).
``vtk``
    VTK for ParaView through meshio: legacy ``.vtk`` (ASCII) or XML ``.vtu`` by the output's
    suffix; quad cells on the grid, point data ``velocity`` (3 components, w = 0) and every
    scalar field; one file per pair for a sequence.
``openpiv``
    OpenPIV's text format (``openpiv.tools.save``): tab-separated columns
    ``x y u v flags mask``, a ``#`` header (its second line names the frame), row-major;
    flags 0 valid, 1 invalid, 2 replaced.
    One file per pair for a sequence.
``csv``
    One row per vector (and pair): ``pair, x, y, u, v, ...`` with a header row.
``netcdf``
    One netCDF-4 file (h5netcdf) of the whole dataset.

With a scaling or a plane calibration (results with ``U``, ``V``), tecplot and csv also
carry the physical coordinates (columns ``X_mm``, ``Y_mm``) and velocities, vtk and openpiv
are written in mm and m/s, pivlab in metres and m/s (``units`` says so).
Statistics (``pairs-cl stats``): vtk and openpiv write the mean field (``mean_u``, ``mean_v``,
or ``mean_U``, ``mean_V``) as the velocity (openpiv flags a point without any valid vector
invalid), vtk's scalars, tecplot, csv and netcdf every statistic; the pivlab and pairs
layouts, a PIV result's, are refused.
Every file is written atomically (:mod:`pairs_cl.fileio`).
"""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np

from .errors import ConfigError, InputError
from .fileio import atomic_path, atomic_write_text

__all__ = ["FORMATS", "export", "read_openpiv", "read_pivlab", "read_pairs", "open_result",
           "format_for"]

#: format -> output suffixes it takes
FORMATS = {
    "tecplot": (".dat", ".plt.txt", ".tec"),
    "pivlab": (".mat",),
    "pairs": (".mat",),
    "vtk": (".vtk", ".vtu"),
    "openpiv": (".txt", ".vec"),
    "csv": (".csv",),
    "netcdf": (".nc",),
}

_REPLACED = 4  # pairs_cl.validation.FLAG_REPLACED, FLAG_MASKED (not imported at start-up)
_MASKED = 64


def _measured(flags) -> np.ndarray:
    """:func:`pairs_cl.validation.measured`: neither rejected (no peak, a failed test, no
    signal, replaced; a second-peak substitute counts as measured) nor masked."""
    from .validation import measured

    return measured(flags)


def format_for(path, fmt: str | None) -> str:
    """The format named, or the one the suffix implies (an error names the choices)."""
    path = Path(path)
    if fmt is not None:
        if fmt not in FORMATS:
            raise ConfigError(f"--format must be one of {', '.join(FORMATS)}; got {fmt!r}")
        if not any(path.name.lower().endswith(s) for s in FORMATS[fmt]):
            raise ConfigError(f"{fmt} output must end in {' or '.join(FORMATS[fmt])}; "
                              f"got {path.name!r}")
        return fmt
    suffix = path.suffix.lower()
    matches = [f for f, s in FORMATS.items() if suffix in s]
    if len(matches) == 1:
        return matches[0]
    raise ConfigError(f"cannot tell the format of {path.name!r} from its suffix; give "
                      f"--format ({', '.join(FORMATS)})")


def open_result(path):
    """A result: a sequence store (lazy, done pairs) or a netCDF file (one pair or the
    statistics), as a Dataset."""
    from .store import is_store, open_store

    path = Path(path)
    if is_store(path):
        return open_store(path)
    if path.is_dir():
        raise InputError(f"result {str(path)!r} is a folder that is not a pairs-cl result "
                         f"store (a .zarr store or a .nc file is expected)")
    if not path.is_file():
        raise InputError(f"result {str(path)!r} does not exist (a .zarr store or a .nc file "
                         f"is expected)")
    import h5py
    import xarray as xr

    if not h5py.is_hdf5(path):  # HDF5's own words: "file signature not found"
        raise InputError(f"result {str(path)!r} is not a netCDF-4 file (a .nc result of "
                         f"pairs-cl piv or stats, or a .zarr store, is expected)")
    try:
        with xr.open_dataset(path, engine="h5netcdf") as ds:
            return ds.load()
    except Exception as exc:
        raise InputError(f"cannot read result {str(path)!r}: {exc}") from None


def _fields(ds):
    """(pair, Dataset (y, x)) for each pair of ``ds`` (one, without a t dimension)."""
    if "t" in ds.dims:
        pairs = ds["pair"].values if "pair" in ds.coords or "pair" in ds else range(ds.sizes["t"])
        for k in range(ds.sizes["t"]):
            yield int(pairs[k]), ds.isel(t=k).load()
    else:
        yield 0, ds


def _scalars(ds):
    """Names of the numeric (y, x) variables of one pair, u and v first."""
    names = [n for n, v in ds.data_vars.items() if v.dims == ("y", "x")
             and np.issubdtype(v.dtype, np.number)]
    first = [n for n in ("u", "v", "U", "V") if n in names]
    return first + [n for n in names if n not in first]


def _numbered(path: Path, pair: int, many: bool) -> Path:
    if not many:
        return path
    suffix = ".vtu" if path.name.lower().endswith(".vtu") else "".join(path.suffixes[-1:])
    return path.with_name(f"{path.name[:-len(suffix)]}_{pair:05d}{suffix}")


def _grid(f):
    xx, yy = np.meshgrid(f["x"].values, f["y"].values)
    return xx, yy


def _physical_grid(f):
    """(X, Y) in mm on the grid (from a scaling's x_mm, y_mm or a plane calibration's
    X_mm, Y_mm), or None for pixel results."""
    if "x_mm" in f.coords and "y_mm" in f.coords:
        return np.meshgrid(f["x_mm"].values, f["y_mm"].values)
    if "X_mm" in f.coords and "Y_mm" in f.coords:
        return f["X_mm"].values, f["Y_mm"].values
    return None


def _velocity_names(f, physical: bool) -> tuple[str, str]:
    """The velocity fields of ``f`` to write: U, V (m/s) where ``physical`` and the data
    hold them, else u, v (px); of statistics (``pairs-cl stats``), their means (mean_U,
    mean_V / mean_u, mean_v). An InputError when there is none."""
    choices = (("U", "V"), ("mean_U", "mean_V")) if physical else ()
    for a, b in (*choices, ("u", "v"), ("mean_u", "mean_v")):
        if a in f and b in f:
            return a, b
    raise InputError("no velocity field to export: neither u, v or U, V (a result) nor "
                     "their means (statistics) in the data")


def _tecplot(ds, path: Path) -> list[Path]:
    out = io.StringIO()
    first = next(_fields(ds))[1]
    names = _scalars(first)
    phys = _physical_grid(first) is not None
    cols = ["x", "y"] + (["X_mm", "Y_mm"] if phys else []) + names
    out.write('TITLE = "pairs-cl PIV result"\n')
    out.write("VARIABLES = " + " ".join(f'"{c}"' for c in cols) + "\n")
    for pair, f in _fields(ds):
        xx, yy = _grid(f)
        data = [xx, yy]
        if phys:
            data += list(_physical_grid(f))
        data += [f[n].values.astype(np.float64) for n in names]
        ny, nx = xx.shape
        out.write(f'ZONE T="pair {pair}", I={nx}, J={ny}, F=POINT, SOLUTIONTIME={pair}\n')
        np.savetxt(out, np.column_stack([d.ravel() for d in data]), fmt="%.7g")
    return [atomic_write_text(path, out.getvalue())]


def _typevector(flags):
    tv = np.ones(flags.shape, np.float64)
    tv[(flags & _REPLACED) > 0] = 2
    tv[(flags & _MASKED) > 0] = 0
    return tv


def _pivlab(ds, path: Path) -> list[Path]:
    import scipy.io

    frames = list(_fields(ds))
    phys = "U" in ds and _physical_grid(frames[0][1]) is not None
    keys = ["x", "y", "u_original", "v_original", "typevector_original", "u_filtered",
            "v_filtered", "typevector_filtered", "u_smoothed", "v_smoothed"]
    cells = {k: [] for k in keys}
    for _, f in frames:
        if phys:
            xx, yy = (g * 1e-3 for g in _physical_grid(f))
            u, v = f["U"].values.astype(np.float64), f["V"].values.astype(np.float64)
        else:
            xx, yy = _grid(f)
            xx, yy = xx + 1.0, yy + 1.0  # MATLAB's 1-based pixel centres
            u, v = f["u"].values.astype(np.float64), f["v"].values.astype(np.float64)
        flags = f["flags"].values.astype(np.int64) if "flags" in f else np.zeros(u.shape, int)
        measured = _measured(flags)
        tv = _typevector(flags)
        vals = [xx, yy, np.where(measured, u, np.nan), np.where(measured, v, np.nan),
                np.where(tv == 0, 0.0, 1.0), u, v, tv, np.zeros((0, 0)), np.zeros((0, 0))]
        for k, val in zip(keys, vals, strict=True):
            cells[k].append(val)
    mdict = {}
    for k in keys:
        if len(frames) == 1:
            mdict[k] = cells[k][0]
        else:
            cell = np.empty((len(frames), 1), dtype=object)
            for i, val in enumerate(cells[k]):
                cell[i, 0] = val
            mdict[k] = cell
    mdict.update({
        "calxy": 1.0, "calu": 1.0, "calv": 1.0,
        "units": "[m] respectively [m/s]" if phys else "[px] respectively [px/frame]",
        "information": np.array([[
            "Written by pairs-cl in PIVlab's MAT layout; the first dimension of the cell "
            "arrays is the pair.",
            "Typevector is 0 for masked vector, 1 for regular vector, 2 for filtered vector",
            "u_original and v_original are NaN where pairs-cl rejected or replaced the vector.",
        ]], dtype=object).T,
    })
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as fh:
            scipy.io.savemat(fh, mdict, do_compression=True)
    return [path]


def _pairs(ds, path: Path) -> list[Path]:
    import scipy.io

    frames = list(_fields(ds))
    written = []
    for pair, f in frames:
        xx, yy = _grid(f)
        flags = f["flags"].values.astype(np.int64) if "flags" in f else np.zeros(xx.shape, int)
        mdict = {
            "x": xx + 0.5, "y": yy + 0.5,  # PaIRS's pixel-edge coordinates
            "U": f["u"].values.astype(np.float64), "V": f["v"].values.astype(np.float64),
            "CC": np.full(xx.shape, np.nan),
            "Info": _measured(flags).astype(np.float64),
            "SN": (f["peak_ratio"].values.astype(np.float64) if "peak_ratio" in f
                   else np.full(xx.shape, np.nan)),
        }
        target = _numbered(path, pair, len(frames) > 1)
        with atomic_path(target) as tmp:
            with open(tmp, "wb") as fh:
                scipy.io.savemat(fh, mdict)
        written.append(target)
    return written


def _vtk(ds, path: Path) -> list[Path]:
    import meshio

    frames = list(_fields(ds))
    written = []
    for pair, f in frames:
        grid = _physical_grid(f)
        xx, yy = grid if grid is not None else _grid(f)
        ny, nx = xx.shape
        points = np.column_stack([xx.ravel(), yy.ravel(), np.zeros(xx.size)])
        j, i = np.meshgrid(np.arange(ny - 1), np.arange(nx - 1), indexing="ij")
        p0 = (j * nx + i).ravel()
        quads = np.column_stack([p0, p0 + 1, p0 + nx + 1, p0 + nx])
        a, b = _velocity_names(f, grid is not None)
        vel = np.column_stack([f[a].values.ravel(), f[b].values.ravel(),
                               np.zeros(xx.size)]).astype(np.float64)
        point_data = {"velocity": vel}
        for n in _scalars(f):
            point_data[n] = f[n].values.ravel().astype(np.float64)
        mesh = meshio.Mesh(points, [("quad", quads)] if quads.size else [], point_data=point_data)
        target = _numbered(path, pair, len(frames) > 1)
        legacy = not target.name.lower().endswith(".vtu")
        with atomic_path(target) as tmp:
            if legacy:
                meshio.write(tmp, mesh, file_format="vtk", binary=True)  # meshio nags ASCII
            else:
                meshio.write(tmp, mesh, file_format="vtu")
        written.append(target)
    return written


def _openpiv(ds, path: Path) -> list[Path]:
    frames = list(_fields(ds))
    written = []
    for pair, f in frames:
        grid = _physical_grid(f)
        a, b = _velocity_names(f, grid is not None)
        if a.endswith("U"):
            xx, yy = grid
            u, v = f[a].values, f[b].values
            frame = _OPENPIV_AS_GIVEN
        else:  # OpenPIV's frame, as its tools.transform_coordinates makes it before its
            # windef saves a field: the rows top first, their y reversed (y up), v negated
            xx, yy = _grid(f)
            yy = yy.min() + yy.max() - yy
            u, v = f[a].values, -f[b].values
            frame = _OPENPIV_Y_UP
        flags = f["flags"].values.astype(np.int64) if "flags" in f else np.zeros(xx.shape, int)
        # 2 replaced, 1 rejected and left so (no peak, a failed test, no signal), 0 valid
        oflags = np.where((flags & _REPLACED) > 0, 2,
                          np.where(_measured(flags) | ((flags & _MASKED) > 0), 0, 1))
        mask = ((flags & _MASKED) > 0).astype(int)
        if "flags" not in f and "count" in f:  # statistics: no valid vector there, no mean
            oflags = np.where(f["count"].values > 0, 0, 1)
        out = io.StringIO()
        table = np.column_stack([m.ravel() for m in (xx, yy, u, v, oflags, mask)])
        np.savetxt(out, table, fmt="%.4e", delimiter="\t",
                   header="\t".join(("x", "y", "u", "v", "flags", "mask")) + "\n" + frame)
        target = _numbered(path, pair, len(frames) > 1)
        written.append(atomic_write_text(target, out.getvalue()))
    return written


#: the second header line of our OpenPIV files: which frame the columns are in (the order
#: of the rows cannot tell it for a field of one row of vectors)
_OPENPIV_Y_UP = "pairs-cl: OpenPIV frame (y up, v up)"
_OPENPIV_AS_GIVEN = "pairs-cl: physical frame (mm, m/s), as the scaling gives it"


def _openpiv_marker(path) -> str | None:
    """The frame our writer named in the header of ``path`` (the comment lines before the
    first row), or None (another tool's file)."""
    try:
        with open(path, encoding="utf-8", errors="replace") as fh:
            for line in fh:
                if not line.startswith("#"):
                    return None
                text = line[1:].strip()
                if text in (_OPENPIV_Y_UP, _OPENPIV_AS_GIVEN):
                    return text
    except OSError:
        return None
    return None


def _csv(ds, path: Path) -> list[Path]:
    import csv

    out = io.StringIO()
    w = csv.writer(out, lineterminator="\n")
    first = next(_fields(ds))[1]
    names = _scalars(first)
    phys = _physical_grid(first) is not None
    w.writerow(["pair", "x", "y"] + (["X_mm", "Y_mm"] if phys else []) + names)
    for pair, f in _fields(ds):
        xx, yy = _grid(f)
        cols = [np.full(xx.size, pair), xx.ravel(), yy.ravel()]
        if phys:
            cols += [g.ravel() for g in _physical_grid(f)]
        cols += [f[n].values.ravel() for n in names]
        for row in zip(*cols, strict=True):
            w.writerow([int(row[0])] + [f"{float(c):.7g}" for c in row[1:]])
    return [atomic_write_text(path, out.getvalue())]


def _netcdf(ds, path: Path) -> list[Path]:
    ds = ds.load()
    with atomic_path(path) as tmp:
        ds.to_netcdf(tmp, engine="h5netcdf")
    return [path]


_WRITERS = {"tecplot": _tecplot, "pivlab": _pivlab, "pairs": _pairs, "vtk": _vtk,
            "openpiv": _openpiv, "csv": _csv, "netcdf": _netcdf}


def export(ds, path, fmt: str | None = None) -> list[Path]:
    """Write the result ``ds`` (one pair, a sequence with ``t``, or statistics) to
    ``path`` in format ``fmt`` (default: from the suffix); returns the files written
    (several for the one-file-per-pair formats: ``OUT_00000.ext``, named by pair)."""
    path = Path(path)
    fmt = format_for(path, fmt)
    if "u" not in ds and fmt in ("pivlab", "pairs"):
        raise InputError(f"the {fmt} layout needs u and v (a PIV result, not statistics)")
    return _WRITERS[fmt](ds, path)


# -- readers of other tools' results ----------------------------------------------------
def _dataset_from_columns(x, y, fields: dict, attrs: dict):
    import xarray as xr

    xs, ys = np.unique(x), np.unique(y)
    ix, iy = np.searchsorted(xs, x), np.searchsorted(ys, y)
    if xs.size * ys.size != x.size:
        raise InputError(f"the vectors do not lie on a grid ({x.size} vectors, {xs.size} x "
                         f"and {ys.size} y positions)")
    data = {}
    for name, (col, vattrs) in fields.items():
        grid = np.full((ys.size, xs.size), np.nan)
        grid[iy, ix] = col
        data[name] = (("y", "x"), grid, vattrs)
    return xr.Dataset(data, coords={"x": ("x", xs, {"units": "px"}),
                                    "y": ("y", ys, {"units": "px"})}, attrs=attrs)


def read_openpiv(path):
    """An OpenPIV text file (``x y u v [flags [mask]]``, ``tools.save``'s columns) as a
    Dataset on pairs-cl's axes (the same pixel positions: ``bench/peer_openpiv.py``).

    OpenPIV's own files (``windef``'s, and ``tools.save`` after
    ``tools.transform_coordinates``, as its tutorials do) are in its right-handed frame: the
    top row of vectors first but labelled with the largest y, v positive upwards.  A field
    saved before ``transform_coordinates`` (the image axes) has its y growing along the
    file.  Our writer names the frame in a second header line; without it the order of
    the rows tells them apart (a field of one row of vectors is taken in OpenPIV's frame),
    and the first is turned into the image axes (y downwards, v downwards)."""
    try:
        table = np.loadtxt(path, comments="#", ndmin=2)
    except (OSError, ValueError) as exc:
        raise InputError(f"cannot read OpenPIV text file {str(path)!r}: {exc}") from None
    if table.shape[1] < 4:
        raise InputError(f"{str(path)!r}: expected columns x y u v [flags mask]; got "
                         f"{table.shape[1]}")
    y, v = table[:, 1], table[:, 3]
    marker = _openpiv_marker(path)
    if marker is not None:  # ours: the header says the frame
        y_up = marker == _OPENPIV_Y_UP
    else:  # OpenPIV's: its y-up frame (transform_coordinates) numbers its rows downwards;
        # one row of vectors cannot tell, and is taken in OpenPIV's frame, as windef saves
        y_up = bool(y[0] > y[-1]) or bool(np.all(y == y[0]))
    if y_up:
        y, v = y.min() + y.max() - y, -v
    fields = {"u": (table[:, 2], {"units": "px"}), "v": (v, {"units": "px"})}
    if table.shape[1] >= 5:
        of = table[:, 4].astype(int)
        flags = np.where(of == 2, _REPLACED, np.where(of == 1, 2, 0))
        if table.shape[1] >= 6:
            flags = flags | np.where(table[:, 5] > 0, _MASKED, 0)
        fields["flags"] = (flags, {})
    ds = _dataset_from_columns(table[:, 0], y, fields,
                               {"source": f"OpenPIV text {Path(path).name}"})
    if "flags" in ds:
        ds["flags"] = ds["flags"].fillna(0).astype(np.uint8)
    return ds


def _loadmat(path):
    import scipy.io

    try:
        return scipy.io.loadmat(path, squeeze_me=False)
    except Exception as exc:
        raise InputError(f"cannot read MATLAB file {str(path)!r}: {exc}") from None


def _from_meshes(xx, yy, fields: dict, attrs: dict):
    import xarray as xr

    x = np.asarray(xx, np.float64)[0, :]
    y = np.asarray(yy, np.float64)[:, 0]
    data = {n: (("y", "x"), np.asarray(v, np.float64), a) for n, (v, a) in fields.items()}
    return xr.Dataset(data, coords={"x": ("x", x, {"units": "px"}),
                                    "y": ("y", y, {"units": "px"})}, attrs=attrs)


def read_pivlab(path):
    """A PIVlab MAT file (its "save MAT file" layout) as a Dataset on pairs-cl's pixel
    axes (x = x_pivlab - 1): ``u``, ``v`` from ``u_filtered``/``v_filtered`` (the
    originals where those are empty), ``flags`` from the typevector; ``t`` for several
    frames. Calibrated files (``calxy != 1``) are refused."""
    import xarray as xr

    m = _loadmat(path)
    missing = [k for k in ("x", "y", "u_original", "v_original") if k not in m]
    if missing:
        raise InputError(f"{str(path)!r} is not a PIVlab MAT file (no {', '.join(missing)})")
    if "calxy" in m and float(np.squeeze(m["calxy"])) != 1.0:
        raise InputError(f"{str(path)!r} holds calibrated PIVlab data (calxy != 1); export "
                         f"it from PIVlab in pixels to compare it with pairs-cl")

    def frames(key):
        val = m[key]
        if val.dtype == object:
            return [np.asarray(val.flat[i]) for i in range(val.size)]
        return [val]

    xs, ys = frames("x"), frames("y")
    uo, vo = frames("u_original"), frames("v_original")
    uf = frames("u_filtered") if "u_filtered" in m else [np.zeros((0, 0))] * len(xs)
    vf = frames("v_filtered") if "v_filtered" in m else [np.zeros((0, 0))] * len(xs)
    tv = frames("typevector_filtered") if "typevector_filtered" in m else [None] * len(xs)
    out = []
    for k in range(len(xs)):
        use_f = uf[k].size > 0
        u, v = (uf[k], vf[k]) if use_f else (uo[k], vo[k])
        t = tv[k] if tv[k] is not None and tv[k].size else np.ones(u.shape)
        flags = np.where(t == 2, _REPLACED, np.where(t == 0, _MASKED, 0)).astype(np.uint8)
        out.append(_from_meshes(np.asarray(xs[k]) - 1.0, np.asarray(ys[k]) - 1.0,
                                {"u": (u, {"units": "px"}), "v": (v, {"units": "px"}),
                                 "flags": (flags, {})},
                                {"source": f"PIVlab MAT {Path(path).name}"}))
    if len(out) == 1:
        ds = out[0]
    else:
        ds = xr.concat(out, dim="t").assign_coords(pair=("t", np.arange(len(out))))
    ds["flags"] = ds["flags"].astype(np.uint8)
    return ds


def read_pairs(path):
    """A PaIRS-UniNa result (.mat as its PIV process writes it: ``x``, ``y``, ``U``,
    ``V``, ``Info``...) as a Dataset on pairs-cl's pixel axes (x = x_pairs - 0.5)."""
    m = _loadmat(path)
    missing = [k for k in ("x", "y", "U", "V") if k not in m]
    if missing:
        raise InputError(f"{str(path)!r} is not a PaIRS-UniNa result (no "
                         f"{', '.join(missing)})")
    fields = {"u": (m["U"], {"units": "px"}), "v": (m["V"], {"units": "px"})}
    if "Info" in m:
        fields["flags"] = (np.where(np.asarray(m["Info"]) == 1, 0, _REPLACED), {})
    if "SN" in m:
        fields["peak_ratio"] = (m["SN"], {"units": "1"})
    ds = _from_meshes(np.asarray(m["x"]) - 0.5, np.asarray(m["y"]) - 0.5, fields,
                      {"source": f"PaIRS-UniNa {Path(path).name}"})
    if "flags" in ds:
        ds["flags"] = ds["flags"].astype(np.uint8)
    return ds
