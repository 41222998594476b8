"""``mtf_request``: the modulation transfer function of a configured method and the
engine's plan of it, computed by the daemon for its clients (the Process tab's MTF plot).

Pure numpy/scipy (``pairs_cl.mtf``, ``pairs_cl.plan``): no engine, no device.  The cost
is bounded: 30 wavelengths, at most :data:`MAX_ITERATIONS` final iterations, at most
:data:`MAX_PASSES` passes (about a second of CPU for the presets); the server runs it off
its shell thread (a deferred reply) and at most two at a time.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from pairs_cl.config import PIVConfig
from pairs_cl.errors import ConfigError, PairsError

from .errors import ContentError, LimitError
from .protocol import short_repr

__all__ = ["check_mtf_request", "mtf_curves", "plan_text", "MAX_ITERATIONS", "MAX_PASSES"]

MAX_ITERATIONS = 100
MAX_PASSES = 16
N_WAVELENGTHS = 30
_KEYS = {"config", "shape", "backend"}


def check_mtf_request(content: Mapping) -> tuple[PIVConfig, tuple[int, int], str]:
    """``(config, shape, backend)`` of a request; ContentError (with the configuration's
    own message) or LimitError otherwise."""
    unknown = sorted(set(content) - _KEYS)
    if unknown:
        raise ContentError(f"mtf_request has no field(s) {', '.join(unknown)}; known: "
                           f"{', '.join(sorted(_KEYS))}")
    spec = content.get("config")
    if spec is None:
        raise ContentError("field 'config' is required")
    try:
        from pairs_cl.config import parse_config

        cfg = parse_config(spec, None, what="config")
    except (ConfigError, ValueError, TypeError) as exc:
        raise ContentError(str(exc)) from None
    if cfg.final_iterations > MAX_ITERATIONS:
        raise LimitError(f"the MTF is computed for at most {MAX_ITERATIONS} final iterations; "
                         f"got {cfg.final_iterations}")
    if len(cfg.passes) > MAX_PASSES:
        raise LimitError(f"the MTF is computed for at most {MAX_PASSES} passes; got "
                         f"{len(cfg.passes)}")
    shape = content.get("shape", [1024, 1024])
    if (not isinstance(shape, list) or len(shape) != 2
            or not all(isinstance(n, int) and not isinstance(n, bool) and 0 < n <= 1 << 16
                       for n in shape)):
        raise ContentError(f"shape must be [height, width] in px; got {short_repr(shape)}")
    backend = content.get("backend", "opencl")
    if not isinstance(backend, str) or len(backend) > 32:
        raise ContentError(f"backend must be a backend name; got {short_repr(backend)}")
    return cfg, (shape[0], shape[1]), backend


def mtf_curves(cfg: PIVConfig, n: int = N_WAVELENGTHS) -> tuple:
    """(wavelengths, {label: MTF}) of the configured method and of the same with 10 final
    iterations (the paper's Figure 3), from :func:`pairs_cl.mtf.method_mtf`."""
    import numpy as np

    from pairs_cl.mtf import method_mtf

    lam = np.geomspace(4, 256, n)
    fi = cfg.final_iterations
    res = method_mtf(cfg, lam, iterations=max(10, fi))
    curves = {f"as configured ({fi} final iterations)": np.asarray(res.iterations[fi], float)}
    if fi < 10:
        curves["with 10 final iterations"] = np.asarray(res.iterations[10], float)
    return lam, curves


def plan_text(config: PIVConfig | dict, shape, backend: str = "opencl") -> str:
    """The engine's own account of the method as planned (``MethodPlan.describe()``) for
    frames of ``shape`` (before pre-processing: the region of interest and the rotation
    are applied here) on ``backend``, or the reason it cannot be planned.

    ``pairs_cl.plan`` resolves the configuration with numpy and scipy only: neither the
    engine nor a backend nor pyopencl is imported."""
    from pairs_cl.plan import resolve_plan
    from pairs_cl.preprocess import output_shape

    try:
        cfg = config if isinstance(config, PIVConfig) else PIVConfig.from_dict(config)
        shape = output_shape((int(shape[0]), int(shape[1])), cfg.preprocess)
        return resolve_plan(cfg, shape, backend).describe()
    except (PairsError, ValueError) as exc:
        return f"cannot plan the method for {shape[0]}x{shape[1]} px frames: {exc}"


def mtf_reply(cfg: PIVConfig, shape, backend: str) -> dict[str, Any]:
    lam, curves = mtf_curves(cfg)
    return {"wavelengths": [float(x) for x in lam],
            "curves": [{"label": k, "mtf": [float(x) for x in v]} for k, v in curves.items()],
            "plan": plan_text(cfg, shape, backend)}
