"""Small HDP networks and macro-transition batches shared by the loss tests."""

from __future__ import annotations

import torch
from tensordict import TensorDict

from torchrl_hdp.modules import Actor, Critic, Guider

OBS, ACT, CON, T_O, T_P, T_R, B = 5, 2, 3, 2, 8, 4, 6


def make_guider(**kw) -> Guider:
    return Guider(
        OBS, CON, T_O, hidden_dims=(32, 32), step_embed_dim=16, num_diffusion_steps=10, **kw
    )


def make_actor(contact_dim: int = CON, **kw) -> Actor:
    return Actor(
        OBS,
        ACT,
        contact_dim,
        T_O,
        T_P,
        down_dims=(16, 32),
        step_embed_dim=16,
        num_diffusion_steps=5,
        **kw,
    )


def make_critic(contact_dim: int = CON, **kw) -> Critic:
    return Critic(OBS, ACT, contact_dim, T_O, T_R, hidden_dims=(32, 32), **kw)


def make_batch(batch: int = B, seed: int = 0, noise_level: bool = True) -> TensorDict:
    g = torch.Generator().manual_seed(seed)

    def r(*shape):
        return torch.rand(*shape, generator=g) * 2 - 1

    td = TensorDict(
        {
            "observation": r(batch, T_O, OBS),
            "objective_contact": r(batch, CON),
            "action": r(batch, T_P, ACT),
            "next": {
                "observation": r(batch, T_O, OBS),
                "objective_contact": r(batch, CON),
                "action": r(batch, T_P, ACT),
                "reward": (torch.rand(batch, 1, generator=g) > 0.5).float() * 10,
                "reached": torch.zeros(batch, 1, dtype=torch.bool),
            },
        },
        [batch],
    )
    td["next", "reached"] = td["next", "reward"] > 0
    if noise_level:
        td["noise_level"] = torch.arange(batch) % 3
    return td
