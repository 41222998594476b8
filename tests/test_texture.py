"""The 'no signal' validation (pairs_cl.texture, ValidationConfig.signal_min, flag 128)."""

import warnings

import numpy as np
import pytest

import pairs_cl
from pairs_cl import preprocess, synthetic, texture
from pairs_cl.config import PreprocessConfig, ValidationConfig
from pairs_cl.errors import ConfigError, QualityWarning
from pairs_cl.texture import SignalMap, noise_floor
from pairs_cl.validation import (
    FLAG_MASKED,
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
    # errs towards a higher floor (the texture is over it: more windows flagged), never
    # below the noise
    p = synthetic.condition_pair("snr-10", (256, 256), seed=3)
    true = p.spec.noise * 65535
    assert true <= noise_floor(p.frame_a) <= 1.4 * true


def test_pure_noise_texture_is_one():
    a, b = _noise((512, 512), 900.0, 25.0, 2), _noise((512, 512), 900.0, 25.0, 3)
    t = SignalMap(a, b).texture(make_grid(a.shape, (32, 32), (8, 8)))
    # accurate's 1.15 is above every window (measured mean 0.970, max 1.085)
    assert 0.9 < np.mean(t) < 1.05 and t.max() < 1.12


def test_smooth_light_is_no_texture():
    # a ramp of light and a constant offset carry no band-pass energy: still noise-like
    yy, xx = np.mgrid[0:256, 0:256]
    ramp = 30.0 * xx + 10.0 * yy
    a = _noise((256, 256), 1000.0, 10.0, 4) + ramp.astype(np.uint16)
    b = _noise((256, 256), 1000.0, 10.0, 5) + ramp.astype(np.uint16)
    t = SignalMap(a, b).texture(make_grid(a.shape, (32, 32), (16, 16)))
    assert t.max() < 1.12  # under accurate's 1.15 (measured 1.064)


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
    assert np.all(t[inside] < 1.15) and np.all(t[outside] > 1.15)
    # the control: the seeded frames as rendered have no window at the noise floor
    assert SignalMap(p.frame_a, p.frame_b).texture(g).min() > 1.15


@pytest.mark.parametrize("backend", ["opencl", "numpy"])
def test_engine_fills_the_patch_from_its_neighbours(runtime, backend):
    p, a, b = _patched_pair()
    acc = pairs_cl.preset("accurate")
    kw = {"runtime": runtime} if backend == "opencl" else {"backend": "numpy"}
    out = {}
    for name, cfg in (("accurate", acc),
                      ("control", acc.replace(validation=acc.validation.replace(
                          signal_min=None, signal_particles=None)))):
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
    assert pairs_cl.preset("accurate").validation.signal_min == 1.15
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


def _half_seeded(shape=(256, 256), cut=128, **spec):
    """A uniform flow (2, 1) px whose frames hold camera noise only (same background and
    noise, no particle image) from row ``cut`` down; the windows wholly below it."""
    kw = {"bit_depth": 16, "noise": 0.005, "background": 0.05, **spec}
    p = synthetic.make_pair(shape, synthetic.Uniform(2.0, 1.0),
                            synthetic.ParticleImageSpec(**kw), seed=3)
    blank = synthetic.make_pair(shape, synthetic.Uniform(2.0, 1.0),
                                synthetic.ParticleImageSpec(**{**kw, "density": 1e-9}), seed=4)
    a, b = p.frame_a.copy(), p.frame_b.copy()
    a[cut:], b[cut:] = blank.frame_a[cut:], blank.frame_b[cut:]
    return a, b


def _process(cfg, a, b, *, mask=None, runtime=None):
    """``cfg``'s result on the numpy backend, or on OpenCL with ``runtime``."""
    kw = {"runtime": runtime} if runtime is not None else {"backend": "numpy"}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", QualityWarning)
        return pairs_cl.Engine(cfg, **kw).process(a, b, mask=mask)


@pytest.mark.parametrize("backend", ["numpy", "opencl"])
def test_no_signal_after_a_highpass(runtime, backend):
    # the texture is measured on the recorded frames (after the geometry only): the
    # high-pass clips the noise's negative half to 0, which shrank the floor's estimate
    # (median |HH|) far more than the band-pass, and the unseeded half read as texture.
    # Measured, both backends: 100 % of the unseeded windows flagged (8.3 % when the
    # SignalMap saw the high-passed frames), their error 0.17 px RMS (3.7 px before)
    a, b = _half_seeded()
    acc = pairs_cl.preset("accurate")
    cfg = acc.replace(preprocess=PreprocessConfig(highpass=4.0))
    ds = _process(cfg, a, b, runtime=runtime if backend == "opencl" else None)
    below = ds.y.values - 16 > 128
    assert np.all(ds.flags.values[below] & FLAG_NO_SIGNAL)
    err = np.hypot(ds.u.values[below] - 2.0, ds.v.values[below] - 1.0)
    assert np.sqrt(np.mean(err ** 2)) < 0.5  # filled from the flow above, not noise
    # the control: the high-passed frames' own texture flags few of those windows
    g = make_grid(a.shape, (32, 32), (8, 8))
    t = SignalMap(*preprocess.apply_pair(a, b, cfg.preprocess)).texture(g)
    assert np.mean(t[g.y - 16 > 128] < acc.validation.signal_min) < 0.5


def test_integer_floor_survives_preprocessing(monkeypatch):
    # 8-bit frames with 0.2 grey level of noise: the floor is the quantisation's,
    # 1/sqrt(12); any pre-processing (here a region of interest of the whole frame) made
    # the frames float32 and the floor 1e-12: none of the unseeded windows was flagged
    a, b = _half_seeded(cut=96, bit_depth=8, noise=0.0008, background=0.04)
    acc = pairs_cl.preset("accurate")
    whole = acc.replace(preprocess=PreprocessConfig(roi=(0, 0, 256, 256)))
    ds = _process(whole, a, b)
    below = ds.y.values - 16 > 96
    assert np.all(ds.flags.values[below] & FLAG_NO_SIGNAL)
    geo = [preprocess.geometry(f, whole.preprocess) for f in (a, b)]
    assert geo[0].dtype == np.uint8
    # the floor: at least the quantisation's 1/sqrt(12) = 0.289 (the lattice median of the
    # Haar coefficients, interpolated within its bin, gives 0.335), never the 1e-12 of a
    # float frame
    assert 1 / np.sqrt(12) <= SignalMap(*geo).noise[0] < 0.4
    # the control: frames whose grey-level lattice is not seen (as the pre-processed
    # float32 frames were before the map took the recorded ones; float32 frames of integer
    # values now keep it through pairs_cl.lattice) lose the floor and the flags
    monkeypatch.setattr(texture, "quantum", lambda frame: 0.0)
    g = make_grid(a.shape, (32, 32), (8, 8))
    t = SignalMap(a.astype(np.float32), b.astype(np.float32)).texture(g)
    assert not np.any(t[g.y - 16 > 96] < acc.validation.signal_min)


def test_noise_floor_leaves_the_mask_out():
    # a rough bright body (static, masked) over the left 150 columns: over the whole frame
    # the median |HH| is the body's, 5224 grey levels against the fluid's 2832, and 54 %
    # of the fluid windows read as without signal; over the unmasked blocks the floor is
    # the fluid's and none does
    spec = synthetic.ParticleImageSpec(density=0.01, noise=0.04, background=0.12)
    p = synthetic.make_pair((256, 256), synthetic.Uniform(1.5, 0.5), spec, seed=3)
    rng = np.random.default_rng(1)
    body = np.clip(rng.normal(0.5, 0.15, (256, 150)) * 65535, 0, 65535).astype(np.uint16)
    a, b = p.frame_a.copy(), p.frame_b.copy()
    a[:, :150] = b[:, :150] = body
    m = np.zeros(a.shape, bool)
    m[:, :150] = True
    fluid_only = SignalMap(p.frame_a, p.frame_b).noise
    assert SignalMap(a, b, masked=m).noise == pytest.approx(fluid_only, rel=0.03)
    ds = _process(pairs_cl.preset("accurate"), a, b, mask=m)
    fluid = (ds.flags.values & FLAG_MASKED) == 0
    assert fluid.sum() > 100 and not np.any(ds.flags.values[fluid] & FLAG_NO_SIGNAL)
    # the control: without the mask the body sets the floor
    assert SignalMap(a, b).noise[0] > 1.5 * fluid_only[0]


def test_no_signal_fills_come_from_the_final_vectors(monkeypatch):
    # the windows at the edge of an unseeded half pass the passes' median test, seed the
    # no-signal fills, and are rejected by the filter's test later; the fills are made
    # again from the filtered field's valid vectors.  Measured fills' error (uniform flow
    # 2, 1): median 0.29 px, max 0.70 (the half-seeded edge windows set it); without the
    # new fill 2.43 / 4.74 (the control)
    a, b = _half_seeded()
    acc = pairs_cl.preset("accurate")

    def fills_error():
        ds = _process(acc, a, b)
        ns = (ds.flags.values & FLAG_NO_SIGNAL) > 0
        assert ns.sum() > 100
        err = np.hypot(ds.u.values - 2.0, ds.v.values - 1.0)[ns]
        return float(np.median(err)), float(err.max())

    med, top = fills_error()
    assert med < 0.6 and top < 1.2, (med, top)
    monkeypatch.setattr(pairs_cl.Engine, "_refill_no_signal",
                        staticmethod(lambda plan, field: None))
    med, top = fills_error()
    assert med > 1.5, (med, top)


def test_a_mostly_unseeded_frame_says_why_it_is_mostly_invalid(runtime):
    # frames seeded in their top quarter only: most windows hold no image signal, so fewer
    # than half of the vectors pass; the warning says so (and how many of the seeded
    # windows passed), not that the frames "barely correlate"
    a, b = _half_seeded(cut=64)
    engine = pairs_cl.Engine("accurate", runtime=runtime)
    with pytest.warns(QualityWarning, match=r"% of the windows hold no image signal .* and "
                                            r"([89]\d|100) % of the others passed"):
        ds = engine.process(a, b)
    assert ds.attrs["mostly_invalid"] == 1 and ds.attrs["no_signal_fraction"] > 0.6
    # control: uncorrelated frames (every window has signal) keep the other reason
    spec = synthetic.ParticleImageSpec(noise=0.005, background=0.05)
    one, two = (synthetic.make_pair((256, 256), synthetic.Uniform(2.0, 1.0), spec, seed=s)
                for s in (8, 9))
    strict = pairs_cl.preset("accurate")  # a 0.3 peak-height minimum: see test_silent_failures
    strict = strict.replace(validation=strict.validation.replace(peak_height_min=0.3))
    with pytest.warns(QualityWarning, match="the frames barely correlate"):
        ds = pairs_cl.Engine(strict, runtime=runtime).process(one.frame_a, two.frame_b)
    assert ds.attrs["no_signal_fraction"] < 0.25


# The particle count (ValidationConfig.signal_particles, texture.particle_blocks): a
# window of low texture holding at least 8 particle images in frames A and B holds a
# signal.  Why: the noise floor of a frame densely seeded with fine particle images is
# the particles' (PIV Challenge 2001 case A: 25.8 grey levels, its vortex core's own
# 2.2), so that a thinned seeding reads as texture under 1.15 although it is measurable.
_DENSE = dict(density=0.3, diameter=1.2, noise=0.004, background=0.01, bit_depth=8,
              peak_intensity=0.5, intensity_spread=0.5)


def _line_noise(shape, rng):
    """uint8 noise of 2 grey levels about 50 plus an offset of 2 grey levels per row."""
    return np.clip(np.round(50 + 2 * rng.standard_normal(shape)
                            + 2 * rng.standard_normal((shape[0], 1))), 0, 255).astype(np.uint8)


def _cored_pair(core, seed=5):
    """256x256 8-bit frames of a uniform flow, densely seeded with fine images (0.3
    particles/px, d 1.2 px; camera noise 1.0 grey level), whose disc of radius 64 px at
    the centre holds: 'sparse' 0.03 particles/px over the same background; 'noise' the
    background and noise only; 'black' zeros; 'clipped' noise of 3 grey levels about 0.5,
    clipped at 0 (a background-subtracted unseeded region); 'line' noise of 2 grey levels
    with row offsets as large (:func:`_line_noise`)."""
    flow = synthetic.Uniform(2.3, -1.4)
    spec = synthetic.ParticleImageSpec(**_DENSE)
    p = synthetic.make_pair((256, 256), flow, spec, seed=seed)
    rng = np.random.default_rng(seed)
    if core == "sparse":
        q = synthetic.make_pair((256, 256), flow,
                                synthetic.ParticleImageSpec(**{**_DENSE, "density": 0.03}),
                                seed=seed + 1)
        ca, cb = q.frame_a, q.frame_b
    elif core == "black":
        ca = cb = np.zeros((256, 256), np.uint8)
    elif core == "line":
        ca, cb = (_line_noise((256, 256), rng) for _ in range(2))
    else:
        level, std = (2.55, 1.02) if core == "noise" else (0.5, 3.0)
        ca, cb = (np.clip(np.round(level + std * rng.standard_normal((256, 256))), 0,
                          255).astype(np.uint8) for _ in range(2))
    yy, xx = np.mgrid[0:256, 0:256]
    inside = np.hypot(yy - 128, xx - 128) < 64
    return np.where(inside, ca, p.frame_a), np.where(inside, cb, p.frame_b)


def _core_windows(g):
    oy, ox = (o.reshape(g.shape) for o in g.origins())
    return np.hypot(oy + 16 - 128, ox + 16 - 128) < 40  # wholly inside the disc


@pytest.mark.parametrize("seed", [5, 6])
def test_thinned_core_of_dense_fine_seeding_holds_a_signal(seed):
    a, b = _cored_pair("sparse", seed)
    g = make_grid(a.shape, (32, 32), (8, 8))
    core = _core_windows(g)
    sm = SignalMap(a, b, particles_min=8)
    # the cause: the floor is the dense seeding's, 12 times the camera's 1.02 grey level
    # (measured 12.4 / 12.7), so the core's 0.03 particles/px read as texture 0.65-1.11
    assert sm.noise[0] > 8 * 1.02
    # the control (the texture alone, the test before the count): every core window flagged
    assert np.all(sm.texture(g)[core] < 1.15)
    # counted: a median of 25 / 21 images per window (at least 16 / 14), none flagged
    assert np.median(sm.particles(g)[core]) > 15
    assert not sm.no_signal(g, 1.15)[core].any()


@pytest.mark.parametrize("core", ["noise", "black", "clipped", "line"])
def test_unseeded_core_of_dense_seeding_stays_flagged(core):
    # the same frames with no particle image in the disc: every core window flagged, by
    # the texture and still with the count (measured: no image counted in any core
    # window; the clipped noise's lower quartile reads as no noise, and its maxima stay
    # under 5 % of the brightest images' height: a median of 22 per window with the
    # engine detector's 2 %; the line noise neither: texture at most 0.30, no image)
    a, b = _cored_pair(core)
    g = make_grid(a.shape, (32, 32), (8, 8))
    inside = _core_windows(g)
    sm = SignalMap(a, b, particles_min=8)
    assert sm.particles(g)[inside].max() <= 2
    assert np.all(sm.no_signal(g, 1.15)[inside])


@pytest.mark.parametrize("kind", ["white-8bit", "white-16bit", "clipped"])
def test_noise_alone_counts_no_particle_images(kind, monkeypatch):
    # frames of noise alone (512x512, every window flagged by the texture): pure white
    # noise (8 and 16 bit), noise of 3 grey levels about 1 clipped at the black level:
    # none counted (no image stands out of the noise by BRIGHT_MIN, measured 4.3 and 7.1),
    # so the flags are the texture's; the control: without that guard the clipped noise's
    # maxima count (its lower quartile reads as no noise: measured up to 36 per window)
    rng = np.random.default_rng(7)
    shape = (512, 512)
    make = {"white-8bit": lambda: _noise(shape, 100, 3.0, int(rng.integers(1 << 30))).astype(
                np.uint8),
            "white-16bit": lambda: _noise(shape, 1000, 20.0, int(rng.integers(1 << 30))),
            "clipped": lambda: np.clip(np.round(1 + 3 * rng.standard_normal(shape)), 0,
                                       255).astype(np.uint8)}[kind]
    a, b = make(), make()
    g = make_grid(shape, (32, 32), (8, 8))
    sm = SignalMap(a, b, particles_min=8)
    assert sm.particles(g).max() == 0
    assert np.all(sm.no_signal(g, 1.15)) and np.all(sm.texture(g) < 1.15)
    if kind == "clipped":
        monkeypatch.setattr(texture, "BRIGHT_MIN", 0.0)
        assert SignalMap(a, b, particles_min=8).particles(g).max() > 8


def test_particle_count_config():
    assert pairs_cl.preset("accurate").validation.signal_particles == 8
    assert ValidationConfig().signal_particles is None
    for bad in (0, -1, 2.5, "x"):
        with pytest.raises(ConfigError, match="signal_particles"):
            ValidationConfig(signal_particles=bad)
    a, b = _cored_pair("sparse")
    with pytest.raises(ValueError, match="particles_min"):
        SignalMap(a, b).particles(make_grid(a.shape, (32, 32), (8, 8)))


def test_engine_measures_the_thinned_core(runtime):
    # the engine with accurate: the thinned core measured (the uniform flow within
    # 0.1 px: measured RMS 0.045 px), not flagged; with the texture alone (the control)
    # every core window flagged and filled (from the uniform flow around: 0.14 px)
    a, b = _cored_pair("sparse")
    acc = pairs_cl.preset("accurate")
    out = {}
    for name, cfg in (("accurate", acc), ("control", acc.replace(
            validation=acc.validation.replace(signal_particles=None)))):
        ds = _process(cfg, a, b, runtime=runtime)
        x, y = np.meshgrid(ds.x.values, ds.y.values)
        core = np.hypot(x - 128, y - 128) < 40
        out[name] = (np.mean((ds.flags.values[core] & FLAG_NO_SIGNAL) > 0),
                     float(np.sqrt(np.mean(np.hypot(ds.u.values - 2.3,
                                                    ds.v.values + 1.4)[core] ** 2))))
    assert out["accurate"][0] == 0 and out["accurate"][1] < 0.1, out
    assert out["control"][0] == 1, out


def test_the_local_noise_leaves_the_masked_pixels_out():
    """A masked body, zero-filled, straddling 16 px cells: its flat pixels pulled the lower
    quartile of those cells' differences down (0.56 grey levels for noise of std 3), so the
    particle count's threshold dropped beside a mask; with the mask the quartile is the
    unmasked pixels' (3.4), the unmasked cells are bit for bit as without it, and the
    wholly masked cells get no estimate (NaN: nothing counted there)."""
    from pairs_cl.texture import local_noise

    rng = np.random.default_rng(1)
    clean = np.rint(100 + 3 * rng.standard_normal((128, 160)))
    masked = np.zeros(clean.shape, bool)
    masked[:, :72] = True  # the edge at x = 72: inside the cells of columns 64-79
    frame = clean.copy()
    frame[masked] = 0
    blind = local_noise(frame, 16)
    seen = local_noise(frame, 16, masked=masked)
    assert np.nanmedian(blind[:, 4]) < 1.0  # the control: the defect, without the mask
    assert 2.6 < np.nanmedian(seen[:, 4]) < 3.8  # noise std 3 (3.18 on the clean frame)
    assert np.array_equal(blind[:, 5:], seen[:, 5:])
    assert np.isnan(seen[:, :4]).all()
