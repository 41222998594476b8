"""The stationary light of one pair (pairs_cl.stationary): found, taken away, left alone."""

import numpy as np
import pytest

import pairs_cl
from pairs_cl import ConfigError
from pairs_cl.preprocess import PreprocessConfig, apply_pair
from pairs_cl.stationary import remove_stationary, stationary_light
from pairs_cl.synthetic import ParticleImageSpec, Uniform, make_pair

SHAPE = (256, 256)
SHIFT = (3.3, -1.6)
# 16-bit, some noise (0.5 % of full scale), 0.03 particles/px of 2.6 px
SPEC = ParticleImageSpec(density=0.03, diameter=2.6, noise=0.005, background=0.02,
                         bit_depth=16)
BAND = 40000.0  # peak of the band, grey levels (0.6 of full scale)


def _band(shape=SHAPE, row=0.6):
    """A reflection band along x (1/e^2 half-width 4 px, wavy by +-3 px), as
    tests/independent_render.py draws it."""
    h, w = shape
    yy = np.arange(h, dtype=np.float64)[:, None]
    xx = np.arange(w, dtype=np.float64)[None, :]
    centre = row * h + 3.0 * np.sin(2 * np.pi * xx / (0.8 * w))
    return BAND * np.exp(-2.0 * ((yy - centre) / 4.0) ** 2)


def _distance(shape=SHAPE, row=0.6):
    """Distance in y of every pixel from the band's centre line."""
    h, w = shape
    yy = np.arange(h, dtype=np.float64)[:, None]
    xx = np.arange(w, dtype=np.float64)[None, :]
    return np.abs(yy - (row * h + 3.0 * np.sin(2 * np.pi * xx / (0.8 * w))))


def _pair(field=None, band=None, seed=3):
    p = make_pair(SHAPE, field or Uniform(*SHIFT), SPEC, seed=seed)
    a, b = p.frame_a.astype(np.float32), p.frame_b.astype(np.float32)
    if band is not None:
        band = np.rint(band).astype(np.float32)  # whole grey levels, as a camera gives
        a, b = a + band, b + band
    return a, b


def test_the_band_is_found_and_taken_away():
    band = _band()
    a, b = _pair(band=band)
    found = stationary_light(a, b)
    assert found.light is not None
    inside = band > 0.1 * BAND
    # the band is found where it is: the light it left is within 3 % of its peak there
    # (the rest: the noise's min of two frames, the chance overlaps the opening leaves,
    # and the flanks under the threshold; 1.1 % measured)
    assert np.sqrt(np.mean((found.light - band)[inside] ** 2)) < 0.03 * BAND
    # and nothing away from it: the threshold (1.5 % of the peak here) is crossed 5.8 px
    # from the band's centre; the opening along y keeps the minimum itself up to L - 1 =
    # 14 px beyond, where the band is steeper than the noise; the region grows by 2 px:
    # no light over 5.8 + 14 + 2 = 21.8 px from the centre
    assert np.all(found.light[_distance() > 21.8] == 0)
    assert 0.04 < found.share < 0.1  # measured 7.1 %
    a2, b2, _ = remove_stationary(a, b)
    # control: the raw pixel-wise minimum keeps the particle overlaps on the band; the
    # opening does not (they would be subtracted from both frames, taking signal away)
    m = np.minimum(a, b)
    floor = np.median(m)
    raw = np.sqrt(np.mean(((m - floor) - band)[inside] ** 2))
    kept = np.sqrt(np.mean((found.light - band)[inside] ** 2))
    assert kept < 0.5 * raw
    # nothing is clipped: a frame minus the light is at least the floor
    assert a2.min() >= 0.0 and b2.min() >= 0.0


def test_a_clean_pair_is_left_unchanged():
    a, b = _pair()
    found = stationary_light(a, b)
    assert found.light is None and found.share == 0.0
    a2, b2, _ = remove_stationary(a, b)
    assert a2 is a and b2 is b  # the very arrays: nothing changed
    # control: the same particles with the band are changed
    band = _band()
    assert stationary_light(a + band.astype(np.float32), b + band.astype(np.float32)
                            ).light is not None


