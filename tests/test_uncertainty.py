"""Per-vector uncertainty (u_std, v_std): the device statistic against its numpy
reference, what the statistic means on cases with a known answer, the configuration, the
Dataset and the store, and the coverage against the truth of synthetic conditions (with
the control that a σ scaled by 2 or 1/2 fails the same bounds)."""

import dataclasses

import numpy as np
import pytest
import xarray as xr

import pairs_cl
from pairs_cl import synthetic
from pairs_cl.backend import make_backend
from pairs_cl.config import CorrelationConfig
from pairs_cl.errors import ConfigError
from pairs_cl.plan import resolve_plan
from pairs_cl.uncertainty import STAT_FIELDS, correlation_statistics_numpy, wieneke_sigma
from pairs_cl.windows import make_grid, weighting_window

SHAPE = (128, 160)


def _with(cfg, method="statistics"):
    return cfg.replace(correlation=cfg.correlation.replace(uncertainty=method))


@pytest.fixture(scope="module")
def pair():
    return synthetic.condition_pair("snr-10", SHAPE, seed=4)


def test_device_statistics_match_the_numpy_reference(runtime, pair):
    cfg = _with(pairs_cl.preset("accurate"))
    spec = resolve_plan(cfg, SHAPE).passes[-1]
    out = []
    for be in (make_backend("numpy"), make_backend("opencl", runtime)):
        a, b = be.upload_pair(pair.frame_a, pair.frame_b)
        out.append(be.correlation_statistics(a, b, spec))
    ref, got = out
    assert ref.shape == got.shape == (len(STAT_FIELDS), spec.grid.size)
    # float32 sums of ~1000 terms on the device: 1e-5 of the largest value of each row
    scale = np.abs(ref).max(axis=1, keepdims=True)
    assert np.all(np.abs(got - ref) <= 1e-5 * scale)


def test_a_padded_window_has_the_statistics_of_the_window_itself(runtime, pair):
    # a 48 px window is correlated in a 64 px plane with its mean over the window only:
    # the statistics run on the 48 px window at the same centres (both backends), and are
    # those of a plain 48 px grid there; the whole plane's statistics differ (the control)
    from pairs_cl.config import PassConfig
    from pairs_cl.uncertainty import statistics_grid

    base = _with(pairs_cl.preset("fast"))
    cfg = base.replace(passes=(PassConfig(64, 32), PassConfig(48, 16)))
    spec = resolve_plan(cfg, SHAPE).passes[-1]
    assert spec.grid.window == (64, 64) and spec.weighting.support == (48, 48)
    grid, weight = statistics_grid(spec)
    assert grid.window == (48, 48)
    np.testing.assert_allclose(grid.x, spec.grid.x)
    np.testing.assert_allclose(grid.y, spec.grid.y)
    out = []
    for be in (make_backend("numpy"), make_backend("opencl", runtime)):
        a, b = be.upload_pair(pair.frame_a, pair.frame_b)
        out.append(be.correlation_statistics(a, b, spec))
    ref, got = out
    scale = np.abs(ref).max(axis=1, keepdims=True)
    assert np.all(np.abs(got - ref) <= 1e-5 * scale)
    direct = correlation_statistics_numpy(pair.frame_a, pair.frame_b, grid,
                                          weighting_window(spec.weighting.kind, (48, 48)))
    np.testing.assert_allclose(ref, direct, rtol=1e-5, atol=1e-6)
    plane = correlation_statistics_numpy(pair.frame_a, pair.frame_b, spec.grid,
                                         spec.weighting.array())
    assert not np.allclose(plane, ref, rtol=1e-3)
    with pytest.raises(ConfigError, match="multiple of 8"):
        base.replace(passes=(PassConfig(64, 32), PassConfig(20, 10)))


def _windows_stats(a, b, window=32):
    grid = make_grid(a.shape, (window, window), (window, window))
    return correlation_statistics_numpy(a, b, grid, weighting_window("tophat", grid.window))


def test_independent_white_noise_has_uncorrelated_contributions():
    # a_i b_(i+e) - a_(i+e) b_i of independent zero-mean pixels: neighbours uncorrelated,
    # so S1 (with the lag-1 covariances) equals S0 up to sampling (~3 % over 64 windows)
    rng = np.random.default_rng(0)
    a, b = rng.standard_normal((2, 256, 256))
    st = _windows_stats(a, b)
    for s0, s1 in ((st[3], st[4]), (st[7], st[8])):
        assert abs(np.mean(s1**2) / np.mean(s0**2) - 1.0) < 0.1


