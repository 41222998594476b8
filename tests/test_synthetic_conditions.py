"""The hard conditions of the generator are what they claim (noise, loss, density, ...)."""

import dataclasses

import numpy as np
import pytest

from pairs_cl import synthetic
from pairs_cl.errors import InputError


def _quiet(spec, **changes):
    """``spec`` without noise and background, unquantised: the particles alone."""
    return dataclasses.replace(spec, noise=0.0, background=0.0, bit_depth=0, **changes)


def test_every_condition_renders_seeded_with_its_truth():
    for name in synthetic.condition_names():
        a = synthetic.condition_pair(name, (96, 128), seed=3)
        b = synthetic.condition_pair(name, (96, 128), seed=3)
        assert a.frame_a.shape == (96, 128)
        assert np.array_equal(a.frame_a, b.frame_a) and np.array_equal(a.frame_b, b.frame_b)
        u, v = a.truth([10.0, 50.0], [20.0, 40.0])
        assert np.all(np.isfinite(u)) and np.all(np.isfinite(v))
    with pytest.raises(InputError, match="unknown synthetic condition 'nope'"):
        synthetic.condition_pair("nope")


def test_plain_spec_pairs_are_unchanged_by_the_new_options():
    # the options draw random numbers only when on: default pairs stay bit-identical to
    # the same spec with every new option explicitly off
    field = synthetic.Uniform(1.5, -0.5)
    a = synthetic.make_pair((64, 64), field, seed=7)
    b = synthetic.make_pair((64, 64), field, synthetic.ParticleImageSpec(
        pair_loss=0.0, intensity_spread=0.0, illumination=0.0, specks=0.0), seed=7)
    assert np.array_equal(a.frame_a, b.frame_a) and np.array_equal(a.frame_b, b.frame_b)


@pytest.mark.parametrize("snr", [20, 10, 5])
def test_snr_is_particle_peak_over_noise_std(snr):
    # the noise is drawn last, so the same seed without noise gives the same particles:
    # the difference is the noise alone (clipped at 0 and 1 where it reaches there)
    cond = synthetic.CONDITIONS[f"snr-{snr}"]
    spec = dataclasses.replace(cond.spec((256, 256)), bit_depth=0)
    noisy = synthetic.make_pair((256, 256), cond.field((256, 256)), spec, seed=1)
    clean = synthetic.make_pair((256, 256), cond.field((256, 256)),
                                dataclasses.replace(spec, noise=0.0), seed=1)
    std = np.std(noisy.frame_a.astype(float) - clean.frame_a)
    # 65536 samples: the std is known to 0.3 %; clipping at 0 (3 std away) removes < 1 %
    assert spec.snr == pytest.approx(snr)
    assert spec.peak_intensity / std == pytest.approx(snr, rel=0.02)


@pytest.mark.parametrize("loss", [10, 25, 40])
def test_pair_loss_is_the_share_of_unpaired_particles(loss):
    # frames of independent particles S + P_A and S + P_B (S shared): their correlation
    # coefficient is var(S) / var(A) = 1 - loss, on a 512x512 pair at 0.02 particles/px
    spec = _quiet(synthetic.CONDITIONS[f"loss-{loss}"].spec(), density=0.02)
    p = synthetic.make_pair((512, 512), synthetic.Uniform(0.0, 0.0), spec, seed=2)
    r = np.corrcoef(p.frame_a.ravel(), p.frame_b.ravel())[0, 1]
    # ~5200 particles: the estimate's spread is ~0.01; frame-B-only particles keep density
    assert r == pytest.approx(1 - loss / 100, abs=0.025)
    assert p.frame_b.sum() == pytest.approx(p.frame_a.sum(), rel=0.03)


def test_no_loss_control_correlates_fully():
    spec = _quiet(synthetic.CONDITIONS["clean"].spec(), density=0.02)
    p = synthetic.make_pair((256, 256), synthetic.Uniform(0.0, 0.0), spec, seed=2)
    assert np.corrcoef(p.frame_a.ravel(), p.frame_b.ravel())[0, 1] == pytest.approx(1.0, abs=1e-9)


@pytest.mark.parametrize("name,ppp", [("density-0.005", 0.005), ("density-0.01", 0.01),
                                      ("density-0.15", 0.15)])
