"""The 'no signal' validation (pairs_cl.texture, ValidationConfig.signal_min, flag 128)."""

import warnings

import numpy as np
import pytest

import pairs_cl
from pairs_cl import synthetic
from pairs_cl.config import ValidationConfig
from pairs_cl.errors import ConfigError, QualityWarning
from pairs_cl.texture import SignalMap, noise_floor
from pairs_cl.validation import (
    FLAG_MEANINGS,
    FLAG_MEDIAN,
    FLAG_NO_SIGNAL,
    FLAG_REPLACED,
    FLAG_SUBSTITUTED,
    mark_no_signal,
    rejected,
    validate,
)
from pairs_cl.windows import make_grid


def _noise(shape, level, std, seed):
    rng = np.random.default_rng(seed)
    return np.clip(np.round(level + std * rng.standard_normal(shape)), 0, 65535).astype(np.uint16)


@pytest.mark.parametrize("std", [3.0, 20.0, 400.0])
def test_noise_floor_of_pure_noise(std):
    est = noise_floor(_noise((512, 512), 1000.0, std, 1))
    assert est == pytest.approx(std, rel=0.03)


def test_noise_floor_with_particles_errs_high():
    # particle images raise the median of the Haar coefficients a little: the estimate
    # errs towards a higher floor (fewer windows flagged), never below the noise
    p = synthetic.condition_pair("snr-10", (256, 256), seed=3)
    true = p.spec.noise * 65535
    assert true <= noise_floor(p.frame_a) <= 1.4 * true


def test_pure_noise_texture_is_one():
    a, b = _noise((512, 512), 900.0, 25.0, 2), _noise((512, 512), 900.0, 25.0, 3)
    t = SignalMap(a, b).texture(make_grid(a.shape, (32, 32), (8, 8)))
    assert 0.9 < np.mean(t) < 1.05 and t.max() < 1.2  # accurate's 1.25 is above all


def test_smooth_light_is_no_texture():
    # a ramp of light and a constant offset carry no band-pass energy: still noise-like
    yy, xx = np.mgrid[0:256, 0:256]
    ramp = 30.0 * xx + 10.0 * yy
    a = _noise((256, 256), 1000.0, 10.0, 4) + ramp.astype(np.uint16)
    b = _noise((256, 256), 1000.0, 10.0, 5) + ramp.astype(np.uint16)
    t = SignalMap(a, b).texture(make_grid(a.shape, (32, 32), (16, 16)))
    assert t.max() < 1.2


def _patched_pair(seed=3):
    """A uniform flow at SNR 10 whose frames hold noise only (same background and
    noise, no particles) in rows and columns 64:160."""
    spec = synthetic.CONDITIONS["snr-10"].spec((256, 256))
    p = synthetic.make_pair((256, 256), synthetic.Uniform(2.3, -1.4), spec, seed=seed)
    a, b = p.frame_a.copy(), p.frame_b.copy()
    for k, f in enumerate((a, b)):
        f[64:160, 64:160] = _noise((96, 96), 65535 * spec.background, 65535 * spec.noise,
                                   10 + k)
    return p, a, b


def test_noise_patch_flagged_seeded_not():
    p, a, b = _patched_pair()
    g = make_grid(a.shape, (32, 32), (8, 8))
    oy, ox = (o.reshape(g.shape) for o in g.origins())
    inside = (oy >= 64) & (oy + 32 <= 160) & (ox >= 64) & (ox + 32 <= 160)
    outside = (oy >= 160) | (oy + 32 <= 64) | (ox >= 160) | (ox + 32 <= 64)
    t = SignalMap(a, b).texture(g)
    assert np.all(t[inside] < 1.25) and np.all(t[outside] > 1.25)
    # the control: the seeded frames as rendered have no window at the noise floor
    assert SignalMap(p.frame_a, p.frame_b).texture(g).min() > 1.25


