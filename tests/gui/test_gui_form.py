"""The process form: presets, levels, per-pass table; refused values keep the config."""

from __future__ import annotations

import pytest

from pairs_cl.config import PIVConfig
from pairs_cl.errors import ConfigError
from pairs_cl.gui_tk.form import FIELDS, ProcessForm, parse_value
from pairs_cl.gui_tk.project import Project
from pairs_cl.presets import preset


@pytest.fixture
def form():
    return ProcessForm(Project.new("p").add_process("piv"))


def test_presets_and_levels(form):
    assert "accurate" in form.presets
    assert form.set_preset("accurate") is None
    assert form.process.config == preset("accurate").to_dict()
    assert form.process.preset == "accurate"
    simple = {f.path for f in form.fields("simple")}
    expert = {f.path for f in form.fields("expert")}
    assert simple == {("final_window",), ("final_step",)}
    assert simple < {f.path for f in form.fields("advanced")} < expert == {f.path for f in FIELDS}
    assert "nope" in form.set_preset("nope")


def test_valid_edits_go_into_the_config(form):
    assert form.set(("final_window",), "16") is None
    assert form.process.config["passes"][-1]["window"] == [16, 16]
    assert form.process.preset is None  # edited: custom
    assert form.set(("validation", "threshold"), " 2.5 ") is None
    assert form.process.piv_config().validation.threshold == 2.5
    assert form.set(("convergence",), "none") is None
    assert form.set(("final_window",), "32x64") is None
    assert form.text(("final_window",)) == "32x64"
    assert form.set_pass(0, "direct", "yes") is None
    assert form.process.piv_config().passes[0].direct is True
    assert form.add_pass() is None and len(form.passes()) == 3
    assert form.remove_pass(2) is None and len(form.passes()) == 2


def _config_message(**change):
    try:
        PIVConfig.from_dict({**preset("fast").to_dict(), **change})
    except ConfigError as exc:
        return str(exc)
    raise AssertionError("the config took it")


@pytest.mark.parametrize("path, text", [
    (("final_window",), "13"), (("final_window",), "512"), (("final_window",), "abc"),
    (("final_step",), "0"), (("validation", "threshold"), "-1"),
    (("validation", "threshold"), "two"), (("validation", "radius"), "5"),
    (("validation", "method"), "mean"), (("correlation", "weighting"), "hamming"),
    (("deformation", "velocity_radius"), "2.5"), (("final_iterations",), "-1"),
    (("deformation", "final_passes"), "2"), (("validation", "peak_height_min"), "3"),
    (("convergence",), "0"), (("adaptive", "min_width"), "x"),
])
def test_invalid_values_are_refused_with_the_configs_message(form, path, text):
    before = dict(form.process.config)
    err = form.set(path, text)
    assert err, f"{path}={text!r} was taken"
    assert form.process.config == before  # nothing changed
    assert form.blocking() and err in form.blocking()[0]
    # the message is the configuration's own, word for word
    new = {k: (v.copy() if isinstance(v, dict) else v) for k, v in before.items()}
    new["passes"] = [dict(p) for p in before["passes"]]
    v = parse_value(text, next(f.kind for f in FIELDS if f.path == path))
    if path[0] in ("final_window", "final_step"):
        new["passes"][-1][path[0].split("_")[1]] = v
    elif len(path) == 1:
        new[path[0]] = v
    else:
        new[path[0]][path[1]] = v
    assert err == _config_message(**new)
    # a valid value clears the block
    ok = {"final_window": "32", "final_step": "16"}.get(path[0])
    if ok:
        assert form.set(path, ok) is None and not form.blocking()


def test_clearing_the_texture_test_with_a_particle_count_says_what_to_clear(form):
    """accurate sets signal_min and signal_particles: clearing signal_min alone is
    refused with the configuration's message naming the count (not a traceback), and
    clearing the count first lets it go."""
    assert form.set_preset("accurate") is None
    before = dict(form.process.config)
    err = form.set(("validation", "signal_min"), "")
    assert err and "signal_particles needs signal_min to be set" in err, err
    assert form.process.config == before and err in form.blocking()[0]
    assert form.set(("validation", "signal_min"), "1.15") is None and not form.blocking()
    assert form.set(("validation", "signal_particles"), "") is None
    assert form.set(("validation", "signal_min"), "") is None
    assert form.process.piv_config().validation.signal_min is None


def test_pass_table_refusals(form):
    err = form.set_pass(1, "max_displacement", "20")
    assert err.startswith("pass 2: ") and "half the window minus one" in err
    assert form.set_pass(0, "adaptive", "yes").startswith("pass 1: ")
    assert "first pass cannot be adaptive" in form.set_pass(0, "adaptive", "yes")
    assert form.set_pass(1, "weighting", "hann") is None
    assert form.passes()[1]["weighting"] == "hann"
    assert form.remove_pass(0) is None
    assert form.remove_pass(0) == "a process needs at least one pass"


def test_not_a_piv_process():
    with pytest.raises(ConfigError, match="not a PIV process"):
        ProcessForm(Project.new("p").add_process("background"))


def test_the_plan_text_is_the_engine_s_describe_without_the_engine(tmp_path):
    """The Process tab's plan (``mtf_request``'s ``plan``, computed by the daemon):
    ``MethodPlan.describe()`` for the frame after the region of interest, computed without
    loading the engine, a backend or pyopencl."""
    import subprocess
    import sys

    from pairs_cl.daemon.mtf import plan_text
    from pairs_cl.plan import resolve_plan

    proc = Project.new("p").add_process("piv")
    cfg = PIVConfig.from_dict(proc.config)
    text = plan_text(proc.config, (512, 384), "opencl")
    assert text == resolve_plan(cfg, (512, 384), "opencl").describe()
    assert text.startswith("512x384 px on opencl:")
    # the region of interest is what the engine plans for
    with_roi = PIVConfig.from_dict({**proc.config, "preprocess": {
        **proc.config["preprocess"], "roi": [0, 0, 256, 200]}}).to_dict()
    roi = plan_text(with_roi, (512, 384), "numpy")
    assert roi.startswith("256x200 px on numpy:") and roi != text
    # a frame smaller than the window: the plan's own refusal, one line
    small = plan_text(PIVConfig().to_dict(), (16, 16))
    assert small.startswith("cannot plan the method for 16x16 px frames:"), small
    code = ("import sys\n"
            "from pairs_cl.daemon.mtf import plan_text\n"
            "from pairs_cl.config import PIVConfig\n"
            "print(plan_text(PIVConfig().to_dict(), (256, 256)).splitlines()[0])\n"
            "bad = [m for m in sys.modules if m.split('.')[0] == 'pyopencl' or m in"
            " ('pairs_cl.engine', 'pairs_cl._backend_opencl', 'pairs_cl._backend_numpy',"
            " 'pairs_cl.runtime', 'pairs_cl.backend')]\n"
            "print('BAD', bad)\n")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == 0, r.stderr
    assert "256x256 px on opencl" in r.stdout and "BAD []" in r.stdout, r.stdout
