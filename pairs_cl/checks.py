"""Checks of single values given by people (a field of the front end, an option of a
request), shared by the front end and calvi's workflow."""

from __future__ import annotations

import math
from typing import Any

from pairs_cl.errors import ConfigError

__all__ = ["positive_number"]


def positive_number(value: Any, what: str, unit: str = "") -> float:
    """``value`` (a number or the text of a field) as a float > 0, or a ConfigError saying
    ``"{what} must be a positive number ({unit}); got ..."``."""
    label = f"{what} must be a positive number{f' ({unit})' if unit else ''}; got {value!r}"
    if isinstance(value, bool):
        raise ConfigError(label)
    try:
        number = float(value)
    except (TypeError, ValueError, OverflowError):
        raise ConfigError(label) from None
    if not (math.isfinite(number) and number > 0):  # also NaN and infinity
        raise ConfigError(label)
    return number
