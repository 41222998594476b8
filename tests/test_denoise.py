"""The noise-adaptive Wiener filter of the final field (pairs_cl.denoise), against exact
fields with known noise."""

import numpy as np
import pytest

import pairs_cl
from pairs_cl.config import PIVConfig
from pairs_cl.denoise import wiener_field
from pairs_cl.errors import ConfigError

SHAPE = (96, 120)


def _smooth_field():
    y, x = np.mgrid[0:SHAPE[0], 0:SHAPE[1]].astype(float)
    u = 1.5 + 0.01 * x - 0.0002 * (y - 40) ** 2 + 0.8 * np.sin(2 * np.pi * x / 60.0)
    v = -0.5 + 0.6 * np.cos(2 * np.pi * y / 48.0) * np.sin(2 * np.pi * x / 90.0)
    return u, v


def _rms(a, b):
    return float(np.sqrt(np.mean(a ** 2 + b ** 2)))


def test_white_noise_is_measured_and_removed():
    u, v = _smooth_field()
    rng = np.random.default_rng(1)
    sigma = 0.1
    nu, nv = rng.normal(0, sigma, SHAPE), rng.normal(0, sigma, SHAPE)
    out = wiener_field(u + nu, v + nv)
    # white noise: the power per coefficient of u and v together is 2 sigma^2
    assert out.noise == pytest.approx(np.sqrt(2) * sigma, rel=0.1)
    before, after = _rms(nu, nv), _rms(out.u - u, out.v - v)
    assert after < 0.5 * before, (before, after)  # measured 0.42
    # the same field without noise is left as it is
    clean = wiener_field(u, v)
    assert _rms(clean.u - u, clean.v - v) < 1e-3


def test_a_sinusoid_keeps_its_amplitude():
    # 6 vectors per period (48 px at an 8 px step): the MTF's wavelength
    y, x = np.mgrid[0:32, 0:128].astype(float)
    rng = np.random.default_rng(2)
    v = 0.5 * np.sin(2 * np.pi * x / 6.0)
    out = wiener_field(np.zeros_like(v) + rng.normal(0, 0.01, v.shape),
                       v + rng.normal(0, 0.01, v.shape))
    amp = 2 * np.mean(out.v * np.sin(2 * np.pi * x / 6.0))
    assert amp == pytest.approx(0.5, abs=0.005)


def test_a_known_ceiling_bounds_the_noise_floor():
    # a field of real structures at all scales: its own estimate takes them for noise and
    # smooths them away (the control); a ceiling known from elsewhere (the stereo w filter:
    # the cameras' floors propagated) bounds the floor and leaves them
    rng = np.random.default_rng(4)
    u, v = rng.normal(0, 0.2, SHAPE), rng.normal(0, 0.2, SHAPE)
    own = wiener_field(u, v)
    assert own.noise > 0.2 and own.removed > 0.1, (own.noise, own.removed)
    bounded = wiener_field(u, v, ceiling=0.01)
    assert bounded.noise == pytest.approx(0.01) and bounded.removed < 0.01
    # a ceiling above the floor changes nothing
    loose = wiener_field(u, v, ceiling=10.0)
    np.testing.assert_array_equal(loose.u, own.u)


def test_the_correlation_quality_caps_the_noise():
    # a field with real structures at all scales, measured by perfect correlations
    # (peak height 1 - 1e-4): not noise, left alone; the same field with peak heights of a
    # noisy image (0.6) is taken as noisy and smoothed - the control
    rng = np.random.default_rng(3)
    u, v = rng.normal(0, 0.2, SHAPE), rng.normal(0, 0.2, SHAPE)
    sharp = wiener_field(u, v, np.full(SHAPE, 1 - 1e-4))
    assert sharp.removed < 0.01 and sharp.noise < 0.01
    noisy = wiener_field(u, v, np.full(SHAPE, 0.6))
    assert noisy.removed > 0.1


def test_unmeasured_vectors_come_back_unchanged():
    u, v = _smooth_field()
    rng = np.random.default_rng(4)
    u, v = u + rng.normal(0, 0.1, SHAPE), v + rng.normal(0, 0.1, SHAPE)
    h = np.full(SHAPE, 0.7)
    h[70:, :] = 0.05  # a wall: no correlation
    u[70:, :] = 5.0 * rng.normal(size=(SHAPE[0] - 70, SHAPE[1]))  # garbage
    u[10, 10] = np.nan
    out = wiener_field(u, v, h)
    np.testing.assert_array_equal(out.u[70:], u[70:])
    assert np.isnan(out.u[10, 10]) and np.isfinite(out.u[:70]).sum() == 70 * SHAPE[1] - 1
    # the garbage does not leak into the fluid: the noise floor is the fluid's
    assert out.noise < 0.2
    assert not out.reliable[70:].any()


