"""Validation: the normalized median test finds planted outliers and replaces them."""

import itertools

import numpy as np
import pytest

from pairs_cl.config import ValidationConfig
from pairs_cl.validation import (
    FLAG_MASKED,
    FLAG_MEDIAN,
    FLAG_NO_PEAK,
    FLAG_NO_SIGNAL,
    FLAG_PEAK_HEIGHT,
    FLAG_PEAK_RATIO,
    FLAG_REPLACED,
    FLAG_SUBSTITUTED,
    MedianStats,
    _sort0,
    median_stats_numpy,
    normalized_median_residual,
    rejected,
    replace_outliers,
    sweep_final,
    valid_fraction,
    validate,
    weak_correlation,
)


def smooth_field(ny=60, nx=70, noise=0.03, seed=0):
    rng = np.random.default_rng(seed)
    yy, xx = np.mgrid[0:ny, 0:nx] * 8.0
    u = 3 * np.sin(xx / 90.0) + 0.02 * yy
    v = 2 * np.cos(yy / 70.0)
    return u + noise * rng.standard_normal(u.shape), v + noise * rng.standard_normal(u.shape), u, v


def plant(u, v, fraction, seed=1):
    rng = np.random.default_rng(seed)
    bad = rng.random(u.shape) < fraction
    ang = rng.uniform(0, 2 * np.pi, u.shape)
    mag = rng.uniform(1.5, 8.0, u.shape)  # typical wrong-peak errors, px
    return np.where(bad, u + mag * np.cos(ang), u), np.where(bad, v + mag * np.sin(ang), v), bad


def test_planted_outliers_are_all_flagged_and_replaced():
    u, v, tu, tv = smooth_field()
    pu, pv, bad = plant(u, v, 0.05)
    assert bad.sum() > 150
    ou, ov, flags = validate(pu, pv, np.zeros_like(bad), ValidationConfig())
    flagged = (flags & FLAG_MEDIAN) > 0
    assert np.all(flagged[bad]), f"{np.sum(bad & ~flagged)} planted outliers missed"
    assert np.all((flags[bad] & FLAG_REPLACED) > 0)
    # few false alarms on a field with 0.03 px noise (threshold 2 on the normalized residual)
    assert np.sum(flagged & ~bad) <= 0.01 * bad.size
    # replacements are neighbour averages of a smooth field: close to the truth
    err = np.hypot(ou - tu, ov - tv)[bad]
    assert err.max() < 0.3


def test_threshold_is_used():
    u, v, _, _ = smooth_field()
    pu, pv, bad = plant(u, v, 0.05)
    loose = validate(pu, pv, np.zeros_like(bad), ValidationConfig(threshold=50.0))[2]
    strict = validate(pu, pv, np.zeros_like(bad), ValidationConfig(threshold=2.0))[2]
    assert ((loose & FLAG_MEDIAN) > 0).sum() < ((strict & FLAG_MEDIAN) > 0).sum()


def test_no_peak_vectors_are_replaced_and_flagged():
    u, v, _, _ = smooth_field(20, 20)
    no_peak = np.zeros(u.shape, bool)
    no_peak[5:8, 5:8] = True  # a 3x3 hole: filled from its rim
    u2 = np.where(no_peak, np.nan, u)
    ou, ov, flags = validate(u2, v, no_peak, ValidationConfig())
    assert np.all(np.isfinite(ou)) and np.all((flags[no_peak] & FLAG_NO_PEAK) > 0)
    assert np.abs(ou - u)[no_peak].max() < 0.3


def test_residual_of_a_single_spike():
    u = np.zeros((5, 5))
    u[2, 2] = 1.0
    r = normalized_median_residual(u, np.zeros_like(u), eps=0.1)
    assert r[2, 2] == pytest.approx(10.0)  # |1 - 0| / (0 + 0.1)


def test_all_bad_is_not_made_up():
    # a field with no valid vector has nothing to fill from: NaN, not zeros (the former
    # behaviour turned a blank pair into a confident zero field)
    u = np.ones((3, 3))
    ou, ov = replace_outliers(u, u, np.ones((3, 3), bool))
    assert np.all(np.isnan(ou)) and np.all(np.isnan(ov))
    _, _, flags = validate(u, u, np.ones((3, 3), bool), ValidationConfig())
    assert not np.any(flags & FLAG_REPLACED)  # nothing was replaced
    assert np.all(rejected(flags)) and valid_fraction(flags) == 0.0


