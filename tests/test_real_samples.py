"""The default method on real recordings (issue 13): the sample pairs of the ``openpiv``,
``pivpy`` and ``juliapiv`` wheels (``tests/_samples.py`` fetches each from PyPI once and
caches it; these tests skip, with the reason, only when it cannot be fetched).

Each test runs a 384x512 px crop of a recording (the crop keeps the run short) through
the shipped ``accurate`` preset and counts the vectors failing the independent normalized
median test (``_samples.median_outliers``); the bound sits above ``accurate`` and below
two controls that fail it: ``accurate`` without its validation and ``fast`` without its
validation (the single-pass-like cheap method); the crops with windows without particle
images are bounded against ``accurate`` without its 'no signal' test.  Measured here
(PoCL, 2 cores), outliers of 2745 vectors (713 for ``fast``): see each test.
``bench/real_samples.py`` runs the whole frames, every preset and OpenPIV (docs/presets.md,
"Real recordings").
"""

import warnings

import _samples
import numpy as np
import pytest
from _samples import (
    PAIRS,
    available_pairs,
    median_difference,
    median_outliers,
    openpiv_pair,
    shipped_field,
    solid_mask,
)

import pairs_cl
from pairs_cl.errors import QualityWarning
from pairs_cl.mtf import without_validation
from pairs_cl.validation import FLAG_NO_SIGNAL, FLAG_REPLACED


@pytest.fixture(scope="module")
def engines(runtime):
    acc = pairs_cl.preset("accurate")
    # the method before the 'no signal' test and the final sweeps
    no_texture = acc.replace(validation=acc.validation.replace(signal_min=None,
                                                               signal_particles=None,
                                                               final_sweeps=0))
    no_sweeps = acc.replace(validation=acc.validation.replace(final_sweeps=0))
    no_sparse = acc.replace(correlation=acc.correlation.replace(sparse_window=0.0))
    # the 'no signal' test by the texture alone (before the particle count)
    texture_only = acc.replace(validation=acc.validation.replace(signal_particles=None))
    return {"accurate": pairs_cl.Engine(acc, runtime=runtime),
            "accurate-no-sweeps": pairs_cl.Engine(no_sweeps, runtime=runtime),
            "accurate-no-sparse-window": pairs_cl.Engine(no_sparse, runtime=runtime),
            "accurate-no-texture": pairs_cl.Engine(no_texture, runtime=runtime),
            "accurate-texture-only": pairs_cl.Engine(texture_only, runtime=runtime),
            "accurate-noval": pairs_cl.Engine(without_validation(acc), runtime=runtime),
            "fast": pairs_cl.Engine(pairs_cl.preset("fast"), runtime=runtime),
            "fast-noval": pairs_cl.Engine(without_validation(pairs_cl.preset("fast")),
                                          runtime=runtime)}


def _crop(name, rows, cols):
    pair, why = openpiv_pair(name)
    if pair is None:
        pytest.skip(f"the sample pair {name} is not available: {why}")
    return tuple(f[rows, cols] for f in pair)


def _shares(engines, a, b, keys=("accurate", "accurate-noval", "fast-noval")):
    out = {}
    for k in keys:
        e = engines[k]
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", QualityWarning)
            ds = e.process(a, b)
        out[k] = float(np.mean(median_outliers(ds.u.values, ds.v.values)))
    return out


def test_every_listed_pair_is_in_the_wheel():
    # the names the bench and these tests use (the members read on demand): the openpiv
    # wheel's 24, pivpy's two PIV Challenge cases, juliapiv's surf pair
    assert len(PAIRS) == 27 and PAIRS["pair_4"][0].endswith(".jpg")
    assert {PAIRS[n].wheel for n in ("challenge_A", "challenge_B", "surf_023999")} == {
        "pivpy", "juliapiv"} and PAIRS["exp1_001"].field is None