def test_config_choice():
    assert pairs_cl.preset("accurate").denoise == "wiener"
    assert PIVConfig().denoise == "none"
    with pytest.raises(ConfigError, match="denoise"):
        PIVConfig(denoise="median")
    d = pairs_cl.preset("accurate").to_dict()
    assert PIVConfig.from_dict(d) == pairs_cl.preset("accurate")


def test_engine_filter_with_a_mask(runtime):
    # a masked body: its vectors stay NaN, the rest is filtered, the floor is recorded
    from pairs_cl import synthetic

    # (a body at the side of the field; one on the vortex core of a 256 px image is a case
    # the filter does not help: the vortex fills the field's band, the floor reads high)
    p = synthetic.condition_pair("snr-10", (384, 384), seed=2)
    mask = np.zeros((384, 384), bool)
    mask[150:230, 300:384] = True
    cfg = pairs_cl.preset("accurate")
    ds = pairs_cl.Engine(cfg, runtime=runtime).process(p.frame_a, p.frame_b, mask=mask)
    raw = pairs_cl.Engine(cfg.replace(denoise="none"), runtime=runtime).process(
        p.frame_a, p.frame_b, mask=mask)
    blank = np.isnan(raw.u.values)
    assert blank.any()
    np.testing.assert_array_equal(np.isnan(ds.u.values), blank)
    assert 0 < ds.attrs["denoise_noise_px"] < 0.3 and ds.attrs["denoise_change_px"] > 0
    assert "denoise_noise_px" not in raw.attrs
    yy, xx = np.meshgrid(ds.y.values, ds.x.values, indexing="ij")
    tu, tv = p.truth(xx, yy)
    # away from the mask: the vectors beside it carry the engine's own mask-border error
    # (0.3-0.7 px here, with or without the filter)
    from scipy import ndimage

    near = ndimage.binary_dilation(blank, iterations=2)
    ok = ~near & (xx > 40) & (xx < 343) & (yy > 40) & (yy < 343)
    err = {k: np.sqrt(np.mean(((d.u.values - tu) ** 2 + (d.v.values - tv) ** 2)[ok]))
           for k, d in (("filtered", ds), ("raw", raw))}
    assert err["filtered"] < 0.85 * err["raw"], err  # measured 0.049 against 0.068


def test_flag_only_results_are_filtered_too(runtime):
    # replacement 'none' keeps the outliers as measured; the filter must still reach the
    # vectors that passed (it was computed and then dropped: the result equalled no filter)
    from pairs_cl import synthetic
    from pairs_cl.validation import rejected

    p = synthetic.condition_pair("snr-5", (256, 256), seed=3)
    base = pairs_cl.preset("fast")
    cfg = base.replace(denoise="wiener",
                       validation=base.validation.replace(replacement="none"))
    ds = pairs_cl.Engine(cfg, runtime=runtime).process(p.frame_a, p.frame_b)
    raw = pairs_cl.Engine(cfg.replace(denoise="none"), runtime=runtime).process(
        p.frame_a, p.frame_b)
    assert ds.attrs["denoise_change_px"] > 0
    out = rejected(ds.flags.values)
    assert not np.allclose(ds.u.values[~out], raw.u.values[~out])  # the filter shows
    yy, xx = np.meshgrid(ds.y.values, ds.x.values, indexing="ij")
    tu, tv = p.truth(xx, yy)
    good = ~out & ~rejected(raw.flags.values) & (xx > 40) & (xx < 215) & (yy > 40) & (yy < 215)
    err = {k: np.sqrt(np.mean(((d.u.values - tu) ** 2 + (d.v.values - tv) ** 2)[good]))
           for k, d in (("filtered", ds), ("raw", raw))}
    assert err["filtered"] < 0.8 * err["raw"], err
    # the outliers the filtered field's median test found are kept as measured
    both = out & rejected(raw.flags.values) & np.isfinite(raw.u.values)
    np.testing.assert_array_equal(ds.u.values[both], raw.u.values[both])