def test_flag_only_keeps_outliers_as_measured():
    u, v, _, _ = smooth_field()
    pu, pv, bad = plant(u, v, 0.05)
    no_peak = np.zeros(u.shape, bool)
    no_peak[3, 4] = True
    ou, ov, flags = validate(pu, pv, no_peak, ValidationConfig(replacement="none"))
    caught = rejected(flags)
    assert caught[bad].all() and caught[3, 4]
    keep = ~no_peak
    assert np.array_equal(ou[keep], pu[keep]) and np.array_equal(ov[keep], pv[keep])
    assert np.isnan(ou[3, 4]) and np.isnan(ov[3, 4])
    assert not np.any(flags & FLAG_REPLACED)
    # control: the default replaces the same outliers
    ru, _, rflags = validate(pu, pv, no_peak, ValidationConfig())
    assert np.all(rflags[bad] & FLAG_REPLACED) and not np.array_equal(ru[bad], pu[bad])


def test_valid_fraction_leaves_masked_and_substituted_out():
    flags = np.array([[0, FLAG_MEDIAN, FLAG_MEDIAN | FLAG_SUBSTITUTED, FLAG_MASKED]], np.uint8)
    assert valid_fraction(flags) == pytest.approx(2 / 3)


def test_a_substitute_replaced_later_is_rejected():
    # a vector rescued by its second peak in the passes (34) that the final sweeps then
    # replace (38 = 32 | 4 | 2) is no longer what was measured: rejected, and out of the
    # valid fraction (48 of 49); it counted as valid (49 of 49)
    u, v = np.ones((7, 7)), np.zeros((7, 7))
    u[3, 3] = 6.0
    flags = np.zeros((7, 7), np.uint8)
    flags[3, 3] = FLAG_MEDIAN | FLAG_SUBSTITUTED
    su, _, sf = sweep_final(u, v, flags, ValidationConfig(final_sweeps=10))
    assert su[3, 3] == pytest.approx(1.0)
    assert sf[3, 3] == FLAG_MEDIAN | FLAG_SUBSTITUTED | FLAG_REPLACED and rejected(sf)[3, 3]
    assert valid_fraction(sf) == pytest.approx(48 / 49)
    # the control: the substitute the sweeps left alone is still valid
    assert not rejected(flags)[3, 3] and valid_fraction(flags) == 1.0


def test_method_none_keeps_everything():
    u, v, _, _ = smooth_field()
    pu, pv, bad = plant(u, v, 0.05)
    ou, _, flags = validate(pu, pv, np.zeros_like(bad), ValidationConfig(method="none"))
    assert np.all(flags == 0) and np.array_equal(ou, pu)


def test_classic_median_test_uses_px():
    u, v, _, _ = smooth_field()
    pu, pv, bad = plant(u, v, 0.05)
    flags = validate(pu, pv, np.zeros_like(bad),
                     ValidationConfig(method="classic", threshold=1.0))[2]
    caught = (flags & FLAG_MEDIAN) > 0
    # planted errors are >= 1.5 px, the field's neighbour differences < 0.3 px
    assert np.all(caught[bad]) and caught[~bad].sum() <= 0.01 * bad.size


def test_peak_ratio_and_height_tests():
    u, v, _, _ = smooth_field(20, 20)
    ratio = np.full(u.shape, 3.0)
    height = np.full(u.shape, 0.6)
    ratio[3, 4] = 1.05
    height[10, 11] = 0.05
    cfg = ValidationConfig(peak_ratio_min=1.2, peak_height_min=0.1)
    _, _, flags = validate(u, v, np.zeros(u.shape, bool), cfg, ratio=ratio, height=height)
    assert flags[3, 4] & FLAG_PEAK_RATIO and flags[3, 4] & FLAG_REPLACED
    assert flags[10, 11] & FLAG_PEAK_HEIGHT
    assert np.count_nonzero(flags & (FLAG_PEAK_RATIO | FLAG_PEAK_HEIGHT)) == 2