def test_an_exact_match_has_no_uncertainty_and_unpaired_particles_correlated_terms():
    spec = synthetic.ParticleImageSpec(noise=0.0)
    exact = synthetic.make_pair((256, 256), synthetic.Uniform(0.0, 0.0), spec, seed=2)
    st = _windows_stats(exact.frame_a, exact.frame_b)
    # every contribution a_i b_(i+e) - a_(i+e) b_i cancels: C+ = C-, S0 = S1 = 0, sigma 0
    np.testing.assert_allclose(st[1], st[2], rtol=1e-5)
    assert np.all(st[[3, 4, 7, 8]] == 0.0)
    assert np.all(wieneke_sigma(st, 1)[0] == 0.0)
    # a quarter of the particles unpaired: each one's contributions share a sign over its
    # image, so the lag-1 covariances add (S1 > S0); with white noise they would not
    lost = synthetic.make_pair((256, 256), synthetic.Uniform(0.0, 0.0),
                               synthetic.ParticleImageSpec(noise=0.0, pair_loss=0.25), seed=2)
    st = _windows_stats(lost.frame_a, lost.frame_b)
    assert np.median(st[4] / st[3]) > 1.4 and np.median(st[8] / st[7]) > 1.4


def test_wieneke_sigma_computes_the_lag_asked_for():
    """wieneke_sigma(stats, lag) is the lag's half of what sigma_terms uses (both lags in
    one call), computed alone; S1 > S0 here (unpaired images), so the lags differ."""
    from pairs_cl import uncertainty as unc

    lost = synthetic.make_pair((256, 256), synthetic.Uniform(0.3, 0.0),
                               synthetic.ParticleImageSpec(noise=0.0, pair_loss=0.25), seed=2)
    st = _windows_stats(lost.frame_a, lost.frame_b)
    both = unc._wieneke(st)
    for lag in (0, 1):
        got = wieneke_sigma(st, lag)
        np.testing.assert_array_equal(got[0], both[lag, 0])
        np.testing.assert_array_equal(got[1], both[lag, 1])
    assert np.nanmedian(both[1, 0]) > 1.2 * np.nanmedian(both[0, 0])
    with pytest.raises(ValueError):
        wieneke_sigma(st, 2)


def test_the_statistic_grows_in_proportion_to_the_noise():
    # frame B = frame A + white noise of std n: the random error of the peak grows as n
    # (at small n), and so does the statistic's sigma
    pair = synthetic.make_pair((256, 256), synthetic.Uniform(0.0, 0.0), seed=2)
    a = pair.frame_a.astype(np.float64)
    noise = np.random.default_rng(3).standard_normal(a.shape) * a.std()
    meds = [np.median(wieneke_sigma(_windows_stats(a, a + k * noise), 1)[0])
            for k in (0.05, 0.2)]
    assert 3.0 < meds[1] / meds[0] < 5.0


def test_the_statistic_sees_photon_noise_as_it_sees_flat_noise():
    """Shot noise (variance = the photons of each pixel: on the particle images, where the
    correlation's signal is) against Gaussian noise of the same mean variance (flat, as
    pairs_cl.synthetic adds it): over 40 realisations of each on the same particle image
    (zero shift, ~100 photons at the brightest pixel), the spread of each window's 3-point
    fit of C-, C0, C+ over its RMS σ_S1 is ~0.98 for both (measured 0.985 / 0.976), so
    the window term needs no photon-noise correction (docs/uncertainty.md, session 9: the
    unfiltered error over it is 1.9-2.1 on both generators).  Bounds ±15 %: 40
    realisations give the spread within ~11 % (2 standard errors); the control: the
    statistic of the same frames with their noise's σ × 2 (what a statistic misjudging
    the noise twofold would say) over the fits of the frames as they are gives 0.47 /
    0.48 (shot / flat; the test itself, with these seeds, 0.96 / 0.99)."""
    from pairs_cl.uncertainty import _fit3

    pair = synthetic.make_pair((256, 256), synthetic.Uniform(0.0, 0.0),
                               synthetic.ParticleImageSpec(noise=0.0), seed=2)
    photons = pair.frame_a.astype(np.float64)
    photons *= 100.0 / photons.max()
    rng = np.random.default_rng(5)
    noises = {"shot": lambda: rng.poisson(photons).astype(np.float64),
              "flat": lambda: photons + rng.standard_normal(photons.shape)
              * np.sqrt(photons.mean())}

    def spread_over_sigma(fits, sig):
        return np.median(np.nanstd(fits, axis=0) / np.sqrt(np.nanmean(np.square(sig), axis=0)))

    for make in noises.values():
        fits, sig, sig2 = [], [], []
        for _ in range(40):
            a, b = make(), make()
            st = _windows_stats(a, b)
            fits.append(_fit3(st[1], st[0], st[2]))
            sig.append(wieneke_sigma(st, 1)[0])
            # the control: the same noise twice as strong (σ x 2) in both frames
            sig2.append(wieneke_sigma(_windows_stats(2 * a - photons, 2 * b - photons), 1)[0])
        ratio = spread_over_sigma(fits, sig)
        assert 0.85 < ratio < 1.15
        control = spread_over_sigma(fits, sig2)
        assert not 0.85 < control < 1.15


