"""The backend contract: both backends implement every step of pairs_cl.backend.Backend
with the same signatures and returns, and give the same answers on the same cases (the
numpy backend is the reference; the OpenCL kernels compute in float32)."""

import inspect

import numpy as np
import pytest

from pairs_cl import synthetic
from pairs_cl.backend import Backend, PlanCache, make_backend
from pairs_cl.config import PassConfig, PIVConfig, ValidationConfig
from pairs_cl.plan import VelocityWindow, resolve_plan
from pairs_cl.predictor import grid_coefficients
from pairs_cl.windows import make_grid

SHAPE = (128, 160)


@pytest.fixture(scope="module")
def backends(runtime):
    return make_backend("numpy"), make_backend("opencl", runtime)


@pytest.fixture(scope="module")
def pair():
    return synthetic.make_pair(SHAPE, synthetic.Uniform(2.3, -1.6), seed=5)


def _field(grid, seed=0):
    rng = np.random.default_rng(seed)
    yy, xx = np.meshgrid(grid.y, grid.x, indexing="ij")
    return (2.0 + np.sin(xx / 40.0) + 0.1 * rng.standard_normal(grid.shape),
            -1.0 + np.cos(yy / 30.0) + 0.1 * rng.standard_normal(grid.shape))


def test_both_implement_every_step_with_the_same_signatures(backends):
    steps = [n for n, f in inspect.getmembers(Backend, inspect.isfunction)
             if not n.startswith("_")]
    assert len(steps) >= 9
    for be in backends:
        assert isinstance(be, Backend)
        for name in steps:
            want = inspect.signature(getattr(Backend, name))
            got = inspect.signature(getattr(type(be), name))
            assert list(got.parameters) == list(want.parameters), (type(be).__name__, name)


def test_a_backend_missing_a_step_is_not_a_backend(backends):
    # control for the test above: drop one step and the protocol check fails
    class Partial:
        pass

    numpy_be = type(backends[0])
    for name, f in vars(numpy_be).items():
        if callable(f) and name != "correlate_peaks":
            setattr(Partial, name, f)
    Partial.description = "partial"
    assert not isinstance(Partial(), Backend)


def test_upload_and_prefilter(backends, pair):
    a = pair.frame_a
    outs = []
    for be in backends:
        fa, fb = be.upload_pair(a, pair.frame_b)
        assert np.array_equal(be.read(fa, SHAPE), a.astype(np.float32))  # exact conversion
        ca, cb = be.prefilter_pair(fa, fb, "bspline3", SHAPE)
        outs.append((be.read(ca, SHAPE), be.read(cb, SHAPE)))
    # float32 recursions on the device against float64 scipy: 1e-5 of the image's scale
    scale = float(a.max())
    for ref, got in zip(outs[0], outs[1], strict=True):
        assert np.max(np.abs(ref - got)) < 1e-5 * scale


@pytest.mark.parametrize("kind", ["bilinear", "bspline3", "simplex"])
def test_dense_predictor_and_deform(backends, pair, kind):
    grid = make_grid(SHAPE, (32, 32), (16, 16))
    u, v = _field(grid)
    cu, cv = grid_coefficients(u, kind), grid_coefficients(v, kind)
    dense, deformed = [], []
    for be in backends:
        du, dv = be.dense_predictor(grid, cu, cv, kind, SHAPE)
        dense.append((be.read(du, SHAPE), be.read(dv, SHAPE)))
        fa, fb = be.upload_pair(pair.frame_a, pair.frame_b)
        da, db = be.deform(fa, fb, grid, cu, cv, kind, "bilinear", SHAPE)
        deformed.append((be.read(da, SHAPE), be.read(db, SHAPE)))
    for ref, got in zip(dense[0], dense[1], strict=True):
        assert np.max(np.abs(ref - got)) < 1e-4  # px: float32 sums of a few px
    scale = float(pair.frame_a.max())
    for ref, got in zip(deformed[0], deformed[1], strict=True):
        # bilinear samples at float32 positions: 1e-4 px of position error times the
        # largest gradient (one particle image edge per pixel) bounds the difference
        assert np.max(np.abs(ref - got)) < 2e-3 * scale


@pytest.mark.parametrize("kind,radius", [("bspline3", 0), ("bspline3", 4), ("simplex", 3)])
def test_predictor_at_vectors(backends, kind, radius):
    old = make_grid(SHAPE, (64, 64), (32, 32))
    new = make_grid(SHAPE, (32, 32), (16, 16))
    u, v = _field(old, 1)
    cu, cv = grid_coefficients(u, kind), grid_coefficients(v, kind)
    vel = VelocityWindow("tophat", radius, 0.2)
    ref, got = (be.predictor_at(old, cu, cv, kind, new, vel, SHAPE) for be in backends)
    for r, g in zip(ref, got, strict=True):
        assert r.shape == new.shape and g.shape == new.shape
        assert np.max(np.abs(r - g)) < 1e-4


