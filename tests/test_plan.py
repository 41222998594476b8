"""The method plan: every scheduled pass resolved once, frozen, and described."""

import dataclasses
import threading

import pytest

import pairs_cl
from pairs_cl.config import DeformationConfig
from pairs_cl.plan import resolve_plan

SHAPE = (256, 320)


def test_one_spec_per_scheduled_pass_with_its_previous_grid():
    cfg = pairs_cl.preset("high-resolution")
    plan = resolve_plan(cfg, SHAPE)
    assert len(plan.passes) == len(cfg.pass_schedule()) == 8
    first, *later = plan.passes
    assert first.first and first.image_interpolation is None and first.previous is None
    for prev, spec in zip(plan.passes, later, strict=False):
        assert spec.previous == prev.grid and spec.predictor_interpolation == "bspline3"
    # B-spline 7 in the last two passes, B-spline 3 before: two kinds, so no in-place
    assert [p.image_interpolation for p in later] == ["bspline3"] * 5 + ["bspline7"] * 2
    assert not any(p.in_place for p in plan.passes)
    # convergence is not configured: no pass tests it
    assert not any(p.converges for p in plan.passes)
    with pytest.raises(dataclasses.FrozenInstanceError):
        plan.passes[0].n_alt = 2
    hash(plan.passes[3])  # the backends key their plans by the specifications


def test_in_place_prefilter_when_the_later_passes_share_one_prefiltered_kind():
    std = pairs_cl.preset("standard")               # B-spline 3 in every pass
    assert all(p.in_place for p in resolve_plan(std, SHAPE).passes)
    bil = std.replace(deformation=DeformationConfig("bilinear", "bspline3"))
    assert not any(p.in_place for p in resolve_plan(bil, SHAPE).passes)  # no prefilter
    # accurate: B-spline 3, then B-spline 7 in the last two passes: the raw frames are
    # needed again, so no pass overwrites them
    assert not any(p.in_place for p in resolve_plan(pairs_cl.preset("accurate"), SHAPE).passes)


def test_options_resolve_to_named_settings():
    acc = pairs_cl.preset("adaptive")
    cfg = acc.replace(convergence=0.01,
                      validation=dataclasses.replace(acc.validation, substitute_peaks=2))
    plan = resolve_plan(cfg, SHAPE)
    assert [p.adaptive is not None for p in plan.passes] == [False, False] + [True] * 4
    assert all(p.n_alt == 2 for p in plan.passes)
    # the repetitions of the last pass (positions 4, 5) test the change since the pass before
    assert [p.converges for p in plan.passes] == [False] * 4 + [True, True]
    assert plan.passes[-1].velocity.radius == 0 and plan.passes[0].weighting.kind == "blackman"


def test_describe_says_what_will_run():
    from pairs_cl.presets import _accurate_blackman  # 4 passes, B-spline 3 throughout

    text = resolve_plan(_accurate_blackman(), SHAPE).describe()
    lines = text.splitlines()
    assert len(lines) == 5 and "256x320 px" in lines[0] and "validation median" in lines[0]
    assert "frames as they are" in lines[1] and "64x64 px windows" in lines[1]
    assert "deformed by bspline3 (in place)" in lines[2] and "+-4 px" in lines[2]


def test_engine_plans_once_per_shape(runtime):
    eng = pairs_cl.Engine(pairs_cl.preset("fast"), runtime=runtime)
    assert eng.plan(SHAPE) is eng.plan(SHAPE) and eng.plan((128, 128)) is not eng.plan(SHAPE)
    assert [g.window for g in eng.grids(SHAPE)] == [(64, 64), (32, 32)]


def test_daemon_engines_share_one_runtime_per_worker_thread():
    from pairs_cl.daemon.engines import EngineCache, engine_factory

    factory = engine_factory("opencl")
    cache = EngineCache(factory)
    e1 = cache.get(pairs_cl.preset("fast"))
    e2 = cache.get(pairs_cl.preset("accurate"))
    assert e1 is not e2 and e1._backend.rt is e2._backend.rt
    other = []
    t = threading.Thread(target=lambda: other.append(factory(pairs_cl.preset("fast"))))
    t.start()
    t.join(60)
    assert other and other[0]._backend.rt is not e1._backend.rt  # its own queue


def test_masked_passes_reuse_one_fluid_buffer(runtime):
    import numpy as np

    from pairs_cl import synthetic

    pair = synthetic.make_pair((128, 128), synthetic.Uniform(1.2, 0.7), seed=9)
    mask = np.zeros((128, 128), bool)
    mask[50:70, 50:70] = True
    eng = pairs_cl.Engine(pairs_cl.preset("fast"), runtime=runtime)
    plans = eng._backend._plans
    eng.process(pair.frame_a, pair.frame_b, mask=mask)
    (buf,) = plans.get(("fluid", (128, 128)), lambda: pytest.fail("no fluid buffer"))
    eng.process(pair.frame_a, pair.frame_b, mask=mask)
    assert plans.get(("fluid", (128, 128)), lambda: None)[0] is buf  # the same buffer
    assert sum(1 for k in plans._plans if k[0] == "fluid") == 1