def test_the_option_is_validated_and_off_by_default():
    assert CorrelationConfig().uncertainty == "none"
    assert CorrelationConfig(uncertainty="STATISTICS").uncertainty == "statistics"
    with pytest.raises(ConfigError, match="CorrelationConfig.uncertainty must be one of"):
        CorrelationConfig(uncertainty="moment")
    cfg = _with(pairs_cl.preset("fast"))
    assert pairs_cl.PIVConfig.from_dict(cfg.to_dict()) == cfg
    assert "uncertainty by statistics" in resolve_plan(cfg, SHAPE).describe()


def test_dataset_carries_u_std_v_std_and_the_store_keeps_them(runtime, pair, tmp_path):
    cfg = pairs_cl.preset("fast")
    plain = pairs_cl.Engine(cfg, runtime=runtime).process(pair.frame_a, pair.frame_b)
    assert "u_std" not in plain and "v_std" not in plain
    ds = pairs_cl.Engine(_with(cfg), runtime=runtime).process(pair.frame_a, pair.frame_b)
    # the uncertainty does not change the vectors
    np.testing.assert_array_equal(ds.u.values, plain.u.values)
    for name in ("u_std", "v_std"):
        var = ds[name]
        assert var.dims == ("y", "x") and var.dtype == np.float32
        assert var.attrs["units"] == "px" and "uncertainty" in var.attrs["long_name"]
        assert np.all(np.isfinite(var.values)) and np.all(var.values > 0)
    from pairs_cl.sequence import Pair
    from pairs_cl.store import ResultStore

    fake = Pair(0, tmp_path / "a.tif", tmp_path / "b.tif")
    store = ResultStore(tmp_path / "run.zarr", [fake], {"config": cfg.to_json()})
    store.write(fake, ds)
    back = xr.open_zarr(tmp_path / "run.zarr")
    np.testing.assert_array_equal(back.u_std.values[0], ds.u_std.values)
    assert back.v_std.attrs["units"] == "px"


def test_a_masked_vector_has_no_uncertainty(runtime):
    p = synthetic.make_pair((128, 128), synthetic.Uniform(1.2, 0.4), seed=1)
    mask = np.zeros((128, 128), bool)
    mask[:, :48] = True
    ds = pairs_cl.Engine(_with(pairs_cl.preset("fast")), runtime=runtime).process(
        p.frame_a, p.frame_b, mask=mask)
    blank = np.isnan(ds.u.values)
    assert blank.any() and np.array_equal(np.isnan(ds.u_std.values), blank)


# -- coverage against the truth (seed 3: not one the calibration was fitted on) -----------

MARGIN = 40


def _coverage(name, size, runtime, seed=3, preset="accurate", denoise=None):
    pair = synthetic.condition_pair(name, (size, size), seed=seed)
    cfg = _with(pairs_cl.preset(preset))
    if denoise is not None:
        cfg = cfg.replace(denoise=denoise)
    eng = pairs_cl.Engine(cfg, runtime=runtime)
    ds = eng.process(pair.frame_a, pair.frame_b)
    return _cover(ds, pair.truth, size, lambda xx, yy: pair.fluid_at(xx, yy))


def _cover(ds, truth, size, keep):
    """``scale -> `` the share of the interior components (``MARGIN`` px from the border of
    a ``size`` px frame, where ``keep(xx, yy)``) whose error against ``truth(x, y)`` lies
    within ``scale`` times their sigma (u_std, v_std)."""
    yy, xx = np.meshgrid(ds.y.values, ds.x.values, indexing="ij")
    tu, tv = truth(xx, yy)
    inside = ((xx >= MARGIN) & (xx <= size - 1 - MARGIN) & (yy >= MARGIN)
              & (yy <= size - 1 - MARGIN) & keep(xx, yy))
    err = np.abs(np.concatenate([(ds.u.values - tu)[inside], (ds.v.values - tv)[inside]]))
    sig = np.concatenate([ds.u_std.values[inside], ds.v_std.values[inside]])
    return lambda scale: float(np.mean(err <= scale * sig))


#: the goal: 68.3 % within +-1 sigma, +-5 points (one 512 px pair is ~5000 components
#: whose errors are correlated over a window: a sampling spread of ~1-2 points); a sigma
#: 2x too large gives ~95 %, one 2x too small ~37 % (the control below)
LO, HI = 0.633, 0.733


#: the sparse-seeding smoothing (pairs_cl.seeding, on in accurate since 2026-12-22) cut the
#: error at 0.005 / 0.01 particles/px 2.7-2.9x and the calibrated sigma more (its scatter
#: terms see a smoother field): 46 / 54 % within +-1 sigma here (seed 3) until the sparse
#: term (pairs_cl.uncertainty.sparse_term, from the smoothing the engine applied) was
#: added and the calibration refitted


