"""Windows twice the size where the seeding is sparse (pairs_cl.sparse_window,
``CorrelationConfig.sparse_window``)."""

import warnings

import numpy as np
import pytest

import pairs_cl
from pairs_cl import sparse_window as sw
from pairs_cl import synthetic
from pairs_cl.errors import ConfigError, QualityWarning
from pairs_cl.peak import Peaks
from pairs_cl.seeding import particle_positions
from pairs_cl.windows import make_grid


def test_effective_count_of_equal_and_of_mixed_images():
    # one 32 px window: 9 equally bright images count 9; 2 bright ones among 20 of a
    # tenth of their height count ~2 ((sum h^2)^2 / sum h^4 = (2 + 0.2)^2 / (2 + 0.002)
    # = 2.42); the control: the plain number of images is 22
    grid = make_grid((32, 32), (32, 32), (8, 8))
    rows, cols = np.mgrid[4:29:10, 4:29:10].reshape(2, -1)
    assert sw.window_counts(sw.Particles(rows, cols, np.full(9, 5.0)),
                            grid)[0, 0] == pytest.approx(9.0)
    rng = np.random.default_rng(0)
    r, c = rng.integers(0, 32, 22), rng.integers(0, 32, 22)
    h = np.r_[1.0, 1.0, np.full(20, 0.1)]
    assert sw.window_counts(sw.Particles(r, c, h), grid)[0, 0] == pytest.approx(
        2.2**2 / 2.002)


def test_counts_follow_the_rendered_images():
    # 40 isolated images of equal brightness on a lattice 12 px apart (no noise): each
    # 24 px window counts the ones inside it (4), within 2 % (the images' heights differ
    # by their sub-pixel positions)
    ys, xs = np.mgrid[6:96:12, 6:60:12].reshape(2, -1).astype(float)
    img = (synthetic.render_particles((100, 64), xs, ys, 0.6, 2.5) + 0.02).astype(np.float32)
    r, c, h = particle_positions(img, heights=True)
    assert r.size == xs.size
    grid = make_grid(img.shape, (24, 24), (12, 12))
    n = sw.window_counts(sw.Particles(r, c, h), grid)
    oy = grid.y0 + 12 * np.arange(grid.ny)
    ox = grid.x0 + 12 * np.arange(grid.nx)
    truth = np.array([[np.sum((ys >= y) & (ys < y + 24) & (xs >= x) & (xs < x + 24))
                       for x in ox] for y in oy])
    np.testing.assert_allclose(n, truth, rtol=0.02)


@pytest.mark.parametrize("window,step,support", [((32, 32), (8, 8), None),
                                                 ((32, 32), (8, 8), (24, 24)),
                                                 ((64, 32), (16, 12), None)])
def test_counts_match_a_brute_force_sum(window, step, support):
    # random images and weights: the binned sums equal the sums over each window's pixels
    rng = np.random.default_rng(3)
    shape = (150, 173)
    r, c = rng.integers(0, shape[0], 300), rng.integers(0, shape[1], 300)
    h = rng.uniform(0.1, 2.0, 300)
    grid = make_grid(shape, window, step)
    n = sw.window_counts(sw.Particles(r, c, h), grid, support)
    sh, sw_ = support or window
    wgt = (h / h.max()) ** 2
    for iy in range(grid.ny):
        for ix in range(grid.nx):
            y0 = grid.y0 + iy * step[0] + (window[0] - sh) // 2
            x0 = grid.x0 + ix * step[1] + (window[1] - sw_) // 2
            m = (r >= y0) & (r < y0 + sh) & (c >= x0) & (c < x0 + sw_)
            s1, s2 = wgt[m].sum(), (wgt[m] ** 2).sum()
            assert n[iy, ix] == pytest.approx(s1 * s1 / s2 if s2 else 0.0)


@pytest.mark.parametrize("window,step,support", [((32, 32), (8, 8), None),
                                                 ((32, 32), (16, 16), None),
                                                 ((32, 32), (8, 8), (24, 24))])
