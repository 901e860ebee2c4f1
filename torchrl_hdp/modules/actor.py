"""The Actor: a conditional DDPM over action chunks A_t ~ p(A | O_t, C_t) (eq. 43)."""

from __future__ import annotations

from typing import TYPE_CHECKING

import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey
from torch import Tensor

from ..nets import ConditionalUnet1D
from .base import ConditionalDiffusionModule, DiffusionOptions

if TYPE_CHECKING:
    from typing_extensions import Unpack

__all__ = ["Actor"]


class Actor(ConditionalDiffusionModule):
    """Samples a T_p × action_dim chunk given the observation and the objective contact.

    Reads ``observation`` (*batch, T_o, obs_dim), optionally ``point_cloud``
    (*batch, T_o, N, 3) and ``objective_contact`` (*batch, contact_dim); writes
    ``action`` (*batch, T_p, action_dim). The ε-network is Diffusion Policy's
    1-D conv UNet with FiLM (global condition = [observation embedding,
    objective contact]); ``contact_dim=0`` drops the contact condition (the
    paper's no-OC ablation — with ``point_cloud=False`` this *is* Diffusion
    Policy). Horizon semantics (Diffusion Policy's): prediction index 0 is the
    time of the first observation frame, so the action at the current time t is
    index T_o − 1, and a policy executes indices T_o − 1 … T_o − 2 + T_a.

    Args:
        obs_dim, action_dim, contact_dim: sizes (contact_dim 0 = no-OC).
        T_o, T_p: observation frames and predicted actions.
        down_dims, n_res_blocks, kernel_size, n_groups, step_embed_dim: UNet shape
            (paper: (128, 256, 512), one residual block per level, kernel 5).
        num_diffusion_steps: K (paper: 10).
        contact_key, out_key: TensorDict keys.
        **options: what the Guider takes too (:class:`~torchrl_hdp.modules.base.DiffusionOptions`):
            ``point_cloud`` (condition on an object point cloud too), its encoder, the
            observation keys, the schedule, the ``sampler`` at inference, the exploration mode.

    Example:
        >>> from tensordict import TensorDict
        >>> actor = Actor(obs_dim=20, action_dim=2, contact_dim=3, down_dims=(32, 64))
        >>> td = TensorDict({"observation": torch.randn(4, 2, 20),
        ...                  "objective_contact": torch.randn(4, 3)}, [4])
        >>> actor(td)["action"].shape
        torch.Size([4, 16, 2])
    """

    def __init__(self, obs_dim: int, action_dim: int, contact_dim: int, T_o: int = 2, T_p: int = 16,
                 *, down_dims: tuple[int, ...] = (128, 256, 512), n_res_blocks: int = 1,
                 kernel_size: int = 5, n_groups: int = 8, step_embed_dim: int = 128,
                 num_diffusion_steps: int = 10, contact_key: NestedKey = "objective_contact",
                 out_key: NestedKey = "action", **options: Unpack[DiffusionOptions]) -> None:
        if contact_dim < 0:
            raise ValueError(f"contact_dim must be >= 0 (0 = no-OC), got {contact_dim}")
        super().__init__(obs_dim, T_o, num_diffusion_steps, **options)
        self.action_dim = int(action_dim)
        self.contact_dim = int(contact_dim)
        self.T_p = int(T_p)
        self.denoiser = ConditionalUnet1D(
            self.action_dim,
            self.encoder.out_dim + self.contact_dim,
            diffusion_step_embed_dim=step_embed_dim,
            down_dims=tuple(down_dims),
            kernel_size=kernel_size,
            n_groups=n_groups,
            n_res_blocks=n_res_blocks,
        )
        self.denoiser.check_horizon(self.T_p)  # fail at construction, not at first call
        self.sample_shape = (self.T_p, self.action_dim)
        self.contact_key = contact_key
        self.out_key = out_key
        self.in_keys = self._condition_keys(contact_key)
        self.out_keys = [out_key]

    def condition(
        self, observation: Tensor, point_cloud: Tensor | None = None, contact: Tensor | None = None
    ) -> Tensor:
        """Global condition [embedding(O_t), C_t] for a flat batch (encoder runs once)."""
        cond = self.encode(observation, point_cloud)
        if self.contact_dim:
            if contact is None:
                raise ValueError("Actor was built with contact_dim > 0: pass objective_contact")
            cond = torch.cat([cond, contact.to(cond.dtype)], dim=-1)
        return cond

    def condition_from(self, td: TensorDictBase) -> tuple[torch.Size, Tensor]:
        batch, obs, pc = self._read_observation(td)
        contact = None
        if self.contact_dim:
            contact = self._read_contact(td, self.contact_key, batch, finite=True)
        return batch, self.condition(obs, pc, contact)

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        batch, actions = self.sample_from(tensordict)
        tensordict.set(self.out_key, actions.reshape(*batch, self.T_p, self.action_dim))
        return tensordict
