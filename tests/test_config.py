"""Configuration objects: validated at the edge, serialisable, presets overridable."""

import json

import pytest

from pairs_cl import ConfigError, PassConfig, PIVConfig, load_config, preset, preset_names
from pairs_cl.config import CorrelationConfig, DeformationConfig, ValidationConfig


def test_round_trip_through_dict_and_json():
    for name in preset_names():
        c = preset(name)
        assert PIVConfig.from_dict(json.loads(c.to_json())) == c


def test_accurate_and_fast_presets_are_what_the_docs_say():
    acc = preset("accurate")
    assert [(p.window, p.step) for p in acc.passes] == [
        ((64, 64), (32, 32)), ((32, 32), (16, 16)), ((32, 32), (8, 8)), ((32, 32), (8, 8))]
    assert acc.deformation.image_interpolation == "bspline3"
    # issue 13: Gaussian weighting (sigma 0.3), 4 iterations, B-spline 7 at the end,
    # median test 1.5 with second-peak substitution (docs/presets.md, "Robustness")
    assert (acc.correlation.weighting, acc.correlation.gaussian_sigma) == ("gaussian", 0.3)
    assert acc.final_iterations == 4 and acc.deformation.velocity_radius == 3
    assert acc.deformation.final_image_interpolation == "bspline7"
    assert acc.correlation.uncertainty == "statistics"  # u_std, v_std (docs/uncertainty.md)
    v = acc.validation
    assert (v.threshold, v.substitute_peaks, v.replacement) == (1.5, 1, "weighted")
    # the field between sparse particles smoothed (docs/presets.md, "Sparse seeding")
    assert acc.deformation.sparse_smoothing == 0.6
    assert all(preset(n).deformation.sparse_smoothing == 0.0 for n in preset_names()
               if n != "accurate")
    # sparse windows arbitrated by windows twice the size (docs/presets.md, "Sparse
    # windows"); off in the other presets
    assert acc.correlation.sparse_window == 12.0
    assert all(preset(n).correlation.sparse_window == 0.0 for n in preset_names()
               if n != "accurate")
    fast = preset("fast")
    assert [p.window[0] for p in fast.passes] == [64, 32]
    assert fast.deformation.image_interpolation == "bilinear"


@pytest.mark.parametrize("make,words", [
    (lambda: PassConfig(window=31), ["PassConfig.window", "even numbers", "31"]),
    (lambda: PassConfig(step=0), ["PassConfig.step", ">= 1", "0"]),
    (lambda: PassConfig(window=32, max_displacement=20), ["max_displacement", "15"]),
    (lambda: CorrelationConfig(weighting="hamming"), ["weighting", "'blackman'", "hamming"]),
    (lambda: ValidationConfig(threshold=-1), ["threshold", "-1"]),
    (lambda: DeformationConfig(image_interpolation="cubic"), ["image_interpolation", "cubic"]),
    (lambda: DeformationConfig(sparse_smoothing=-0.5), ["sparse_smoothing", ">= 0", "-0.5"]),
    (lambda: DeformationConfig(sparse_smoothing="lots"), ["sparse_smoothing", "lots"]),
    (lambda: CorrelationConfig(sparse_window=-2), ["sparse_window", ">= 0", "-2"]),
    (lambda: PIVConfig(passes=()), ["passes", "at least one"]),
    (lambda: PIVConfig.from_dict({"passes": [{"window": 32, "stpe": 8}]}), ["stpe", "passes[0]"]),
    (lambda: PIVConfig.from_dict({"schema_version": 99}), ["schema_version", "99"]),
    (lambda: preset("turbo"), ["turbo", "accurate"]),
])
def test_errors_name_the_field_the_allowed_values_and_the_value(make, words):
    with pytest.raises(ConfigError) as info:
        make()
    for w in words:
        assert w in str(info.value)


def test_a_particle_count_needs_the_texture_test():
    """signal_particles qualifies the texture test (signal_min): without it the count
    would be taken and never used; the control: both, or neither, are taken."""
    with pytest.raises(ConfigError, match=r"ValidationConfig\.signal_particles needs "
                       r"signal_min to be set.*; got 8"):
        ValidationConfig(signal_particles=8)
    assert ValidationConfig(signal_min=1.15, signal_particles=8).signal_particles == 8
    assert ValidationConfig().signal_particles is None
    acc = preset("accurate").validation
    with pytest.raises(ConfigError, match="signal_particles needs signal_min"):
        acc.replace(signal_min=None)
    assert acc.replace(signal_min=None, signal_particles=None).signal_min is None


def test_rectangular_windows_and_replace():
    p = PassConfig(window=(16, 32), step=(8, 16))
    assert p.window == (16, 32) and p.step == (8, 16)
    assert p.search_radius == (4.0, 8.0)
    c = preset("accurate")
    c2 = c.replace(validation=ValidationConfig(threshold=3.0))
    assert c2.validation.threshold == 3.0 and c.validation.threshold == 1.5


def test_validation_replace_is_the_method_and_replacement_the_field():
    v = ValidationConfig()
    # the field was named 'replace' and hid the method: v.replace(...) was a TypeError
    w = v.replace(threshold=3.0, replacement="none")
    assert (w.threshold, w.replacement) == (3.0, "none") and v.replacement == "average"


@pytest.mark.parametrize("obj", [preset("fast"), ValidationConfig(), PassConfig()])
def test_replace_with_an_unknown_field_is_a_config_error(obj):
    with pytest.raises(ConfigError) as info:
        obj.replace(nonsense=1)
    msg = str(info.value)
    assert type(obj).__name__ in msg and "nonsense" in msg and "known fields" in msg
    assert fields_of(obj)[0] in msg


def fields_of(obj):
    import dataclasses

    return [f.name for f in dataclasses.fields(obj)]


def test_old_replace_key_is_read_with_a_deprecation_note(tmp_path):
    f = tmp_path / "old.toml"
    f.write_text('preset = "fast"\n[validation]\nreplace = "weighted"\n')
    with pytest.warns(DeprecationWarning, match="'replace' is deprecated.*'replacement'"):
        c = load_config(f)
    assert c.validation.replacement == "weighted"
    old = preset("fast").to_dict()
    old["validation"]["replace"] = old["validation"].pop("replacement")
    with pytest.warns(DeprecationWarning):
        assert PIVConfig.from_dict(old) == preset("fast")
    both = {"replace": "average", "replacement": "weighted"}
    with pytest.raises(ConfigError, match="not both"):
        ValidationConfig.from_dict(both)


def test_load_toml_with_preset_override(tmp_path):
    f = tmp_path / "my.toml"
    f.write_text('preset = "accurate"\n[validation]\nthreshold = 3.5\n')
    c = load_config(f)
    assert c.validation.threshold == 3.5
    assert c.passes == preset("accurate").passes


def test_load_json_and_bad_files(tmp_path):
    f = tmp_path / "c.json"
    f.write_text(preset("fast").to_json())
    assert load_config(f) == preset("fast")
    bad = tmp_path / "bad.toml"
    bad.write_text("passes = [")
    with pytest.raises(ConfigError, match="not valid TOML"):
        load_config(bad)
    with pytest.raises(ConfigError, match="cannot read"):
        load_config(tmp_path / "missing.toml")
