"""Quantities derived from a vector field's velocity gradient.

All of them are computed in a **right-handed frame with Y up** (X right, Z out of the
image towards the viewer), whatever the frame of the data:

- on pixel results (``u``, ``v`` on ``x``, ``y`` with y pointing down) the gradients are
  taken on the image axes and turned into that frame (Y = -y, V = -v), so a positive
  vorticity is a counter-clockwise rotation as the image is displayed;
- on scaled results (:func:`pairs_cl.units.apply_scaling`: ``U``, ``V`` in m/s on
  ``x_mm``, ``y_mm``) the scaling's own axes are used (with ``y_axis="up"``, the same
  frame); units are then 1/s (Q and λ² 1/s²).

With A = [[dU/dX, dU/dY], [dV/dX, dV/dY]] (central differences, second order, one-sided
second order at the edges: exact for fields quadratic in X, Y):

- vorticity ω_z = dV/dX - dU/dY
- divergence (in-plane) = dU/dX + dV/dY
- shear strain rate e_xy = (dU/dY + dV/dX) / 2, and the strain rate magnitude
  sqrt(((dU/dX - dV/dY) / 2)^2 + e_xy^2) (the principal rate of the traceless strain)
- Q = -(1/2) tr(A A) = -(dU/dX^2 + dV/dY^2)/2 - dU/dY dV/dX (Hunt et al. 1988):
  positive where rotation beats strain
- swirling strength λ_ci = imaginary part of A's complex eigenvalues,
  sqrt(max(0, det A - (tr A)^2 / 4)) (Zhou et al. 1999), zero where they are real.

Pixel results give gradients in px/px per frame interval (units ``1``); NaN vectors
spread to their neighbours' derivatives.
"""

from __future__ import annotations

import numpy as np

__all__ = ["velocity_gradient", "vorticity", "divergence", "shear_strain", "strain_rate",
           "q_criterion", "swirling_strength", "add_derived", "DERIVED"]

#: name -> (function of the gradient, long name, CF-style unit for scaled results)
DERIVED = {
    "vorticity": "out-of-plane vorticity dV/dX - dU/dY (Z towards the viewer)",
    "divergence": "in-plane divergence dU/dX + dV/dY",
    "shear_strain": "shear strain rate (dU/dY + dV/dX)/2",
    "strain_rate": "strain rate magnitude sqrt(((dU/dX - dV/dY)/2)^2 + e_xy^2)",
    "q_criterion": "Q criterion -(1/2) tr(grad V grad V)",
    "swirling_strength": "swirling strength (imaginary part of the gradient eigenvalues)",
}


def velocity_gradient(x, y, u, v):
    """(dU/dX, dU/dY, dV/dX, dV/dY) of fields ``u``, ``v`` (..., ny, nx) on coordinates
    ``x`` (nx), ``y`` (ny), all in the same right-handed frame."""
    x = np.asarray(x, np.float64)
    y = np.asarray(y, np.float64)
    u = np.asarray(u, np.float64)
    v = np.asarray(v, np.float64)
    edge = 2 if min(x.size, y.size) >= 3 else 1
    du_dy, du_dx = np.gradient(u, y, x, axis=(-2, -1), edge_order=edge)
    dv_dy, dv_dx = np.gradient(v, y, x, axis=(-2, -1), edge_order=edge)
    return du_dx, du_dy, dv_dx, dv_dy


def vorticity(grad):
    ux, uy, vx, vy = grad
    return vx - uy


def divergence(grad):
    ux, uy, vx, vy = grad
    return ux + vy


def shear_strain(grad):
    ux, uy, vx, vy = grad
    return 0.5 * (uy + vx)


def strain_rate(grad):
    ux, uy, vx, vy = grad
    return np.hypot(0.5 * (ux - vy), 0.5 * (uy + vx))


def q_criterion(grad):
    ux, uy, vx, vy = grad
    return -0.5 * (ux * ux + vy * vy) - uy * vx


def swirling_strength(grad):
    ux, uy, vx, vy = grad
    disc = (ux * vy - uy * vx) - 0.25 * (ux + vy) ** 2
    return np.sqrt(np.maximum(disc, 0.0))


def _frame(ds):
    """(x, y, u, v, units) of a result in the right-handed Y-up frame."""
    if "U" in ds and "x_mm" in ds.coords:
        from .units import scaling_of

        s = scaling_of(ds)
        x = ds["x_mm"].values * 1e-3  # m, so that the gradients are in 1/s
        y = ds["y_mm"].values * 1e-3
        u, v = ds["U"].values, ds["V"].values
        if s is not None and s.y_axis == "down":  # into the right-handed Y-up frame
            y, v = -y, -v
        return x, y, u, v, "s-1"
    if "u" not in ds:  # a plane calibration's U, V alone: taken on the pixel grid
        from .errors import InputError

        raise InputError("the derived quantities of a plane calibration's results are "
                         "taken on the pixel grid, from u, v: for statistics, pairs-cl stats "
                         "--units pixels")
    return ds["x"].values, -ds["y"].values, ds["u"].values, -ds["v"].values, "1"


def _velocity_field(ds):
    """``ds`` itself, or for the statistics of a sequence (``pairs-cl stats``: ``mean_u``,
    ``mean_v``, ``mean_U``, ``mean_V``) its mean field under the plain names, and the words
    saying which; an InputError when it holds no velocity field."""
    if "u" in ds or "U" in ds:
        return ds, ""
    if "mean_u" not in ds and "mean_U" not in ds:
        from .errors import InputError

        raise InputError("no velocity field to differentiate: neither u, v or U, V (a "
                         "result) nor their means (statistics) in the data")
    names = {f"mean_{c}": c for c in ("u", "v", "U", "V") if f"mean_{c}" in ds}
    return ds[list(names)].rename(names), " of the mean velocity field"


def add_derived(ds, names=tuple(DERIVED)):
    """``ds`` with the derived quantities ``names`` added as variables (see the module
    docstring for the frame and the units); of statistics, those of the mean field."""
    field, of = _velocity_field(ds)
    x, y, u, v, unit = _frame(field)
    grad = velocity_gradient(x, y, u, v)
    dims = field["U" if "U" in field else "u"].dims
    out = ds.copy()
    funcs = {"vorticity": vorticity, "divergence": divergence, "shear_strain": shear_strain,
             "strain_rate": strain_rate, "q_criterion": q_criterion,
             "swirling_strength": swirling_strength}
    for name in names:
        if name not in funcs:
            from .errors import ConfigError

            raise ConfigError(f"derived quantity must be one of {', '.join(funcs)}; "
                              f"got {name!r}")
        units = {"q_criterion": "s-2"}.get(name, unit) if unit != "1" else "1"
        attrs = {"units": units, "long_name": DERIVED[name] + of,
                 "comment": "right-handed frame, Y up, Z towards the viewer"}
        out[name] = (dims, funcs[name](grad).astype(np.float32), attrs)
    return out
