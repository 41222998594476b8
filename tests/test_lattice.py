"""Noise estimates of quantised frames (pairs_cl.lattice, used by pairs_cl.texture and
pairs_cl.seeding): they follow the noise, not the camera's gain or the frames' scaling."""

import numpy as np
import pytest

from pairs_cl import seeding
from pairs_cl.lattice import lattice_median, quantum
from pairs_cl.texture import binned, noise_floor

STDS = (0.8, 1.0, 1.3, 1.7, 2.5)


def _quantised_noise(std, seed=0, shape=(512, 512)):
    rng = np.random.default_rng(seed)
    return np.rint(300.0 + std * rng.standard_normal(shape)).astype(np.uint16)


def _true(std):
    # rounding adds a uniform error of variance 1/12 grey level^2 (std >= 0.8: the
    # rounding error is nearly independent of the noise)
    return np.sqrt(std * std + 1.0 / 12.0)


def _plain_floor(frame):
    # the estimate before pairs_cl.lattice: the plain median of |HH| / 0.6745
    hh = binned(frame)[1]
    return float(np.median(np.abs(hh[::2, ::2]))) / 0.6745


@pytest.mark.parametrize("std", STDS)
def test_noise_floor_of_quantised_noise(std):
    # 32 768 coefficients: the median's sampling spread is ~0.7 %, the bin interpolation's
    # bias at 0.8 grey level ~2 % (measured 0.868 for 0.850): 4 % holds every level
    assert noise_floor(_quantised_noise(std)) == pytest.approx(_true(std), rel=0.04)


def test_plain_median_of_quantised_noise_jumps():
    # the control: the plain median lands on multiples of 0.74 grey level, 12-29 % off
    errs = [abs(_plain_floor(_quantised_noise(s)) / _true(s) - 1.0) for s in STDS]
    assert max(errs) > 0.2 and sum(e > 0.04 for e in errs) >= 3


def test_noise_floor_ignores_scaling():
    # the same frame shifted to the top bits of 16 (x16) or as float DN / 4095: the same
    # floor in grey levels (a 12-bit camera's three usual file formats)
    f = _quantised_noise(1.3, seed=3)
    n = noise_floor(f)
    assert quantum(f) == 1.0 and quantum(f * np.uint16(16)) == 16.0
    assert noise_floor(f * np.uint16(16)) / 16.0 == pytest.approx(n, rel=1e-6)
    assert noise_floor((f / 4095.0).astype(np.float32)) * 4095.0 == pytest.approx(n, rel=1e-3)
    # continuous values lie on no lattice: the plain median
    g = np.random.default_rng(1).standard_normal((256, 256)).astype(np.float32)
    assert quantum(g) == 0.0
    a = np.abs(g).ravel()
    assert lattice_median(a, quantum(g)) == pytest.approx(float(np.median(a)))


def test_lattice_median_interpolates_in_its_bin():
    # values 0, 1, 1, 2 (step 1): the median 1 interpolated in its bin 0.5 .. 1.5: half
    # the values (2) are below 1 ... 1 of them in bin 0, so (2 - 1) / 2 of the bin
    assert lattice_median(np.array([0.0, 1.0, 1.0, 2.0]), 1.0) == pytest.approx(1.0)
    assert lattice_median(np.array([0.0, 1.0, 1.0, 1.0]), 1.0) == pytest.approx(0.5 + 1 / 3)


@pytest.mark.parametrize("std", (1.0, 1.7, 2.5))
def test_seeding_noise_of_quantised_noise(std):
    f = _quantised_noise(std, seed=5, shape=(1024, 1024))
    est = seeding._noise_std(f.astype(np.float32), quantum(f))
    # 65 000 differences: ~1 % spread; the interpolation's bias below 3 %
    assert est == pytest.approx(_true(std), rel=0.04)


def test_seeding_noise_plain_mad_jumps():
    # the control: the plain MAD (q = 0) of integer differences is a multiple of 1.05 grey
    # levels: 2.10 for noise of 1.72 (+22 %), 2.10 or 3.15 for 2.52
    for std in (1.7, 2.5):
        f = _quantised_noise(std, seed=5, shape=(1024, 1024))
        plain = seeding._noise_std(f.astype(np.float32))
        assert abs(plain / _true(std) - 1.0) > 0.1