def test_density_is_particles_per_pixel(name, ppp):
    # each particle carries peak * 2 pi sigma^2 of light; the seeding extends past the
    # edges, so the light inside the frame counts density * area particles on average
    cond = synthetic.CONDITIONS[name]
    spec = _quiet(cond.spec())
    p = synthetic.make_pair((512, 512), cond.field((512, 512)), spec, seed=4)
    sigma = spec.diameter / 4
    count = p.frame_a.astype(float).sum() / (spec.peak_intensity * 2 * np.pi * sigma**2)
    # Poisson: at 0.005 ppp, 1311 +- 36 particles; 4 sigma is 11 %
    assert count / (512 * 512) == pytest.approx(ppp, rel=4 / np.sqrt(ppp * 512 * 512))


def test_diameter_conditions_set_the_particle_size():
    for d in (1.0, 1.2, 5.0):
        assert synthetic.CONDITIONS[f"diameter-{d:g}"].spec().diameter == d


def test_saturation_clips_a_share_of_the_particles():
    p = synthetic.condition_pair("saturated-8bit", (256, 256), seed=1)
    assert p.frame_a.dtype == np.uint8
    saturated = np.mean(p.frame_a == 255)
    # ~3300 particles, about half of which have a saturated centre pixel (or more)
    assert 0.01 < saturated < 0.2
    clean = synthetic.condition_pair("clean", (256, 256), seed=1)
    assert np.mean(clean.frame_a == 65535) < 0.1 * saturated


def test_wall_glare_is_static_and_the_solid_is_unseeded():
    shape = (256, 256)
    cond = synthetic.CONDITIONS["wall-glare"]
    p = cond.pair(shape, seed=5)
    wall = cond.spec(shape).wall_y
    assert p.fluid.shape == shape
    assert not p.fluid[int(wall) + 1:].any() and p.fluid[:int(wall)].all()
    a, b = p.frame_a.astype(float) / 65535, p.frame_b.astype(float) / 65535
    solid = slice(int(wall) + 5, None)
    # the solid: glare (0.3) plus background (0.02), no particles: only noise (0.005)
    assert np.mean(a[solid]) == pytest.approx(0.32, abs=0.01)
    assert np.std(a[solid] - b[solid]) == pytest.approx(0.005 * np.sqrt(2), rel=0.1)
    # the reflection line on the wall saturates in both frames
    assert a[int(wall)].min() > 0.99 and b[int(wall)].min() > 0.99
    # the boundary layer: no motion in the solid, 6 px far from the wall
    assert p.truth(10.0, wall + 3)[0] == 0
    assert p.truth(10.0, 10.0)[0] == pytest.approx(6.0, rel=0.01)
    assert p.fluid_at([0, 0], [10.0, wall + 1]).tolist() == [True, False]


def test_uneven_illumination_moves_between_frames():
    shape = (256, 256)
    cond = synthetic.CONDITIONS["uneven-illumination"]
    p = synthetic.make_pair(shape, synthetic.Uniform(), _quiet(cond.spec(shape)), seed=6)
    a, b = p.frame_a, p.frame_b
    top, bottom = slice(0, 64), slice(192, 256)
    # frame A's beam is centred at 0.4 h, B's at 0.6 h: A is brighter at the top
    assert a[top].sum() / a[bottom].sum() > 1.3 and b[bottom].sum() / b[top].sum() > 1.3


def test_specks_are_the_same_in_both_frames():
    shape = (128, 128)
    cond = synthetic.CONDITIONS["specks"]
    # faint particles: a speck on a particle stays below full scale (no clipping)
    spec = _quiet(cond.spec(shape), peak_intensity=0.1)
    with_ = synthetic.make_pair(shape, synthetic.Uniform(2.0, 1.0), spec, seed=8)
    without = synthetic.make_pair(shape, synthetic.Uniform(2.0, 1.0),
                                  dataclasses.replace(spec, specks=0.0), seed=8)
    da = with_.frame_a - without.frame_a
    db = with_.frame_b - without.frame_b
    assert np.allclose(da, db, atol=1e-6)
    n = da.sum() / (spec.speck_intensity * 2 * np.pi * 0.75**2)
    assert n == pytest.approx(0.002 * 128 * 128, rel=4 / np.sqrt(0.002 * 128 * 128))


def test_spec_options_are_checked():
    for bad in ({"pair_loss": 1.5}, {"intensity_spread": 1.0}, {"illumination": -0.1},
                {"glare": 0.2}, {"specks": -1.0}):
        with pytest.raises(InputError, match="ParticleImageSpec"):
            synthetic.ParticleImageSpec(**bad)
