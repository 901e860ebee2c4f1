"""The Critic: Q(O_t, C_t, A_t[:T_r]) — one head; the losses make the twins."""

from __future__ import annotations

from typing import TYPE_CHECKING

import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey
from torch import Tensor

from .._checks import check_trailing, fetch
from ..nets import CriticMLP
from .base import ObservationModule, ObservationOptions

if TYPE_CHECKING:
    from typing_extensions import Unpack

__all__ = ["Critic"]


class Critic(ObservationModule):
    """One Q head on the observation, the objective contact and T_r actions.

    Reads ``observation`` (*batch, T_o, obs_dim), optionally ``point_cloud``,
    ``objective_contact`` (*batch, contact_dim) and ``action``; writes
    ``state_action_value`` (*batch, 1). Given a whole chunk (*batch, T_p, A)
    it scores the T_r actions executed from now, ``action[..., action_offset :
    action_offset + T_r, :]`` with ``action_offset = T_o − 1`` by default (the
    slice the paper's Q term uses, eq. 45); given exactly T_r actions it uses
    them as they are. Each head has its own observation encoder (its own
    PointNet, as in the official implementation).

    Twin critics with twin targets follow TorchRL's convention: the loss holds
    ``num_qvalue_nets`` parameter copies of this module (see
    :class:`~torchrl_hdp.objectives.HDPCriticLoss`), so one definition serves
    both heads and both targets.

    Args:
        obs_dim, action_dim, contact_dim: sizes (contact_dim 0 = no-OC).
        T_o, T_r: observation frames and scored actions.
        hidden_dims: widths of the Q MLP.
        action_offset: first scored index of a whole chunk (default ``T_o − 1``).
        contact_key, action_key, out_key: TensorDict keys.
        **options: the observation's (:class:`~torchrl_hdp.modules.base.ObservationOptions`):
            ``point_cloud`` (condition on an object point cloud too), its encoder, the keys.

    Example:
        >>> from tensordict import TensorDict
        >>> critic = Critic(obs_dim=20, action_dim=2, contact_dim=3, T_r=8,
        ...                 hidden_dims=(64, 64))
        >>> td = TensorDict({"observation": torch.randn(4, 2, 20),
        ...                  "objective_contact": torch.randn(4, 3),
        ...                  "action": torch.randn(4, 16, 2)}, [4])
        >>> critic(td)["state_action_value"].shape
        torch.Size([4, 1])
    """

    def __init__(self, obs_dim: int, action_dim: int, contact_dim: int, T_o: int = 2, T_r: int = 8,
                 *, hidden_dims: tuple[int, ...] = (512, 256, 128),
                 action_offset: int | None = None, contact_key: NestedKey = "objective_contact",
                 action_key: NestedKey = "action", out_key: NestedKey = "state_action_value",
                 **options: Unpack[ObservationOptions]) -> None:
        if T_r < 1:
            raise ValueError(f"T_r must be >= 1, got {T_r}")
        super().__init__(obs_dim, T_o, **options)
        self.action_dim = int(action_dim)
        self.contact_dim = int(contact_dim)
        self.T_r = int(T_r)
        self.action_offset = T_o - 1 if action_offset is None else int(action_offset)
        in_dim = self.encoder.out_dim + self.contact_dim + self.T_r * self.action_dim
        self.q_net = CriticMLP(in_dim, hidden_dims)
        self.contact_key = contact_key
        self.action_key = action_key
        self.out_key = out_key
        self.in_keys = self._condition_keys(contact_key) + [action_key]
        self.out_keys = [out_key]

    def scored_actions(self, action: Tensor) -> Tensor:
        """The T_r actions Q scores: the whole input if it has T_r steps, else a slice."""
        steps = action.shape[-2]
        if steps == self.T_r:
            return action
        end = self.action_offset + self.T_r
        if steps < end:
            raise ValueError(
                f"Critic: {self.action_key!r} has {steps} steps; it needs exactly T_r={self.T_r} "
                f"or at least action_offset + T_r = {end} to score "
                f"[{self.action_offset}:{end}]"
            )
        return action[..., self.action_offset:end, :]

    def q_value(
        self, observation: Tensor, point_cloud: Tensor | None, contact: Tensor | None,
        action: Tensor,
    ) -> Tensor:
        """Q for a flat batch; ``action`` (B, ≥T_r, A)."""
        return self.q_from_features(self.features(observation, point_cloud), contact, action)

    def features(self, observation: Tensor, point_cloud: Tensor | None) -> Tensor:
        """The observation embedding Q reads, (B, encoder.out_dim), for a flat batch."""
        return self.encoder(observation, point_cloud)

    def q_from_features(self, features: Tensor, contact: Tensor | None, action: Tensor) -> Tensor:
        """Q from :meth:`features`' embedding (reused by the actor loss within one HDP step)."""
        parts = [features]
        if self.contact_dim:
            parts.append(contact.to(features.dtype))
        parts.append(self.scored_actions(action).reshape(action.shape[0], -1))
        return self.q_net(torch.cat(parts, dim=-1))

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        owner = type(self).__name__
        batch, obs, pc = self._read_observation(tensordict)
        contact = None
        if self.contact_dim:
            contact = self._read_contact(tensordict, self.contact_key, batch, finite=False)
        action = fetch(tensordict, self.action_key, owner)
        a_batch = check_trailing(action, self.action_key, (None, self.action_dim), owner)
        self._check_batch(a_batch, self.action_key, batch)
        q = self.q_value(obs, pc, contact, action.reshape(-1, *action.shape[len(batch):]))
        tensordict.set(self.out_key, q.reshape(*batch, 1))
        return tensordict
