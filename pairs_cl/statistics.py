"""Statistics over a sequence of fields, out of core: one field in memory at a time.

Per grid point, over the fields where the vector there is valid: the count of valid
vectors, the mean and standard deviation of each component, and the Reynolds stresses
<u'u'>, <v'v'>, <u'v'>. By default a vector is *not* valid when it was replaced or
rejected (flags no peak, median test, replaced, peak ratio, peak height, masked; a vector
from the second or third peak counts as measured), and never when it is NaN.

The accumulation is Welford's update (one field at a time, numerically stable), and two
accumulators of parts of a sequence merge exactly by Chan et al.'s parallel formulas
(:meth:`RunningStats.merge`), so workers may each reduce their share. Variances and
stresses divide by ``n - ddof`` (``ddof=1`` by default: unbiased; NaN where ``n <= ddof``).

Convergence of the mean: after each field, the RMS over the grid of the standard error of
the mean, sqrt(var / n), and the RMS of the change of the mean field brought by that field.
"""

from __future__ import annotations

import numpy as np

__all__ = ["RunningStats", "INVALID_FLAGS", "sequence_statistics"]

#: flags that make a vector invalid for the statistics: every test's failure, replaced,
#: masked and no-signal; a vector that failed a test but was rescued by its second or third
#: correlation peak ('substituted', 32, e.g. flags 34) is measured and counts, unless it
#: was replaced later (:func:`pairs_cl.validation.rejected`)
INVALID_FLAGS = 1 | 2 | 4 | 8 | 16 | 64 | 128


class RunningStats:
    """Streaming per-point statistics of two components (u, v).

    Parameters
    ----------
    shape : tuple
        The grid's shape (ny, nx).
    invalid_flags : int
        Vectors with any of these flag bits set are left out (0: keep them all).
    ddof : int
        Delta degrees of freedom of the variances and stresses.
    """

    def __init__(self, shape, *, invalid_flags: int = INVALID_FLAGS, ddof: int = 1):
        self.shape = tuple(shape)
        self.invalid_flags = int(invalid_flags)
        self.ddof = int(ddof)
        self.n = np.zeros(self.shape, np.int64)
        self.mean_u = np.zeros(self.shape)
        self.mean_v = np.zeros(self.shape)
        self.m2_u = np.zeros(self.shape)
        self.m2_v = np.zeros(self.shape)
        self.c_uv = np.zeros(self.shape)
        self.fields = 0
        self.sem_rms: list[float] = []
        self.change_rms: list[float] = []

    def valid(self, u, v, flags=None) -> np.ndarray:
        ok = np.isfinite(u) & np.isfinite(v)
        if flags is not None and self.invalid_flags:
            from .validation import FLAG_SUBSTITUTED, measured

            # the bits asked for, read as the engine means them (a substitute is measured
            # unless replaced later)
            ok &= measured(np.asarray(flags).astype(np.int64)
                           & (self.invalid_flags | int(FLAG_SUBSTITUTED)))
        return ok

    def add(self, u, v, flags=None) -> None:
        """Accumulate one field."""
        u = np.asarray(u, np.float64)
        v = np.asarray(v, np.float64)
        if u.shape != self.shape or v.shape != self.shape:
            from .errors import InputError

            raise InputError(f"field of shape {u.shape} does not fit the statistics' grid "
                             f"{self.shape}: every pair of a sequence needs the same grid")
        ok = self.valid(u, v, flags)
        old_u, old_v = self.mean_u.copy(), self.mean_v.copy()
        self.n += ok
        n = np.where(ok, self.n, 1)
        du = np.where(ok, u - self.mean_u, 0.0)
        dv = np.where(ok, v - self.mean_v, 0.0)
        self.mean_u += du / n
        self.mean_v += dv / n
        self.m2_u += du * np.where(ok, u - self.mean_u, 0.0)
        self.m2_v += dv * np.where(ok, v - self.mean_v, 0.0)
        self.c_uv += du * np.where(ok, v - self.mean_v, 0.0)
        self.fields += 1
        with np.errstate(invalid="ignore", divide="ignore"):
            sem = np.sqrt((self.var_u + self.var_v) / self.n)
        finite = np.isfinite(sem)
        self.sem_rms.append(float(np.sqrt(np.mean(sem[finite] ** 2))) if finite.any()
                            else float("nan"))
        change = np.hypot(self.mean_u - old_u, self.mean_v - old_v)
        self.change_rms.append(float(np.sqrt(np.mean(change ** 2))))

    def merge(self, other: RunningStats) -> RunningStats:
        """A new accumulator of both parts (Chan et al.'s pairwise formulas)."""
        out = RunningStats(self.shape, invalid_flags=self.invalid_flags, ddof=self.ddof)
        na, nb = self.n.astype(np.float64), other.n.astype(np.float64)
        n = na + nb
        safe = np.where(n > 0, n, 1.0)
        du = other.mean_u - self.mean_u
        dv = other.mean_v - self.mean_v
        out.n = self.n + other.n
        out.mean_u = self.mean_u + du * nb / safe
        out.mean_v = self.mean_v + dv * nb / safe
        out.m2_u = self.m2_u + other.m2_u + du * du * na * nb / safe
        out.m2_v = self.m2_v + other.m2_v + dv * dv * na * nb / safe
        out.c_uv = self.c_uv + other.c_uv + du * dv * na * nb / safe
        out.fields = self.fields + other.fields
        return out

    def _per_dof(self, m):
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.where(self.n > self.ddof, m / (self.n - self.ddof), np.nan)

    @property
    def var_u(self):
        return self._per_dof(self.m2_u)

    @property
    def var_v(self):
        return self._per_dof(self.m2_v)

    @property
    def cov_uv(self):
        return self._per_dof(self.c_uv)

    def means(self):
        """(mean u, mean v), NaN where no vector was valid."""
        none = self.n == 0
        return np.where(none, np.nan, self.mean_u), np.where(none, np.nan, self.mean_v)

    def to_dataset(self, x, y, *, names=("u", "v"), units="px", x_name="x", y_name="y"):
        """The statistics as an xarray Dataset on coordinates ``x``, ``y``."""
        import xarray as xr

        a, b = names
        mu, mv = self.means()
        dims = (y_name, x_name)
        sq = {"px": "px2", "m s-1": "m2 s-2"}.get(units, f"({units})2")
        data = {
            f"mean_{a}": (dims, mu, {"units": units, "long_name": f"mean of {a}"}),
            f"mean_{b}": (dims, mv, {"units": units, "long_name": f"mean of {b}"}),
            f"std_{a}": (dims, np.sqrt(self.var_u), {"units": units,
                                                    "long_name": f"standard deviation of {a}"}),
            f"std_{b}": (dims, np.sqrt(self.var_v), {"units": units,
                                                    "long_name": f"standard deviation of {b}"}),
            f"{a}{a}": (dims, self.var_u, {"units": sq,
                                           "long_name": f"Reynolds stress <{a}'{a}'>"}),
            f"{b}{b}": (dims, self.var_v, {"units": sq,
                                           "long_name": f"Reynolds stress <{b}'{b}'>"}),
            f"{a}{b}": (dims, self.cov_uv, {"units": sq,
                                            "long_name": f"Reynolds stress <{a}'{b}'>"}),
            "count": (dims, self.n.astype(np.int32), {
                "units": "1", "long_name": "number of valid vectors"}),
            "sem_rms": ("field", np.asarray(self.sem_rms), {
                "units": units, "long_name": "RMS over the grid of the standard error of "
                                             "the mean, after each field"}),
            "mean_change_rms": ("field", np.asarray(self.change_rms), {
                "units": units, "long_name": "RMS change of the mean field by each field"}),
        }
        ds = xr.Dataset(data, coords={x_name: x, y_name: y,
                                      "field": np.arange(1, len(self.sem_rms) + 1)})
        ds.attrs.update({"fields": self.fields, "ddof": self.ddof,
                         "invalid_flags": self.invalid_flags,
                         "comment": "vectors with any of the invalid_flags bits left out"})
        return ds