@pytest.mark.slow
@pytest.mark.parametrize("preset, name", [
    ("accurate", "snr-5"), ("accurate", "loss-25"),
    ("accurate", "density-0.005"), ("accurate", "diameter-1.6"), ("accurate", "density-0.01"),
    ("accurate", "specks"), ("fast", "snr-10"), ("fast", "loss-10"), ("fast", "specks")])
def test_coverage_within_68_percent_and_a_scaled_sigma_fails(preset, name, runtime):
    cover = _coverage(name, 512, runtime, preset=preset)
    assert LO <= cover(1.0) <= HI, (preset, name, cover(1.0))
    # control: the same bounds reject a sigma scaled by 2 or by 1/2
    assert cover(2.0) > HI and cover(0.5) < LO, (preset, name, cover(2.0), cover(0.5))


@pytest.mark.slow
@pytest.mark.parametrize("name", ["clean", "density-0.01", "diameter-1.2"])
def test_coverage_at_1024_px_within_68_percent(name, runtime):
    """The size effect: before the kept share grew with the field's vectors these were
    64.0-64.3 % at 1024 px against 68.4-74.1 % at 512 px (seed 3, never fitted); then
    65.1-67.6 %, with the sparse term 64.3-67.2 % (docs/uncertainty.md).  The same
    bounds and controls as at 512 px (a guard of the calibration at the second size,
    not a test of the new term alone: the old values were just inside the bounds)."""
    cover = _coverage(name, 1024, runtime)
    assert LO <= cover(1.0) <= HI, (name, cover(1.0))
    assert cover(2.0) > HI and cover(0.5) < LO, (name, cover(2.0), cover(0.5))


# -- coverage on images of the independent renderer (tests/independent_render.py) --------
#
# The calibration is fitted on pairs_cl.synthetic and on 11 rows of this renderer at 512 px
# (bench/uncertainty_fit.py, seeds 1-2; its brightness-spread term acts where the particle
# images differ in brightness, which only these images have).  These scenes are not among
# the fitted ones: bench/independent_images.py's rows at 384 px (a Burgers vortex of 6 px
# peak, 0.03 particles/px of lognormal diameters in a Gaussian light sheet with 5 %
# out-of-plane loss, pixels of fill factor 0.6, shot + dark + read noise, 12 bits).  The
# share of the interior components (40 px margin, vectors the engine did not reject)
# inside +-1 sigma, measured on seeds 1-4 at 384 px: clean 71.5 / 73.7 / 70.9 / 68.0 %
# (before the term 64.8 / 67.8 / 64.4 / 62.7 %; sigma x 0.5: 39-45 %, x 2: 94-96 %).
# The bounds are the goal's 68.3 +- 5 points; the controls show that they reject a sigma
# half or twice as large.  Small particles (d 1.2 px: 73.9 / 72.8 / 77.1 / 73.1 %, before
# 62-66 %) now over-cover at this size (at 512 px: 72.5-73.8 %), and low light (photons-8
# below: 58.2 / 56.7 / 57.9 / 59.8 %, before 56.2-59.8 %) is still biased low
# (docs/uncertainty.md "The brightness spread"): strict xfails, so that a fix shows.
IND_N = 384


def _independent_coverage(runtime, seeding=None, camera=None, seed=1):
    import warnings

    from independent_render import Burgers, Camera, Scene, Seeding, render_pair

    from pairs_cl.errors import QualityWarning
    from pairs_cl.validation import rejected

    n = IND_N
    flow = Burgers(centre=(0.5 * (n - 1) + 3.3, 0.5 * (n - 1) - 2.1), core=0.08 * n, peak=6.0)
    scene = Scene(flow, (n, n), seeding or Seeding(), camera or Camera())
    p = render_pair(scene, seed=seed)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", QualityWarning)
        ds = pairs_cl.Engine("accurate", runtime=runtime).process(p.frame_a, p.frame_b)
    measured = ~rejected(ds.flags.values)
    return _cover(ds, p.truth, n, lambda xx, yy: measured)


@pytest.mark.parametrize("case", ["clean", pytest.param("small-d1.2", marks=pytest.mark.xfail(
    strict=True, reason="sigma too large for small particles on the independent renderer's "
    "384 px images (73-77 % on seeds 1-4; 62-66 % before the brightness-spread term): "
    "docs/uncertainty.md"))])
def test_coverage_on_the_independent_renderer_and_a_scaled_sigma_fails(case, runtime):
    from independent_render import Seeding

    seeding = Seeding(diameter=1.2, log_spread=0.2) if case == "small-d1.2" else None
    cover = _independent_coverage(runtime, seeding=seeding)
    assert LO <= cover(1.0) <= HI, (case, cover(1.0))
    assert cover(2.0) > HI and cover(0.5) < LO, (case, cover(2.0), cover(0.5))


