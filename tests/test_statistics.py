"""Streaming statistics against numpy on the stacked data."""

import numpy as np
import pytest
import xarray as xr

from pairs_cl.statistics import INVALID_FLAGS, RunningStats, sequence_statistics


def _stack(n=40, shape=(5, 7), seed=0):
    rng = np.random.default_rng(seed)
    u = 3 + rng.normal(size=(n, *shape)) * 2
    v = -1 + 0.5 * u + rng.normal(size=(n, *shape))
    flags = np.where(rng.random((n, *shape)) < 0.1, 4, 0).astype(np.uint8)
    flags[rng.random((n, *shape)) < 0.05] |= 32  # substituted: stays valid
    u[rng.random((n, *shape)) < 0.02] = np.nan
    return u, v, flags


def _numpy_reference(u, v, flags, invalid=INVALID_FLAGS):
    ok = np.isfinite(u) & np.isfinite(v) & ((flags & invalid) == 0)
    um, vm = np.where(ok, u, np.nan), np.where(ok, v, np.nan)
    cov = np.nanmean((um - np.nanmean(um, 0)) * (vm - np.nanmean(vm, 0)), 0)
    n = ok.sum(0)
    return dict(n=n, mu=np.nanmean(um, 0), mv=np.nanmean(vm, 0),
                su=np.nanstd(um, 0, ddof=1), sv=np.nanstd(vm, 0, ddof=1),
                uv=cov * n / (n - 1))


def test_welford_matches_numpy():
    u, v, flags = _stack()
    s = RunningStats(u.shape[1:])
    for k in range(len(u)):
        s.add(u[k], v[k], flags[k])
    ref = _numpy_reference(u, v, flags)
    np.testing.assert_array_equal(s.n, ref["n"])
    mu, mv = s.means()
    np.testing.assert_allclose(mu, ref["mu"], rtol=1e-12)
    np.testing.assert_allclose(mv, ref["mv"], rtol=1e-12)
    np.testing.assert_allclose(np.sqrt(s.var_u), ref["su"], rtol=1e-12)
    np.testing.assert_allclose(np.sqrt(s.var_v), ref["sv"], rtol=1e-12)
    np.testing.assert_allclose(s.cov_uv, ref["uv"], rtol=1e-10)
    # control: keeping the replaced vectors gives other counts
    keep = RunningStats(u.shape[1:], invalid_flags=0)
    for k in range(len(u)):
        keep.add(u[k], v[k], flags[k])
    assert (keep.n > s.n).any()
    np.testing.assert_array_equal(keep.n, np.isfinite(u).sum(0))


def test_substitutes_count_and_no_signal_does_not():
    # the engine's flag combinations: 34 = a median-test failure rescued by its second peak
    # (measured: counts), 38 = that substitute replaced later (does not), 128 | 4 = a
    # window without signal, filled (does not), 2 | 4 = replaced, 64 = masked
    flags = np.array([[0, 34, 38, 132, 6, 64]], np.uint8)
    u = np.ones(flags.shape)
    s = RunningStats(flags.shape)
    s.add(u, u, flags)
    np.testing.assert_array_equal(s.n, [[1, 1, 0, 0, 0, 0]])
    # control: with the plain bitmask of the same flags (what the statistics did before)
    # the substitute is left out
    class Plain(RunningStats):
        def valid(self, u, v, flags=None):
            return (np.isfinite(u) & np.isfinite(v)
                    & ((np.asarray(flags).astype(np.int64) & self.invalid_flags) == 0))

    plain = Plain(flags.shape)
    plain.add(u, u, flags)
    np.testing.assert_array_equal(plain.n, [[1, 0, 0, 0, 0, 0]])


def test_merge_is_the_whole():
    u, v, flags = _stack(seed=1)
    a, b, whole = (RunningStats(u.shape[1:]) for _ in range(3))
    for k in range(len(u)):
        (a if k < 13 else b).add(u[k], v[k], flags[k])
        whole.add(u[k], v[k], flags[k])
    m = a.merge(b)
    np.testing.assert_array_equal(m.n, whole.n)
    for name in ("var_u", "var_v", "cov_uv"):
        np.testing.assert_allclose(getattr(m, name), getattr(whole, name), rtol=1e-10)
    np.testing.assert_allclose(m.means(), whole.means(), rtol=1e-12)


def test_convergence_of_the_mean_falls_like_one_over_sqrt_n():
    u, v, flags = _stack(n=400, seed=2)
    s = RunningStats(u.shape[1:], invalid_flags=0)
    for k in range(len(u)):
        s.add(np.nan_to_num(u[k], nan=3.0), v[k])
    sem = np.asarray(s.sem_rms)
    # sem ~ sigma/sqrt(n): from 25 to 400 fields it falls by sqrt(16) = 4 (+-15 % noise)
    assert 3.4 < sem[24] / sem[399] < 4.6
    assert np.isnan(sem[0])  # one field: no variance yet


def test_sequence_statistics_of_datasets():
    u, v, flags = _stack(n=12, seed=3)
    x, y = np.arange(7) * 8.0, np.arange(5) * 8.0
    fields = (xr.Dataset({"u": (("y", "x"), u[k]), "v": (("y", "x"), v[k]),
                          "flags": (("y", "x"), flags[k])}, coords={"x": x, "y": y})
              for k in range(12))
    st = sequence_statistics(fields)
    ref = _numpy_reference(u, v, flags)
    np.testing.assert_allclose(st.mean_u, ref["mu"], rtol=1e-12)
    np.testing.assert_allclose(st.uv, ref["uv"], rtol=1e-10)
    np.testing.assert_array_equal(st["count"], ref["n"])
    assert st.sem_rms.shape == (12,) and st.uu.attrs["units"] == "px2"


def test_grid_change_refused():
    s = RunningStats((3, 3))
    with pytest.raises(ValueError, match="same grid"):
        s.add(np.zeros((3, 4)), np.zeros((3, 4)))