def test_second_peak_substitution():
    u, v, tu, tv = smooth_field()
    pu, pv, bad = plant(u, v, 0.05)
    # the true displacement is available as the second peak of every outlier
    alt = (np.where(bad, u, np.nan), np.where(bad, v, np.nan))
    junk = (np.full(u.shape, 40.0), np.full(u.shape, 40.0))
    cfg = ValidationConfig(substitute_peaks=2)
    ou, ov, flags = validate(pu, pv, np.zeros_like(bad), cfg, alternatives=[junk, alt])
    sub = (flags & FLAG_SUBSTITUTED) > 0
    assert np.array_equal(sub, bad)  # the junk (first alternative) fails, the true one passes
    assert np.allclose(ou[bad], u[bad]) and not np.any(flags[bad] & FLAG_REPLACED)
    none = validate(pu, pv, np.zeros_like(bad), ValidationConfig(substitute_peaks=0),
                    alternatives=[alt])[2]
    assert not np.any(none & FLAG_SUBSTITUTED)


def test_weighted_replacement_favours_near_neighbours():
    u = np.zeros((3, 3))
    u[0, :] = 1.0  # edge neighbours: (0,1) is 1 px away, (0,0) and (0,2) diagonal
    bad = np.zeros((3, 3), bool)
    bad[1, 1] = True
    avg = replace_outliers(u, u, bad)[0][1, 1]
    wtd = replace_outliers(u, u, bad, weighted=True)[0][1, 1]
    assert avg == pytest.approx(3 / 8)
    w_edge, w_diag = 1.0, 1 / np.sqrt(2)
    assert wtd == pytest.approx((w_edge + 2 * w_diag) / (4 * w_edge + 4 * w_diag))


def test_masked_vectors_are_flagged_and_left_out_of_the_test():
    u, v, _, _ = smooth_field(20, 20)
    masked = np.zeros(u.shape, bool)
    masked[5:9, 5:9] = True
    pu = np.where(masked, 50.0, u)  # garbage under the mask must not spoil its neighbours
    ou, ov, flags = validate(pu, v, np.zeros(u.shape, bool), ValidationConfig(), masked=masked)
    assert np.all(flags[masked] & FLAG_MASKED)
    assert not np.any(flags[~masked] & FLAG_MEDIAN)
    assert np.all(np.isfinite(ou)) and np.abs(ou - u)[masked].max() < 1.0


def test_sorting_network_sorts_every_zero_one_input():
    # the zero-one principle: a comparator network that sorts all 2^8 0/1 inputs sorts all
    cases = np.array(list(itertools.product([0.0, 1.0], repeat=8))).T  # (8, 256)
    assert np.array_equal(_sort0(cases.copy()), np.sort(cases, axis=0))


def test_nan_median_of_the_network_matches_numpy():
    rng = np.random.default_rng(3)
    u = rng.normal(size=(40, 50))
    valid = rng.random(u.shape) < 0.3  # some vectors have no valid neighbour
    (med, res), _ = median_stats_numpy(u, u, 1, valid)
    nb = np.full((42, 52), np.nan)
    nb[1:-1, 1:-1] = np.where(valid, u, np.nan)
    stack = np.stack([nb[1 + dy:41 + dy, 1 + dx:51 + dx] for dy in (-1, 0, 1) for dx in (-1, 0, 1)
                      if dy or dx])
    empty = np.all(np.isnan(stack), axis=0)
    assert empty.any() and (~empty).any()
    with np.errstate(all="ignore"), pytest.warns(RuntimeWarning):
        ref = np.nanmedian(stack, axis=0)
    np.testing.assert_array_equal(med, ref)
    with np.errstate(all="ignore"), pytest.warns(RuntimeWarning):
        ref_res = np.nanmedian(np.abs(stack - ref), axis=0)
    np.testing.assert_array_equal(res, ref_res)


@pytest.mark.parametrize("radius", [1, 2, 3])
@pytest.mark.parametrize("shape", [(1, 1), (1, 6), (9, 4), (37, 41)])
def test_median_kernel_equals_the_numpy_reference(runtime, radius, shape):
    rng = np.random.default_rng(radius * 100 + shape[1])
    u = 5 * rng.normal(size=shape)
    v = rng.normal(size=shape)
    valid = rng.random(shape) < 0.7
    got = MedianStats(runtime, shape, radius)(u, v, radius, valid)
    ref = median_stats_numpy(u, v, radius, valid)
    exact = "cl_khr_fp64" in runtime.device.extensions
    for g_pair, r_pair in zip(got, ref, strict=True):
        for g, r in zip(g_pair, r_pair, strict=True):
            np.testing.assert_array_equal(np.isnan(g), np.isnan(r))
            np.testing.assert_allclose(g, r, rtol=0, atol=0 if exact else 1e-5)


