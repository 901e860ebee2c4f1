"""The Guider: a conditional DDPM over the objective contact C_t ~ p(C | O_t) (eq. 41)."""

from __future__ import annotations

from typing import TYPE_CHECKING

import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey
from torch import Tensor

from ..nets import DenoisingMLP
from .base import ConditionalDiffusionModule, DiffusionOptions

if TYPE_CHECKING:
    from typing_extensions import Unpack

__all__ = ["Guider"]


class Guider(ConditionalDiffusionModule):
    """Samples the objective contact given the observation window.

    Reads ``observation`` (*batch, T_o, obs_dim) and, when built with
    ``point_cloud=True``, ``point_cloud`` (*batch, T_o, N, 3); writes
    ``objective_contact`` (*batch, contact_dim). The denoiser is the paper's
    MLP (1024-512-256, eq. 41–42) on [step embedding, observation embedding,
    noisy contact]; the observation is encoded once per call and the DDPM
    (squared-cosine, 100 steps, x̂⁰ clipped) reuses it at every step.

    Args:
        obs_dim: size of one frame of low-dim state.
        contact_dim: size of the objective contact (F·D positions + F flags).
        T_o: observation frames.
        hidden_dims, step_embed_dim: widths of the denoising MLP and of its step embedding.
        num_diffusion_steps: K (paper: 100).
        out_key: TensorDict key of the sample.
        **options: what the Actor takes too (:class:`~torchrl_hdp.modules.base.DiffusionOptions`):
            ``point_cloud`` (condition on an object point cloud too), its encoder, the
            observation keys, the schedule, the ``sampler`` at inference, the exploration mode.

    Example:
        >>> from tensordict import TensorDict
        >>> guider = Guider(obs_dim=20, contact_dim=3, hidden_dims=(64, 64),
        ...                 num_diffusion_steps=10)
        >>> td = TensorDict({"observation": torch.randn(5, 2, 20)}, [5])
        >>> guider(td)["objective_contact"].shape
        torch.Size([5, 3])
    """

    def __init__(
        self,
        obs_dim: int,
        contact_dim: int,
        T_o: int = 2,
        *,
        hidden_dims: tuple[int, ...] = (1024, 512, 256),
        step_embed_dim: int = 128,
        num_diffusion_steps: int = 100,
        out_key: NestedKey = "objective_contact",
        **options: Unpack[DiffusionOptions],
    ) -> None:
        if contact_dim < 1:
            raise ValueError(f"Guider needs contact_dim >= 1, got {contact_dim}")
        super().__init__(obs_dim, T_o, num_diffusion_steps, **options)
        self.contact_dim = int(contact_dim)
        self.denoiser = DenoisingMLP(
            self.contact_dim, self.encoder.out_dim, hidden_dims, step_embed_dim
        )
        self.sample_shape = (self.contact_dim,)
        self.out_key = out_key
        self.in_keys = self._condition_keys()
        self.out_keys = [out_key]

    def condition(self, observation: Tensor, point_cloud: Tensor | None = None) -> Tensor:
        """Observation embedding for a flat batch (the Guider's condition O_t)."""
        return self.encode(observation, point_cloud)

    def condition_from(self, td: TensorDictBase) -> tuple[torch.Size, Tensor]:
        batch, obs, pc = self._read_observation(td)
        return batch, self.condition(obs, pc)

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        batch, contact = self.sample_from(tensordict)
        tensordict.set(self.out_key, contact.reshape(*batch, self.contact_dim))
        return tensordict
