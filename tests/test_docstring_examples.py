"""Every ``>>>`` example in the public modules runs and prints what it says."""

import doctest
import importlib

import pytest

MODULES = [
    "torchrl_hdp.diffusion.schedule",
    "torchrl_hdp.diffusion.samplers",
    "torchrl_hdp.modules.base",
    "torchrl_hdp.modules.encoder",
    "torchrl_hdp.modules.guider",
    "torchrl_hdp.modules.actor",
    "torchrl_hdp.modules.critic",
    "torchrl_hdp.modules.policy",
    "torchrl_hdp.modules.planning",
    "torchrl_hdp.modules.base",
    "torchrl_hdp.objectives.ema",
    "torchrl_hdp.objectives.guider",
    "torchrl_hdp.objectives.critic",
    "torchrl_hdp.objectives.actor",
    "torchrl_hdp.objectives.hdp",
    "torchrl_hdp.data.transforms",
    "torchrl_hdp.envs.history",
    "torchrl_hdp.envs.pusht_sim",
    "torchrl_hdp.envs.pusht",
    "torchrl_hdp.envs.pusht_render",
    "torchrl_hdp.envs.pusht_batched",
    "torchrl_hdp.envs.robosuite_points",
    "torchrl_hdp.eval.stats",
    "torchrl_hdp._io",
    "torchrl_hdp._rotation",
    "torchrl_hdp._checks",
    "torchrl_hdp.distributed",
    "torchrl_hdp.train",
    "torchrl_hdp.train.config",
    "torchrl_hdp.train.checkpoint",
    "torchrl_hdp.train.trainer",
    "torchrl_hdp.eval.policy",
    "torchrl_hdp.eval.rollout",
    "torchrl_hdp.trainers",
    # the MuJoCo demonstrators' examples run in tests/experts/ (they need robosuite)
    "torchrl_hdp.experts.base",
    "torchrl_hdp.experts.pusht",
    "torchrl_hdp.recipe",
    "torchrl_hdp.recipe.config",
    "torchrl_hdp.recipe.checkpoint",
    "torchrl_hdp.recipe.parts",
    "torchrl_hdp.recipe.pusht",
    "torchrl_hdp.recipe.robosuite",
    "torchrl_hdp.recipe.movet",
    "torchrl_hdp.recipe.pipeline",
    "torchrl_hdp.experts.collect",
    "torchrl_hdp.experts.collect_loop",
    "torchrl_hdp.experts.collect_record",
]


@pytest.mark.parametrize("name", MODULES)
def test_examples(name):
    module = importlib.import_module(name)
    import torch

    result = doctest.testmod(module, extraglobs={"torch": torch}, optionflags=doctest.ELLIPSIS)
    assert result.attempted > 0, f"{name} has no examples"
    assert result.failed == 0
