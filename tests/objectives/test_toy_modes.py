"""A 1-D problem with a known answer: the Q term pulls the Actor toward the rewarded mode.

Demonstrations hold two equally likely modes, a = −0.5 and a = +0.5 (constant
chunks, constant observation). A fixed critic scores the mean action, so it
rewards the +0.5 mode. Trained with η = 0 the Actor reproduces both modes
(about half of its samples are positive); with η > 0 the majority moves to
the rewarded mode.
"""

from __future__ import annotations

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torch import nn

from torchrl_hdp.modules import Actor
from torchrl_hdp.objectives import HDPActorLoss

T_P = 4


class MeanActionCritic(TensorDictModuleBase):
    """Q = 2 + mean(action): higher for the positive mode (no parameters to train)."""

    def __init__(self) -> None:
        super().__init__()
        self.in_keys, self.out_keys = ["observation", "action"], ["state_action_value"]
        self.contact_dim, self.action_dim, self.T_r, self.action_offset = 0, 1, T_P, 0
        self.dummy = nn.Parameter(torch.zeros(()))

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        a = tensordict.get("action")
        q = 2.0 + a.mean((-2, -1)) + 0 * self.dummy
        tensordict.set("state_action_value", q.unsqueeze(-1))
        return tensordict


def _train(eta: float, steps: int = 150, batch: int = 64, seed: int = 0) -> float:
    torch.manual_seed(seed)
    actor = Actor(
        1, 1, 0, T_o=1, T_p=T_P, down_dims=(16, 32), step_embed_dim=16, num_diffusion_steps=10
    )
    loss = HDPActorLoss(actor, MeanActionCritic(), eta=eta, denoising="oneshot")
    optim = torch.optim.AdamW(loss.parameters(), lr=2e-3)
    g = torch.Generator().manual_seed(seed)
    for _ in range(steps):
        sign = (torch.rand(batch, generator=g) < 0.5).float() * 2 - 1
        td = TensorDict(
            {
                "observation": torch.zeros(batch, 1, 1),
                "action": (0.5 * sign).view(batch, 1, 1).expand(batch, T_P, 1).clone(),
            },
            [batch],
        )
        out = loss(td)
        optim.zero_grad()
        (out["loss_actor_bc"] + out["loss_actor_q"]).backward()
        optim.step()
    with torch.no_grad():
        actor.generator = torch.Generator().manual_seed(123)
        samples = actor(TensorDict({"observation": torch.zeros(400, 1, 1)}, [400]))["action"]
    return float((samples.mean((-2, -1)) > 0).float().mean())


# ~12 s on 2 shared cores (< 60 s budget): in CI, it is the loss's correctness check
def test_q_term_moves_samples_to_the_rewarded_mode():
    frac_bc = _train(eta=0.0)
    frac_q = _train(eta=1.0)
    assert 0.3 < frac_bc < 0.7, frac_bc  # BC keeps both modes
    assert frac_q > 0.8, frac_q  # the critic's mode dominates
    assert frac_q > frac_bc + 0.2
