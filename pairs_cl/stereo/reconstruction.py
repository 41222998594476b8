"""Three components from two (or more) cameras' planar displacements (Soloff et al. 1997).

Each camera measures, on its dewarped images, the apparent in-plane displacement
``a_c`` (mm) of the particles at a grid node. A displacement ``d = (u, v, w)`` of the fluid
(sheet coordinates, mm) moves the particle's image by ``J_c d`` (px), ``J_c`` the 2x3
derivative of the camera's mapping; the same image motion seen through the in-plane part
``J_c^xy`` of the mapping is the apparent displacement: ``J_c^xy a_c = J_c d``. The
equations of all cameras (2 per camera) are solved for ``d`` by least squares in image
pixels; the norm of the residual (px) is kept as a quality figure.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from .geometry import inplane_jacobian

__all__ = ["reconstruct"]


def reconstruct(apparent: Sequence[tuple[np.ndarray, np.ndarray]],
                jacobians: Sequence[np.ndarray],
                inplane: Sequence[np.ndarray] | None = None) -> tuple[np.ndarray, ...]:
    """``(u, v, w, residual)`` from the cameras' apparent displacements.

    Parameters
    ----------
    apparent : per camera ``(a_x, a_y)``, arrays of one shape ``S`` (mm on the sheet plane)
    jacobians : per camera ``d(u, v)/d(x, y, z)``, shape ``S + (2, 3)`` (px/mm)
    inplane : per camera the derivative ``S + (2, 2)`` along the surface the images were
        dewarped on (:func:`.geometry.inplane_jacobian`); default ``J^xy`` (the plane)

    Returns
    -------
    u, v, w : ndarray, shape S (mm); NaN where a camera's displacement is NaN
    residual : ndarray, shape S: norm of the least-squares residual (px)
    """
    if len(apparent) < 2 or len(apparent) != len(jacobians):
        raise ValueError("reconstruct needs the displacements and mappings of >= 2 cameras")
    rows, rhs = [], []
    if inplane is None:
        inplane = [inplane_jacobian(j, None) for j in jacobians]
    for (ax, ay), jac, jin in zip(apparent, jacobians, inplane, strict=True):
        jac = np.asarray(jac, float)
        a = np.stack([np.asarray(ax, float), np.asarray(ay, float)], axis=-1)
        image_motion = np.einsum("...ij,...j->...i", np.asarray(jin, float), a)  # jin a (px)
        rows.append(jac)
        rhs.append(image_motion)
    m = np.concatenate(rows, axis=-2)            # S + (2n, 3)
    b = np.concatenate(rhs, axis=-1)             # S + (2n,)
    good = np.all(np.isfinite(b), axis=-1)
    b0 = np.where(good[..., None], b, 0.0)
    mtm = np.einsum("...ki,...kj->...ij", m, m)
    mtb = np.einsum("...ki,...k->...i", m, b0)
    d = np.linalg.solve(mtm, mtb[..., None])[..., 0]
    res = np.linalg.norm(np.einsum("...ki,...i->...k", m, d) - b0, axis=-1)
    d[~good] = np.nan
    res = np.where(good, res, np.nan)
    return d[..., 0], d[..., 1], d[..., 2], res
