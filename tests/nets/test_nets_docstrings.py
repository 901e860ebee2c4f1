"""Run the ``>>>`` examples of the public docstrings."""

import doctest

import pytest

from torchrl_hdp.nets import (
    embeddings,
    mlp,
    mlp_inference,
    pointnet,
    pointnet2,
    quant,
    unet1d,
    unet1d_blocks,
    unet1d_inference,
)

MODULES = [embeddings, mlp, mlp_inference, pointnet, pointnet2, quant, unet1d, unet1d_blocks,
           unet1d_inference]


@pytest.mark.parametrize("module", MODULES, ids=lambda m: m.__name__)
def test_docstring_examples(module):
    result = doctest.testmod(module, optionflags=doctest.ELLIPSIS)
    assert result.failed == 0
    assert result.attempted > 0
