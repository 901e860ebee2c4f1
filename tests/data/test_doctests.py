"""The docstring examples of torchrl_hdp.data run as written."""

from __future__ import annotations

import doctest
import importlib

import pytest

MODULES = ["contacts", "poses", "contact_sensing", "transforms", "replay_buffer", "normaliser",
           "episodes", "importers"]


@pytest.mark.parametrize("name", MODULES)
def test_docstring_examples(name):
    module = importlib.import_module(f"torchrl_hdp.data.{name}")
    result = doctest.testmod(module, optionflags=doctest.ELLIPSIS)
    assert result.failed == 0