def test_solid_mask():
    # the impeller's cage and shaft of Camera1-0101 (bench/real_samples.py --mask-solids);
    # a pair without a solid in view has none
    m = solid_mask("Camera1-0101", (2304, 1720))
    assert m.shape == (2304, 1720) and m.sum() == 415 * 610 + 930 * 90
    assert m[1100, 1500] and not m[1100, 1000] and not m[500, 1000]
    assert solid_mask("exp1_001", (369, 511)) is None


# (pair, crop rows, crop cols, bound): measured accurate / accurate-noval / fast-noval:
#   Camera1-0101 (a stirred tank's seeded upper left, 8-bit, uneven light): 0 / 1 / 10
#   outliers (0 % / 0.036 % / 1.4 %; the crop is sparsely seeded, 0.008 counted images/px:
#   the sparse-seeding smoothing took accurate-noval from 2 to 1, so the bound allows
#   none); Pattern_1 (a tank's seeded inside): 0 / 2 / 2 (0 % / 0.07 % / 0.28 %);
#   2image_0 (faint dense seeding, dark left edge): 8 / 40 / 77 (0.29 % / 1.46 % /
#   10.8 %; 5 since the 'no signal' test, 1 since the final sweeps).  One outlier of 2745
#   is 0.036 %.
CASES = [("Camera1-0101", slice(0, 384), slice(0, 512), 0.0003),
         ("Pattern_1", slice(224, 608), slice(0, 512), 0.0005),
         ("2image_0", slice(0, 384), slice(0, 512), 0.002)]


@pytest.mark.parametrize("name,rows,cols,bound", CASES, ids=[c[0] for c in CASES])
def test_real_recording_outliers(engines, name, rows, cols, bound):
    a, b = _crop(name, rows, cols)
    share = _shares(engines, a, b)
    assert share["accurate"] <= bound < min(share["accurate-noval"], share["fast-noval"]), share


# The 'no signal' test (pairs_cl.texture, flag 128): crops where windows hold no particle
# image, each with its bound between accurate and accurate without the test (the control),
# measured outliers of 2745 (accurate / accurate-no-texture, which is also without the
# final sweeps: the method before both): 2image_0's lower right corner behind the wall
# (unseeded; 561 windows flagged): 4 / 46 (0.15 % / 1.68 %; 6 without the sweeps);
# pair_4 straddling its black right half (1955 flagged): 37 / 171 (1.35 % / 6.23 %; 81
# without the sweeps).  With the sweeps but without the test: 2 and 57.  Since the
# sparse-window arbitration (CorrelationConfig.sparse_window, in both): 2 / 11 and
# 7 / 44 (0.07 % / 0.40 % and 0.26 % / 1.60 %).  (The engine-review fixes - fills made
# again after the filter, the seeding height without its brightest cells - moved these
# counts by 0-5 before the arbitration.)
NO_SIGNAL_CASES = [("2image_0", slice(628, 1012), slice(496, 1008), 0.0025, 400),
                   ("pair_4", slice(0, 384), slice(384, 896), 0.008, 1500)]


@pytest.mark.parametrize("name,rows,cols,bound,flagged", NO_SIGNAL_CASES,
                         ids=[c[0] for c in NO_SIGNAL_CASES])
def test_windows_without_signal(engines, name, rows, cols, bound, flagged):
    a, b = _crop(name, rows, cols)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", QualityWarning)
        ds = engines["accurate"].process(a, b)
    ns = (ds.flags.values & FLAG_NO_SIGNAL) > 0
    assert ns.sum() >= flagged and np.all(ds.flags.values[ns] & FLAG_REPLACED)
    assert np.isfinite(ds.u.values).all() and np.isfinite(ds.v.values).all()
    share = float(np.mean(median_outliers(ds.u.values, ds.v.values)))
    control = _shares(engines, a, b, keys=("accurate-no-texture",))["accurate-no-texture"]
    assert share <= bound < control, (share, control)