def test_larger_windows_are_centred_on_vectors(window, step, support):
    grid = make_grid((200, 333), window, step)
    big, big_support = sw.large_grid(grid, support)
    small = support or window
    assert big.window == tuple(int(2 ** np.ceil(np.log2(2 * s))) for s in small)
    assert big_support == (None if support is None else (48, 48))
    assert big.step == (small[0], small[1])  # 50 % overlap
    for centres, all_centres in ((big.y, grid.y), (big.x, grid.x)):
        assert np.all(np.isin(centres, all_centres))
    h, w = grid.image_shape
    assert big.y0 >= 0 and big.x0 >= 0
    assert big.y0 + (big.ny - 1) * big.step[0] + big.window[0] <= h
    assert big.x0 + (big.nx - 1) * big.step[1] + big.window[1] <= w
    # no larger window fits: no grid
    assert sw.large_grid(make_grid((40, 200), (32, 32), (8, 8))) == (None, None)


def _peaks(dx, dy, alt_dx, alt_dy, ratio=3.0, height=0.5):
    n = np.size(dx)
    return Peaks(np.asarray(dx, np.float32).ravel(), np.asarray(dy, np.float32).ravel(),
                 np.full(n, height, np.float32), np.full(n, ratio, np.float32),
                 np.ones(n, bool), np.asarray(alt_dx, np.float32).reshape(n, 2),
                 np.asarray(alt_dy, np.float32).reshape(n, 2))


def test_arbitration_keeps_the_agreeing_peak_or_takes_the_larger_window():
    # a grid of 3x4 windows of 32 px, the larger ones (64 px) every 4 vectors: a 2x1
    # grid, so every vector interpolates between two larger windows that both measure
    # (1.0, 0.5). Vector (0, 0): its second peak agrees -> taken; (0, 1): no peak within
    # 1 px -> the larger window's corrector; (0, 2): its first peak agrees -> unchanged;
    # (1, 0): the same as (0, 1) but not judged -> unchanged (the control)
    grid = make_grid((96, 120), (32, 32), (8, 8))
    big, _ = sw.large_grid(grid)
    shp = grid.shape
    dx = np.full(shp, 4.0)
    dy = np.full(shp, -3.0)
    alt_dx = np.full(shp + (2,), 6.0)
    alt_dy = np.full(shp + (2,), 6.0)
    alt_dx[0, 0, 0], alt_dy[0, 0, 0] = 1.2, 0.7
    dx[0, 2], dy[0, 2] = 0.9, 0.4
    small = _peaks(dx, dy, alt_dx, alt_dy)
    large = _peaks(np.full(big.shape, 1.0), np.full(big.shape, 0.5),
                   np.full(big.shape + (2,), np.nan), np.full(big.shape + (2,), np.nan),
                   ratio=9.0, height=0.7)
    judged = np.ones(shp, bool)
    judged[1, 0] = False
    out, taken = sw.arbitrate(small, grid, large, big, judged)
    odx, ody = out.dx.reshape(shp), out.dy.reshape(shp)
    assert (odx[0, 0], ody[0, 0]) == pytest.approx((1.2, 0.7))
    assert (odx[0, 1], ody[0, 1]) == pytest.approx((1.0, 0.5))
    assert out.ratio.reshape(shp)[0, 1] == pytest.approx(9.0)  # the larger window's
    assert out.alt_dx.reshape(shp + (2,))[0, 1, 0] == pytest.approx(4.0)  # own first peak
    assert (odx[0, 2], ody[0, 2]) == pytest.approx((0.9, 0.4))
    assert (odx[1, 0], ody[1, 0]) == pytest.approx((4.0, -3.0))
    assert taken[0, 1] and not taken[0, 0] and not taken[0, 2] and not taken[1, 0]


def _random_peaks(rng, n, offset=0.0):
    return Peaks(*(rng.uniform(-2, 2, n).astype(np.float32) + offset for _ in range(2)),
                 rng.uniform(0.1, 1, n).astype(np.float32),
                 rng.uniform(1, 5, n).astype(np.float32), rng.random(n) > 0.1,
                 *(rng.uniform(-2, 2, (n, 2)).astype(np.float32) + 2 * offset
                   for _ in range(2)), rng.uniform(0.1, 1, (n, 2)).astype(np.float32))


