"""Method options end to end: masks, direct passes, final iterations, pre-processing."""

import numpy as np
import pytest
from sine_fit import amplitude_ratio

import pairs_cl
from pairs_cl import synthetic
from pairs_cl.preprocess import PreprocessConfig
from pairs_cl.validation import FLAG_MASKED

N = 512


@pytest.fixture(scope="module")
def pair():
    return synthetic.make_pair((N, N), synthetic.Uniform(3.3, 1.2), seed=4)


def engine(runtime, cfg):
    return pairs_cl.Engine(cfg, runtime=runtime)


def test_masked_solid_body(runtime, pair):
    # a static bright textured disc of radius 60 px in both frames, masked
    a, b = pair.frame_a.astype(np.float32), pair.frame_b.astype(np.float32)
    yy, xx = np.mgrid[0:N, 0:N]
    body = (xx - 256) ** 2 + (yy - 256) ** 2 <= 60**2
    rng = np.random.default_rng(0)
    a[body] = 40000 + 5000 * rng.random(body.sum())
    b[body] = 40000 + 5000 * rng.random(body.sum())
    # the correlation's mask handling, without the final filter (which leaves the vectors
    # whose windows reach into the mask as they are, and lowers the free-stream error
    # below: checked at the end)
    eng = engine(runtime, pairs_cl.preset("accurate").replace(denoise="none"))
    ds = eng.process(a, b, mask=body)
    x, y = np.meshgrid(ds.x.values, ds.y.values)
    r = np.hypot(x - 256, y - 256)
    err = np.hypot(ds.u.values - 3.3, ds.v.values - 1.2)
    inside = r < 60 - 16  # windows at least half inside the body
    near = (r > 60) & (r < 60 + 32)  # vectors whose windows touch the body
    far = (r > 120) & (x > 40) & (x < N - 40) & (y > 40) & (y < N - 40)
    assert np.all(np.isnan(ds.u.values[inside])) and np.all(ds.flags.values[inside] & FLAG_MASKED)
    rms_near = np.sqrt(np.nanmean(err[near] ** 2))
    rms_far = np.sqrt(np.nanmean(err[far] ** 2))
    # stated bound: next to the body the error stays within twice the free-stream error
    # (measured 0.025 vs 0.017 px; without the mask it is 0.73 px)
    assert rms_near <= 2 * rms_far and np.nanmax(err[near]) < 0.25
    unmasked = eng.process(a, b)
    err_un = np.hypot(unmasked.u.values - 3.3, unmasked.v.values - 1.2)
    assert np.sqrt(np.mean(err_un[near] ** 2)) > 0.3  # the body would spoil them
    # with the filter (the preset as shipped): the masked vectors stay NaN, the free
    # stream gets better (measured 0.0040 against 0.0074 px), next to the body nothing
    # gets worse
    fds = engine(runtime, pairs_cl.preset("accurate")).process(a, b, mask=body)
    ferr = np.hypot(fds.u.values - 3.3, fds.v.values - 1.2)
    assert np.all(np.isnan(fds.u.values[inside]))
    assert np.sqrt(np.nanmean(ferr[far] ** 2)) < 0.7 * rms_far
    assert np.sqrt(np.nanmean(ferr[near] ** 2)) <= 1.1 * rms_near and np.nanmax(ferr[near]) < 0.25


def test_mask_must_match_the_frames(runtime, pair):
    eng = engine(runtime, pairs_cl.preset("fast"))
    with pytest.raises(pairs_cl.InputError, match="mask has shape"):
        eng.process(pair.frame_a, pair.frame_b, mask=np.zeros((10, 10), bool))


def test_direct_final_passes(runtime, pair):
    base = pairs_cl.preset("accurate")
    cfg = base.replace(passes=base.passes[:2] + tuple(
        p.replace(direct=True, max_displacement=3) for p in base.passes[2:]))
    ds = engine(runtime, cfg).process(pair.frame_a, pair.frame_b)
    inner = ds.isel(x=slice(5, -5), y=slice(5, -5))
    eu = inner.u.values - 3.3
    # same accuracy class as the FFT passes (bias from the B-spline, ~0.015 px)
    assert np.sqrt(np.mean(eu**2)) < 0.025


def test_final_iterations_and_convergence(runtime):
    # one 64 px Blackman pass responds weakly to a 64 px wave (W = 0.60); repeating it iterates the
    # response towards 1 (the paper's Figure 3).  Validation off: the method's linear
    # response is measured, not the median test's reaction to the sine's crests.
    p = synthetic.make_pair((256, 512), synthetic.Sinusoidal(2.0, 64.0), seed=8)
    base = pairs_cl.PIVConfig(passes=(pairs_cl.PassConfig(64, 16),),
                              validation=pairs_cl.ValidationConfig(method="none"))
    seen = []
    ds0 = engine(runtime, base).process(p.frame_a, p.frame_b)
    ds4 = engine(runtime, base.replace(final_iterations=4)).process(
        p.frame_a, p.frame_b, progress=lambda d, t: seen.append((d, t)))
    assert seen == [(k, 5) for k in range(1, 6)] and ds4.attrs["passes_run"] == 5
    m0, m4 = amplitude_ratio(ds0, 64, 2.0, margin=2), amplitude_ratio(ds4, 64, 2.0, margin=2)
    assert m0 < 0.8 and m4 > m0 + 0.15 and m4 < 1.02
    seen.clear()
    stop = base.replace(final_iterations=30, convergence=0.02)
    ds = engine(runtime, stop).process(p.frame_a, p.frame_b,
                                       progress=lambda d, t: seen.append((d, t)))
    assert 3 < ds.attrs["passes_run"] < 31 and seen[-1] == (31, 31)


def test_region_of_interest_keeps_full_frame_coordinates(runtime, pair):
    cfg = pairs_cl.preset("fast").replace(preprocess=PreprocessConfig(roi=(100, 60, 256, 320)))
    ds = engine(runtime, cfg).process(pair.frame_a, pair.frame_b)
    assert ds.attrs["image_width"] == 320 and ds.attrs["image_height"] == 256
    assert ds.x.values[0] >= 60 + 15.5 and ds.y.values[0] >= 100 + 15.5
    assert abs(float(ds.u.mean()) - 3.3) < 0.05


def test_rectangular_windows(runtime, pair):
    # 16 x 64 windows (long along x) with their own steps: the shift comes out right and
    # the grid follows the rectangular geometry
    cfg = pairs_cl.PIVConfig(passes=(pairs_cl.PassConfig((32, 64), (16, 32)),
                                     pairs_cl.PassConfig((16, 64), (8, 16))))
    ds = engine(runtime, cfg).process(pair.frame_a, pair.frame_b)
    assert ds.attrs["window"] == [16, 64] and ds.attrs["step"] == [8, 16]
    assert ds.y.values[1] - ds.y.values[0] == 8 and ds.x.values[1] - ds.x.values[0] == 16
    inner = ds.isel(x=slice(3, -3), y=slice(3, -3))
    assert abs(float(inner.u.mean()) - 3.3) < 0.03 and abs(float(inner.v.mean()) - 1.2) < 0.03


def test_direct_passes_refuse_a_mask_clearly(runtime, pair):
    cfg = pairs_cl.PIVConfig(passes=(pairs_cl.PassConfig(32, 16),
                                     pairs_cl.PassConfig(32, 16, direct=True)))
    mask = np.zeros(pair.frame_a.shape, bool)
    mask[:50, :50] = True
    with pytest.raises(pairs_cl.ConfigError, match="direct correlation does not take a mask"):
        engine(runtime, cfg).process(pair.frame_a, pair.frame_b, mask=mask)