def test_validate_with_the_median_kernel_gives_the_numpy_result(runtime):
    u, v, _, _ = smooth_field()
    pu, pv, _ = plant(u, v, 0.05)
    no_peak = np.zeros(u.shape, bool)
    no_peak[10, 10:14] = True
    cfg = ValidationConfig()
    ref = validate(pu, pv, no_peak, cfg)
    got = validate(pu, pv, no_peak, cfg, median_stats=MedianStats(runtime, u.shape, 1))
    np.testing.assert_array_equal(got[2], ref[2])
    np.testing.assert_allclose(got[0], ref[0], atol=1e-12)
    np.testing.assert_allclose(got[1], ref[1], atol=1e-12)


def test_replacement_leaves_the_valid_component_of_a_half_missing_vector():
    u, v, _, _ = smooth_field(20, 20)
    u = u.copy()
    u[5, 5] = np.nan  # only u is missing there
    ru, rv = replace_outliers(u, v, np.zeros(u.shape, bool))
    assert np.isfinite(ru[5, 5])
    assert rv[5, 5] == v[5, 5]


SWEEPS = ValidationConfig(threshold=1.5, replacement="weighted", final_sweeps=10)


def test_final_sweeps_leave_no_vector_failing_the_test():
    # a field with planted outliers in clusters (3x3 blocks: the centre, among its own
    # kind, passes the first sweep) that no earlier validation caught
    u, v, tu, tv = smooth_field(noise=0.01)
    pu, pv = u.copy(), v.copy()
    planted = np.zeros(u.shape, bool)
    for y, x in [(5, 5), (20, 30), (40, 12), (50, 60), (31, 45)]:
        planted[y:y + 3, x:x + 3] = True
    pu[planted] += 3.0
    pv[planted] -= 2.0
    flags = np.zeros(u.shape, np.uint8)
    su, sv, sf = sweep_final(pu, pv, flags, SWEEPS)
    r = normalized_median_residual(su, sv, eps=SWEEPS.eps)
    assert np.all(r <= SWEEPS.threshold), np.sum(r > SWEEPS.threshold)
    assert np.all((sf[planted] & (FLAG_MEDIAN | FLAG_REPLACED)) == FLAG_MEDIAN | FLAG_REPLACED)
    # their neighbours' median, biased by the cluster's own members within the field's
    # change over two vector steps (0.27 px a step here), against the planted 3.6 px
    assert np.hypot(su - tu, sv - tv)[planted].max() < 0.6
    assert np.sum(sf > 0) <= planted.sum() + 0.005 * u.size  # few others touched
    # the control: one sweep leaves the clusters' centres failing
    one = sweep_final(pu, pv, flags, SWEEPS.replace(final_sweeps=1))
    assert np.any(normalized_median_residual(one[0], one[1]) > SWEEPS.threshold)
    # and none, the field as it was
    none = sweep_final(pu, pv, flags, SWEEPS.replace(final_sweeps=0))
    np.testing.assert_array_equal(none[0], pu)
    np.testing.assert_array_equal(none[2], flags)


def test_final_sweeps_and_masked_fills_and_flag_only_fields():
    u, v, _, _ = smooth_field(noise=0.01)
    flags = np.zeros(u.shape, np.uint8)
    flags[10:14, 10:14] = FLAG_MASKED
    flags[30:34, 30:34] = FLAG_NO_SIGNAL | FLAG_REPLACED  # fills: windows without signal
    pu = u.copy()
    pu[10:14, 10:14] = 50.0  # a masked vector holds anything
    pu[30:34, 30:34] = u[30:34, 30:34]
    pu[31, 31] = u[31, 31] - 5.0  # a fill out of line with the fills and vectors around
    pu[20, 20] = u[20, 20] + 4.0
    su, sv, sf = sweep_final(pu, v, flags, SWEEPS)
    np.testing.assert_array_equal(su[10:14, 10:14], 50.0)
    np.testing.assert_array_equal(sf[10:14, 10:14], FLAG_MASKED)
    # the fill takes its neighbours' median, its flags as they were
    assert abs(su[31, 31] - u[31, 31]) < 0.35
    np.testing.assert_array_equal(sf[30:34, 30:34], FLAG_NO_SIGNAL | FLAG_REPLACED)
    # masked values are never a neighbour's: nothing near the block moves towards 50
    # (beside a block the neighbourhood is one-sided, as in validate(): a vector there
    # may take the one-sided median, within the field's change over a vector step)
    out = np.ones(u.shape, bool)
    out[10:14, 10:14] = False
    assert np.abs(su - u)[out].max() < 0.35
    assert abs(su[20, 20] - u[20, 20]) < 0.1 and sf[20, 20] == FLAG_MEDIAN | FLAG_REPLACED
    # a fill is never a measured vector's neighbour: a measured vector amid wild fills
    # (all its neighbours) is left as it is
    wild, wflags = pu.copy(), flags.copy()
    wild[30:34, 30:34] = -50.0
    wild[31, 31], wflags[31, 31] = u[31, 31], 0
    wu = sweep_final(wild, v, wflags, SWEEPS)[0]
    assert wu[31, 31] == u[31, 31]
    keep = sweep_final(pu, v, flags, SWEEPS.replace(replacement="none"))
    np.testing.assert_array_equal(keep[0], pu)


