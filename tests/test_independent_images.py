"""``accurate`` on images of an independent renderer (``tests/independent_render.py``).

The presets were tuned on ``pairs_cl.synthetic`` (additive Gaussian noise, point-sampled
spots, pair loss by re-drawing particles).  These cases come from a renderer with its own
physics - particles in a 3-D slab crossing a laser sheet, lognormal image diameters, spots
integrated over pixels of fill factor 0.6, shot + dark + read noise, gain, pedestal,
12-bit quantisation - so that a bound here is not a bound on the generator the method was
fitted to.  ``bench/independent_images.py`` runs the full grid beside OpenPIV and
PaIRS-UniNa.

Every case is 320x320 px; the error is the RMS error-vector length over the vectors at
least 40 px from the border (against the exact Lagrangian displacement of the renderer),
and an outlier is a vector more than 0.5 px off.  Measured (PoCL, 2 cores, seeds 1-4 of
each case; the tests run one seed): see each test.
"""

import warnings

import numpy as np
import pytest
from independent_render import Burgers, Camera, Scene, Seeding, render_pair

import pairs_cl
from pairs_cl import texture
from pairs_cl.errors import QualityWarning
from pairs_cl.windows import make_grid

N = 320
MARGIN = 40
VORTEX = Burgers(centre=(161.3, 157.9), core=40.0, peak=5.0)


def _photons(snr):
    # the photons of a median particle (d 2.6 px, fill factor 0.6: 20 % of them on its
    # peak pixel) for an image SNR (peak e- over the background's sqrt(dark + read^2))
    return snr * np.sqrt(2.0 + 3.0 ** 2) / (0.6 * 0.2012)


@pytest.fixture(scope="module")
def engines(runtime):
    out = {name: pairs_cl.Engine(pairs_cl.preset(name), runtime=runtime)
           for name in ("accurate", "fast")}
    # the 'no signal' threshold at this low-light scene's median texture (1.25-1.27), where
    # an error of the noise floor moves the most flags (the preset's 1.15 leaves 0-11 %)
    acc = pairs_cl.preset("accurate")
    out["signal-1.25"] = pairs_cl.Engine(
        acc.replace(validation=acc.validation.replace(signal_min=1.25)), runtime=runtime)
    return out


