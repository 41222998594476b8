"""The process form: the presets, the simple / advanced / expert levels and the per-pass
table of a PIV process, with every value checked by the configuration itself.

A value typed in a field is parsed (numbers, ``none``, ``yes``/``no``, ``32`` or
``32x64``), put into a copy of the process's ``PIVConfig.to_dict()`` and the copy is
rebuilt with ``PIVConfig.from_dict``: a value the configuration refuses is refused in the
field, with the configuration's own error message, and the process keeps its last valid
configuration.  Nothing here imports tkinter.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass
from typing import Any

from pairs_cl.config import (
    INTERPOLATIONS,
    STATIONARY_MODES,
    SUBPIXEL_METHODS,
    UNCERTAINTY_METHODS,
    WEIGHTINGS,
    PIVConfig,
)
from pairs_cl.denoise import DENOISERS
from pairs_cl.errors import ConfigError
from pairs_cl.presets import preset, preset_names

from .project import Process

__all__ = ["Field", "FIELDS", "PASS_COLUMNS", "LEVELS", "ProcessForm", "parse_value"]

LEVELS = ("simple", "advanced", "expert")


@dataclass(frozen=True)
class Field:
    """One option of the form: where it lives in the config dict, how it is typed, and the
    tooltip (from the paper's glossary and the config's docstrings)."""

    path: tuple
    label: str
    kind: str  # int | float | optfloat | optint | choice | optchoice | bool | size
    level: str
    tip: str
    choices: tuple = ()
    unit: str = ""


FIELDS: tuple[Field, ...] = (
    Field(("final_window",), "Final window", "size", "simple",
          "Interrogation window of the last pass (px): an even size from 8 to 256 (not a "
          "power of two: zero-padded to the next one's FFT), square (32) or height x "
          "width (32x64).", unit="px"),
    Field(("final_step",), "Final grid step", "size", "simple",
          "Grid step of the last pass (px): window minus overlap; 8 with a 32 px window "
          "is 75 % overlap.", unit="px"),
    Field(("final_iterations",), "Final iterations", "int", "advanced",
          "Repeat the last pass this many more times (the iterations of the paper's "
          "Figure 3)."),
    Field(("denoise",), "Noise filter", "choice", "advanced",
          "'wiener': a final filter that measures the field's noise and removes only what "
          "the noise swamps (nothing on clean images); 'none': the field as measured.",
          DENOISERS),
    Field(("preprocess", "stationary"), "Stationary light", "choice", "advanced",
          "'auto': a thin band of light that does not move between the frames (a "
          "reflection band, a glare line) is found in the pair and taken away before "
          "the correlation; a pair without one, and light that moves, are left "
          "unchanged. A lit body or wall is not taken: mask it.",
          STATIONARY_MODES),
    Field(("validation", "method"), "Validation", "choice", "advanced",
          "Normalized median test (Westerweel & Scarano 2005), classic median test, or none.",
          ("median", "classic", "none")),
    Field(("validation", "threshold"), "Median threshold", "float", "advanced",
          "Outlier when the normalized residual exceeds this (2 is usual); px for 'classic'."),
    Field(("correlation", "weighting"), "Correlation window", "choice", "advanced",
          "Weighting window of the correlation (default of every pass).", WEIGHTINGS),
    Field(("correlation", "subpixel"), "Sub-pixel fit", "choice", "advanced",
          "Peak estimator: 3-point Gaussian, 2-D Gaussian, parabolic, centroid.",
          SUBPIXEL_METHODS),
    Field(("deformation", "image_interpolation"), "Image interpolation", "choice",
          "advanced", "Interpolation of the images when they are deformed.", INTERPOLATIONS),
    Field(("deformation", "velocity_radius"), "Velocity window radius", "int", "advanced",
          "Half-width (px) of the weighted-average step of the predictor; 0: none.",
          unit="px"),
    Field(("convergence",), "Convergence", "optfloat", "expert",
          "Stop the final iterations once the RMS change of the field is below this (px); "
          "'none': run them all.", unit="px"),
    Field(("deformation", "predictor_interpolation"), "Predictor interpolation", "choice",
          "expert", "Interpolation of the vector field to every pixel (dense predictor).",
          INTERPOLATIONS),
    Field(("deformation", "velocity_window"), "Velocity window", "choice", "expert",
          "Window of the weighted-average step.", WEIGHTINGS),
    Field(("deformation", "final_image_interpolation"), "Final image interpolation",
          "optchoice", "expert", "Image interpolation of the last 'final passes' passes.",
          INTERPOLATIONS),
    Field(("deformation", "final_passes"), "Final passes", "int", "expert",
          "How many of the last passes use the final image interpolation."),
    Field(("deformation", "sparse_smoothing"), "Sparse smoothing", "float", "expert",
          "Where the frames hold fewer particle images than vectors, the field each pass "
          "starts from is smoothed over this share of the particle spacing; 0: off."),
    Field(("correlation", "gaussian_sigma"), "Gaussian sigma", "float", "expert",
          "Width of the 'gaussian' windows as a fraction of their size."),
    Field(("correlation", "mask_threshold"), "Mask threshold", "float", "expert",
          "Windows with more than this share of masked pixels give no vector."),
    Field(("correlation", "sparse_window"), "Sparse window", "float", "expert",
          "Where a window holds fewer than this many particle images, a window twice its "
          "size picks its peak, or gives the vector; 0: off."),
    Field(("correlation", "sparse_window_always"), "Sparse window always", "optfloat",
          "expert",
          "Windows of fewer images than this are arbitrated whatever their vector, those "
          "up to 'Sparse window' only where their vector disagrees with its neighbours; "
          "empty: all."),
    Field(("correlation", "uncertainty"), "Uncertainty", "choice", "expert",
          "Per-vector uncertainty u_std, v_std (px): 'statistics' is calibrated on the "
          "accurate preset (docs/uncertainty.md).", UNCERTAINTY_METHODS),
    Field(("validation", "eps"), "Median eps", "float", "expert",
          "Noise level added to the median residual (px).", unit="px"),
    Field(("validation", "radius"), "Median radius", "int", "expert",
          "Neighbourhood half-size: 1 is 3x3, 2 is 5x5."),
    Field(("validation", "peak_ratio_min"), "Min peak ratio", "optfloat", "expert",
          "Reject vectors whose first-to-second peak ratio is below this (e.g. 1.2)."),
    Field(("validation", "peak_height_min"), "Min peak height", "optfloat", "expert",
          "Reject vectors whose normalised correlation peak is below this (e.g. 0.1)."),
    Field(("validation", "signal_min"), "Min image texture", "optfloat", "expert",
          "Windows whose image texture is below this many times the camera noise's (1 "
          "is pure noise; accurate: 1.15) hold no signal: flagged no_signal, filled from "
          "valid neighbours."),
    Field(("validation", "signal_particles"), "Min particle images", "optint", "expert",
          "A window of low texture still holds a signal where frames A and B hold at least "
          "this many particle images in it (geometric mean; accurate: 8; empty: the "
          "texture alone)."),
    Field(("validation", "final_sweeps"), "Final sweeps", "int", "expert",
          "Sweeps of the median test over the final, filtered field: weak-correlation "
          "vectors and fills that fail it take their neighbours' median (accurate: 10)."),
    Field(("validation", "substitute_peaks"), "Substitute peaks", "int", "expert",
          "Try the 2nd (and 3rd) correlation peak before replacing an outlier: 0, 1 or 2."),
    Field(("validation", "replacement"), "Replacement", "choice", "expert",
          "Remaining outliers become the mean or the weighted mean of valid neighbours "
          "(none: flagged only, kept as measured).",
          ("average", "weighted", "none")),
    Field(("adaptive", "weighting"), "Adaptive window", "choice", "expert",
          "Family of the adaptive windows (Astarita 2009).", WEIGHTINGS),
    Field(("adaptive", "min_width"), "Adaptive min width", "int", "expert",
          "Smallest adaptive window width (px).", unit="px"),
    Field(("adaptive", "random_error"), "Adaptive random error", "float", "expert",
          "Random error of the measurement with the full window (px).", unit="px"),
)

#: the columns of the per-pass table: (key in the pass dict, heading, kind, tooltip)
PASS_COLUMNS = (
    ("window", "Window", "size", "Interrogation window (px), power of two 8-256."),
    ("step", "Step", "size", "Grid step (px)."),
    ("max_displacement", "Max disp.", "optfloat",
     "Largest correction searched (px); 'none': a quarter of the window."),
    ("direct", "Direct", "bool", "Direct (spatial, linear) correlation instead of FFT."),
    ("weighting", "Weighting", "optchoice", "Correlation window of this pass; 'none': the "
     "default."),
    ("velocity_radius", "Vel. radius", "optint", "Weighted-average half-width of this pass "
     "(px); 'none': the default."),
    ("adaptive", "Adaptive", "bool", "Adaptive resolution (Astarita 2009)."),
)
_PASS_CHOICES = {"weighting": WEIGHTINGS}


def parse_value(text: Any, kind: str) -> Any:
    """Turn what was typed into the value the config takes; what cannot be parsed is given
    to the config as typed, so that its own message refuses it."""
    if not isinstance(text, str):
        return text
    t = text.strip()
    low = t.lower()
    if kind.startswith("opt") and low in ("", "none", "-", "default"):
        return None
    base = kind[3:] if kind.startswith("opt") else kind
    if base == "bool":
        if low in ("1", "yes", "true", "on", "y"):
            return True
        if low in ("0", "no", "false", "off", "n"):
            return False
        return t
    if base == "size":
        parts = low.replace("×", "x").replace(",", "x").split("x")
        try:
            nums = [int(p) for p in parts]
        except ValueError:
            return t
        return nums[0] if len(nums) == 1 else nums
    if base == "int":
        try:
            return int(t)
        except ValueError:
            try:
                return float(t)  # 2.5 -> the config says 'must be an integer'
            except ValueError:
                return t
    if base == "float":
        try:
            return float(t)
        except ValueError:
            return t
    return t


def _fmt(value: Any) -> str:
    if value is None:
        return "none"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, (list, tuple)):
        return str(value[0]) if len(set(value)) == 1 else "x".join(map(str, value))
    if isinstance(value, float) and value.is_integer():
        return f"{value:g}"
    return str(value)


class ProcessForm:
    """The form of one PIV process; edits go straight into ``process.config`` when valid.

    Every setter returns ``None`` when the value was taken, else the error message (and the
    process keeps its configuration)."""

    def __init__(self, process: Process):
        if process.kind not in ("piv", "stereo"):
            raise ConfigError(f"process {process.name!r} is a {process.kind_name} process, "
                              "not a PIV process")
        self.process = process
        self.errors: dict[Any, str] = {}

    # -- reading ------------------------------------------------------------------------
    @property
    def presets(self) -> tuple[str, ...]:
        return preset_names()

    @property
    def level(self) -> str:
        return self.process.level

    def fields(self, level: str | None = None) -> list[Field]:
        """The fields shown at ``level`` (and those of the levels below)."""
        level = level or self.level
        upto = LEVELS[: LEVELS.index(level) + 1]
        return [f for f in FIELDS if f.level in upto]

    def value(self, path: tuple) -> Any:
        cfg = self.process.config
        if path == ("final_window",):
            return cfg["passes"][-1]["window"]
        if path == ("final_step",):
            return cfg["passes"][-1]["step"]
        node = cfg
        for k in path:
            node = node[k]
        return node

    def text(self, path: tuple) -> str:
        return _fmt(self.value(path))

    def passes(self) -> list[dict[str, str]]:
        """The per-pass table as text, one dict per pass (keys of PASS_COLUMNS)."""
        return [{k: _fmt(p.get(k)) for k, *_ in PASS_COLUMNS}
                for p in self.process.config["passes"]]

    def summary(self) -> str:
        cfg = self.process.piv_config()
        passes = " -> ".join(f"{_fmt(p.window)}/{_fmt(p.step)}" for p in cfg.passes)
        extra = f" + {cfg.final_iterations} iterations" if cfg.final_iterations else ""
        name = self.process.preset or "custom"
        return f"{name}: passes {passes}{extra}, {cfg.correlation.weighting}, " \
               f"{cfg.deformation.image_interpolation}"

    # -- writing ------------------------------------------------------------------------
    def _commit(self, key: Any, new: dict) -> str | None:
        try:
            cfg = PIVConfig.from_dict(new)
        except ConfigError as exc:
            self.errors[key] = str(exc)
            return str(exc)
        except (TypeError, ValueError) as exc:  # a shape the config does not take
            self.errors[key] = f"{key}: {exc}"
            return self.errors[key]
        self.errors.pop(key, None)
        self.process.config = cfg.to_dict()
        self.process.preset = None  # edited: no longer the preset as it is
        return None

    def set_level(self, level: str) -> None:
        if level not in LEVELS:
            raise ConfigError(f"level must be one of {', '.join(LEVELS)}; got {level!r}")
        self.process.level = level

    def set_preset(self, name: str) -> str | None:
        try:
            cfg = preset(name)
        except ConfigError as exc:
            return str(exc)
        self.process.config = cfg.to_dict()
        self.process.preset = name
        self.errors.clear()
        return None

    def set(self, path: tuple, text: Any) -> str | None:
        """Set one field from what was typed; None or the config's error message."""
        fld = next((f for f in FIELDS if f.path == path), None)
        if fld is None:
            raise KeyError(f"no field {path!r}")
        value = parse_value(text, fld.kind)
        new = copy.deepcopy(self.process.config)
        if path == ("final_window",):
            new["passes"][-1]["window"] = value
        elif path == ("final_step",):
            new["passes"][-1]["step"] = value
        else:
            node = new
            for k in path[:-1]:
                node = node[k]
            node[path[-1]] = value
        return self._commit(path, new)

    def set_pass(self, index: int, key: str, text: Any) -> str | None:
        kind = next((c[2] for c in PASS_COLUMNS if c[0] == key), None)
        if kind is None:
            raise KeyError(f"no pass column {key!r}")
        new = copy.deepcopy(self.process.config)
        value = parse_value(text, kind)
        if key == "max_displacement":
            new["passes"][index]["max_displacement_fraction"] = None
        new["passes"][index][key] = value
        err = self._commit(("passes", index, key), new)
        if err is not None:
            return f"pass {index + 1}: {err}"
        return None

    def add_pass(self) -> str | None:
        new = copy.deepcopy(self.process.config)
        new["passes"].append(copy.deepcopy(new["passes"][-1]))
        return self._commit(("passes",), new)

    def remove_pass(self, index: int) -> str | None:
        new = copy.deepcopy(self.process.config)
        if len(new["passes"]) <= 1:
            return "a process needs at least one pass"
        del new["passes"][index]
        return self._commit(("passes",), new)

    def blocking(self) -> list[str]:
        """What blocks a run (shown before Run): the fields whose last value was refused."""
        return [f"{'.'.join(map(str, k)) if isinstance(k, tuple) else k}: {v}"
                for k, v in self.errors.items()]