@pytest.mark.parametrize("backend", ["opencl", "numpy"])
def test_engine_fills_the_patch_from_its_neighbours(runtime, backend):
    p, a, b = _patched_pair()
    acc = pairs_cl.preset("accurate")
    kw = {"runtime": runtime} if backend == "opencl" else {"backend": "numpy"}
    out = {}
    for name, cfg in (("accurate", acc),
                      ("control", acc.replace(validation=acc.validation.replace(
                          signal_min=None)))):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", QualityWarning)
            ds = pairs_cl.Engine(cfg, **kw).process(a, b)
        x, y = np.meshgrid(ds.x.values, ds.y.values)
        inside = (x >= 80) & (x <= 144) & (y >= 80) & (y <= 144)
        err = np.hypot(ds.u.values - 2.3, ds.v.values + 1.4)
        out[name] = (ds, inside, float(np.sqrt(np.mean(err[inside] ** 2))),
                     float(np.sqrt(np.mean(err[~inside & ((x < 48) | (x > 176) | (y < 48)
                                                          | (y > 176))] ** 2))))
    ds, inside, rms_in, rms_out = out["accurate"]
    fl = ds.flags.values
    assert np.all(fl[inside] & FLAG_NO_SIGNAL) and np.all(fl[inside] & FLAG_REPLACED)
    assert np.isfinite(ds.u.values).all() and np.isfinite(ds.v.values).all()
    # filled from the uniform flow around it, not measured from noise: measured 0.51 px
    # (the error of the half-seeded windows around the patch, which the fill extends:
    # 0.2-0.5 px, in the control too) against 5.5 px of random vectors in the control;
    # 0.71 px since the sparse-window arbitration (CorrelationConfig.sparse_window: the
    # half-seeded windows at the patch's border are judged, and their larger windows
    # reach into the patch; 1.74 px when the windows without signal were judged too)
    assert rms_in < 0.8 < 2.0 < out["control"][2], (rms_in, out["control"][2])
    assert rms_out <= 1.05 * out["control"][3] + 1e-3
    assert "no_signal" in ds.flags.attrs["flag_meanings"]


def test_validate_no_signal_left_out_of_neighbourhoods():
    # a junk vector without signal next to a valid one: flagged, replaced by the mean of
    # its valid neighbours, and no neighbour's median test sees it
    u = np.full((5, 5), 1.0)
    v = np.zeros((5, 5))
    u[2, 2] = 40.0
    ns = np.zeros((5, 5), bool)
    ns[2, 2] = True
    cfg = ValidationConfig(threshold=2.0)
    uu, vv, flags = validate(u, v, np.zeros((5, 5), bool), cfg, no_signal=ns)
    assert flags[2, 2] == FLAG_NO_SIGNAL | FLAG_REPLACED and uu[2, 2] == pytest.approx(1.0)
    assert np.all(flags[~ns] == 0) and rejected(flags)[2, 2]
    # with 'none' replacement: NaN (nothing was measured), never the junk or a zero
    uu, vv, flags = validate(u, v, np.zeros((5, 5), bool), cfg.replace(replacement="none"),
                             no_signal=ns)
    assert np.isnan(uu[2, 2]) and flags[2, 2] & FLAG_NO_SIGNAL
    # no second-peak substitution for a window without signal
    alt = (np.full((5, 5), 1.0), np.zeros((5, 5)))
    _, _, flags = validate(u, v, np.zeros((5, 5), bool), cfg.replace(substitute_peaks=1),
                           alternatives=[alt], no_signal=ns)
    assert flags[2, 2] == FLAG_NO_SIGNAL | FLAG_REPLACED


def test_flag_meaning_and_config():
    assert FLAG_MEANINGS[int(FLAG_NO_SIGNAL)] == "no_signal"
    assert pairs_cl.preset("accurate").validation.signal_min == 1.25
    assert ValidationConfig(signal_min=2).signal_min == 2.0
    for bad in (0, -1, "x"):
        with pytest.raises(ConfigError, match="signal_min"):
            ValidationConfig(signal_min=bad)


def test_mark_no_signal_fills_from_valid_vectors_only():
    # the final field: a block without signal (one of its vectors had been substituted by
    # a second peak in the pass, one replaced from junk neighbours) is filled from the
    # valid vectors around it, never from itself; 'none' leaves NaN
    u = np.full((7, 7), 2.0)
    v = np.full((7, 7), -1.0)
    u[2:5, 2:5] = 30.0
    flags = np.zeros((7, 7), np.uint8)
    flags[3, 3] = FLAG_SUBSTITUTED
    flags[2, 2] = FLAG_MEDIAN | FLAG_REPLACED
    ns = np.zeros((7, 7), bool)
    ns[2:5, 2:5] = True
    cfg = ValidationConfig(replacement="weighted")
    uu, vv, ff = mark_no_signal(u, v, flags, ns, cfg)
    assert np.allclose(uu, 2.0) and np.allclose(vv, -1.0)
    assert np.all(ff[ns] & FLAG_NO_SIGNAL) and np.all(ff[ns] & FLAG_REPLACED)
    assert np.all(ff[~ns] == 0) and rejected(ff)[3, 3]
    uu, vv, ff = mark_no_signal(u, v, flags, ns, cfg.replace(replacement="none"))
    assert np.all(np.isnan(uu[ns])) and np.all(uu[~ns] == 2.0)
    # the control: without the mark, the block keeps its 30 px
    uu, _, _ = mark_no_signal(u, v, flags, np.zeros((7, 7), bool), cfg)
    assert uu[3, 3] == 30.0