def _stagnant(x, y):
    """The uniform shift outside a 96 px square, no motion inside it."""
    inside = (np.abs(x - 128) < 48) & (np.abs(y - 128) < 48)
    return np.where(inside, 0.0, SHIFT[0]), np.where(inside, 0.0, SHIFT[1])


def test_a_seeded_stagnant_region_is_not_taken_for_stationary_light():
    # its particles are the same in both frames (A = B there but for the noise): the
    # opening drops particle images, so nothing is found and its zero vectors stay
    a, b = _pair(field=_stagnant)
    assert np.corrcoef(a[96:160, 96:160].ravel(), b[96:160, 96:160].ravel())[0, 1] > 0.9
    assert stationary_light(a, b).light is None
    # control: a band across the same pair is found
    band = _band(row=0.85)
    assert stationary_light(a + band.astype(np.float32), b + band.astype(np.float32)
                            ).light is not None


def _errors(cfg, a, b):
    ds = pairs_cl.Engine(cfg, backend="numpy").process(a, b)
    y, x = np.meshgrid(ds.y.values, ds.x.values, indexing="ij")
    near = np.abs(y - 0.6 * SHAPE[0]) < 24  # the vectors on and near the band
    err = np.hypot(ds.u.values - SHIFT[0], ds.v.values - SHIFT[1])
    return float(np.sqrt(np.mean(err[near] ** 2))), ds


def test_the_engine_takes_the_band_away_with_stationary_auto():
    base = pairs_cl.preset("standard")
    a, b = _pair(band=_band())
    kept, _ = _errors(base.replace(preprocess=PreprocessConfig(stationary="none")), a, b)
    taken, ds = _errors(base.replace(preprocess=PreprocessConfig(stationary="auto")), a, b)
    # measured 0.50 px with the band kept (its zero-displacement peak wins windows on it)
    # and 0.023 px with it taken away (the numpy backend, 'standard')
    assert kept > 0.3  # control: the band does pull the vectors
    assert taken < 0.06
    assert 0.04 < ds.attrs["stationary_share"] < 0.1  # the band's rows, as found above
    assert "stationary_share" not in _errors(base, a, b)[1].attrs  # off: not reported
    assert '"stationary": "auto"' in ds.attrs["config"]


def test_preprocess_apply_pair_leaves_the_light_to_the_engine():
    # per-frame pre-processing does not take the pair's light (the engine does, after it)
    a, b = _pair(band=_band())
    got = apply_pair(a, b, PreprocessConfig(stationary="auto"))
    np.testing.assert_array_equal(got[0], a)
    assert PreprocessConfig(stationary="auto").is_identity


def test_the_light_is_whole_grey_levels_on_integer_frames():
    # so that the frames keep their lattice of grey levels (noise floors of
    # pairs_cl.lattice); control: float frames of fractional levels keep fractions
    a, b = _pair(band=_band())
    light = stationary_light(a, b).light
    assert np.all(light == np.floor(light))
    frac = stationary_light(a + 0.25, b + 0.5).light
    assert not np.all(frac == np.floor(frac))


def test_the_option_is_validated_and_serialised():
    cfg = PreprocessConfig(stationary="AUTO")
    assert cfg.stationary == "auto"
    assert PreprocessConfig.from_dict(cfg.to_dict()) == cfg
    assert PreprocessConfig().stationary == "none"
    with pytest.raises(ConfigError, match=r"PreprocessConfig\.stationary must be one of "
                                          r"'none', 'auto'"):
        PreprocessConfig(stationary="min")


def test_both_backends_get_the_same_frames(runtime):
    # host-side: the OpenCL and the numpy backends see the same treated frames, so their
    # fields agree to the backends' float32 agreement (tests/test_engine.py: 2e-3 px)
    cfg = pairs_cl.preset("standard").replace(preprocess=PreprocessConfig(stationary="auto"))
    a, b = _pair(band=_band())
    cl = pairs_cl.Engine(cfg, runtime=runtime).process(a, b)
    ref = pairs_cl.Engine(cfg, backend="numpy").process(a, b)
    assert np.max(np.abs(cl.u.values - ref.u.values)) < 2e-3
    assert np.max(np.abs(cl.v.values - ref.v.values)) < 2e-3
    # control: the band is gone on OpenCL too (0.5 px near it when kept)
    near = np.abs(cl.y.values - 0.6 * SHAPE[0]) < 24
    err = np.hypot(cl.u.values - SHIFT[0], cl.v.values - SHIFT[1])[near]
    assert np.sqrt(np.mean(err ** 2)) < 0.06