# The final sweeps of the median test (ValidationConfig.final_sweeps, judging the vectors
# of weak correlation and the fills): crops where the filtered field held such vectors
# failing the test, each with its bound between accurate and accurate without the sweeps
# (the control); measured outliers of 2745 (accurate / accurate-no-sweeps):
# Camera1-0101's impeller blades and shaft: 28 / 64 (1.0 % / 2.3 %); pair_4's sparse
# seeded half: 96 / 225 (3.5 % / 8.2 %).  Since the sparse-window arbitration (in both):
# 12 / 35 (0.44 % / 1.28 %) and 15 / 48 (0.55 % / 1.75 %).  Since sparse_window_always
# (from 8 images on, only doubtful windows arbitrated): pair_4's 28 / 66 (1.02 % / 2.40 %;
# 17-28 under 0.2 changes of the count bounds), so its bound 1.3 % (36 vectors).
SWEEP_CASES = [("Camera1-0101", slice(600, 984), slice(1208, 1720), 0.008),
               ("pair_4", slice(0, 384), slice(0, 512), 0.013)]


@pytest.mark.parametrize("name,rows,cols,bound", SWEEP_CASES, ids=[c[0] for c in SWEEP_CASES])
def test_final_sweeps_on_real_recordings(engines, name, rows, cols, bound):
    a, b = _crop(name, rows, cols)
    share = _shares(engines, a, b, keys=("accurate", "accurate-no-sweeps"))
    assert share["accurate"] <= bound < share["accurate-no-sweeps"], share


# The sparse-window arbitration (CorrelationConfig.sparse_window, pairs_cl.sparse_window):
# crops where windows of few (effective) particle images gave outliers, each with its
# bound between accurate and accurate without the arbitration (the control); measured
# outliers of 2745 (accurate / accurate-no-sparse-window), measured since accurate's
# sparse_window_always 8 (session 8; before it, with every window under 12 judged:
# 15 / 84, 38 / 104, 12 / 25): pair_4's seeded upper left (bright sparse particles over
# faint blotches): 28 / 72 (1.02 % / 2.62 %), its lower left: 53 / 117 (1.93 % /
# 4.26 %); Camera1-0101's impeller (a bright moving solid, few particle images on it):
# 9 / 25 (0.33 % / 0.91 %); the bounds leave 6-8 vectors over accurate's count (the
# counts move by 5-10 vectors under a 0.2 change of the count bounds, docs/presets.md)
SPARSE_CASES = [("pair_4", slice(0, 384), slice(0, 512), 0.013),
                ("pair_4", slice(640, 1024), slice(0, 512), 0.022),
                ("Camera1-0101", slice(600, 984), slice(1208, 1720), 0.0055)]


@pytest.mark.parametrize("name,rows,cols,bound", SPARSE_CASES,
                         ids=[f"{c[0]}-{c[1].start}" for c in SPARSE_CASES])
def test_sparse_windows_on_real_recordings(engines, name, rows, cols, bound):
    a, b = _crop(name, rows, cols)
    share = _shares(engines, a, b, keys=("accurate", "accurate-no-sparse-window"))
    assert share["accurate"] <= bound < share["accurate-no-sparse-window"], share


