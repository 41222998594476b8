"""Correlation stage: the OpenCL kernel against the numpy reference, and known answers."""

import numpy as np
import pytest

from pairs_cl import synthetic
from pairs_cl.correlation import (
    Correlator,
    DirectCorrelator,
    correlate_direct_numpy,
    correlate_numpy,
    cut_windows,
)
from pairs_cl.peak import find_peaks_numpy
from pairs_cl.windows import make_grid, weighting_window


@pytest.fixture(scope="module")
def pair():
    p = synthetic.make_pair((160, 192), synthetic.Uniform(2.4, -1.3), seed=11)
    return p.frame_a.astype(np.float32), p.frame_b.astype(np.float32)


@pytest.mark.parametrize("window,step,weighting", [
    ((32, 32), (16, 16), "blackman"),
    ((16, 32), (8, 16), "tophat"),
    ((64, 64), (32, 32), "blackman"),
    ((8, 8), (8, 8), "hann"),
    ((128, 128), (32, 64), "blackman"),
    ((64, 128), (32, 64), "tophat"),
])
def test_kernel_matches_numpy(runtime, pair, window, step, weighting):
    a, b = pair
    grid = make_grid(a.shape, window, step)
    w = weighting_window(weighting, window)
    ref = correlate_numpy(a, b, grid, w)
    corr = Correlator(runtime, grid, w)
    corr(runtime.to_device(a), runtime.to_device(b))
    got = corr.planes_to_numpy()
    assert got.shape == ref.shape
    # normalised planes are <= 1; float32 FFTs of 4096 terms agree to ~1e-6 absolute
    np.testing.assert_allclose(got, ref, atol=2e-5)


@pytest.mark.slow
def test_kernel_matches_numpy_with_the_largest_windows(runtime):
    # 256 x 256 windows (the largest a pass takes): a cold build costs PoCL ~30 s
    p = synthetic.make_pair((320, 288), synthetic.Uniform(7.4, -11.2), seed=12)
    a, b = p.frame_a.astype(np.float32), p.frame_b.astype(np.float32)
    grid = make_grid(a.shape, (256, 256), (64, 32))
    w = weighting_window("blackman", (256, 256))
    ref = correlate_numpy(a, b, grid, w)
    corr = Correlator(runtime, grid, w)
    corr(runtime.to_device(a), runtime.to_device(b))
    # float32 FFTs of 65536 terms: measured 3.4e-5 absolute on normalised planes
    np.testing.assert_allclose(corr.planes_to_numpy(), ref, atol=5e-5)
    peaks = find_peaks_numpy(ref, (64, 64))
    np.testing.assert_allclose(peaks.dx, 7.4, atol=0.1)
    np.testing.assert_allclose(peaks.dy, -11.2, atol=0.1)


def test_peak_at_known_integer_shift():
    # frame B is frame A moved by (+3, -2) px: the correlation peak sits at that shift
    rng = np.random.default_rng(0)
    big = rng.random((96, 96))
    a = big[10:74, 10:74]
    b = big[10 + 2:74 + 2, 10 - 3:74 - 3]  # b(x) = a(x - (3, -2))
    grid = make_grid(a.shape, (64, 64), (64, 64))
    planes = correlate_numpy(a, b, grid, weighting_window("tophat", (64, 64)))
    iy, ix = np.unravel_index(np.argmax(planes[0]), planes[0].shape)
    assert (ix, iy) == (3, (64 - 2) % 64)


def test_blank_window_gives_zero_plane(runtime):
    a = np.zeros((64, 64), np.float32)
    grid = make_grid(a.shape, (32, 32), (32, 32))
    w = weighting_window("blackman", (32, 32))
    corr = Correlator(runtime, grid, w)
    corr(runtime.to_device(a), runtime.to_device(a))
    assert np.all(corr.planes_to_numpy() == 0)
    assert not find_peaks_numpy(correlate_numpy(a, a, grid, w), (8, 8)).valid.any()


def test_weighting_changes_the_result(pair):
    # a weighting that were silently replaced by another would leave the planes unchanged
    a, b = pair
    grid = make_grid(a.shape, (32, 32), (16, 16))
    top = correlate_numpy(a, b, grid, weighting_window("tophat", (32, 32)))
    bla = correlate_numpy(a, b, grid, weighting_window("blackman", (32, 32)))
    assert np.abs(top - bla).max() > 0.05


@pytest.mark.parametrize("window,step,radius", [((32, 32), (16, 16), (4, 4)),
                                                ((16, 32), (8, 8), (3, 6))])
def test_direct_kernel_matches_numpy(runtime, pair, window, step, radius):
    a, b = pair
    grid = make_grid(a.shape, window, step)  # border windows take the bounds-checked path
    w = weighting_window("blackman", window)
    ref = correlate_direct_numpy(a, b, grid, w, radius)
    corr = DirectCorrelator(runtime, grid, w, radius)
    corr(runtime.to_device(a), runtime.to_device(b))
    # sums of 1024 float32 products vs float64: ~1e-6 on planes <= 1
    np.testing.assert_allclose(corr.planes_to_numpy(), ref, atol=2e-5)


