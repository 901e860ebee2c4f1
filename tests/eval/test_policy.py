"""EnvPolicy: the planner in env units, on whatever device its networks are."""

import pytest
import torch
from tensordict import TensorDict

from torchrl_hdp import Actor, Guider, HDPPolicy
from torchrl_hdp.data import Normaliser
from torchrl_hdp.eval import EnvPolicy


def _planner(point_cloud: bool) -> HDPPolicy:
    torch.manual_seed(0)
    obs = 13 if point_cloud else 20
    guider = Guider(obs, 8 if point_cloud else 3, 2, point_cloud=point_cloud,
                    hidden_dims=(16,), num_diffusion_steps=4)
    actor = Actor(obs, 10 if point_cloud else 2, 8 if point_cloud else 3, 2, 8,
                  point_cloud=point_cloud, down_dims=(8, 16), num_diffusion_steps=3)
    return HDPPolicy(guider, actor, T_a=4)


@pytest.mark.parametrize("point_cloud", [False, True], ids=["push-t", "3-d"])
def test_planning_makes_every_tensor_on_its_inputs_device(point_cloud):
    """With the default device set to 'meta', a CPU planner on CPU observations still plans:
    no tensor of the call (normalising, encoders, both samplers, de-normalising) is made on
    the default device, which is what lets the same code plan on a GPU."""
    planner = _planner(point_cloud)
    obs_dim, act_dim = (13, 10) if point_cloud else (20, 2)
    g = torch.Generator().manual_seed(1)
    fit = TensorDict(observation=torch.rand(50, obs_dim, generator=g) * 4,
                     action=torch.rand(50, act_dim, generator=g) * 4, batch_size=[50])
    policy = EnvPolicy(planner, Normaliser().fit(fit))
    td = TensorDict(observation=torch.rand(3, 2, obs_dim, generator=g) * 4, batch_size=[3])
    if point_cloud:
        td["point_cloud"] = torch.rand(3, 2, 32, 3, generator=g)
    torch.set_default_device("meta")
    try:
        out = policy(td)
    finally:
        torch.set_default_device("cpu")
    chunk = out["action_chunk"]
    assert chunk.shape == (3, 4, act_dim) and chunk.device.type == "cpu"
    assert torch.isfinite(chunk).all()
