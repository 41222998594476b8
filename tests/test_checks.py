"""pairs_cl.checks: the one positive-number check of the front end's fields and calvi's
workflow options."""

from __future__ import annotations

import pytest

from pairs_cl.checks import positive_number
from pairs_cl.errors import ConfigError


@pytest.mark.parametrize("value,want", [(2, 2.0), ("0.5", 0.5), (1e-9, 1e-9)])
def test_positive_numbers_pass(value, want):
    assert positive_number(value, "pitch", "mm") == want


@pytest.mark.parametrize("value", [0, -1, "x", None, "nan", "inf", float("inf"), 10 ** 400,
                                   True, [1]])
def test_everything_else_is_refused_with_the_field_named(value):
    with pytest.raises(ConfigError, match=r"^pitch must be a positive number \(mm\); got "):
        positive_number(value, "pitch", "mm")