def test_a_lit_solid_is_left_as_it_is():
    # a wall: the lower 56 rows a lit solid without particles (its light 0.3 of full
    # scale, textured along x), the fluid above glowing next to it: a region 32-40 px
    # thick on average, over THICK: left (its vectors read ~0 with the light and noise
    # without it: mask it)
    a, b = _pair()
    yy, xx = np.mgrid[: SHAPE[0], : SHAPE[1]]
    wall = 200
    glow = np.where(yy >= wall, 20000.0 * (0.8 + 0.2 * np.sin(xx / 5.0)),
                    20000.0 * np.exp(-(wall - yy) / 12.0))
    glow = np.rint(glow).astype(np.float32)
    solid_a = np.where(yy >= wall, glow + (a - np.median(a)) * 0.1, a + glow)
    solid_b = np.where(yy >= wall, glow + (b - np.median(b)) * 0.1, b + glow)
    found = stationary_light(np.rint(solid_a), np.rint(solid_b))
    assert found.light is None
    # control: with the thickness allowed up to 40 px it is found (19 % of the frame)
    assert stationary_light(np.rint(solid_a), np.rint(solid_b), thick=40.0).light is not None


def test_accurate_takes_the_stationary_light_and_the_other_presets_do_not():
    assert pairs_cl.preset("accurate").preprocess.stationary == "auto"
    others = set(pairs_cl.preset_names()) - {"accurate"}
    assert {pairs_cl.preset(n).preprocess.stationary for n in others} == {"none"}


def test_a_band_whose_shot_noise_drowns_the_particles_is_left():
    # the band's own noise (independent in A and B, 8000 grey levels at its peak) over
    # particle images of ~1300: the spread of A - B on it is ~12x that elsewhere, over
    # SHOT (5): taking the band would leave noise whose random vectors are worse than the
    # zeros (the independent renderer at SNR 4: 0.72 -> 1.40 px)
    faint = ParticleImageSpec(density=0.03, diameter=2.6, peak_intensity=0.02, noise=0.005,
                              background=0.02, bit_depth=16)
    p = make_pair(SHAPE, Uniform(*SHIFT), faint, seed=3)
    band = np.rint(_band()).astype(np.float32)
    rng = np.random.default_rng(0)
    noisy = [np.rint(f.astype(np.float32) + band
                     + 8000.0 * np.sqrt(band / BAND) * rng.standard_normal(SHAPE))
             for f in (p.frame_a, p.frame_b)]
    noisy = [np.clip(f, 0, None).astype(np.float32) for f in noisy]
    assert stationary_light(*noisy).light is None
    assert stationary_light(*noisy, move=None).light is None  # by this rule alone
    # control: without the shot-noise rule (and the motion rule, which the band's noise
    # in the opened frames fails too) the band is found
    assert stationary_light(*noisy, shot=None, move=None).light is not None


def test_the_numpy_filters_are_scipys():
    # the running min / max (by doubling) and the 3x3 median are scipy.ndimage's with
    # mode 'nearest', exactly; control: a window one sample shorter is not
    from scipy import ndimage

    from pairs_cl.stationary import _median3, _running

    x = np.random.default_rng(1).normal(size=(37, 53)).astype(np.float32)
    for length in (3, 7, 15, 31):
        for axis, size in ((1, (1, length)), (0, (length, 1))):
            want = ndimage.minimum_filter(x, size=size, mode="nearest")
            assert np.array_equal(_running(x, length, axis, np.minimum), want)
            want = ndimage.maximum_filter(x, size=size, mode="nearest")
            assert np.array_equal(_running(x, length, axis, np.maximum), want)
    assert not np.array_equal(_running(x, 13, 1, np.minimum),
                              ndimage.minimum_filter(x, size=(1, 15), mode="nearest"))
    g = x[:9, :11]
    assert np.array_equal(_median3(g), ndimage.median_filter(g, size=3, mode="nearest"))