@pytest.mark.xfail(strict=True, reason="sigma too small at low light on the independent "
                   "renderer's images (57-60 %): docs/uncertainty.md")
def test_coverage_on_the_independent_renderer_at_low_light(runtime):
    from independent_render import Camera

    # SNR 8: the photons of a median particle (d 2.6 px, fill 0.6: 20 % on its peak pixel)
    photons = 8 * np.sqrt(2.0 + 3.0 ** 2) / (0.6 * 0.2002)
    cover = _independent_coverage(runtime, camera=Camera(photons=photons))
    assert LO <= cover(1.0) <= HI, cover(1.0)


@pytest.mark.parametrize("preset", ["fast", "accurate"])
def test_numpy_backend_gives_the_same_uncertainty(runtime, pair, preset):
    """The window statistics come from the device, the rest (accurate's particle counts
    and brightness spread included) is host arithmetic: both backends give the same σ
    (measured on accurate: within 2.3e-6 relative; the bound is float32 statistics')."""
    cfg = _with(pairs_cl.preset(preset))
    ref = pairs_cl.Engine(cfg, backend="numpy").process(pair.frame_a, pair.frame_b)
    got = pairs_cl.Engine(cfg, runtime=runtime).process(pair.frame_a, pair.frame_b)
    for name in ("u_std", "v_std"):
        np.testing.assert_allclose(got[name].values, ref[name].values, rtol=1e-3, atol=1e-5)


# -- the window term through the final Wiener filter --------------------------------------


def _filtered_noise(gain, noise):
    """The filter's linear part (fixed gains) applied to each realisation in ``noise``."""
    from scipy import fft

    return np.stack([fft.idctn(fft.dctn(n, norm="ortho") * gain, norm="ortho") for n in noise])


def _correlated_noise(rng, shape, count, width):
    """Realisations of a unit-variance noise correlated over ``width`` vectors (a PIV
    error: the windows overlap)."""
    from scipy import ndimage

    out = np.stack([ndimage.gaussian_filter(rng.standard_normal(shape), width, mode="wrap")
                    for _ in range(count)])
    return out / out.std()


@pytest.mark.parametrize("width", [0.0, 0.8])
def test_filter_variance_factor_predicts_the_filtered_error_variance(width):
    from pairs_cl.denoise import wiener_field
    from pairs_cl.uncertainty import filter_variance_factor

    rng = np.random.default_rng(7)
    shape = (48, 64)
    y, x = np.mgrid[0:shape[0], 0:shape[1]]
    flow = 2.0 * np.sin(2 * np.pi * x / 40.0)  # a structure the filter keeps
    draw = ((lambda n: rng.standard_normal((n, *shape))) if width == 0.0
            else (lambda n: _correlated_noise(rng, shape, n, width)))
    n0 = 0.1 * draw(2)
    res = wiener_field(flow + n0[0], n0[1])
    assert res.gain is not None and res.kept is not None and not res.kept.any()
    # the same gains applied to many fresh realisations of the same kind of noise
    var = _filtered_noise(res.gain, draw(400)).var(axis=0)
    shaped = filter_variance_factor(res, shaped=True)
    white = filter_variance_factor(res, shaped=False)
    assert 0.0 < shaped.mean() < 0.9  # the filter does remove noise
    inner = (slice(4, -4), slice(4, -4))
    rel = np.median(shaped[inner] / var[inner])
    rel_white = np.median(white[inner] / var[inner])
    if width:
        # a correlated error (overlapping windows): the measured spectrum capped at the
        # floor gets it within 35 % (0.74 measured: the floor, measured at 32-64 px, is
        # below the error's power at longer wavelengths), the white model is 5x too low
        assert 0.65 < rel < 1.35, rel
        assert rel_white < 0.4, rel_white  # control: the white model fails this bound
    else:  # a white error: both are right
        assert 0.8 < rel < 1.25 and 0.8 < rel_white < 1.25, (rel, rel_white)


def test_sigma_is_the_calibrated_sum_of_its_terms(runtime, pair):
    """σ is exactly :func:`combine` of :func:`sigma_terms` with the method's calibration;
    without the filter its share is 1 and there is no filtered scatter, with it the
    unfiltered terms go through the filter's variance factor (a smaller σ)."""
    from pairs_cl import uncertainty as unc

    seen = []
    real = unc.vector_sigma

    def spy(field, config=None):
        seen.append(field)
        return real(field, config)

    base = _with(pairs_cl.preset("accurate"))
    out = {}
    unc.vector_sigma = spy
    try:
        for den in ("none", "wiener"):
            out[den] = pairs_cl.Engine(base.replace(denoise=den), runtime=runtime).process(
                pair.frame_a, pair.frame_b)
    finally:
        unc.vector_sigma = real
    plain, filt = seen
    assert plain.denoised is None and filt.denoised is not None
    cal = unc.calibration_for(base)
    for field, ds in ((plain, out["none"]), (filt, out["wiener"])):
        t = unc.sigma_terms(field, cal)
        for axis, name in enumerate(("u_std", "v_std")):
            want = unc.combine(cal, *(t[k][axis] for k in unc.TERM_KEYS), t["width"],
                               t["vectors"])
            ok = np.isfinite(want)
            np.testing.assert_allclose(ds[name].values[ok], want[ok], rtol=1e-5)
    tp = unc.sigma_terms(plain, cal)
    assert np.all(tp["r"][0] == 1.0) and not tp["filtered_scatter"][0].any()
    assert np.median(out["wiener"].u_std.values) < np.median(out["none"].u_std.values)


