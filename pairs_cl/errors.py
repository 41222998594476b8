"""Exceptions of pairs-cl meant for people: each says what was wrong, where, and what to do."""

from __future__ import annotations

__all__ = ["PairsError", "ConfigError", "InputError", "CancelledError", "DeviceError",
           "NoDeviceError", "KernelBuildError", "DeviceMemoryError", "QualityWarning"]


class PairsError(Exception):
    """Base class of the user-facing errors of pairs-cl."""


class ConfigError(PairsError, ValueError):
    """A configuration value is not allowed (the message names the field, the allowed values
    and the value given)."""


class InputError(PairsError, ValueError):
    """An input image or array cannot be processed (the message says which and why)."""


class CancelledError(PairsError):
    """Processing was cancelled (raised between passes when the cancel event is set)."""


class DeviceError(PairsError, RuntimeError):
    """The OpenCL device could not do the work (not a mistake in the user's input)."""


class NoDeviceError(DeviceError):
    """No OpenCL platform or device matches (the message lists what exists and how to
    choose one with ``PAIRS_CL_DEVICE``)."""


class KernelBuildError(DeviceError):
    """An OpenCL program failed to build; the message carries the device and the build
    log."""


class DeviceMemoryError(DeviceError, MemoryError):
    """The device ran out of memory for a buffer (the message says how much was asked and
    what to reduce)."""


class QualityWarning(UserWarning):
    """A result was made but is poor: e.g. most of its vectors failed validation (the
    result says so in its attributes too)."""
