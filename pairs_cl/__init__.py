"""pairs-cl: particle image velocimetry by iterative multigrid image deformation on OpenCL.

Conventions: image row = y downwards, column = x right, the centre of pixel (0, 0) is at
(0.0, 0.0); displacements (u, v) in px from frame A to frame B, u along +x, v along +y.

>>> import pairs_cl
>>> ds = pairs_cl.piv(frame_a, frame_b, "accurate")        # doctest: +SKIP
>>> engine = pairs_cl.Engine(pairs_cl.preset("fast"))       # doctest: +SKIP
>>> ds = engine.process(frame_a, frame_b)                   # doctest: +SKIP

The public names are imported on first use (PEP 562), so that ``import pairs_cl`` (and
``pairs-cl --help``) does not load numpy, scipy, xarray and the engine.
"""

from __future__ import annotations

import importlib

__version__ = "0.1.0"

#: public name -> the module that defines it
_LAZY = {
    "PIVConfig": ".config",
    "PassConfig": ".config",
    "CorrelationConfig": ".config",
    "ValidationConfig": ".config",
    "DeformationConfig": ".config",
    "load_config": ".config",
    "Engine": ".engine",
    "piv": ".engine",
    "preset": ".presets",
    "preset_names": ".presets",
    "read_image": ".images",
    "read_result": ".result",
    "write_result": ".result",
    "PairsError": ".errors",
    "ConfigError": ".errors",
    "InputError": ".errors",
    "CancelledError": ".errors",
}

__all__ = [
    "__version__",
    "PIVConfig",
    "PassConfig",
    "CorrelationConfig",
    "ValidationConfig",
    "DeformationConfig",
    "load_config",
    "Engine",
    "piv",
    "preset",
    "preset_names",
    "read_image",
    "read_result",
    "write_result",
    "PairsError",
    "ConfigError",
    "InputError",
    "CancelledError",
]


def __getattr__(name: str):
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'pairs_cl' has no attribute {name!r}")
    value = getattr(importlib.import_module(module, __name__), name)
    globals()[name] = value  # later look-ups skip this function
    return value


def __dir__():
    return sorted(set(globals()) | set(__all__))
