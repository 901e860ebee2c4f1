"""Tiny Push-T HDP parts shared by the trainer, rollout and env-transform tests (seconds on CPU).

Push-T's sizes: observations 20-D (agent 2 + block keypoints 18), actions 2-D, one finger's
contact 3-D; the networks are the smallest that still run every code path.
"""

from __future__ import annotations

import math

import torch

from torchrl_hdp import Actor, Critic, Guider, HDPPolicy
from torchrl_hdp.data import ActionNoise, Normaliser, PhasedContacts, make_replay_buffer

#: observation, action and contact sizes of Push-T
OBS, ACT, CONTACT = 20, 2, 3


def tiny_planner(T_o: int = 2, T_p: int = 16, T_a: int = 8) -> HDPPolicy:
    """An untrained planner (Guider + Actor), seeded: the same weights at every call."""
    torch.manual_seed(0)
    return HDPPolicy(
        Guider(OBS, CONTACT, T_o, hidden_dims=(8,), num_diffusion_steps=2),
        Actor(OBS, ACT, CONTACT, T_o, T_p, down_dims=(8, 16)),
        T_a=T_a,
    )


def tiny_networks() -> tuple[Guider, Actor, Critic]:
    """Guider, Actor and Critic for T_o 2, T_p 8, T_r 4 (call after seeding torch)."""
    guider = Guider(OBS, CONTACT, hidden_dims=(16,), num_diffusion_steps=5)
    actor = Actor(OBS, ACT, CONTACT, 2, 8, down_dims=(8, 16))
    critic = Critic(OBS, ACT, CONTACT, 2, 4, hidden_dims=(16,))
    return guider, actor, critic


def tiny_buffer(episodes: list) -> tuple:
    """``(replay buffer, normaliser)`` over Push-T ``episodes``: phased contacts (T_r 4), the
    fitted normaliser and the critic's action noise, batches of 8 windows (T_o 2, T_p 8)."""
    norm = Normaliser(n_fingers=1, contact_obs_dims=[18, 19]).fit(episodes)
    labeller = PhasedContacts(T_r=4, R=10.0, tau_l=3.0, tau_r=math.radians(1), tau_f=7.5)
    noise = ActionNoise(tau_n1=-0.02, tau_n2=0.02, seed=1)
    rb = make_replay_buffer(episodes, T_o=2, T_p=8, T_r=4, batch_size=8, storage="tensor",
                            seed=3, transforms=[labeller, norm, noise])  # fmt: skip
    return rb, norm
