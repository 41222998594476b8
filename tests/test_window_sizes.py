"""Windows that are not powers of two (issue 14): correlated zero-padded in the FFT of the
next power of two, against exact truth."""

import numpy as np
import pytest

import pairs_cl
from pairs_cl import PassConfig, synthetic
from pairs_cl.correlation import Correlator, correlate_numpy, cut_windows
from pairs_cl.errors import ConfigError
from pairs_cl.plan import resolve_plan
from pairs_cl.windows import fft_size, make_grid, weighting_window


def test_sizes_accepted_and_refused():
    assert PassConfig(window=24).window == (24, 24)
    assert PassConfig(window=(48, 24)).window == (48, 24)
    for bad in (25, 258, 6):
        with pytest.raises(ConfigError, match="PassConfig.window"):
            PassConfig(window=bad)
    for kind in ("direct", "adaptive"):
        with pytest.raises(ConfigError, match="powers of two"):
            PassConfig(window=24, **{kind: True})
    assert fft_size((24, 48)) == (32, 64) and fft_size((32, 8)) == (32, 8)


def _linear(a, b, support, weight, shifts):
    """Brute-force linear correlation of the mean-removed, weighted support windows of
    a (n, P, P) and b at the integer shifts ``shifts`` (the truth of the padded FFT)."""
    p = a.shape[1]
    o = (p - support) // 2
    w = np.sqrt(weight)
    out = {}
    for sy, sx in shifts:
        vals = []
        for k in range(a.shape[0]):
            wa = a[k, o:o + support, o:o + support].astype(np.float64)
            wb = b[k, o:o + support, o:o + support].astype(np.float64)
            wa = (wa - wa.mean()) * w
            wb = (wb - wb.mean()) * w
            norm = np.sqrt((wa ** 2).sum() * (wb ** 2).sum())
            pb = np.zeros((support + 2 * p, support + 2 * p))
            pb[p:p + support, p:p + support] = wb
            vals.append((wa * pb[p + sy:p + sy + support, p + sx:p + sx + support]).sum() / norm)
        out[(sy, sx)] = np.array(vals)
    return out


@pytest.mark.parametrize("support", [24, 48])
def test_padded_planes_are_the_linear_correlation(support, runtime):
    rng = np.random.default_rng(4)
    a = rng.random((160, 160)).astype(np.float32)
    b = np.roll(a, (2, -3), axis=(0, 1)) + 0.1 * rng.random((160, 160)).astype(np.float32)
    plane = fft_size((support, support))
    grid = make_grid(a.shape, plane, (40, 40))
    spec = resolve_plan(pairs_cl.preset("standard").replace(
        passes=(PassConfig(support, 40),)), a.shape).passes[0]
    assert spec.grid == grid and spec.weighting.support == (support, support)
    weight = spec.weighting.array()
    ref = correlate_numpy(a, b, grid, weight, support=(support, support))
    corr = Correlator(runtime, grid, weight, support=(support, support))
    corr(runtime.to_device(a), runtime.to_device(b))
    dev = corr.planes_to_numpy()
    np.testing.assert_allclose(dev, ref, atol=2e-5)
    # inside +-(P - N) the zero-padded circular correlation is the linear one: no wrap-around
    m = plane[0] - support
    shifts = [(0, 0), (2, -3), (-m, m), (m // 2, -m), (1, 1)]
    truth = _linear(cut_windows(a, grid), cut_windows(b, grid), support,
                    weighting_window("blackman", (support, support)), shifts)
    for (sy, sx), t in truth.items():
        np.testing.assert_allclose(ref[:, sy % plane[0], sx % plane[1]], t, atol=2e-5)
    # control: the mean over the whole plane instead of the window is not the truth
    wrong = correlate_numpy(a, b, grid, weight)
    assert np.max(np.abs(wrong[:, 0, 0] - truth[(0, 0)])) > 1e-3


def _uniform(x, y):
    return np.full_like(x, 3.3), np.full_like(x, -1.7)


def _shear(x, y):
    return 0.02 * (y - 128.0), np.zeros_like(x)


BOUNDS = {(24, "_uniform"): (0.012, 0.04), (24, "_shear"): (0.012, 0.05),
          (48, "_uniform"): (0.008, 0.02), (48, "_shear"): (0.03, 0.13)}


@pytest.mark.parametrize("field", [_uniform, _shear], ids=["uniform", "shear"])
@pytest.mark.parametrize("size", [24, 48])
def test_npot_windows_recover_exact_displacements(size, field):
    p = synthetic.make_pair((256, 256), field, seed=3)
    base = pairs_cl.preset("accurate")
    cfg = base.replace(passes=(PassConfig(64, 32), PassConfig(size, size // 2),
                               PassConfig(size, size // 4)), final_iterations=1)
    ds = pairs_cl.piv(p.frame_a, p.frame_b, cfg)
    assert ds.u.shape == make_grid((256, 256), fft_size((size, size)), (size // 4,) * 2).shape
    yy, xx = np.meshgrid(ds.y.values, ds.x.values, indexing="ij")
    tu, tv = p.truth(xx, yy)
    inside = (xx > 40) & (xx < 215) & (yy > 40) & (yy < 215)
    err = np.hypot(ds.u.values - tu, ds.v.values - tv)[inside]
    assert inside.sum() > 20
    # measured (RMS, max): 24 px 0.008/0.026 uniform, 0.008/0.036 shear; 48 px 0.005/0.010,
    # 0.022/0.099 (the shear's error grows with the window here: 32 px 0.007, 64 px 0.051)
    rms_bound, max_bound = BOUNDS[(size, field.__name__)]
    assert np.sqrt(np.mean(err ** 2)) < rms_bound and err.max() < max_bound