def test_arbitration_reads_only_the_needed_larger_windows():
    # arbitrate() given only the larger windows of needed() (the others no peak, spread())
    # gives what it gives with all of them, bit for bit; they are a small part of the
    # larger grid where few vectors are judged. The control: without one of them a judged
    # vector changes (the small windows' peaks are 10 px off the larger ones', so every
    # judged vector takes the larger windows' corrector)
    rng = np.random.default_rng(4)
    grid = make_grid((600, 711), (32, 32), (8, 8))
    big, _ = sw.large_grid(grid)
    small = _random_peaks(rng, grid.size, offset=10.0)
    large = _random_peaks(rng, big.size)
    judged = rng.random(grid.shape) < 0.005
    judged[-1, -1] = judged[0, 0] = True  # the grid's corners (clamped positions)
    full = sw.arbitrate(small, grid, large, big, judged)
    need = sw.needed(grid, big, judged)
    assert 0 < need.size < 0.5 * big.size
    part = sw.arbitrate(small, grid, sw.spread(large.take(need), need, big.size), big, judged)
    for got, want in zip((*vars(part[0]).values(), part[1]), (*vars(full[0]).values(), full[1]),
                         strict=True):
        assert (got is None and want is None) or np.array_equal(got, want, equal_nan=True)
    fewer = np.delete(need, need.size // 2)
    less = sw.arbitrate(small, grid, sw.spread(large.take(fewer), fewer, big.size), big,
                        judged)
    assert not np.array_equal(less[0].dx, full[0].dx)


@pytest.mark.parametrize("backend", ["numpy", "opencl"])
@pytest.mark.parametrize("masked", [False, True])
def test_a_window_subset_correlates_as_the_whole_grid(runtime, backend, masked):
    # correlate_peaks(windows=...) on the larger windows of accurate's third pass: the
    # peaks of those windows, in their order, bit for bit the whole grid's there (the
    # engine's results do not change); the control: a wrong index map differs
    from pairs_cl.backend import make_backend

    pair = synthetic.make_pair((300, 420), synthetic.LambOseenVortex((150, 210), 40.0, 8.0),
                               seed=3)
    spec = pairs_cl.Engine("accurate", backend="numpy").plan(pair.frame_a.shape).passes[3]
    big, support = sw.large_grid(spec.grid, spec.weighting.support)
    big_spec = sw.large_spec(spec, big, support)
    be = make_backend(backend, runtime)
    a, b = be.upload_pair(pair.frame_a, pair.frame_b)
    fluid = None
    if masked:
        f = np.ones(pair.frame_a.shape, np.float32)
        f[:70, :130] = 0.0
        fluid = be.fluid(f)
    whole = be.correlate_peaks(a, b, big_spec, fluid=fluid)
    rng = np.random.default_rng(1)
    fields = ("dx", "dy", "height", "ratio", "valid", "alt_dx", "alt_dy", "alt_height")
    for count in (1, 9, 40, big.size - 3):
        idx = np.sort(rng.choice(big.size, count, replace=False))
        part = be.correlate_peaks(a, b, big_spec, fluid=fluid, windows=idx[::-1])
        for k in fields:
            assert np.array_equal(getattr(part, k), getattr(whole, k)[idx[::-1]],
                                  equal_nan=k != "valid"), (count, k)
        assert not np.array_equal(part.dx, whole.dx[(idx[::-1] + 1) % big.size])
    assert be.correlate_peaks(a, b, big_spec, fluid=fluid, windows=idx[:0]).dx.size == 0
    with pytest.raises(ValueError, match="FFT correlation"):
        be.correlate_peaks(a, b, pairs_cl.Engine("fast", backend="numpy").plan(
            pair.frame_a.shape).passes[0], windows=idx, widths=(idx, idx))


def test_a_window_subset_keeps_each_window_beside_its_lane_partner(runtime):
    # why Correlator.subset lays the windows out in their pairs (k, k + 8 of a block of
    # 16): the two halves of a work-item share one inverse FFT, so a window packed beside
    # another partner gets a plane that differs in its last bits (the control of the
    # test above on OpenCL: the same windows, packed in order, are not bit for bit the
    # whole grid's)
    from pairs_cl.correlation import Correlator

    pair = synthetic.make_pair((300, 420), synthetic.Uniform(1.3, -0.7), seed=3)
    grid = make_grid(pair.frame_a.shape, (64, 64), (32, 32))
    weight = sw.large_spec(pairs_cl.Engine("accurate", backend="numpy").plan(
        pair.frame_a.shape).passes[3], grid, None).weighting.array()
    corr = Correlator(runtime, grid, weight)
    a, b = (runtime.to_device(f.astype(np.float32)) for f in (pair.frame_a, pair.frame_b))
    corr(a, b)
    whole = corr.planes_to_numpy()
    idx = np.arange(0, grid.size, 3)
    origins, count, place = corr.subset(idx)
    corr(a, b, origins=origins, count=count)
    assert np.array_equal(corr.planes_to_numpy()[place], whole[idx])
    oy, ox = grid.origins()
    packed = np.concatenate([idx, np.full(-idx.size % 64, idx[-1])])
    corr(a, b, origins=(runtime.to_device(oy[packed]), runtime.to_device(ox[packed])),
         count=idx.size)
    got = corr.planes_to_numpy()[: idx.size]
    assert np.allclose(got, whole[idx], atol=1e-6)
    assert not np.array_equal(got, whole[idx])


def test_config_field():
    assert pairs_cl.CorrelationConfig().sparse_window == 0.0
    with pytest.raises(ConfigError, match="sparse_window"):
        pairs_cl.CorrelationConfig(sparse_window=-1.0)
    assert pairs_cl.CorrelationConfig().sparse_window_always is None
    assert pairs_cl.preset("accurate").correlation.sparse_window_always == 8.0
    with pytest.raises(ConfigError, match="sparse_window_always"):
        pairs_cl.CorrelationConfig(sparse_window=12.0, sparse_window_always=-1.0)
    # it travels through the config's dict form
    cfg = pairs_cl.preset("accurate")
    assert type(cfg).from_dict(cfg.to_dict()) == cfg
    cfg = cfg.replace(correlation=cfg.correlation.replace(sparse_window_always=None))
    assert type(cfg).from_dict(cfg.to_dict()) == cfg


def half_sparse_pair(seed: int, shape=(256, 256), shift=(2.6, -1.3)):
    """A uniform shift: the left half seeded densely (0.05 particles/px), the right half
    sparsely (0.003 particles/px, ~3 per 32 px window) among faint unpaired blotches
    (0.03 per px, a fifth to a quarter of the particles' brightness, different in each
    frame) - like OpenPIV's JPEG pair_4."""
    rng = np.random.default_rng(seed)
    h, w = shape
    n_dense, n_sparse = int(0.05 * h * w / 2), int(0.003 * h * w / 2)
    xs = np.concatenate([rng.uniform(-4, w / 2, n_dense), rng.uniform(w / 2, w + 4, n_sparse)])
    ys = rng.uniform(-4, h + 4, xs.size)
    amp = rng.uniform(0.3, 1.0, xs.size)
    frames = [synthetic.render_particles(shape, xs + s * shift[0] / 2, ys + s * shift[1] / 2,
                                         amp, 2.5) for s in (-1, 1)]
    nj = int(0.03 * h * w / 2)
    for f in frames:
        jx, jy = rng.uniform(w / 2, w, nj), rng.uniform(0, h, nj)
        f += synthetic.render_particles(shape, jx, jy, rng.uniform(0.05, 0.2, nj), 3.0)
    return tuple((f + 0.02 + 0.004 * rng.standard_normal(shape)).astype(np.float32)
                 for f in frames)


def _errors(engine, a, b, shift=(2.6, -1.3)):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", QualityWarning)
        ds = engine.process(a, b)
    err = np.hypot(ds.u.values - shift[0], ds.v.values - shift[1])
    x = ds.x.values
    return ds, err[:, x > a.shape[1] / 2 + 32], err[:, x < a.shape[1] / 2 - 48]


@pytest.mark.parametrize("backend,seeds", [("numpy", (0,)), ("opencl", (0, 2))])
def test_sparse_half_gains_and_dense_half_is_unchanged(runtime, backend, seeds):
    # accurate without its final filter (a global filter would move the dense half by
    # what the sparse half changes), with the stage (12 effective images) and without
    # it (the control). The sparse half's vectors off by more than 0.5 px, measured
    # (256 px): seed 0 20 -> 11 of 290 (both backends), seed 2 20 -> 4; its RMS error
    # 0.287 -> 0.264 and 0.274 -> 0.203 px. The dense half, 48 px and more from the
    # middle, moves by at most 1.3e-4 px (the predictor's reach), its RMS not at all.
    acc = pairs_cl.preset("accurate").replace(denoise="none")
    base = acc.replace(correlation=acc.correlation.replace(sparse_window=0.0))
    on = acc.replace(correlation=acc.correlation.replace(sparse_window=12.0))
    kw = {"backend": backend} if backend == "numpy" else {"runtime": runtime}
    engines = [pairs_cl.Engine(c, **kw) for c in (base, on)]
    bad_off = bad_on = 0
    for seed in seeds:
        a, b = half_sparse_pair(seed)
        (ds0, sp0, de0), (ds1, sp1, de1) = (_errors(e, a, b) for e in engines)
        bad_off += int((sp0 > 0.5).sum())
        bad_on += int((sp1 > 0.5).sum())
        assert np.sqrt(np.mean(sp1**2)) < np.sqrt(np.mean(sp0**2))
        assert np.abs(de1 - de0).max() < 5e-4  # measured 1.3e-4
        assert np.sqrt(np.mean(de1**2)) == pytest.approx(np.sqrt(np.mean(de0**2)), abs=1e-4)
        # about half the vectors judged (the sparse half), a few taken from larger windows
        assert 0.4 < ds1.attrs["sparse_window_judged"] < 0.65
        assert 0.0 < ds1.attrs["sparse_window_taken"] < 0.1
        assert "sparse_window_judged" not in ds0.attrs
    assert bad_off >= 15 * len(seeds)  # the control: the sparse half has outliers
    assert bad_on <= 0.7 * bad_off, (bad_on, bad_off)


def test_dense_seeding_is_not_judged(runtime):
    # dense seeding (0.15 particles/px): no window under 12 effective images in 256 px
    # (the clean condition, 0.05, has ~1 % of them at 512 px, where nothing changes:
    # docs/presets.md, and test_arbitration_stops_once_it_changes_nothing)
    pair = synthetic.condition_pair("density-0.15", (256, 256), seed=1)
    acc = pairs_cl.preset("accurate")
    cfg = acc.replace(correlation=acc.correlation.replace(sparse_window=12.0))
    ds = pairs_cl.Engine(cfg, runtime=runtime).process(pair.frame_a, pair.frame_b)
    assert ds.attrs["sparse_window_judged"] == 0.0


def test_arbitration_stops_once_it_changes_nothing(runtime):
    # the clean condition at 512 px: ~1 % of the windows are judged (dense seeding whose
    # brightness varies), all keep their first peak, so only the first arbitrated pass
    # (the third of accurate's eight) correlates the larger windows; the control: the
    # half-sparse pair, whose arbitration takes larger windows' correctors in every pass,
    # correlates them in all six passes that keep the window size. With accurate's
    # sparse_window_always 8 (from 8 images on only doubtful vectors) none of the clean
    # pair's windows is judged (they count 8-12 and agree with their neighbours) and no
    # larger window is correlated after the first pass
    calls = []
    acc = pairs_cl.preset("accurate")
    engines = [pairs_cl.Engine(acc.replace(
        correlation=acc.correlation.replace(sparse_window_always=None)), runtime=runtime),
        pairs_cl.Engine(acc, runtime=runtime)]
    for engine in engines:
        backend = engine._backend
        correlate = backend.correlate_peaks

        def counted(a, b, spec, _correlate=correlate, **kw):
            calls.append(spec.grid.window)
            return _correlate(a, b, spec, **kw)

        backend.correlate_peaks = counted
    clean = synthetic.condition_pair("clean", (512, 512), seed=1)
    ds = engines[0].process(clean.frame_a, clean.frame_b)
    assert 0.0 < ds.attrs["sparse_window_judged"] < 0.05
    assert ds.attrs["sparse_window_taken"] == 0.0
    assert calls.count((64, 64)) == 2  # the first pass's and one arbitration's
    calls.clear()
    ds = engines[1].process(clean.frame_a, clean.frame_b)
    assert ds.attrs["sparse_window_judged"] == 0.0
    assert calls.count((64, 64)) == 1  # the first pass's
    for engine in engines:
        calls.clear()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", QualityWarning)
            engine.process(*half_sparse_pair(0))
        assert calls.count((64, 64)) == 7


def test_doubtful_vectors():
    # a linear shear of 0.5 px per vector (a strong gradient, no noise): no vector inside
    # is doubtful, whatever the gradient (the first and last rows are: their neighbours
    # lie on one side, residual 0.5 / 0.1 = 5, and are judged as before); one vector 1 px
    # off is (1 / (0 + eps 0.1) = 10), its neighbours are not (their median moves by at
    # most half a step, their residual spread with it); a window without a peak is
    yy, xx = np.mgrid[0:9, 0:11].astype(float)
    u, v = 0.5 * yy, 0.1 * xx
    valid = np.ones(u.shape, bool)
    d = sw.doubtful(u, v, valid, 0.1)
    assert not d[1:-1].any() and d[0].all() and d[-1].all()
    u2 = u.copy()
    u2[4, 5] += 1.0
    d = sw.doubtful(u2, v, valid, 0.1)[1:-1]
    assert d[3, 5] and d.sum() == 1  # the control: the same field with one wrong vector
    valid[2, 2] = False
    d = sw.doubtful(u, np.where(valid, v, np.nan), valid, 0.1)[1:-1]
    assert d[1, 2] and d.sum() == 1


def _gradient_pair(flow):
    from independent_render import Rankine, Scene, ShearLayer, render_pair

    flows = {"shear": ShearLayer(y0=256.3, du=5.0, delta=6.0),  # 0.83 px/px at y0
             "rankine": Rankine((254.3, 258.2), 30.0, 7.0)}  # 7 px at r = 30 px
    return render_pair(Scene(flows[flow], shape=(512, 512)), seed=1)


@pytest.mark.parametrize("flow,bound", [("shear", 0.18), ("rankine", 0.092)])
def test_strong_gradients_keep_their_right_peaks(runtime, flow, bound):
    # the independent renderer's rows of bench/independent_images.py (512 px, seed 1:
    # lognormal image diameters, so 77 % of the windows count under 12 images): where the
    # flow varies across the larger window, its corrector overruled right peaks of
    # vectors that agreed with their neighbours. RMS error px over the interior
    # (measured, PoCL): accurate (sparse_window_always 8: from 8 images on only doubtful
    # vectors judged) 0.1655 / 0.0861, without the stage 0.1651 / 0.0892, the control -
    # every window under 12 judged - 0.2003 / 0.0984 (seeds 2-3: shear 0.166-0.172
    # against 0.225-0.266). The bounds: ~5 % over the option's seeds 1-3 (shear) and its
    # spread under a 0.1 change of the counts (Rankine 0.085-0.089).
    acc = pairs_cl.preset("accurate")
    every = acc.replace(correlation=acc.correlation.replace(sparse_window_always=None))
    pair = _gradient_pair(flow)
    rms = []
    for cfg in (acc, every):
        ds = pairs_cl.Engine(cfg, runtime=runtime).process(pair.frame_a, pair.frame_b)
        y, x = np.meshgrid(ds.y.values, ds.x.values, indexing="ij")
        tu, tv = pair.truth(x, y)
        inside = (x >= 40) & (x <= 471) & (y >= 40) & (y <= 471)
        e = np.hypot(ds.u.values - tu, ds.v.values - tv)[inside]
        rms.append(float(np.sqrt(np.mean(e ** 2))))
    assert rms[0] <= bound < rms[1], rms