def _filament(half_width, shift=(0.0, 0.0), row=0.6, peak=BAND):
    """A bright filament along x (a streak of foam; 1/e^2 half-width ``half_width`` px,
    wavy by +-3 px), textured along it (eight harmonics of 64 px) and across it (a 11 px
    oblique ripple), drawn shifted by ``shift`` (x, y) px: advected with the flow."""
    h, w = SHAPE
    yy = np.arange(h, dtype=np.float64)[:, None] - shift[1]
    xx = np.arange(w, dtype=np.float64)[None, :] - shift[0]
    phases = np.random.default_rng(5).uniform(0, 2 * np.pi, 8)
    tex = 1.0 + sum(0.25 / np.sqrt(k) * np.sin(2 * np.pi * k * xx / 64.0 + phases[k - 1])
                    for k in range(1, 9))
    ripple = 1.0 + 0.2 * np.sin(2 * np.pi * (xx + 2 * yy) / 11.0)
    centre = row * h + 3.0 * np.sin(2 * np.pi * xx / (0.8 * w))
    light = peak * np.clip(tex, 0.2, None) * ripple * np.exp(-2.0 * ((yy - centre)
                                                                      / half_width) ** 2)
    return np.rint(light).astype(np.float32)


@pytest.mark.parametrize("half_width", [4.0, 8.0])
def test_a_bright_filament_moving_with_the_flow_is_left(half_width):
    # light that moves keeps most of itself in min(A, B) and passes the rules of shape
    # and noise; taken away from both frames it leaves its two flanks, which correlate at
    # neither zero nor the flow (the reviewer's case: 'accurate' near it 0.005 -> 0.110
    # px).  Opened A against opened B is best near the flow's (2, -2) px here: left.
    a, b = _pair()
    a, b = a + _filament(half_width), b + _filament(half_width, SHIFT)
    assert stationary_light(a, b).light is None
    # control: without the motion rule it is found (7.1 % / 12.4 % of the frame), as before
    found = stationary_light(a, b, move=None)
    assert found.light is not None and found.share > 0.05
    # control: the same filament standing still is taken
    still = _filament(half_width)
    a0, b0 = _pair()
    assert stationary_light(a0 + still, b0 + still).light is not None


def test_the_engine_leaves_a_moving_filament_to_the_correlation():
    # the filament moves with the flow, so its light is signal: 'auto' leaves the frames
    # as they are and measures as 'none' near it (0.018 px, numpy backend, 'standard';
    # 2x margin); the frames with it taken away, as before the motion rule: 0.20 px
    base = pairs_cl.preset("standard")
    a, b = _pair()
    a, b = a + _filament(4.0), b + _filament(4.0, SHIFT)
    taken, ds = _errors(base.replace(preprocess=PreprocessConfig(stationary="auto")), a, b)
    assert taken < 0.04
    assert ds.attrs["stationary_share"] == 0.0
    a2, b2, found = remove_stationary(a, b, move=None)
    assert found.light is not None
    before, _ = _errors(base, a2, b2)
    assert before > 2 * taken + 0.05  # control: taking it away does hurt


def test_masked_pixels_join_no_region():
    # a band under the user's mask is not the fluid's light: nothing is found
    band = _band()
    a, b = _pair(band=band)
    masked = _distance() < 24
    assert stationary_light(a, b, masked=masked).light is None
    assert stationary_light(a, b).light is not None  # control: unmasked, it is found
    # a mask over part of it: what is found is outside the mask only
    part = np.zeros(SHAPE, bool)
    part[:, :64] = True
    found = stationary_light(a, b, masked=part)
    assert found.light is not None and not found.light[part].any()
    assert found.light[:, 64:].any()


