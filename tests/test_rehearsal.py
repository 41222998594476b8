"""``accurate`` on the rehearsal of issue 13's kept-aside recordings (``rehearsal_scenes``).

Issue 13 checks the default method on four real recordings we do not have (a jet, a
cylinder wake with the body in view, a large wake, a stereo camera view) by the share of
vectors failing an independent normalized median test (``_samples.median_outliers``),
goal <= 0.05 %.  The scenes rebuild them in the independent renderer
(``tests/independent_render.py``), 512 px here (the large wake's field of view scaled
down from 1024 px: its wake and vortices scale with the side).  ``bench/rehearsal.py``
prints the full table beside PaIRS-UniNa and OpenPIV.

Measured (PoCL, 2 cores, load ~5, seeds 1-3; the tests run seed 1): see each test.  The
RMS bounds sit between ``accurate`` and the best peer's RMS on the same scene (seeds 1-2
of the bench), and every test has a control that fails it.
"""

import warnings
from dataclasses import replace

import _samples
import independent_render as ir
import numpy as np
import pytest
from rehearsal_scenes import scene

import pairs_cl
from pairs_cl.seeding import particle_positions

SIZE = 512
MARGIN = 32
#: vectors within this of the body or its shadow are not 'fluid' (px; half a 32 px window)
GROW = 16.0


@pytest.fixture(scope="module")
def engines(runtime):
    return {name: pairs_cl.Engine(pairs_cl.preset(name), runtime=runtime)
            for name in ("accurate", "fast")}


@pytest.fixture(scope="module")
def pairs():
    cache = {}

    def get(name, seed=1):
        if (name, seed) not in cache:
            cache[name, seed] = ir.render_pair(scene(name, SIZE, seed), seed=seed)
        return cache[name, seed]
    return get


def _check(engine, pair, scale=1.0, away=GROW):
    """(median-test outlier share over the whole field, over the fluid vectors, RMS error
    px over the fluid vectors >= MARGIN from the border and >= ``away`` px from the body
    and its shadow); the truth times ``scale``."""
    with warnings.catch_warnings():
        # the engine's quality warnings; numpy's all-NaN slices next to a masked body
        warnings.simplefilter("ignore")
        ds = engine.process(pair.frame_a, pair.frame_b)
        out = _samples.median_outliers(ds.u.values, ds.v.values)
    yy, xx = np.meshgrid(ds.y.values, ds.x.values, indexing="ij")
    fluid = ~pair.excluded(xx, yy, GROW)
    inside = (xx >= MARGIN) & (xx <= SIZE - 1 - MARGIN) & (yy >= MARGIN) & (
        yy <= SIZE - 1 - MARGIN)
    inner = ~pair.excluded(xx, yy, away) & inside
    tu, tv = pair.truth(xx, yy)
    e = np.hypot(ds.u.values - scale * tu, ds.v.values - scale * tv)[inner]
    return float(np.mean(out)), float(np.mean(out[fluid])), float(np.sqrt(np.nanmean(e ** 2)))


GOAL = 0.0005  # issue 13: <= 0.05 % outliers


def test_jet(engines, pairs):
    # planar jet 8 px, shear layers 3 -> 30 px thick with vortices, jet fluid 4x denser
    # than the ambient, SNR 25: accurate 0 outliers of 3721, RMS 0.107-0.115 px (PaIRS
    # 0.141-0.147, OpenPIV 0.231-0.233); bound 0.13.  Control: fast (0.73-1.14 %,
    # 0.28-0.33 px) fails both
    p = pairs("jet")
    share, _, rms = _check(engines["accurate"], p)
    assert share <= GOAL and rms < 0.13
    f_share, _, f_rms = _check(engines["fast"], p)
    assert f_share > GOAL and f_rms > 0.13


def test_stereo_view(engines, pairs):
    # a plane at 40 deg (x-magnification 1.69x across), images elongated and defocused to
    # one side, light 3x uneven: accurate 0 outliers, 0.089-0.093 px (OpenPIV
    # 0.115-0.124, PaIRS 0.167-0.169); bound 0.105.  Control: fast (0.21-0.52 %,
    # 0.141-0.147 px), and accurate against a 5 % wrong truth
    p = pairs("stereo")
    share, _, rms = _check(engines["accurate"], p)
    assert share <= GOAL and rms < 0.105
    f_share, _, f_rms = _check(engines["fast"], p)
    assert f_share > GOAL and f_rms > 0.105
    assert _check(engines["accurate"], p, scale=1.05)[2] > 0.105


def test_large_wake(engines, pairs):
    # d 1.2 px on pixels of fill factor 0.4, 0.015 particles/px, SNR 12, a wide wake
    # deficit with weak vortices: accurate 0 outliers (1 of 15625 at 1024 px), 0.197-0.206
    # px (at 1024 px 0.18-0.20; OpenPIV 0.33-0.56, PaIRS 0.36-0.46); bound 0.24.
    # Control: fast (6.4-7.4 %, 0.27-0.36 px)
    p = pairs("wake")
    share, _, rms = _check(engines["accurate"], p)
    assert share <= GOAL and rms < 0.24
    f_share, _, f_rms = _check(engines["fast"], p)
    assert f_share > GOAL and f_rms > 0.24


