"""The MTF of a configured method (pairs_cl.mtf): the linearised model's known answers and
its check against the engine's response to sinusoidal displacements (issue 3).

Measured cases: 256x1024 px synthetic pairs (long along x, the sinusoid's axis), 2 px
amplitude, vector validation off (the MTF is that of the linear method; the median test
rejects the crests of a clean sinusoid, see test_median_test_rejects_sinusoid_crests).
"""

import numpy as np
import pytest

from pairs_cl import (
    CorrelationConfig,
    DeformationConfig,
    PassConfig,
    PIVConfig,
    preset,
)
from pairs_cl.cli import main
from pairs_cl.errors import ConfigError
from pairs_cl.mtf import measured_response, method_mtf, plot_mtf, without_validation

ACCEPTANCE = (32.0, 48.0, 64.0, 96.0, 128.0)
SHAPE = (256, 1024)


def one_pass(weighting, window=32, step=8, predictor="bspline3", radius=0):
    return PIVConfig(passes=(PassConfig(window, step),),
                     correlation=CorrelationConfig(weighting=weighting),
                     deformation=DeformationConfig("bspline3", predictor,
                                                   velocity_radius=radius))


# -- the model's known answers -------------------------------------------------------------


def test_tophat_correlation_transfer_is_a_dirichlet_kernel():
    n = 32
    lam = np.array([n / 3, n / 2, n, 20.0, 45.0, 100.0])
    w = method_mtf(one_pass("tophat", n), lam).correlation[0]
    k = 2 * np.pi / lam
    # a top-hat of n pixels: sum of cos over the pixel offsets / n, the sampled sinc
    exact = np.sin(n * k / 2) / (n * np.sin(k / 2))
    # exact formula evaluated two ways: only rounding differs
    np.testing.assert_allclose(w, exact, atol=1e-12)
    # zeros at frequencies that are multiples of 1/window (wavelengths n, n/2, n/3)
    assert np.all(np.abs(w[:3]) < 1e-12)
    assert w[3] < 0  # the first side lobe is negative


def test_limit_equals_many_explicit_iterations_where_stable():
    lam = np.geomspace(12, 1024, 40)
    for name in ("accurate", "fast", "preview"):
        r = method_mtf(preset(name), lam, iterations=600)
        ok = r.stable & (np.abs(r.repeat_gain) < 0.95)
        assert ok.sum() > 20
        # |T| < 0.95: after 600 iterations the distance to the fixed point is < 0.95**600
        # ~ 4e-14 of the first one; 1e-9 leaves room for rounding
        np.testing.assert_allclose(r.iterations[-1, ok], r.limit[ok], atol=1e-9)


def test_tophat_without_velocity_averaging_is_unstable_blackman_is_stable():
    lam = np.geomspace(16, 2048, 200)
    top = method_mtf(one_pass("tophat"), lam, iterations=30)
    black = method_mtf(one_pass("blackman"), lam, iterations=30)
    # Astarita (2007): where the top-hat's transfer function is negative (its first side
    # lobe, 16 < lambda < 32 px for a 32 px window) the gain 1 - W exceeds 1
    unstable = top.wavelengths[~top.stable]
    assert unstable.size > 0 and unstable.min() >= 16 and unstable.max() < 32
    assert np.all(np.abs(top.repeat_gain[~top.stable]) > 1)
    # ... and repeating the pass makes those wavelengths grow without bound
    assert np.max(np.abs(top.iterations[-1, ~top.stable])) > 10
    assert black.stable.all()


def test_mtf_tends_to_one_at_long_wavelengths():
    for name in ("accurate", "fast", "preview"):
        r = method_mtf(preset(name), [4096.0, 8192.0], iterations=3)
        # windows of <= 64 px against 4096 px: 1 - W ~ (pi * 64 / 4096)^2 / 6 = 4e-4 for
        # the top-hat, less for the others; interpolation errors are smaller still
        assert np.all(np.abs(r.passes - 1) < 2e-3), name
        assert np.all(np.abs(r.limit - 1) < 2e-3), name
        assert r.stable.all()


def test_textbook_product_is_the_no_alias_limit():
    cfg = preset("fast")
    lam = np.array([48.0, 64.0, 256.0])
    exact = method_mtf(cfg, lam, iterations=0)
    book = method_mtf(cfg, lam, iterations=0, aliasing=False)
    np.testing.assert_allclose(book.gain[1], (book.velocity[1] - book.correlation[1])
                               * book.interpolation[1], atol=1e-12)
    # bilinear predictor, radius 0: the engine takes the interpolant at the vectors, the
    # exact values; the textbook (1 - W) I misses the aliases and differs by > 0.1 at
    # 64 px (the engine sides with the aliased model, see test_fast_preset_...)
    assert exact.passes[-1, 1] - book.passes[-1, 1] > 0.1
    # both agree where the grid samples the wave finely (256 px on a 16 px step)
    assert abs(exact.passes[-1, 2] - book.passes[-1, 2]) < 0.02


def test_axis_y_equals_axis_x_for_square_windows():
    lam = [24.0, 64.0, 200.0]
    rx = method_mtf(preset("accurate"), lam)
    ry = method_mtf(preset("accurate"), lam, axis="y")
    np.testing.assert_allclose(ry.iterations, rx.iterations, atol=1e-12)


def test_bad_arguments_say_what_is_wrong():
    with pytest.raises(ConfigError, match="wavelengths"):
        method_mtf(preset("fast"), [1.5])
    with pytest.raises(ConfigError, match="iterations"):
        method_mtf(preset("fast"), [64], iterations=-1)
    with pytest.raises(ConfigError, match="axis"):
        method_mtf(preset("fast"), [64], axis="z")
    with pytest.raises(ConfigError, match="image_size"):
        method_mtf(preset("fast"), [64], image_size=32)