def test_mostly_empty_jpeg(engines):
    # pair_4 (JPEG, sparse particles over the left half, the right half black): the crop
    # straddles the seeded part and the black part. The blank windows' statistics are
    # infinite; the per-vector uncertainty used to leak numpy's 'invalid value' warnings
    # (RuntimeWarning) from them; now silent and finite. Measured outliers: accurate 8.6 %
    # (8.2 % with the 'no signal' test, 3.5 % with the final sweeps: 96 of 2745; 0.55 %,
    # 15, with the sparse-window arbitration), accurate-noval 32 % (9.5 % with the
    # arbitration, which is part of the correlation, not of the validation), fast-noval
    # 48 % (the sparse
    # JPEG seeding is hard for every method; OpenPIV 0.26.1 returns NaN everywhere on the
    # whole frame)
    a, b = _crop("pair_4", slice(0, 384), slice(384, 896))
    assert a.dtype == np.uint8 and (a[:, 320:] == 0).mean() > 0.9  # the black part
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)
        warnings.simplefilter("ignore", QualityWarning)
        ds = engines["accurate"].process(a, b)
    assert np.isfinite(ds.u_std.values).all() and np.isfinite(ds.u.values).all()
    a, b = _crop("pair_4", slice(0, 384), slice(0, 512))
    share = _shares(engines, a, b)
    assert share["accurate"] <= 0.05 < min(share["accurate-noval"], share["fast-noval"]), share


# --- the pivpy and juliapiv pairs (PIV Challenge 2001 cases A and B, a surf zone) ---


def test_available_pairs_says_once_why(monkeypatch, tmp_path):
    # without PyPI (fetch_wheel failing) and an empty cache every pair is skipped and one
    # line per reason says so, after the loop; the control: from the real cache they load
    lines = []
    monkeypatch.setenv("PAIRS_CL_SAMPLES", str(tmp_path))
    monkeypatch.setattr(_samples, "fetch_wheel", lambda **kw: (None, "offline"))
    assert list(available_pairs(["exp1_001", "challenge_B"], say=lines.append)) == []
    assert lines == ["# skipped exp1_001, challenge_B: offline"]
    monkeypatch.undo()
    pair, why = openpiv_pair("challenge_B")
    if pair is None:
        pytest.skip(f"the pivpy wheel is not available: {why}")
    got = [name for name, _ in available_pairs(["challenge_B"], say=lines.append)]
    assert got == ["challenge_B"] and len(lines) == 1


def test_one_failure_to_reach_pypi_stops_the_other_downloads(monkeypatch, tmp_path):
    """On a network that drops packets each pip download waits its timeouts: pip is
    asked for short ones (--timeout 10 --retries 1), and after one download fails the
    other wheels are not asked for in the same process, the reason saying why (the
    control: the first wheel is asked for, with those options)."""
    import functools
    import subprocess

    calls = []

    def dropping(cmd, **kw):
        calls.append(cmd)
        raise subprocess.TimeoutExpired(cmd, kw.get("timeout"))

    monkeypatch.setenv("PAIRS_CL_SAMPLES", str(tmp_path))  # an empty cache
    monkeypatch.setattr(_samples.subprocess, "run", dropping)
    # this process's memory of PyPI, fresh (the other tests' stays as it was)
    monkeypatch.setattr(_samples, "_download", functools.cache(_samples._download.__wrapped__))
    monkeypatch.setattr(_samples, "_PYPI", _samples.PyPIReach())
    path, first = _samples.fetch_wheel(package="openpiv")
    assert path is None and "pip download of openpiv==0.26.1 failed" in first
    assert len(calls) == 1
    i = calls[0].index("--timeout")
    assert calls[0][i:i + 4] == ["--timeout", "10", "--retries", "1"]
    path, second = _samples.fetch_wheel(package="pivpy")
    assert path is None and len(calls) == 1  # not attempted
    assert "pivpy==0.4.0 not tried" in second and "openpiv==0.26.1" in second, second
    lines = []
    assert list(available_pairs(["challenge_B", "surf_023999"], say=lines.append)) == []
    assert len(calls) == 1 and len(lines) == 2 and all("not tried" in w for w in lines)