def test_each_preset_method_has_its_calibration():
    from pairs_cl import uncertainty as unc

    for name in ("accurate", "fast"):
        cfg = pairs_cl.preset(name)
        assert unc.calibration_for(cfg).method == name
        # the validation and the uncertainty option are not part of the method
        tweaked = _with(cfg).replace(validation=cfg.validation.replace(threshold=2.5))
        assert unc.calibration_for(tweaked).method == name
    assert unc.calibration_for(pairs_cl.preset("standard")).method == "fast"
    assert unc.calibration_for(None).method == "accurate"
    assert unc.CALIBRATIONS["accurate"] != unc.CALIBRATIONS["fast"]


def test_filter_variance_factor_is_one_without_filtering():
    from pairs_cl.denoise import WienerResult
    from pairs_cl.uncertainty import filter_variance_factor

    u = np.zeros((8, 8))
    none = WienerResult(u, u, float("nan"), 0.0, np.ones_like(u, bool))
    assert np.array_equal(filter_variance_factor(none), np.ones_like(u))
    kept = np.zeros_like(u, bool)
    kept[2, 3] = True
    half = WienerResult(u, u, 0.1, 0.0, ~kept, gain=np.full(u.shape, 0.5),
                        power=np.ones_like(u), kept=kept)
    f = filter_variance_factor(half)
    np.testing.assert_allclose(f[~kept], 0.25)  # a flat gain g: g^2 everywhere
    assert f[2, 3] == 1.0  # given back unchanged: all of its error stays


def test_peak_locking_amplitude_falls_with_the_particle_image_size():
    """The bias amplitude from the measured peak width: ~0.04 px for 1 px particles
    (peak width s ~ 0.64 px), nothing left for the 2.5 px particles of clean (s ~ 0.98 px)."""
    from pairs_cl import uncertainty as unc

    cal = unc.CALIBRATIONS["accurate"]
    small, clean = unc.lock_amplitude(cal, 0.64), unc.lock_amplitude(cal, 0.98)
    assert 0.01 < small < 0.1 and clean < 0.1 * small, (small, clean)
    assert unc.lock_amplitude(cal, float("nan")) == 0.0


