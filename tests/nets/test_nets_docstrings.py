"""Run the ``>>>`` examples of the public docstrings."""

import doctest

import pytest

from torchrl_hdp.nets import embeddings, mlp, pointnet, unet1d


@pytest.mark.parametrize("module", [embeddings, mlp, pointnet, unet1d], ids=lambda m: m.__name__)
def test_docstring_examples(module):
    result = doctest.testmod(module, optionflags=doctest.ELLIPSIS)
    assert result.failed == 0
    assert result.attempted > 0