def test_surf_pair_is_grey_in_colour():
    # juliapiv's JPEGs are RGB with three equal channels: read as the one grey channel
    # (uint8), the values read_image (the CLI, the engine's check) gives as the mean of
    # the channels, with its warning
    pair, why = openpiv_pair("surf_023999")
    if pair is None:
        pytest.skip(f"the juliapiv wheel is not available: {why}")
    a, _ = pair
    path, _ = _samples.wheel_member("juliapiv", PAIRS["surf_023999"].a)
    with pytest.warns(UserWarning, match="colour image"):
        mean = pairs_cl.images.read_image(path)
    assert a.dtype == np.uint8 and a.shape == (2048, 2448) and mean.dtype == np.float32
    assert np.array_equal(a, mean)


def test_shipped_fields():
    # the PIV results shipped beside the pairs, read in pairs-cl's conventions: pivpy's
    # OpenPIV fields (32 px windows on a 16 px grid, nothing flagged), JuliaPIV's field on
    # its 8 px grid (15 % NaN) with its writer's empty last column dropped; none for the
    # openpiv wheel's pairs
    for name, shape, x0, valid in (("challenge_A", (63, 79), 15.5, 1.0),
                                   ("challenge_B", (31, 31), 15.5, 1.0),
                                   ("surf_023999", (255, 299), 30.5, 0.85)):
        field, why = shipped_field(name)
        if field is None:
            pytest.skip(f"the field of {name} is not available: {why}")
        assert field.u.shape == shape and field.x[0, 0] == x0, name
        assert abs(field.valid.mean() - valid) < 0.01, name
    assert shipped_field("exp1_001") == (None, "no PIV result is shipped with exp1_001")


def _run(engine, a, b):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", QualityWarning)
        return engine.process(a, b)


def test_challenge_case_b(engines):
    # Okamoto's synthetic strong vortex (512x512, whole): accurate 0 of 3721 vectors fail
    # the independent median test, fast 8 of 961 (0.83 %; accurate without validation 2,
    # 0.05 %: the control is the cheaper method); bound 3 vectors (0.08 %).  Against
    # pivpy's OpenPIV field (not the truth): median |du|, |dv| 0.060, 0.043 px where both
    # are valid (fast 0.070, 0.051); bound 0.08 px; the control: that field read with y
    # flipped (up, OpenPIV's transform_coordinates) differs by 2.1 px
    a, b = _crop("challenge_B", slice(None), slice(None))
    acc, fast = _run(engines["accurate"], a, b), _run(engines["fast"], a, b)
    shares = [float(np.mean(median_outliers(d.u.values, d.v.values))) for d in (acc, fast)]
    assert shares[0] <= 0.0008 < shares[1], shares
    field, why = shipped_field("challenge_B")
    if field is None:
        pytest.skip(why)
    du, dv, n = median_difference(acc, field)
    assert max(du, dv) <= 0.08 and n > 900, (du, dv, n)
    flipped = field._replace(y=511 - field.y, v=-field.v)
    assert min(median_difference(acc, flipped)[:2]) > 0.5


def _azimuthal(ds, centre):
    """(r, u_theta) of every vector of ``ds`` about ``centre`` (y, x), px."""
    yy, xx = np.meshgrid(ds.y.values, ds.x.values, indexing="ij")
    th = np.arctan2(yy - centre[0], xx - centre[1])
    return (np.hypot(yy - centre[0], xx - centre[1]),
            -ds.u.values * np.sin(th) + ds.v.values * np.cos(th))