def sequence_statistics(fields, *, physical: bool | None = None,
                        invalid_flags: int = INVALID_FLAGS, ddof: int = 1):
    """Statistics of an iterable of result Datasets (one pair each, e.g. from
    :func:`pairs_cl.store.iter_pairs`), reading one at a time. ``physical``: use ``U``,
    ``V`` (m/s) rather than ``u``, ``v`` (px); default: when the results have them."""
    stats = None
    first = None
    for ds in fields:
        if first is None:
            first = ds
            if physical is None:
                physical = "U" in ds
            stats = RunningStats(ds["u"].shape, invalid_flags=invalid_flags, ddof=ddof)
        a, b = ("U", "V") if physical else ("u", "v")
        flags = ds["flags"].values if "flags" in ds else None
        stats.add(ds[a].values, ds[b].values, flags)
    if stats is None:
        from .errors import InputError

        raise InputError("no field to compute statistics of (the sequence is empty)")
    if physical:
        out = stats.to_dataset(first["x"].values, first["y"].values, names=("U", "V"),
                               units="m s-1")
        phys = {n: (first[n].dims, first[n].values, first[n].attrs)
                for n in ("x_mm", "y_mm", "X_mm", "Y_mm") if n in first.coords}
        out = out.assign_coords(phys)
    else:
        out = stats.to_dataset(first["x"].values, first["y"].values)
    out["x"].attrs.update(first["x"].attrs)
    out["y"].attrs.update(first["y"].attrs)
    out.attrs["Conventions"] = "CF-1.10"
    return out