def test_kept_share_grows_with_the_number_of_vectors_within_0_and_1():
    """The share the filter keeps: ``kept`` at the reference field (61^2 vectors),
    ``kept_per_doubling`` more per doubling of the vectors, held at the fitted range's
    ends (61^2 to 125^2 vectors), never outside [0, 1]."""
    import dataclasses

    from pairs_cl import uncertainty as unc

    cal = dataclasses.replace(unc.CALIBRATIONS["accurate"], kept=0.1, kept_per_doubling=0.05)
    ref, top = unc.KEPT_REFERENCE_VECTORS, unc.KEPT_LARGEST_VECTORS
    assert unc.kept_share(cal, ref) == pytest.approx(0.1)
    assert unc.kept_share(cal, 2 * ref) == pytest.approx(0.15)
    assert unc.kept_share(cal, top) == pytest.approx(0.1 + 0.05 * np.log2(top / ref))
    # outside the fitted range: the range's end, not an extrapolation
    assert unc.kept_share(cal, 16 * top) == unc.kept_share(cal, top)
    assert unc.kept_share(cal, ref // 8) == unc.kept_share(cal, 0) == pytest.approx(0.1)
    assert unc.kept_share(dataclasses.replace(cal, kept=0.99), top) == 1.0
    assert unc.kept_share(dataclasses.replace(cal, kept=-0.5), ref) == 0.0
    # the shipped accurate calibration keeps more of a 1024 px field's error than of a
    # 512 px field's (the measured size effect); fast's calibration has no filter term
    # (its kept share is 0 and unused)
    acc = unc.CALIBRATIONS["accurate"]
    assert unc.kept_share(acc, 125 * 125) > unc.kept_share(acc, ref)


def test_sparse_term_is_the_smoothing_over_the_step_times_the_scatter():
    """The sparse-seeding term: (smoothing / mean grid step)^p times the scatter, zero
    where the predictor was not smoothed and everywhere without the smoothing."""
    from pairs_cl import uncertainty as unc

    scatter = np.full((3, 4), 0.02)
    smoothing = np.array([[0.0, 4.0, 8.0, 16.0]] * 3)
    assert not unc.sparse_term(None, (8, 8), scatter).any()
    t = unc.sparse_term(smoothing, (8, 8), scatter)
    np.testing.assert_allclose(t[0], [0.0, 0.01, 0.02, 0.04])
    np.testing.assert_allclose(unc.sparse_term(smoothing, (4, 12), scatter, 2.0)[0],
                               [0.0, 0.005, 0.02, 0.08])
    # in sigma: the term's weight adds (weight x term)^2 to the variance, nothing at 0
    cal = unc.CALIBRATIONS["accurate"]
    ones, zeros = np.ones(4), np.zeros(4)
    args = (0.01 * ones, ones, 0.01 * ones, ones, zeros, zeros)
    base = unc.combine(cal, *args, zeros, None, 1.0, 61 * 61)
    more = unc.combine(cal, *args, np.array([0.0, 0.01, 0.02, 0.04]), None, 1.0, 61 * 61)
    assert more[0] == base[0] and cal.sparse > 0
    np.testing.assert_allclose(more**2 - base**2,
                               (cal.sparse * np.array([0.0, 0.01, 0.02, 0.04]))**2)


def test_spread_factor_raises_the_random_terms_below_the_reference_spread():
    """The brightness spread (effective over plain count) and its factor of the random
    terms' variance: max(1, reference / spread)^exponent, 1 at or above the reference,
    for an unknown spread (NaN, a window without images, or no counts) and for a
    calibration without the term (fast); in σ it multiplies the random terms only."""
    from pairs_cl import uncertainty as unc

    counts = np.array([[[10.0, 5.0, 4.0, 0.0]], [[10.0, 10.0, 16.0, 0.0]]])
    rho = unc.brightness_spread(counts)
    np.testing.assert_allclose(rho[0, :3], [1.0, 0.5, 0.25])
    assert np.isnan(rho[0, 3]) and unc.brightness_spread(None) is None
    cal = dataclasses.replace(unc.CALIBRATIONS["accurate"], spread_reference=0.5,
                              spread_exponent=2.0)
    np.testing.assert_allclose(unc.spread_factor(cal, rho[0]), [1.0, 1.0, 4.0, 1.0])
    assert unc.spread_factor(cal, None) == 1.0
    assert unc.spread_factor(unc.CALIBRATIONS["fast"], rho[0]) == 1.0
    ones, zeros = np.ones(3), np.zeros(3)
    args = (0.01 * ones, ones, 0.01 * ones, ones, zeros, 0.01 * ones, zeros)
    base = unc.combine(cal, *args, None, 1.0, 61 * 61)
    more = unc.combine(cal, *args, np.array([1.0, 0.5, 0.25]), 1.0, 61 * 61)
    # the lock pattern (here 0.01 px times its amplitude at width 1) is not multiplied
    lock = (unc.lock_amplitude(cal, 1.0) * 0.01) ** 2
    np.testing.assert_allclose(more**2 - lock, [1.0, 1.0, 4.0] * (base**2 - lock))


def test_the_engine_keeps_the_smoothing_for_the_uncertainty(runtime):
    """The smoothing width the engine hands to the uncertainty (the last pass's grid):
    ~7 px at 0.005 particles/px (a spacing s ~ 14 px against an 8 px step:
    0.6 sqrt(14^2 - 8^2)), nothing on the clean 0.05 particles/px pair, and None for a
    method without the smoothing (fast); and the effective particle count per window."""
    from pairs_cl import uncertainty as unc

    seen = []
    real = unc.vector_sigma

    def spy(field, config=None):
        seen.append(field)
        return real(field, config)

    unc.vector_sigma = spy
    try:
        for preset, name in (("accurate", "density-0.005"), ("accurate", "clean"),
                             ("fast", "density-0.005")):
            p = synthetic.condition_pair(name, (256, 256), seed=4)
            pairs_cl.Engine(_with(pairs_cl.preset(preset)), runtime=runtime).process(
                p.frame_a, p.frame_b)
    finally:
        unc.vector_sigma = real
    sparse, dense, fast = seen
    step = sparse.grid.step
    assert sparse.seeding.shape == sparse.grid.shape
    inner = sparse.seeding[3:-3, 3:-3]
    assert 0.5 * step[0] < np.median(inner) < 1.2 * step[0], np.median(inner)
    assert dense.seeding is not None and not dense.seeding.any()
    assert fast.seeding is None
    t = unc.sigma_terms(sparse, unc.calibration_for(pairs_cl.preset("accurate")))
    assert np.median(t["sparse"][0]) > 0
    # the effective particle count per window (frame A's images): 0.005 particles/px in a
    # 32 px window of Gaussian weighting (sparse_window.window_counts counts the whole
    # window: ~5), 0.05 on the clean pair (~19: images merge and their brightness varies,
    # sparse_window's docstring); none for fast (it counts no particle images)
    assert sparse.counts.shape == (2, *sparse.grid.shape)
    assert 2 < np.median(sparse.counts[0]) < 8 < 14 < np.median(dense.counts[0]) < 25, (
        np.median(sparse.counts[0]), np.median(dense.counts[0]))
    # ... and their brightness spread, effective over plain count: ~1 where sparse images
    # seldom merge, ~0.6 on the clean pair (measured 0.99 and 0.63 at 512 px)
    rho = unc.sigma_terms(dense, unc.CALIBRATIONS["accurate"])["spread"][0]
    assert 0.5 < np.median(rho) < 0.75 < 0.9 < np.nanmedian(
        unc.brightness_spread(sparse.counts)), np.median(rho)
    assert fast.counts is None
    assert np.isnan(unc.sigma_terms(fast, unc.CALIBRATIONS["fast"])["spread"][0]).all()


def test_peak_width_measures_the_gaussian_peak():
    from pairs_cl import uncertainty as unc

    n = 50
    stats = np.zeros((len(STAT_FIELDS), n), np.float32)
    for s in (0.5, 1.2):
        c0, c1 = 1.0, np.exp(-1.0 / (2 * s * s))
        stats[0], stats[[1, 2, 5, 6]] = c0, c1
        assert abs(unc.peak_width(stats) - s) < 1e-3 * s


def test_locking_pattern_is_averaged_away_by_a_strong_gradient():
    from pairs_cl import uncertainty as unc

    cal = unc.CALIBRATIONS["accurate"]
    y, x = np.mgrid[0:32, 0:32].astype(float)
    uniform = np.full(x.shape, 0.25)  # sin(2π u) = 1: the full pattern
    steep = 0.25 + 0.1 * x  # 0.1 px per vector of 8 px: attenuated
    pu, _ = unc.locking_pattern(cal, (uniform, uniform), (8, 8))
    ps, _ = unc.locking_pattern(cal, (steep, steep), (8, 8))
    np.testing.assert_allclose(pu, 1.0, rtol=1e-9)
    assert np.all(ps[4:-4, 4:-4] < 0.9)


@pytest.mark.slow
def test_the_measured_peak_width_tells_small_particles(runtime):
    """On the synthetic conditions (512 px, seed 3) the lock amplitude read from the
    correlation peak is large for 1 px particles and negligible for clean, snr-5 and
    the gradient."""
    from pairs_cl import uncertainty as unc

    seen = []
    real = unc.vector_sigma

    def spy(field, config=None):
        seen.append(field)
        return real(field, config)

    eng = pairs_cl.Engine(_with(pairs_cl.preset("accurate")), runtime=runtime)
    cal = unc.CALIBRATIONS["accurate"]
    got = {}
    unc.vector_sigma = spy
    try:
        for name in ("diameter-1", "clean", "snr-5", "gradient"):
            p = synthetic.condition_pair(name, (512, 512), seed=3)
            eng.process(p.frame_a, p.frame_b)
            got[name] = unc.lock_amplitude(cal, unc.peak_width(seen[-1].stats))
    finally:
        unc.vector_sigma = real
    assert got["diameter-1"] > 0.02, got
    assert max(got["clean"], got["snr-5"], got["gradient"]) < 0.002, got


def test_the_refit_script_writes_each_calibration_back_in_place():
    """bench/uncertainty_fit.py --write replaces one method's entry of CALIBRATIONS and
    nothing else; what it writes reads back as the calibration it was given (4
    significant digits)."""
    import dataclasses
    import importlib.util
    import re
    import sys
    from pathlib import Path

    from pairs_cl import uncertainty as unc

    bench = Path(__file__).resolve().parent.parent / "bench"
    sys.path.insert(0, str(bench))
    try:
        spec = importlib.util.spec_from_file_location("uncertainty_fit",
                                                      bench / "uncertainty_fit.py")
        fit = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(fit)
    finally:
        sys.path.remove(str(bench))
    text = Path(unc.__file__).read_text()
    for name, cal in unc.CALIBRATIONS.items():
        new = dataclasses.replace(cal, window=0.123456, kept_per_doubling=0.5)
        out = fit.with_calibration(text, new)
        entry = re.search(rf'    "{name}": (Calibration\((?:[^()]|\([^()]*\))*\)),\n', out)
        back = eval(entry.group(1), {"Calibration": unc.Calibration})  # noqa: S307
        assert back == dataclasses.replace(new, window=0.1235)
        # the other entries and the rest of the module are untouched
        assert out.replace(entry.group(0), "") == text.replace(
            re.search(rf'    "{name}": Calibration\((?:[^()]|\([^()]*\))*\),\n',
                      text).group(0), "")
        assert max(len(line) for line in out.splitlines()) <= 100