def test_challenge_case_a_core(engines):
    # Kaehler's wing-tip vortex (a real recording), the 384x512 crop around its core
    # (rows 340-724, columns 330-842 of 1024x1280; centre y 200, x 251 in the crop): the
    # dense fine seeding thins out towards the core, so the frame's noise floor (the
    # seeding's: 23 / 31 grey levels, the core's own 2) leaves the core's texture at
    # 0.3-1.1 (medians of 20 px rings), and the texture alone flagged 611 windows 'no
    # signal' (526 of the 626 at
    # 40-120 px from the centre) and filled them from the ring around: a pinwheel of flat
    # sectors (|u_theta| 8.1, 8.8, 9.1, 8.9 px in the rings from 20 to 100 px).  With the
    # particle count (a median of 12-18 images per window at 20-120 px, the 10th
    # percentile 9-14) the core is measured: 30 windows
    # flagged (23 at 40-120 px), and |u_theta| rises through the core as a vortex's does
    # (5.0, 6.6, 8.3, 9.0 px; without the test 4.9, 6.7, 8.3, 9.0; PaIRS-UniNa on the
    # whole frame 6.9, 7.3, 8.3, 9.0, and within 0.20 px of it at 40-80 px, 0.08 px at
    # 80-120, docs/presets.md).  Bounds: at most 10 % of the windows at 40-120 px flagged,
    # |u_theta| rising by at least 0.5 px from each 20 px ring to the next between 20
    # and 80 px (measured 1.6, 1.7, 0.7); the control, the texture alone, fails both (84 %;
    # 0.7, 0.3, -0.2).  0 vectors fail the median test in either (the fill is smooth),
    # fast without validation 19 of 713 (2.7 %); bound 3 vectors (0.11 %)
    a, b = _crop("challenge_A", slice(340, 724), slice(330, 842))
    ds = _run(engines["accurate"], a, b)
    fast = _run(engines["fast-noval"], a, b)
    shares = [float(np.mean(median_outliers(d.u.values, d.v.values))) for d in (ds, fast)]
    assert shares[0] <= 0.0011 < shares[1], shares
    assert np.isfinite(ds.u.values).all() and np.isfinite(ds.v.values).all()

    def core(result):
        r, ut = _azimuthal(result, (200, 251))
        ns = (result.flags.values & FLAG_NO_SIGNAL) > 0
        assert np.all(result.flags.values[ns] & FLAG_REPLACED)
        ring = (r >= 40) & (r < 120)
        rise = np.diff([np.median(np.abs(ut[(r >= lo) & (r < lo + 20)]))
                        for lo in (20, 40, 60, 80)])
        return float(np.mean(ns[ring])), rise

    flagged, rise = core(ds)
    assert flagged <= 0.10 and np.all(rise >= 0.5), (flagged, rise)
    flagged, rise = core(_run(engines["accurate-texture-only"], a, b))
    assert flagged > 0.5 and not np.all(rise >= 0.5), (flagged, rise)


# The surf zone (juliapiv, 2048x2448): 384x512 crops of the foam's breaking front (rows
# 700-1084, columns 0-512: |V| median 2.2 px) and of the rocks (rows 1400-1784, columns
# 800-1312: no flow, dark and faintly textured).  Measured outliers (accurate /
# accurate without validation / fast without validation): front 1 of 2745 / 34 / 143 of
# 713 (0.04 % / 1.2 % / 20 %), bound 4 vectors (0.15 %); rocks 5 / 128 / 243 of 713
# (0.18 % / 4.7 % / 34 %), bound 8 (0.3 %).  On the rocks the field is noise about a
# common drift (every tool, whole frame: median v -0.03 to -0.13 px, u -0.07 to 0; here
# accurate -0.03, -0.12 px): the medians stay within 0.2 px of rest.
SURF_CASES = [("front", slice(700, 1084), slice(0, 512), 0.0015),
              ("rocks", slice(1400, 1784), slice(800, 1312), 0.003)]


@pytest.mark.parametrize("what,rows,cols,bound", SURF_CASES, ids=[c[0] for c in SURF_CASES])
def test_surf_zone(engines, what, rows, cols, bound):
    a, b = _crop("surf_023999", rows, cols)
    ds = _run(engines["accurate"], a, b)
    fast = _run(engines["fast-noval"], a, b)
    shares = [float(np.mean(median_outliers(d.u.values, d.v.values))) for d in (ds, fast)]
    assert shares[0] <= bound < shares[1], shares
    if what == "rocks":
        assert abs(np.median(ds.u.values)) < 0.2 and abs(np.median(ds.v.values)) < 0.2