def test_plot_marks_unstable_region(tmp_path):
    r = method_mtf(one_pass("tophat"), np.geomspace(12, 512, 80), iterations=4)
    out = plot_mtf(r, tmp_path / "mtf.png", measured={64.0: 0.9})
    assert out.stat().st_size > 10_000


# -- against the engine ----------------------------------------------------------------------


@pytest.fixture(scope="module")
def models():
    # each model with the preset's own repetitions of the last pass (``iterations[-1]``)
    return {name: method_mtf(without_validation(preset(name)), ACCEPTANCE,
                             iterations=preset(name).final_iterations)
            for name in ("accurate", "standard", "fast")}


def measured(runtime, name, lam, amplitude=2.0):
    return measured_response(without_validation(preset(name)), lam, amplitude=amplitude,
                             shape=SHAPE, seed=11, runtime=runtime)


@pytest.mark.slow
@pytest.mark.parametrize("lam", ACCEPTANCE)
def test_accurate_preset_response_matches_mtf(runtime, models, lam):
    # the preset repeats its last pass 4 times (issue 13): the model after those
    model = models["accurate"].iterations[-1, ACCEPTANCE.index(lam)]
    # issue 3 acceptance: within 0.05 (measured for issue 13's preset: +0.011 at 32 px,
    # -0.008 at 48 px; the residual is the correlation peak's small nonlinearity)
    assert abs(measured(runtime, "accurate", lam) - model) <= 0.05


@pytest.mark.slow
@pytest.mark.parametrize("lam", ACCEPTANCE)
def test_standard_preset_response_matches_mtf(runtime, models, lam):
    model = models["standard"].passes[-1, ACCEPTANCE.index(lam)]
    # issue 3 acceptance, second preset: within 0.05 (measured: within 0.015 everywhere)
    assert abs(measured(runtime, "standard", lam) - model) <= 0.05


@pytest.mark.slow
@pytest.mark.parametrize("lam", [64.0, 96.0, 128.0])
def test_fast_preset_response_matches_mtf(runtime, models, lam):
    model = models["fast"].passes[-1, ACCEPTANCE.index(lam)]
    # issue 3 acceptance: within 0.05 (measured: +0.016, -0.009, -0.018); at 64 px the
    # textbook (V - W) I model would be 0.14 off (0.910 against 1.05 measured)
    assert abs(measured(runtime, "fast", lam) - model) <= 0.05


@pytest.mark.slow
@pytest.mark.xfail(strict=True, reason="2 px amplitude is outside the linear range of the "
                   "fast preset at short wavelengths: its last pass corrects the full 2 px "
                   "wave (the coarse 32 px grid carries little or no predictor), and the "
                   "correlation peak of a window spanning +-2 px is not the weighted mean "
                   "(measured +0.059 at 32 px, +0.066 at 48 px); see docs/mtf.md")
@pytest.mark.parametrize("lam", [32.0, 48.0])
def test_fast_preset_short_wavelengths_at_2px(runtime, models, lam):
    model = models["fast"].passes[-1, ACCEPTANCE.index(lam)]
    assert abs(measured(runtime, "fast", lam) - model) <= 0.05


@pytest.mark.slow
@pytest.mark.parametrize("lam", [32.0, 48.0])
def test_fast_preset_short_wavelengths_in_the_linear_range(runtime, models, lam):
    model = models["fast"].passes[-1, ACCEPTANCE.index(lam)]
    # 0.5 px amplitude: the linear model holds (measured -0.017 and -0.005); 0.05 as in
    # the acceptance
    assert abs(measured(runtime, "fast", lam, amplitude=0.5) - model) <= 0.05


@pytest.mark.slow
# about half the vectors are rejected on purpose here: the engine's QualityWarning says so
@pytest.mark.filterwarnings("ignore::pairs_cl.errors.QualityWarning")
def test_median_test_rejects_sinusoid_crests(runtime, models):
    # why the measurements switch validation off: at a crest the 8 neighbours' residual
    # median is ~0, so the normalised median test flags the crest and replacement flattens
    # it (the fast preset measures ~0.02 for an MTF of ~1.0 at 64 px)
    from pairs_cl.mtf import _measure

    d = _measure(preset("fast"), 64.0, amplitude=2.0, shape=SHAPE, seed=11, axis="x",
                 margin=None, backend="opencl", runtime=runtime)
    assert d["replaced"] > 0.2 * d["vectors"]
    assert d["ratio"] < models["fast"].passes[-1, 2] - 0.5


# -- command line ---------------------------------------------------------------------------


def test_cli_writes_plot_and_table(tmp_path, capsys):
    out = tmp_path / "m.png"
    rc = main(["mtf", "--preset", "fast", "-o", str(out), "--wavelengths", "32,64,128",
               "--iterations", "3"])
    assert rc == 0 and out.stat().st_size > 10_000
    text = capsys.readouterr().out
    assert "limit" in text and "+3 it" in text and len(text.splitlines()) == 5


@pytest.mark.parametrize("args", [["--wavelengths", "a,b"], ["--iterations", "x"],
                                  ["--preset", "nosuch"], ["--wavelengths", "1"]])
def test_cli_user_errors_are_one_line(tmp_path, capsys, args):
    rc = main(["mtf", "-o", str(tmp_path / "m.png"), *args])
    err = capsys.readouterr().err
    assert rc == 2 and len(err.strip().splitlines()) == 1 and "error" in err
