"""The ``>>>`` examples of the prompt-guidance modules run and print what they say."""

import doctest
import importlib

import pytest
import torch


@pytest.mark.parametrize("name", ["torchrl_hdp.eval.prompts", "torchrl_hdp.eval.supervisor"])
def test_examples(name):
    torch.manual_seed(0)
    module = importlib.import_module(name)
    result = doctest.testmod(module, extraglobs={"torch": torch}, optionflags=doctest.ELLIPSIS)
    assert result.attempted > 0 and result.failed == 0
