"""Every ``>>>`` example in torchrl_hdp.viz runs and prints what it says."""

import doctest
import importlib
import importlib.util

import pytest

pytest.importorskip("pymunk")

MODULES = [
    "torchrl_hdp.viz._io",
    "torchrl_hdp.viz._pusht",
    "torchrl_hdp.viz.demos",
    pytest.param("torchrl_hdp.viz.rerun_log", marks=pytest.mark.skipif(
        importlib.util.find_spec("rerun") is None, reason="rerun-sdk not installed")),
    pytest.param("torchrl_hdp.viz.plots", marks=pytest.mark.skipif(
        importlib.util.find_spec("matplotlib") is None, reason="matplotlib not installed")),
]


@pytest.mark.parametrize("name", MODULES)
def test_viz_examples(name):
    module = importlib.import_module(name)
    result = doctest.testmod(module, optionflags=doctest.ELLIPSIS)
    assert result.attempted > 0, f"{name} has no examples"
    assert result.failed == 0