def _body_polygon(body, grow=2.0, n=64):
    t = np.linspace(0.0, 2 * np.pi, n, endpoint=False)
    return [[(body.centre[0] + (body.radius + grow) * np.cos(a),
              body.centre[1] + (body.radius + grow) * np.sin(a)) for a in t]]


def test_cylinder_with_the_body_masked(engines, pairs, runtime):
    # the cylinder in view (textured, bright rim, stationary), its shadow wedge, a Karman
    # row: with the body masked by a polygon (as a user does), accurate leaves 1-2 fluid
    # outliers of ~3200 (0.03-0.06 %) and 0.070-0.071 px off the body and its shadow;
    # bounds 0.1 % and 0.1 px.  Control: the same without the mask (0.39-0.50 px, seeds
    # 1-3: windows on the stationary rim lock on zero; 0.60-0.64 px while the rim also
    # hid the particles from the seeding count, see test_seeding_count_beside_a_bright_body)
    p = pairs("cylinder")
    acc = pairs_cl.preset("accurate")
    masked = pairs_cl.Engine(acc.replace(preprocess=acc.preprocess.replace(
        mask_polygons=_body_polygon(p.scene.body))), runtime=runtime)
    _, fluid_share, rms = _check(masked, p)
    assert fluid_share <= 0.001 and rms < 0.1
    assert _check(engines["accurate"], p)[2] > 0.1


def test_cylinder_dark_body_unmasked(engines, pairs):
    # the cylinder with a dark textured body (no rim), unmasked: accurate's fluid outliers
    # 1 / 1 / 1 of ~3200 (seeds 1-3; whole field 1-2, two of them at the last column
    # where a wake vortex leaves the frame, flagged and replaced by accurate itself), RMS
    # 0.074-0.078 px >= 40 px from the body and its shadow (OpenPIV 0.118-0.136,
    # high-resolution 0.135); bounds 0.1 % and 0.1 px.  Control: fast (1.1 %, 0.136 px)
    p = ir.render_pair(scene("cylinder-dark", SIZE, 1), seed=1)
    _, fluid_share, far = _check(engines["accurate"], p, away=40.0)
    assert fluid_share <= 0.001 and far < 0.1
    _, f_share, f_far = _check(engines["fast"], p, away=40.0)
    assert f_share > 0.001 and f_far > 0.1


def test_seeding_count_beside_a_bright_body(pairs):
    # the counted particle images per px of the cylinder's frame A: 0.0003 (seeds 1-3)
    # from frame A alone (the stationary rim, brighter than every particle in ~3 % of the
    # cells, set the brightest images' height), 0.0181-0.0186 with frame B telling the
    # rim's cells apart (pairs_cl.seeding._still_cells), 0.0173-0.0177 with the rim dark
    # from frame A alone (true in-sheet 0.031; the count misses the faint ones at SNR
    # 25).  Bound: half the dark-rim count.  Control: frame A alone (the old rule) fails
    p = pairs("cylinder")
    dark = ir.render_pair(replace(p.scene, body=replace(p.scene.body, rim=0.0)), seed=1)
    n_dark = len(particle_positions(dark.frame_a)[0])
    assert n_dark > 0.015 * SIZE * SIZE
    assert len(particle_positions(p.frame_a, frame_b=p.frame_b)[0]) > 0.5 * n_dark
    assert len(particle_positions(p.frame_a)[0]) < 0.5 * n_dark


def test_renderer_perspective_and_shadow():
    # the homography's inverse is exact, and the magnification (the square root of the
    # Jacobian's determinant) changes across the frame by 1.48x at 40 deg (x 1.69x, y
    # 1.30x; 1 at 0 deg: the control); the shadow wedge holds no lit
    # particle (its 99.9th percentile within the background's noise: pedestal 100 +
    # dark + read, < 120 DN) while the same wedge without the shadow is seeded (> 140)
    st = scene("stereo", 256, 1)
    flow = st.flow
    x, y = np.meshgrid(np.linspace(0, 255, 9), np.linspace(0, 255, 9))
    bx, by = flow.to_object(x, y)
    rx, ry = flow.to_image(bx, by)
    assert np.max(np.hypot(rx - x, ry - y)) < 1e-9
    ratio = flow.magnification(0.0, 128.0) / flow.magnification(255.0, 128.0)
    assert 1.4 < ratio < 1.56
    flat = replace(flow, angle=0.0)
    assert flat.magnification(0.0, 128.0) == pytest.approx(flat.magnification(255.0, 128.0))
    cyl = scene("cylinder", 256, 1)
    yy, xx = np.mgrid[0:256, 0:256]
    wedge = cyl.body.in_shadow(xx, yy, -4.0) & ~cyl.body.inside(xx, yy, 4.0)
    assert wedge.sum() > 1000
    lit = ir.render_pair(cyl, seed=1).frame_a
    assert np.quantile(lit[wedge], 0.999) < 120
    open_ = ir.render_pair(replace(cyl, body=replace(cyl.body, shadow=False)), seed=1).frame_a
    assert np.quantile(open_[wedge], 0.999) > 140