def test_masked_pixels_are_left_out_of_the_spread_outside():
    # the shot-noise band of the test above with a masked, noisy lit solid (A - B spread
    # 40x the fluid's over a quarter of the frame): counted outside, the solid's noise
    # would raise the spread there and let the band pass SHOT; masked, it does not
    faint = ParticleImageSpec(density=0.03, diameter=2.6, peak_intensity=0.02, noise=0.005,
                              background=0.02, bit_depth=16)
    p = make_pair(SHAPE, Uniform(*SHIFT), faint, seed=3)
    band = np.rint(_band()).astype(np.float32)
    rng = np.random.default_rng(0)
    solid = np.zeros(SHAPE, bool)
    solid[:64, :] = True
    frames = []
    for f in (p.frame_a, p.frame_b):
        g = f.astype(np.float32) + band + 8000.0 * np.sqrt(band / BAND) * rng.standard_normal(
            SHAPE)
        g[solid] += 20000.0 + 8000.0 * rng.standard_normal(int(solid.sum()))
        frames.append(np.clip(np.rint(g), 0, None).astype(np.float32))
    assert stationary_light(*frames, masked=solid, move=None).light is None
    # control: with the solid counted outside, the band passes the shot-noise rule
    assert stationary_light(*frames, move=None).light is not None


def test_the_engine_passes_the_mask_to_the_estimate():
    base = pairs_cl.preset("standard").replace(preprocess=PreprocessConfig(stationary="auto"))
    a, b = _pair(band=_band())
    engine = pairs_cl.Engine(base, backend="numpy")
    assert engine.process(a, b, mask=_distance() < 24).attrs["stationary_share"] == 0.0
    assert engine.process(a, b).attrs["stationary_share"] > 0.04  # control


def test_the_coarse_reach_check_never_drops_a_region_scipy_would_reach():
    """``_blocks_reach`` (numpy only) is a necessary condition: wherever scipy's 8-connected
    labels give a region reaching ``extent`` px, it says True; random masks of 0.5-40 %
    pixels, a third with a random-walk line across, extents 8-160 px."""
    from scipy import ndimage

    from pairs_cl.stationary import _blocks_reach

    rng = np.random.default_rng(0)
    reached = dropped = spared = 0
    for t in range(200):
        h, w = (int(v) for v in rng.integers(20, 260, 2))
        above = rng.random((h, w)) < rng.uniform(0.005, 0.4)
        if t % 3 == 0:
            y = int(rng.integers(0, h))
            for x in range(w):
                y = int(np.clip(y + rng.integers(-1, 2), 0, h - 1))
                above[y, x] = True
        extent = int(rng.integers(8, 160))
        labels, _ = ndimage.label(above, structure=np.ones((3, 3), bool))
        reach = max((max(s[0].stop - s[0].start, s[1].stop - s[1].start)
                     for s in ndimage.find_objects(labels) if s), default=0)
        says = _blocks_reach(above, extent)
        reached += reach >= extent
        dropped += reach >= extent and not says
        spared += reach < extent and not says
    assert reached > 30 and dropped == 0
    # and it does spare the labels (15 of the 200 here): the control that it is not always True
    assert spared >= 10


_CLEAN = """
import json, sys
import numpy as np
from pairs_cl import synthetic, stationary
p = synthetic.condition_pair("clean", (1024, 1024), seed=1)
if {force!r}:
    stationary._blocks_reach = lambda *a, **k: True
a, b = (np.asarray(f, np.float32) for f in (p.frame_a, p.frame_b))
r = stationary.stationary_light(a, b)
print(json.dumps([r.light is None, "scipy.ndimage" in sys.modules]))
"""


@pytest.mark.parametrize("force", [False, True])
def test_a_clean_mpx_pair_needs_no_scipy_labels(force):
    """The clean 1 MPx pair has 1.5 % of its pixels over the threshold, in every column
    (the numpy pre-check passes), in small clusters: the coarse reach check finds none
    can reach 128 px, so nothing is found without importing scipy.ndimage (0.1-0.15 s of
    a fresh process).  Control: with the check forced True, the labels import it (and
    find nothing either)."""
    import json
    import subprocess
    import sys

    res = subprocess.run([sys.executable, "-c", _CLEAN.format(force=force)],
                         capture_output=True, text=True, timeout=180)
    assert res.returncode == 0, res.stderr
    assert json.loads(res.stdout.strip().splitlines()[-1]) == [True, force]
