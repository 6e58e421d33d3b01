"""The docstring examples of the core modules run and print what they claim."""

import doctest
import importlib

import pytest

MODULES = ["kornia_sobelnet", "kornia_sobelnet.ops", "kornia_sobelnet.perf", "kornia_sobelnet.sobelnet",
           "kornia_sobelnet.desnet", "kornia_sobelnet.detector", "kornia_sobelnet.feature", "kornia_sobelnet.matching",
           "kornia_sobelnet.collection", "kornia_sobelnet.bench.report"]


@pytest.mark.parametrize("name", MODULES)
def test_docstring_examples(name):
    result = doctest.testmod(importlib.import_module(name), optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE)
    assert result.attempted > 0 and result.failed == 0
