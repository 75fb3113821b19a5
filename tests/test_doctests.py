"""The examples in the core modules' docstrings run and print what they say."""

import doctest
import importlib

import pytest

MODULES = [
    "fuzzy.membership",
    "fuzzy.controller",
    "fuzzy.fll",
    "config",
    "rng",
    "ga",
    "td",
    "gp.functional",
    "gp.hyperparameters",
    "gp.sogp",
    "gp.exact",
    "gp.fit",
    "art.module",
]


@pytest.mark.parametrize("name", MODULES)
def test_docstring_examples(name):
    module = importlib.import_module(f"fuzzyrl.{name}")
    result = doctest.testmod(module, optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE)
    assert result.attempted > 0 and result.failed == 0
