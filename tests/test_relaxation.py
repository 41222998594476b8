"""The over-relaxation of the final iterations in strong gradients
(``DeformationConfig.gradient_relaxation``, :mod:`pairs_cl.relaxation`)."""

import numpy as np
import pytest
from independent_render import Scene, ShearLayer, render_pair

import pairs_cl
from pairs_cl.config import DeformationConfig
from pairs_cl.errors import ConfigError
from pairs_cl.relaxation import GRADIENT_RAMP, relaxation_factor

N = 256
MARGIN = 40


def test_factor_follows_the_gradient():
    lo, hi = GRADIENT_RAMP
    y, x = np.mgrid[0:20, 0:30] * 8.0  # a grid of step 8 px
    # uniform flow: nothing; a linear shear du/dy = g: the ramp's value, exactly (np.gradient
    # is exact on a linear field)
    assert np.array_equal(relaxation_factor(np.full(x.shape, 3.0), np.zeros(x.shape),
                                            (8, 8), 2.0), np.ones(x.shape))
    for g, want in ((0.5 * lo, 1.0), (0.5 * (lo + hi), 1.5), (2 * hi, 2.0)):
        k = relaxation_factor(g * y, np.zeros(x.shape), (8, 8), 2.0)
        np.testing.assert_allclose(k, want, atol=1e-12)
    # the gradient of both components counts: rotation at rate g has norm g * sqrt(2)
    g = 0.5 * (lo + hi) / np.sqrt(2.0)
    k = relaxation_factor(-g * y, g * x, (8, 8), 1.5)
    np.testing.assert_allclose(k, 1.25, atol=1e-12)
    # omega 1 (off) gives 1 wherever the gradient is
    assert np.array_equal(relaxation_factor(2 * hi * y, 0 * x, (8, 8), 1.0), np.ones(x.shape))


def test_config_range_and_plan():
    with pytest.raises(ConfigError, match="gradient_relaxation"):
        DeformationConfig(gradient_relaxation=0.5)
    with pytest.raises(ConfigError, match="gradient_relaxation"):
        DeformationConfig(gradient_relaxation=2.5)
    acc = pairs_cl.preset("accurate")
    assert acc.deformation.gradient_relaxation == 1.0  # off in the preset (docs/presets.md)
    on = acc.replace(deformation=acc.deformation.replace(gradient_relaxation=2.0))
    plan = pairs_cl.Engine(on, backend="numpy").plan((256, 256))
    # only the repetitions of the last pass (4 of accurate's 8 passes) are over-relaxed
    assert [p.relaxation for p in plan.passes] == [1.0] * 4 + [2.0] * 4
    assert "corrector x up to 2" in plan.describe()


def _near_layer_rms(engine, pair):
    ds = engine.process(pair.frame_a, pair.frame_b)
    x, y = np.meshgrid(ds.x.values, ds.y.values)
    tu, tv = pair.truth(x, y)
    err = np.hypot(ds.u.values - tu, ds.v.values - tv)
    inside = (x >= MARGIN) & (x <= N - 1 - MARGIN) & (y >= MARGIN) & (y <= N - 1 - MARGIN)
    near = inside & (np.abs(y - 0.5 * N) < 24)  # the layer and a window either side
    return (float(np.sqrt(np.mean(err[near] ** 2))),
            float(np.sqrt(np.mean(err[inside & ~near] ** 2))))


def test_thin_shear_layer_converges_with_the_relaxation(runtime):
    # accurate with gradient_relaxation 2 against the preset (1, off); a tanh shear layer
    # of the independent renderer, du 5 px over delta 6 px (0.83 px/px,
    # far thinner than the 32 px windows), 256 px, seed 1.  Measured (PoCL, seeds 1-3):
    # near the layer (|y - y0| < 24 px) 0.387 / 0.402 / 0.483 px with the relaxation,
    # 0.486 / 0.500 / 0.615 px without; away from it 0.039 / 0.040 / 0.038 against
    # 0.041 / 0.044 / 0.038 px.  Bounds (seed 1): near the layer below 0.43 px and at most
    # 0.85 of the control's (0.80 measured); away from it no worse than 5 % over the
    # control.
    pair = render_pair(Scene(ShearLayer(y0=0.5 * N + 0.3, du=5.0, delta=6.0),
                             shape=(N, N)), seed=1)
    acc = pairs_cl.preset("accurate")
    # the sparse-window arbitration off in both: it judges 63 % of this image's windows
    # (varied brightness, few effective particle images) and moves the layer's vectors too
    off = acc.replace(correlation=acc.correlation.replace(sparse_window=0.0))
    on = off.replace(deformation=off.deformation.replace(gradient_relaxation=2.0))
    near_on, far_on = _near_layer_rms(pairs_cl.Engine(on, runtime=runtime), pair)
    near_off, far_off = _near_layer_rms(pairs_cl.Engine(off, runtime=runtime), pair)
    assert near_on < 0.43 and near_on <= 0.85 * near_off
    assert near_off > 0.45  # the control: the plain iterations miss the bound
    assert far_on <= 1.05 * far_off
