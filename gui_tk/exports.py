"""Exports of results from the Vis tab (no tkinter here): the shown pair, or every pair a
job wrote, in the formats of :mod:`pairs_cl.export` (Tecplot, PIVlab / PaIRS .mat, VTK,
OpenPIV text, CSV, netCDF), with the process's scale and time between frames when both
are set (``pairs_cl.units.apply_scaling``: x_mm, y_mm, U, V beside the pixel values).

``pairs_cl.export`` and ``pairs_cl.units`` import neither the engine nor a backend; the
window runs :func:`export_pair` / :func:`export_job` in a worker thread (scipy.io and
meshio are imported there on first use) and learns the result through its queue.
"""

from __future__ import annotations

from pathlib import Path

from pairs_cl.errors import InputError

from .vis import scaled as _scaled

__all__ = ["EXPORTS", "export_pair", "export_job", "suffix_of"]

#: what the Vis tab offers -> (pairs_cl.export format, suffix)
EXPORTS = {
    "CSV (.csv)": ("csv", ".csv"),
    "Tecplot (.dat)": ("tecplot", ".dat"),
    "MATLAB, PIVlab layout (.mat)": ("pivlab", ".mat"),
    "MATLAB, PaIRS layout (.mat)": ("pairs", ".mat"),
    "VTK for ParaView (.vtu)": ("vtk", ".vtu"),
    "VTK legacy (.vtk)": ("vtk", ".vtk"),
    "OpenPIV text (.txt)": ("openpiv", ".txt"),
    "netCDF (.nc)": ("netcdf", ".nc"),
}


def suffix_of(label: str) -> str:
    return EXPORTS[label][1]


def export_pair(ds, path, label: str, *, px_per_mm: float | None = None,
                dt_s: float | None = None) -> list[Path]:
    """One pair's result ``ds`` to ``path`` in the format ``label`` (of :data:`EXPORTS`);
    the files written."""
    from pairs_cl.export import export

    fmt, suffix = EXPORTS[label]
    path = Path(path)
    if path.suffix.lower() != suffix:
        path = path.with_name(path.name + suffix)
    return export(_scaled(ds, px_per_mm, dt_s), path, fmt)


def export_job(folder, path, label: str, *, px_per_mm: float | None = None,
               dt_s: float | None = None) -> list[Path]:
    """Every ``pair_NNNNN.nc`` of a job's output ``folder``, each to ``path`` with the
    pair's number (``OUT_00003.csv``...); the files written."""
    from pairs_cl.export import open_result

    files = sorted(Path(folder).glob("pair_*.nc"))
    if not files:
        raise InputError(f"{folder} holds no pair_NNNNN.nc result yet")
    path = Path(path)
    suffix = EXPORTS[label][1]
    stem = path.name[:-len(suffix)] if path.name.lower().endswith(suffix) else path.name
    written: list[Path] = []
    for f in files:
        pair = f.stem.split("_")[-1]
        written += export_pair(open_result(f), path.with_name(f"{stem}_{pair}{suffix}"),
                               label, px_per_mm=px_per_mm, dt_s=dt_s)
    return written