def test_direct_correlation_is_the_linear_correlation():
    # the direct planes equal the zero-padded (linear) FFT correlation of the same weighted
    # windows, and differ from the circular one where wrap-around enters (large shifts)
    p = synthetic.make_pair((128, 128), synthetic.Uniform(5.0, 0.0), seed=3)
    a, b = p.frame_a.astype(np.float64), p.frame_b.astype(np.float64)
    grid = make_grid(a.shape, (32, 32), (32, 32))
    w = weighting_window("tophat", (32, 32))
    direct = correlate_direct_numpy(a, b, grid, w, (8, 8))
    wa = [x - x.mean() for x in cut_windows(a, grid)]
    wb = [x - x.mean() for x in cut_windows(b, grid)]
    for k in range(grid.size):
        full = np.zeros((63, 63))
        for sy in range(-9, 10):
            for sx in range(-9, 10):
                sa = wa[k][max(0, -sy):32 - max(0, sy), max(0, -sx):32 - max(0, sx)]
                sb = wb[k][max(0, sy):32 + min(0, sy), max(0, sx):32 + min(0, sx)]
                full[sy, sx] = (sa * sb).sum()
        norm = np.sqrt((wa[k] ** 2).sum() * (wb[k] ** 2).sum())
        for sy in range(-9, 10):
            for sx in range(-9, 10):
                assert direct[k, sy % 32, sx % 32] == pytest.approx(full[sy, sx] / norm, abs=1e-5)
    circ = correlate_numpy(a, b, grid, w)
    assert np.abs(circ[:, 0, 5] - direct[:, 0, 5]).max() > 0.01


def test_masked_kernel_matches_numpy(runtime, pair):
    a, b = pair
    fluid = np.ones(a.shape, np.float32)
    fluid[40:100, 60:120] = 0.0  # a solid body across several windows
    grid = make_grid(a.shape, (32, 32), (16, 16))
    w = weighting_window("blackman", (32, 32))
    ref = correlate_numpy(a, b, grid, w, fluid)
    corr = Correlator(runtime, grid, w, masked=True)
    corr(runtime.to_device(a), runtime.to_device(b), runtime.to_device(fluid))
    np.testing.assert_allclose(corr.planes_to_numpy(), ref, atol=2e-5)


def test_masked_pixels_do_not_enter_the_correlation(pair):
    # whatever the masked pixels hold (a bright body), the planes are the same
    a, b = pair
    fluid = np.ones(a.shape)
    fluid[:, :50] = 0.0
    grid = make_grid(a.shape, (32, 32), (16, 16))
    w = weighting_window("tophat", (32, 32))
    a2, b2 = a.copy(), b.copy()
    a2[:, :50] = 60000.0
    b2[:, :50] = 3.0
    np.testing.assert_allclose(correlate_numpy(a, b, grid, w, fluid),
                               correlate_numpy(a2, b2, grid, w, fluid), atol=1e-6)
    assert np.abs(correlate_numpy(a2, b2, grid, w) - correlate_numpy(a, b, grid, w)).max() > 0.1


@pytest.mark.parametrize("masked", [False, True])
def test_adaptive_kernel_matches_numpy(runtime, pair, masked):
    from pairs_cl.adaptive import profile_tables, window_weights
    from pairs_cl.config import AdaptiveConfig

    a, b = pair
    grid = make_grid(a.shape, (32, 32), (16, 16))
    tx, ty, wx, wy = profile_tables("blackman", grid.window, AdaptiveConfig(min_width=12))
    rng = np.random.default_rng(1)
    ix = rng.integers(0, len(wx), grid.size)
    iy = rng.integers(0, len(wy), grid.size)
    fluid = np.ones(a.shape, np.float32)
    if masked:
        fluid[30:90, 50:100] = 0.0
    ref = correlate_numpy(a, b, grid, window_weights(tx, ty, ix, iy), fluid if masked else None)
    corr = Correlator(runtime, grid, weighting_window("blackman", (32, 32)), masked=masked,
                      tables=(tx, ty))
    corr(runtime.to_device(a), runtime.to_device(b),
         runtime.to_device(fluid) if masked else None, widths=(ix, iy))
    # windows more than half masked give no vector; with a narrow adaptive weight and a
    # 94 % masked window so few pixels remain that float32 loses ~4e-4: compare the rest
    from pairs_cl.preprocess import window_mask_fraction

    keep = window_mask_fraction(fluid == 0, grid).ravel() <= 0.5
    np.testing.assert_allclose(corr.planes_to_numpy()[keep], ref[keep], atol=2e-5)
    # windows of different widths really differ from the full-width weighting
    full = correlate_numpy(a, b, grid, weighting_window("blackman", (32, 32)))
    assert np.abs(full - ref).max() > 0.05


@pytest.mark.parametrize("direct", [False, True])
def test_chunked_correlation_gives_the_same_peaks(runtime, pair, direct):
    # a grid correlated 64 (direct: 128) windows at a time through the same buffers
    # finds the same peaks as the numpy reference over the whole grid
    from pairs_cl.peak import PeakFinder, find_peaks_numpy

    a, b = pair
    grid = make_grid(a.shape, (32, 32), (8, 8))
    assert grid.size > 300
    w = weighting_window("blackman", (32, 32))
    if direct:
        corr = DirectCorrelator(runtime, grid, w, (4, 4), chunk=100)
        ref = find_peaks_numpy(correlate_direct_numpy(a, b, grid, w, (4, 4)), (4, 4))
    else:
        corr = Correlator(runtime, grid, w, chunk=50)
        ref = find_peaks_numpy(correlate_numpy(a, b, grid, w), (4, 4))
    assert corr.chunk < grid.size
    da, db = runtime.to_device(a), runtime.to_device(b)
    pf = PeakFinder(runtime, (32, 32), grid.size, (4, 4))
    for first in range(0, grid.size, corr.chunk):
        planes = corr(da, db, first=first)
        pf.enqueue(planes, first, min(corr.chunk, grid.size - first))
    got = pf.read()
    np.testing.assert_allclose(got.dx, ref.dx, atol=2e-4)
    np.testing.assert_allclose(got.dy, ref.dy, atol=2e-4)