@pytest.mark.parametrize("direct,masked", [(False, False), (True, False), (False, True)])
def test_correlate_peaks(backends, pair, direct, masked):
    cfg = PIVConfig(passes=(PassConfig(32, 16, direct=direct, max_displacement=4 if direct
                                       else None),),
                    validation=ValidationConfig(substitute_peaks=2))
    spec = resolve_plan(cfg, SHAPE).passes[0]
    fluid = None
    if masked:
        fluid = np.ones(SHAPE, np.float32)
        fluid[40:80, 50:90] = 0.0
    peaks = []
    for be in backends:
        fa, fb = be.upload_pair(pair.frame_a, pair.frame_b)
        peaks.append(be.correlate_peaks(fa, fb, spec,
                                        fluid=None if fluid is None else be.fluid(fluid)))
    ref, got = peaks
    assert np.array_equal(ref.valid, got.valid)
    # float32 FFTs on the device: sub-pixel positions agree to 1e-3 px
    assert np.max(np.abs(ref.dx - got.dx)) < 1e-3 and np.max(np.abs(ref.dy - got.dy)) < 1e-3
    assert np.allclose(ref.height, got.height, rtol=1e-3, atol=1e-4)
    assert ref.alt_dx.shape == got.alt_dx.shape == (spec.grid.size, 2)
    # and the answer is the known shift (single FFT pass, no deformation: within 0.1 px)
    assert abs(np.median(ref.dx[ref.valid]) - 2.3) < 0.1


def test_median_stats(backends):
    rng = np.random.default_rng(3)
    u, v = rng.standard_normal((2, 9, 11))
    valid = rng.random((9, 11)) > 0.2
    ref, got = (be.median_stats((9, 11), 2)(u, v, 2, valid) for be in backends)
    for (rm, rr), (gm, gr) in zip(ref, got, strict=True):
        np.testing.assert_allclose(gm, rm, rtol=1e-6, atol=1e-6)
        np.testing.assert_allclose(gr, rr, rtol=1e-6, atol=1e-6)


def test_plan_cache_is_bounded_lru():
    cache = PlanCache(2)
    made = []

    def make(k):
        return lambda: made.append(k) or k

    cache.get("a", make("a"))
    cache.get("b", make("b"))
    cache.get("a", make("a"))  # kept: not made again, now the most recent
    cache.get("c", make("c"))  # drops b, the least recently used
    assert made == ["a", "b", "c"] and len(cache) == 2
    assert "a" in cache and "c" in cache and "b" not in cache


def test_engine_plans_stay_bounded(runtime):
    # many grids through one backend: the plan cache never grows past its bound
    be = make_backend("opencl", runtime)
    for n in range(40):
        be.median_stats((5 + n, 6), 1)
    assert len(be._plans) <= be._plans.size


def test_in_place_prefilter_replaces_the_frames_in_both(backends, pair):
    for be in backends:
        fa, fb = be.upload_pair(pair.frame_a, pair.frame_b)
        ca, _ = be.prefilter_pair(fa, fb, "bspline3", SHAPE)
        want = be.read(ca, SHAPE).copy()
        ga, _ = be.prefilter_pair(fa, fb, "bspline3", SHAPE, in_place=True)
        assert np.array_equal(be.read(ga, SHAPE), want)
        assert np.array_equal(be.read(fa, SHAPE), want)  # the frame itself now holds them


def test_a_window_subset_outside_the_grid_is_refused_by_both(backends, pair):
    """``correlate_peaks(windows=[0, n])``: OpenCL correlated a window of the padding and
    returned a valid-looking peak, numpy raised IndexError (and wrapped -1 round)."""
    spec = resolve_plan(PIVConfig(passes=(PassConfig(window=32, step=16),)), SHAPE).passes[0]
    n = spec.grid.size
    for be in backends:
        a, b = be.upload_pair(pair.frame_a, pair.frame_b)
        for bad in ([0, n], [-1], [0.5]):
            with pytest.raises(ValueError, match="window ind"):
                be.correlate_peaks(a, b, spec, windows=np.asarray(bad))
        # the control: the last window of the grid is in it
        assert be.correlate_peaks(a, b, spec, windows=np.asarray([0, n - 1])).dx.size == 2
