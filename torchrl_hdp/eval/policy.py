"""A planner that speaks the environment's units: normalise in, de-normalise out."""

from __future__ import annotations

import math

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from tensordict.utils import NestedKey

from ..data import Normaliser
from ..data.normaliser import NORMALISED_KEY
from ..modules import HDPPolicy
from ..modules.policy import ChunkExecutor, round_contact

__all__ = ["EnvPolicy"]


class EnvPolicy(TensorDictModuleBase):
    """Wraps an :class:`HDPPolicy` so it reads raw env observations and writes raw actions.

    The observation window is normalised on a copy (the rollout keeps the raw
    values), the planner runs in the normalised space it was trained in, and
    ``action_plan``/``action_chunk`` (and the objective/Guider contacts, and a
    ``prompt`` given in env units) are mapped back to the environment's units.
    A planner on another device (a GPU) gets its input moved there and its
    output moved back to the observation's device. An env that already
    normalises (:meth:`~torchrl_hdp.data.Normaliser.env_transforms`) is an
    error here: use ``planner.multistep()`` on it directly.

    Example:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl_hdp import Actor, Guider, HDPPolicy
        >>> norm = Normaliser().fit(TensorDict(observation=torch.rand(10, 20) * 512,
        ...                                    action=torch.rand(10, 2) * 512, batch_size=[10]))
        >>> planner = HDPPolicy(Guider(20, 3, hidden_dims=(16,), num_diffusion_steps=4),
        ...                     Actor(20, 2, 3, down_dims=(16, 32)), T_a=8)
        >>> td = TensorDict(observation=torch.rand(2, 2, 20) * 512, batch_size=[2])
        >>> EnvPolicy(planner, norm)(td)["action_chunk"].shape
        torch.Size([2, 8, 2])
    """

    def __init__(
        self, planner: HDPPolicy, normaliser: Normaliser | None,
        observation_keys: tuple[NestedKey, ...] = ("observation",),
    ) -> None:
        super().__init__()
        self.planner = planner
        self.normaliser = normaliser
        self.observation_keys = list(observation_keys)
        self.in_keys = list(planner.in_keys) + (
            [planner.prompt_key] if planner.guider is not None else []
        )
        self.out_keys = list(planner.out_keys)
        self.T_a = planner.T_a

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        flag = tensordict.get(NORMALISED_KEY, None)
        if self.normaliser is not None and flag is not None and bool(flag.any()):
            raise RuntimeError("EnvPolicy normalises raw env units, but this env already "
                               "normalises (Normaliser.env_transforms): use planner.multistep()")
        p = self.planner
        keys = [k for k in p.in_keys if k in tensordict.keys(True)]
        if p.prompt_key in tensordict.keys(True):
            keys.append(p.prompt_key)
        sub = self._normalised(tensordict.select(*keys).clone(recurse=False))
        norm = self.normaliser
        if norm is not None:
            if p.prompt_key in sub.keys():
                sub.set(p.prompt_key, norm.normalise_contact(sub.get(p.prompt_key)))
        home = sub.get(keys[0]).device
        device = next(p.parameters()).device
        sub = p(sub.to(device)).to(home) if device != home else p(sub)
        for k in (p.plan_key, p.chunk_key):
            value = sub.get(k)
            tensordict.set(k, norm.denormalise_action(value) if norm is not None else value)
        if p.guider is not None:
            for k in (p.guider_contact_key, p.actor.contact_key):
                value = sub.get(k)
                tensordict.set(
                    k, norm.normalise_contact(value, inverse=True) if norm is not None else value
                )
        return tensordict

    def _normalised(self, sub: TensorDictBase) -> TensorDictBase:
        """``sub`` (a shallow copy) with its observation entries in the planner's normalised
        space."""
        if self.normaliser is not None:
            for key in self.observation_keys:
                if key in sub.keys():
                    sub.set(key, self.normaliser.normalise_observation(sub.get(key)))
        return sub

    def guider_draws(self, tensordict: TensorDictBase, k: int) -> tuple[torch.Tensor, torch.Tensor]:
        """``k`` Guider samples per row of ``tensordict`` (raw env observations), in the form the
        Actor is handed them (rounded and masked, :func:`~torchrl_hdp.modules.policy.round_contact`)
        and in the normalised space: ``(observation window (n, T_o, obs_dim), draws (n, k, D))``,
        both normalised. ``normaliser.normalise_contact(draws, inverse=True)`` gives env units.

        Example:
            >>> import torch
            >>> from tensordict import TensorDict
            >>> from torchrl_hdp import Actor, Guider, HDPPolicy
            >>> planner = HDPPolicy(Guider(20, 3, hidden_dims=(16,), num_diffusion_steps=2),
            ...                     Actor(20, 2, 3, down_dims=(8, 16)), T_a=8)
            >>> obs, draws = EnvPolicy(planner, None).guider_draws(
            ...     TensorDict(observation=torch.zeros(2, 2, 20), batch_size=[2]), k=5)
            >>> obs.shape, draws.shape, sorted(set(draws[..., 2].flatten().tolist())) <= [0.0, 1.0]
            (torch.Size([2, 2, 20]), torch.Size([2, 5, 3]), True)
        """
        guider = self.planner.guider
        if guider is None:
            raise ValueError("guider_draws needs a planner with a Guider (Diffusion Policy has "
                             "none)")
        n = math.prod(tensordict.batch_size) if tensordict.batch_dims else 1
        sub = self._normalised(tensordict.select(*guider.in_keys).reshape(n).clone(recurse=False))
        _, raw = guider.sample_from(sub.expand(k, n).reshape(k * n))
        draws = round_contact(raw.reshape(k, n, -1).transpose(0, 1), self.planner.n_fingers)
        return sub.get(self.observation_keys[0]), draws

    def multistep(self, action_key: NestedKey = "action") -> ChunkExecutor:
        """Receding-horizon execution in an env: T_a actions per plan."""
        return ChunkExecutor(self, n_steps=self.T_a, action_keys=[action_key],
                             chunk_keys=[self.planner.chunk_key])
