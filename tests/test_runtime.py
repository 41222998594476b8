"""The OpenCL runtime layer: device choice, memoised builds, build errors with their log."""

import pytest

from pairs_cl.errors import DeviceError, DeviceMemoryError, NoDeviceError
from pairs_cl.runtime import DeviceNotFoundError, KernelBuildError, Runtime, kernel_source


def test_programs_are_memoised(runtime):
    a = runtime.program("velocity_average.cl")
    assert runtime.program("velocity_average.cl") is a
    assert runtime.program("velocity_average.cl", {"UNUSED": 1}) is not a


def test_build_error_carries_the_log(runtime):
    with pytest.raises(KernelBuildError) as info:
        runtime.program("correlate.cl", {"WH": "not_a_number", "WW": 32})
    err = info.value
    assert err.name == "correlate.cl" and err.defines["WH"] == "not_a_number"
    assert "not_a_number" in err.log and "error" in err.log.lower()


def test_kernel_sources_come_from_the_package():
    assert "__kernel void correlate" in kernel_source("correlate.cl")
    with pytest.raises(FileNotFoundError, match="no OpenCL source"):
        kernel_source("nope.cl")


def test_device_selection_by_environment(monkeypatch):
    monkeypatch.setenv("PAIRS_CL_DEVICE", "portable")
    assert "Portable" in Runtime().device.platform.name
    monkeypatch.setenv("PAIRS_CL_DEVICE", "0:0")
    assert Runtime().device is not None
    monkeypatch.setenv("PAIRS_CL_DEVICE", "no-such-device-anywhere")
    with pytest.raises(DeviceNotFoundError, match="available"):
        Runtime()
    monkeypatch.setenv("PAIRS_CL_DEVICE", "7:3")
    with pytest.raises(DeviceNotFoundError, match="no device 3 on platform 7"):
        Runtime()


def test_errors_are_the_packages_device_errors():
    assert issubclass(KernelBuildError, DeviceError) and DeviceNotFoundError is NoDeviceError


def test_a_source_that_fails_to_build_gives_one_readable_line(runtime):
    with pytest.raises(KernelBuildError) as info:
        runtime.build("broken.cl", "__kernel void f(__global float *x) { x[0] = y; }")
    err = info.value
    assert "\n" not in str(err) and "broken.cl" in str(err) and runtime.description in str(err)
    assert "y" in err.log and "error" in err.log.lower()
    # control: the same source, corrected, builds
    runtime.build("fixed.cl", "__kernel void f(__global float *x) { x[0] = 1.0f; }")


def test_a_huge_buffer_is_a_device_memory_error(runtime):
    with pytest.raises(DeviceMemoryError, match="MiB") as info:
        runtime.empty(1 << 50)
    assert isinstance(info.value, MemoryError) and "\n" not in str(info.value)
    assert runtime.empty(1 << 20) is not None  # control: a modest one is fine


def test_cli_says_one_line_for_a_bad_device_choice(monkeypatch, capsys, tmp_path):
    from pairs_cl.cli import main

    monkeypatch.setenv("PAIRS_CL_DEVICE", "nonexistent")
    assert main(["demo", "-q", "--size", "128", "-o", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "PAIRS_CL_DEVICE='nonexistent'" in err
    assert "available" in err and "Traceback" not in err


def test_cli_exit_status_1_when_the_device_runs_out(monkeypatch, capsys, tmp_path, runtime):
    import pairs_cl.engine
    from pairs_cl.cli import main

    def too_big(self, *a, **k):
        runtime.empty(1 << 50)

    monkeypatch.setattr(pairs_cl.engine.Engine, "process", too_big)
    assert main(["demo", "-q", "--size", "128", "-o", str(tmp_path)]) == 1
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "cannot hold a buffer" in err
