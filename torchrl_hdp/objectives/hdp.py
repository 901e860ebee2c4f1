"""HDPLoss: the Guider, Critic and Actor losses composed, with the critic's SoftUpdate."""

from __future__ import annotations

from typing import Any

from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictModuleBase, dispatch
from tensordict.utils import NestedKey
from torchrl.objectives import SoftUpdate
from torchrl.objectives.common import LossModule

from .actor import HDPActorLoss
from .critic import HDPCriticLoss
from .guider import GuiderLoss

__all__ = ["HDPLoss"]


class HDPLoss(LossModule):
    r"""The three HDP losses on one batch: ``loss_guider``, ``loss_qvalue``, ``loss_actor_*``.

    Computes :class:`GuiderLoss` (eq. 42), :class:`HDPCriticLoss` (eqs. 49,
    433) and :class:`HDPActorLoss` (eqs. 44–47) and returns their entries in
    one TensorDict. Nothing is hidden: the parts stay reachable as
    ``guider_loss``, ``critic_loss`` and ``actor_loss`` (give them separate
    optimisers with the paper's learning rates, log them apart, or call them
    on their own). The actor loss shares the critic loss's parameters and
    freezes them, so summing every ``loss_*`` entry and stepping one optimiser
    per part trains each network only on its own objective — equivalent to
    the paper's "critic first, then the actor against the frozen critic" on
    each batch. Within one call the actor's Q term reuses the critic loss's
    embeddings of the same observation entries (same parameters, so the same
    values; the heads' encoders, a PointNet each on the 3-D tasks, run on O_t
    once instead of twice). ``target_updater`` is TorchRL's ``SoftUpdate`` (τ = 0.005) on
    the critic targets: call :meth:`update_targets` after each optimiser step.
    Extra updaters (e.g. the EMA of the Actor and Guider) can be appended to
    ``updaters``; :meth:`update_targets` steps them all.

    Ablations are constructor arguments: ``eta`` (0 = no Q term),
    ``denoising`` (``"oneshot"``/``"iterative"``), ``T_r`` (the critic's),
    ``guider=None`` (train without a Guider, e.g. the no-OC Actor; with
    ``critic=None`` and ``eta=0`` it is Diffusion Policy).

    Args:
        guider: the Guider, or ``None``.
        actor: the Actor.
        critic: one Critic (twins are made) or a list of them, or ``None``.

    Keyword Args:
        eta, denoising, T_r, clip_denoised: see :class:`HDPActorLoss`.
        num_qvalue_nets, gamma: see :class:`HDPCriticLoss`.
        tau: soft-update rate of the critic targets (default 0.005).
        reduction, check_inputs, deactivate_vmap: passed to every part.

    Example:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl_hdp.modules import Actor, Critic, Guider
        >>> from torchrl_hdp.objectives import HDPLoss
        >>> B, obs, act, con = 4, 5, 2, 3
        >>> loss = HDPLoss(
        ...     Guider(obs, con, hidden_dims=(32,), num_diffusion_steps=10),
        ...     Actor(obs, act, con, T_p=8, down_dims=(16, 32)),
        ...     Critic(obs, act, con, T_r=4, hidden_dims=(32,)))
        >>> optim = torch.optim.AdamW(loss.parameters(), lr=1e-4)
        >>> batch = TensorDict({
        ...     "observation": torch.randn(B, 2, obs), "objective_contact": torch.randn(B, con),
        ...     "action": torch.rand(B, 8, act) * 2 - 1,
        ...     "next": {"observation": torch.randn(B, 2, obs),
        ...              "objective_contact": torch.randn(B, con),
        ...              "action": torch.rand(B, 8, act) * 2 - 1,
        ...              "reward": torch.zeros(B, 1), "done": torch.zeros(B, 1, dtype=torch.bool)},
        ... }, [B])
        >>> out = loss(batch)
        >>> sum(v for k, v in out.items() if k.startswith("loss_")).backward()
        >>> optim.step(); loss.update_targets()
    """

    guider_loss: GuiderLoss | None
    critic_loss: HDPCriticLoss | None
    actor_loss: HDPActorLoss

    def __init__(
        self,
        guider: TensorDictModuleBase | None,
        actor: TensorDictModuleBase,
        critic: TensorDictModuleBase | list[TensorDictModuleBase] | None,
        *,
        eta: float = 1e-3,
        denoising: str = "oneshot",
        T_r: int | None = None,
        clip_denoised: bool | None = None,
        num_qvalue_nets: int = 2,
        gamma: float = 0.95,
        tau: float = 0.005,
        reduction: str | None = None,
        check_inputs: bool = True,
        deactivate_vmap: bool = False,
    ) -> None:
        super().__init__()
        common: dict[str, Any] = {"reduction": reduction, "check_inputs": check_inputs}
        self.guider_loss = GuiderLoss(guider, **common) if guider is not None else None
        self.critic_loss = (
            HDPCriticLoss(critic, num_qvalue_nets=num_qvalue_nets, gamma=gamma,
                          deactivate_vmap=deactivate_vmap, **common)
            if critic is not None else None
        )
        self.actor_loss = HDPActorLoss(
            actor, self.critic_loss, eta=eta, denoising=denoising, T_r=T_r,
            clip_denoised=clip_denoised, deactivate_vmap=deactivate_vmap, **common,
        )
        self.target_updater = (
            SoftUpdate(self.critic_loss, tau=tau) if self.critic_loss is not None else None
        )
        self.updaters: list[Any] = [self.target_updater] if self.target_updater else []

    def _parts(self) -> list[LossModule]:
        return [p for p in (self.guider_loss, self.critic_loss, self.actor_loss) if p is not None]

    @property
    def in_keys(self) -> list[NestedKey]:
        keys: list[NestedKey] = []
        for part in self._parts():
            keys += [k for k in part.in_keys if k not in keys]
        return keys

    @property
    def out_keys(self) -> list[NestedKey]:
        return [k for part in self._parts() for k in part.out_keys]

    def set_keys(self, **kwargs: NestedKey) -> None:
        """Forward each key to every part that accepts it; unknown keys raise ``ValueError``."""
        for name in kwargs:
            if not any(name in p._AcceptedKeys.__dataclass_fields__ for p in self._parts()):
                raise ValueError(f"{name} is not an accepted tensordict key of any HDP loss")
        for part in self._parts():
            accepted = part._AcceptedKeys.__dataclass_fields__
            mine = {k: v for k, v in kwargs.items() if k in accepted}
            if mine:
                part.set_keys(**mine)

    @dispatch
    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        """Guider, critic and actor losses (in that order) on the same batch."""
        out = TensorDict({}, batch_size=[])
        critic = self.critic_loss
        if critic is not None:  # the actor's Q term reuses the critic's embeddings (same params)
            critic.share_features = True
        try:
            for part in self._parts():
                out.update(part(tensordict))
        finally:
            if critic is not None:
                critic.share_features, critic.shared_features = False, None
        return out

    def update_targets(self) -> None:
        """Step every updater (the critic's SoftUpdate first)."""
        for updater in self.updaters:
            updater.step()
