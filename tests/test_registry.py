"""One registry per family of names: the configuration, the kernels and the docs agree."""

from pathlib import Path

import pytest

from pairs_cl import config, registry
from pairs_cl.errors import ConfigError
from pairs_cl.peak import SUBPIXEL_CODES
from pairs_cl.windows import window_profile

DOC = Path(__file__).resolve().parents[1] / "docs" / "architecture.md"


def test_configuration_names_come_from_the_registry():
    assert config.INTERPOLATIONS == tuple(registry.INTERPOLATION_KINDS)
    assert config.WEIGHTINGS == tuple(registry.WEIGHTINGS)
    assert config.SUBPIXEL_METHODS == tuple(registry.SUBPIXEL_ESTIMATORS)
    assert config.VALIDATION_METHODS == tuple(registry.VALIDATION_METHODS)
    assert SUBPIXEL_CODES is registry.SUBPIXEL_ESTIMATORS


def test_a_name_outside_the_registry_is_refused():
    with pytest.raises(ConfigError, match="nogueira2005"):
        config.CorrelationConfig(weighting="hamming")
    with pytest.raises(ConfigError, match="weighting must be one of"):
        window_profile("hamming", [0.0])


def test_the_docs_list_exactly_the_registered_names():
    assert registry.markdown() in DOC.read_text(encoding="utf-8")