def test_final_sweeps_with_the_median_kernel_give_the_numpy_result(runtime):
    u, v, _, _ = smooth_field()
    pu, pv, _ = plant(u, v, 0.05)
    flags = np.zeros(u.shape, np.uint8)
    ref = sweep_final(pu, pv, flags, SWEEPS)
    got = sweep_final(pu, pv, flags, SWEEPS, median_stats=MedianStats(runtime, u.shape, 1))
    np.testing.assert_array_equal(got[2], ref[2])
    np.testing.assert_allclose(got[0], ref[0], atol=1e-12)
    np.testing.assert_allclose(got[1], ref[1], atol=1e-12)


@pytest.mark.parametrize("bad", [-1, 2.5, True])
def test_final_sweeps_must_be_a_count(bad):
    from pairs_cl.errors import ConfigError

    with pytest.raises(ConfigError, match="final_sweeps"):
        ValidationConfig(final_sweeps=bad)


def test_final_sweeps_leave_a_synthetic_field_alone(runtime, monkeypatch):
    # accurate's final field on a synthetic pair holds no vector of weak correlation that
    # fails its own median test after the filter: the sweeps change nothing (measured at
    # 1024 px: nothing on 10 of 11 conditions, 41 vectors beside the wall of 'wall-glare',
    # RMS unchanged: docs/presets.md).  The control: judging every vector with a threshold
    # of 0.3, the sweeps do change it.
    import pairs_cl
    from pairs_cl import engine as engine_module
    from pairs_cl import synthetic

    acc = pairs_cl.preset("accurate")
    p = synthetic.condition_pair("snr-10", (384, 384), seed=1)

    def run(cfg, sweeps):
        c = cfg if sweeps else cfg.replace(validation=cfg.validation.replace(final_sweeps=0))
        ds = pairs_cl.Engine(c, runtime=runtime).process(p.frame_a, p.frame_b)
        return ds.u.values, ds.v.values

    on, off = run(acc, True), run(acc, False)
    np.testing.assert_array_equal(on[0], off[0])
    np.testing.assert_array_equal(on[1], off[1])
    monkeypatch.setattr(engine_module, "weak_correlation",
                        lambda ratio, height: np.ones(np.shape(ratio), bool))
    strict = acc.replace(validation=acc.validation.replace(threshold=0.3))
    assert np.any(run(strict, True)[0] != run(strict, False)[0])


def test_final_sweeps_judge_only_the_suspects():
    u, v, _, _ = smooth_field(noise=0.01)
    pu = u.copy()
    pu[20, 20] += 4.0
    pu[40, 40] += 4.0
    suspect = np.zeros(u.shape, bool)
    suspect[20, 20] = True
    su, _, sf = sweep_final(pu, v, np.zeros(u.shape, np.uint8), SWEEPS, suspect=suspect)
    assert abs(su[20, 20] - u[20, 20]) < 0.1 and su[40, 40] == pu[40, 40]
    assert sf[40, 40] == 0


def test_weak_correlation():
    ratio = np.array([1.0, 1.9, 2.0, 5.0, 5.0, np.nan])
    height = np.array([0.9, 0.9, 0.9, 0.9, 0.4, 0.9])  # median 0.9: half is 0.45
    assert weak_correlation(ratio, height).tolist() == [True, True, False, False, True, True]