def _errors(engine, pair, scale=1.0):
    """(RMS error px, outlier share, no_signal share) over the interior vectors; the
    truth multiplied by ``scale`` (1.05: a wrong truth, the control)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", QualityWarning)
        ds = engine.process(pair.frame_a, pair.frame_b)
    yy, xx = np.meshgrid(ds.y.values, ds.x.values, indexing="ij")
    tu, tv = pair.truth(xx, yy)
    inside = (xx >= MARGIN) & (xx <= N - 1 - MARGIN) & (yy >= MARGIN) & (yy <= N - 1 - MARGIN)
    e = np.hypot(ds.u.values - scale * tu, ds.v.values - scale * tv)[inside]
    ns = (ds.flags.values[inside] & 128) != 0
    return float(np.sqrt(np.mean(e ** 2))), float(np.mean(e > 0.5)), float(np.mean(ns))


def test_clean_vortex(engines):
    # Burgers vortex (5 px peak, 40 px core), 0.03 particles/px, d 2.6 px lognormal,
    # 5 % out-of-plane loss, SNR ~700: accurate 0.0205-0.0241 px, no outlier; the bound
    # 0.035 leaves 45 %.  Controls over it: fast (0.12-0.15 px) and the right field with a
    # 5 % wrong truth (0.18 px)
    p = render_pair(Scene(VORTEX, (N, N)), seed=2)
    rms, out, _ = _errors(engines["accurate"], p)
    assert rms < 0.035 and out == 0.0
    assert _errors(engines["fast"], p)[0] > 0.035
    assert _errors(engines["accurate"], p, scale=1.05)[0] > 0.035


def test_out_of_plane_loss(engines):
    # a top-hat sheet with w = 0.25 of its thickness: 26 % of the particles of A are out
    # of the sheet in B (lost pairs from the sheet, not re-drawn), SNR 10: accurate
    # 0.108-0.135 px, 0-0.6 % outliers; bounds 0.18 px and 1.5 %.  Control: fast
    # (0.23-0.41 px, 2.7-4 %) fails both
    scene = Scene(VORTEX, (N, N), Seeding(w=0.25, profile="tophat"), Camera(photons=_photons(10)))
    p = render_pair(scene, seed=1)
    assert 0.2 < p.loss < 0.32
    rms, out, _ = _errors(engines["accurate"], p)
    assert rms < 0.18 and out <= 0.015
    f_rms, f_out, _ = _errors(engines["fast"], p)
    assert f_rms > 0.18 and f_out > 0.015


def test_dense_small_particles(engines):
    # 0.08 particles/px of d 1.3 px (lognormal 0.2: many under 1.2 px, peak locking's
    # regime), SNR ~60: accurate 0.038-0.044 px, no outlier; bounds 0.065 px and 0.5 %.
    # Control: fast (0.156-0.172 px, 1.3-2.2 %) fails both
    scene = Scene(VORTEX, (N, N), Seeding(density=0.08, diameter=1.3, log_spread=0.2),
                  Camera(photons=_photons(20)))
    p = render_pair(scene, seed=3)
    rms, out, _ = _errors(engines["accurate"], p)
    assert rms < 0.065 and out <= 0.005
    f_rms, f_out, _ = _errors(engines["fast"], p)
    assert f_rms > 0.065 and f_out > 0.005


def _low_light(gain, pedestal, output="int"):
    camera = Camera(photons=_photons(4), gain=gain, pedestal=pedestal, output=output)
    return render_pair(Scene(VORTEX, (N, N), camera=camera), seed=2)


def _median_texture(pair):
    g = make_grid(pair.frame_a.shape, (32, 32), (8, 8))
    return float(np.median(texture.SignalMap(pair.frame_a, pair.frame_b).texture(g)))


def test_no_signal_test_ignores_the_gain(engines, monkeypatch):
    # one scene at SNR 4 (shot + read noise) recorded at 0.5 DN/e- (pedestal 100) and at
    # 2 DN/e- (pedestal 1000), and as float 0..1: the same images to the method.  The
    # windows' texture (pairs_cl.texture) is measured against each frame's noise floor:
    # with the floor from the interpolated median of the quantised Haar coefficients
    # (pairs_cl.lattice) the median textures agree to 1-2 % (measured 1.27 / 1.25 at
    # seed 2) and the no_signal shares at a threshold of 1.25 to 3-5 points (seeds 1-4:
    # 37/32, 34/37, 59/56, 39/36 %); bounds 4 % and 10 points.  Float DN / 4095 is
    # exactly the gain 0.5 frame to the method
    lo, hi, fl = _low_light(0.5, 100.0), _low_light(2.0, 1000.0), _low_light(0.5, 100.0, "float")
    t_lo, t_hi = _median_texture(lo), _median_texture(hi)
    assert abs(t_lo / t_hi - 1.0) < 0.04
    assert _median_texture(fl) == pytest.approx(t_lo, rel=1e-4)
    ns_lo, ns_hi = _errors(engines["signal-1.25"], lo)[2], _errors(engines["signal-1.25"], hi)[2]
    assert abs(ns_lo - ns_hi) < 0.10
    # control: the plain median of the lattice values (the floor before pairs_cl.lattice)
    # puts the gain-0.5 floor at 1.48 DN (true 1.69) and the gain-2 one at 7.41 DN (6.64):
    # textures 1.21x apart, no_signal 0 % against 40 % (seeds 1-4: 0/19, 0/40, 1/70, 0/16)
    monkeypatch.setattr(texture, "lattice_median", lambda a, step: float(np.median(a)))
    t_lo, t_hi = _median_texture(lo), _median_texture(hi)
    assert abs(t_lo / t_hi - 1.0) > 0.10
    ns_lo, ns_hi = _errors(engines["signal-1.25"], lo)[2], _errors(engines["signal-1.25"], hi)[2]
    assert abs(ns_lo - ns_hi) > 0.15
