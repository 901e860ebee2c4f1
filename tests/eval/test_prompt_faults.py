"""Fault 11 of issue 24: prompt inputs that were accepted and then misread."""

from __future__ import annotations

import math

import pytest
import torch
from tensordict import TensorDict

from torchrl_hdp import Actor, Guider, HDPPolicy
from torchrl_hdp.eval.prompts import PromptQueue, as_prompts


@pytest.mark.parametrize("tau_f", [math.nan, math.inf, 0.0, -1.0])
def test_prompt_queue_refuses_a_tau_f_that_is_not_a_positive_distance(tau_f):
    with pytest.raises(ValueError, match="tau_f must be a finite number > 0"):
        PromptQueue(tau_f=tau_f)


def test_three_level_prompt_list_is_refused_not_flattened():
    nested = [[[100, 200], [300, 400]], [[150, 250], [350, 450]]]
    with pytest.raises(ValueError, match="deeper nesting"):
        as_prompts(nested)
    assert as_prompts([[100, 200], [300, 400]]).shape == (2, 3)  # two levels: K prompts


def test_partly_nan_prompt_row_is_an_error_not_the_guider():
    torch.manual_seed(0)
    guider = Guider(20, 3, 2, hidden_dims=(16,), num_diffusion_steps=3)
    actor = Actor(20, 2, 3, 2, 8, down_dims=(8, 16), num_diffusion_steps=3)
    policy = HDPPolicy(guider, actor, T_a=4)
    td = TensorDict(observation=torch.rand(2, 2, 20), batch_size=[2])
    td["prompt"] = torch.tensor([[0.1, 0.2, 1.0], [math.nan, 0.3, 1.0]])
    with pytest.raises(ValueError, match=r"prompt row \(1,\) is partly NaN"):
        policy(td)
    td["prompt"] = torch.tensor([[0.1, 0.2, 1.0], [math.nan] * 3])  # all NaN: no prompt
    out = policy(td)
    assert out["action_chunk"].shape == (2, 4, 2)
