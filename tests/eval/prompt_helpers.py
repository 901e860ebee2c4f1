"""A tiny planner trained in seconds to go to its objective contact (shared by the prompt tests).

The toy task: from a Push-T observation, the action chunk walks the agent in a straight line
towards the objective contact at 20 px per step. The Guider is untrained (its contacts are
noise), so the planner goes where a prompt tells it and nowhere in particular without one.
"""

from __future__ import annotations

import functools

import torch
from tensordict import TensorDict

from torchrl_hdp import Actor, Guider, HDPPolicy
from torchrl_hdp.data import Normaliser
from torchrl_hdp.envs.pusht_sim import KEYPOINTS_LOCAL, pose_to_world
from torchrl_hdp.eval import EnvPolicy
from torchrl_hdp.objectives import HDPActorLoss

T_O, T_P, T_A, SPEED = 2, 16, 8, 20.0
#: the tests' start state: agent (100, 100), block (350, 350, 0.3), out of the toy's way
START = (100.0, 100.0, 350.0, 350.0, 0.3)
BLOCK_KEYPOINTS = torch.as_tensor(pose_to_world(KEYPOINTS_LOCAL, START[2:]),
                                  dtype=torch.float32).reshape(18)


def toy_batch(n: int, g: torch.Generator) -> TensorDict:
    """Observations (n, T_o, 20), contacts (n, 3) and straight-line chunks (n, T_p, 2), px."""
    agent = 50 + 412 * torch.rand(n, 2, generator=g)
    target = 30 + 452 * torch.rand(n, 2, generator=g)
    keypoints = BLOCK_KEYPOINTS.expand(n, 18)  # the block of the tests' start state, at rest
    obs = torch.cat([keypoints, agent], -1).unsqueeze(1).expand(n, T_O, 20)
    delta = target - agent
    dist = delta.norm(dim=-1, keepdim=True).clamp_min(1e-6)
    k = torch.arange(1, T_P + 1, dtype=torch.float32).view(1, T_P, 1)
    frac = (k * SPEED / dist.unsqueeze(1)).clamp(max=1.0)
    chunk = agent.unsqueeze(1) + frac * delta.unsqueeze(1)
    contact = torch.cat([target, torch.ones(n, 1)], -1)
    return TensorDict(observation=obs.clone(), action=chunk, objective_contact=contact,
                      batch_size=[n])


@functools.lru_cache(maxsize=1)
def trained_toy_policy(steps: int = 400, seed: int = 0) -> EnvPolicy:
    """The toy planner in env units (cached: trained once per test session, ~15 s)."""
    torch.manual_seed(seed)
    g = torch.Generator().manual_seed(seed)
    norm = Normaliser(n_fingers=1, contact_obs_dims=[18, 19])
    ref = toy_batch(2048, g)
    span = torch.tensor([[0.0] * 20, [512.0] * 20])  # a fixed, sane scale for every dim
    norm.fit(TensorDict(observation=torch.cat([ref["observation"].reshape(-1, 20), span]),
                        action=torch.cat([ref["action"].reshape(-1, 2),
                                          torch.tensor([[0.0, 0.0], [512.0, 512.0]])]),
                        batch_size=[]))
    actor = Actor(20, 2, 3, T_O, T_P, down_dims=(16, 32), step_embed_dim=16,
                  num_diffusion_steps=10)
    loss = HDPActorLoss(actor, None, eta=0.0)
    optim = torch.optim.AdamW(loss.parameters(), lr=3e-3)
    for _ in range(steps):
        td = toy_batch(64, g)
        td.set("observation", norm.normalise_observation(td["observation"]))
        td.set("action", norm.normalise_action(td["action"]))
        td.set("objective_contact", norm.normalise_contact(td["objective_contact"]))
        out = loss(td)
        optim.zero_grad()
        out["loss_actor_bc"].backward()
        optim.step()
    actor.eval()
    guider = Guider(20, 3, T_O, hidden_dims=(16,), num_diffusion_steps=4).eval()
    return EnvPolicy(HDPPolicy(guider, actor, T_a=T_A), norm)
