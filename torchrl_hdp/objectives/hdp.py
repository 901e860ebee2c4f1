"""HDPLoss: one HDP training step — the Guider, Critic and Actor losses on one batch."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from tensordict import TensorDict, TensorDictBase, TensorDictParams
from tensordict.nn import TensorDictModuleBase, dispatch
from tensordict.utils import NestedKey
from torch import Tensor
from torchrl.objectives import SoftUpdate
from torchrl.objectives.common import LossModule
from torchrl.objectives.utils import ValueEstimators

from ._utils import SelectableOutKeys
from .actor import HDPActorLoss
from .critic import HDPCriticLoss
from .guider import GuiderLoss

__all__ = ["HDPLoss", "PARTS"]

#: the parts of the step, in the order they run
PARTS = ("guider", "critic", "actor")

# state_dict prefixes that alias the critic loss's tensors (it is saved once, as "critic_loss.")
_ALIASES = ("actor_loss.critic_loss.", "target_qvalue_network_params.")


class HDPLoss(SelectableOutKeys, LossModule):
    r"""One HDP step on one batch: ``loss_guider``, ``loss_qvalue`` and ``loss_actor_*``.

    Computes :class:`GuiderLoss` (eq. 42), :class:`HDPCriticLoss` (eqs. 49,
    433) and :class:`HDPActorLoss` (eqs. 44–47) on the same batch, in that
    order, and returns their entries in one TensorDict. ``HDPLoss(batch)`` is
    exactly the step the recipes' Trainer takes: the critic reads the
    critic-only ``noised_action`` / ``noise_level`` that
    :class:`~torchrl_hdp.data.ActionNoise` writes (put it on the replay
    buffer), the Guider and the Actor the clean ``action``. The actor loss holds
    the critic loss and freezes it, so summing every ``loss_*`` entry and
    stepping one optimiser per part trains each network only on its own
    objective. The paper's schedule ("Guider and critic first, then the actor
    against the frozen critic") selects parts: ``loss(batch, parts=("guider",
    "critic"))`` then ``loss(batch, parts=("actor",))``; ``select_out_keys``
    also skips the parts none of whose outputs are selected. Within one call the
    critic loss hands its embeddings of O_t to the actor's Q term (same
    parameters, same values; the heads' encoders, a PointNet each on the 3-D
    tasks, run on O_t once instead of twice).

    The parts stay reachable as ``guider_loss``, ``critic_loss`` and
    ``actor_loss`` (give them separate optimisers with the paper's learning
    rates, log them apart, call them alone). TorchRL's ``SoftUpdate(loss)`` /
    ``HardUpdate(loss)`` find the critic targets (``target_qvalue_network_params``);
    ``target_updater`` is one such ``SoftUpdate`` (τ = 0.005): step it, or your
    own, after each critic step (not both). Extra updaters (e.g. the EMA of the
    Actor and Guider) can be appended to ``updaters``; :meth:`update_targets`
    steps them all. The ``state_dict`` holds every tensor once (the critic under
    ``critic_loss.``).

    Ablations are constructor arguments: ``eta`` (0 = no Q term),
    ``denoising`` (``"oneshot"``/``"iterative"``), ``T_r`` (the critic's),
    ``guider=None`` (train without a Guider, e.g. the no-OC Actor; with
    ``critic=None`` and ``eta=0`` it is Diffusion Policy).

    Args:
        guider: the Guider, or ``None``.
        actor: the Actor.
        critic: one Critic (twins are made) or a list of them, or ``None``.

    Keyword Args:
        eta, denoising, T_r, clip_denoised, q_norm_eps: see :class:`HDPActorLoss`.
        num_qvalue_nets, gamma: see :class:`HDPCriticLoss`.
        tau: soft-update rate of the critic targets (default 0.005).
        reduction, check_inputs, deactivate_vmap: passed to every part.

    Example:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl.objectives import SoftUpdate
        >>> from torchrl_hdp.modules import Actor, Critic, Guider
        >>> from torchrl_hdp.objectives import HDPLoss
        >>> B, obs, act, con = 4, 5, 2, 3
        >>> loss = HDPLoss(
        ...     Guider(obs, con, hidden_dims=(32,), num_diffusion_steps=10),
        ...     Actor(obs, act, con, T_p=8, down_dims=(16, 32)),
        ...     Critic(obs, act, con, T_r=4, hidden_dims=(32,)))
        >>> optim = torch.optim.AdamW(loss.parameters(), lr=1e-4)
        >>> updater = SoftUpdate(loss, tau=0.005)
        >>> batch = TensorDict({
        ...     "observation": torch.randn(B, 2, obs), "objective_contact": torch.randn(B, con),
        ...     "action": torch.rand(B, 8, act) * 2 - 1,
        ...     "next": {"observation": torch.randn(B, 2, obs),
        ...              "objective_contact": torch.randn(B, con),
        ...              "action": torch.rand(B, 8, act) * 2 - 1,
        ...              "reward": torch.zeros(B, 1),
        ...              "reached": torch.zeros(B, 1, dtype=torch.bool)},
        ... }, [B])
        >>> out = loss(batch)
        >>> sum(v for k, v in out.items() if k.startswith("loss_")).backward()
        >>> optim.step(); updater.step()
        >>> sorted(loss(batch, parts=("actor",)).keys())
        ['eta', 'loss_actor_bc', 'loss_actor_q', 'q_actor']
    """

    guider_loss: GuiderLoss | None
    critic_loss: HDPCriticLoss | None
    actor_loss: HDPActorLoss
    target_qvalue_network_params: TensorDictParams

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
        q_norm_eps: float = 1e-6,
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
            HDPCriticLoss(
                critic,
                num_qvalue_nets=num_qvalue_nets,
                gamma=gamma,
                deactivate_vmap=deactivate_vmap,
                **common,
            )
            if critic is not None
            else None
        )
        self.actor_loss = HDPActorLoss(
            actor, self.critic_loss, eta=eta, denoising=denoising, T_r=T_r,
            clip_denoised=clip_denoised, q_norm_eps=q_norm_eps, deactivate_vmap=deactivate_vmap,
            **common,
        )
        self.target_updater: SoftUpdate | None = None
        if self.critic_loss is not None:
            # TorchRL's target updaters look for target_*_params among the loss's children
            # (read from _modules: the attribute access warns until an updater is bound)
            self.target_qvalue_network_params = self.critic_loss._modules[
                "target_qvalue_network_params"
            ]
            self._has_update_associated = self.critic_loss._has_update_associated
            self.target_updater = SoftUpdate(self, tau=tau)
        self.updaters: list[Any] = [self.target_updater] if self.target_updater else []
        self._register_state_dict_hook(_drop_aliases)
        self.register_load_state_dict_pre_hook(_fill_aliases)

    # ------------------------------------------------------------------ parts
    @property
    def qvalue_network_params(self) -> TensorDictParams:
        """The critic heads' parameters (the source of ``target_qvalue_network_params``)."""
        if self.critic_loss is None:
            raise AttributeError("this HDPLoss has no critic")
        return self.critic_loss.qvalue_network_params

    def _parts(self) -> list[LossModule]:
        return [p for p in (self.guider_loss, self.critic_loss, self.actor_loss) if p is not None]

    def _named_parts(self) -> dict[str, LossModule]:
        parts = zip(PARTS, (self.guider_loss, self.critic_loss, self.actor_loss))
        return {name: part for name, part in parts if part is not None}

    @property
    def _all_out_keys(self) -> tuple[NestedKey, ...]:
        return tuple(k for part in self._parts() for k in part.out_keys)

    @property
    def in_keys(self) -> list[NestedKey]:
        # read at every call (tensordict's dispatch): kept while the parts' own lists stay
        lists = [part.in_keys for part in self._parts()]
        cached = self.__dict__.get("_in_keys_cache")
        if cached is not None and len(cached[0]) == len(lists) and all(
                a is b for a, b in zip(cached[0], lists)):
            return cached[1]
        keys: list[NestedKey] = []
        for part_keys in lists:
            keys += [k for k in part_keys if k not in keys]
        self.__dict__["_in_keys_cache"] = (lists, keys)
        return keys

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

    def _make_vmap(self) -> None:
        """The parts own their vmapped calls (see :meth:`set_vmap_randomness`)."""

    def set_vmap_randomness(self, value: str) -> None:
        """Set the vmap randomness of this loss and of every part."""
        super().set_vmap_randomness(value)
        for part in self._parts():
            part.set_vmap_randomness(value)

    # --------------------------------------------------------- value estimator
    def make_value_estimator(self, value_type: ValueEstimators | None = None, **hyperparams):
        """The critic loss's TD(0) estimator (see :meth:`HDPCriticLoss.make_value_estimator`)."""
        if self.critic_loss is None:
            raise RuntimeError("this HDPLoss has no critic, hence no value estimator")
        self.critic_loss.make_value_estimator(value_type, **hyperparams)
        return self

    @property
    def value_estimator(self):
        if self.critic_loss is None:
            raise RuntimeError("this HDPLoss has no critic, hence no value estimator")
        return self.critic_loss.value_estimator

    @value_estimator.setter
    def value_estimator(self, value) -> None:
        if value is not None:  # LossModule's __init__ sets None
            self.critic_loss.value_estimator = value

    @property
    def gamma(self) -> Tensor:
        """The critic's discount (schedulable: ``loss.gamma = 0.9``)."""
        if self.critic_loss is None:
            raise AttributeError("this HDPLoss has no critic, hence no gamma")
        return self.critic_loss.gamma

    @gamma.setter
    def gamma(self, value: float) -> None:
        self.critic_loss.gamma = value

    # --------------------------------------------------------------- forward
    def _active(self, parts: Sequence[str] | None) -> tuple[str, ...]:
        have = self._named_parts()
        if parts is None:
            selected = set(self.out_keys)
            return tuple(n for n, p in have.items() if selected & set(p.out_keys))
        unknown = [p for p in parts if p not in PARTS]
        if unknown:
            raise ValueError(f"unknown parts {unknown}; the parts are {PARTS}")
        return tuple(n for n in PARTS if n in parts and n in have)

    @dispatch
    def forward(
        self, tensordict: TensorDictBase, parts: Sequence[str] | None = None
    ) -> TensorDictBase:
        """The selected parts (default: all) on the same batch, in the order of ``PARTS``."""
        active = self._active(parts)
        if active == ("actor",):  # one part (the Actor phase, Diffusion Policy): its own output
            return self._select_out(
                self.actor_loss._select_out(self.actor_loss.loss_from(tensordict)))
        out = TensorDict({}, batch_size=[])
        features = None
        if "guider" in active:
            out.update(self.guider_loss(tensordict))
        if "critic" in active:
            critic_out, features = self.critic_loss.loss_and_features(tensordict)
            out.update(self.critic_loss._select_out(critic_out))
        if "actor" in active:
            a, c = self.actor_loss.tensor_keys, self.critic_loss and self.critic_loss.tensor_keys
            same_obs = c is not None and (a.observation, a.point_cloud) == (
                c.observation,
                c.point_cloud,
            )
            out.update(
                self.actor_loss._select_out(
                    self.actor_loss.loss_from(tensordict, features if same_obs else None)
                )
            )
        return self._select_out(out)

    def check(self, tensordict: TensorDictBase, parts: Sequence[str] | None = None) -> None:
        """Run the input checks of the parts a call with ``parts`` runs (those with
        ``check_inputs``), raising the error that call would raise for a bad entry.

        Inside a ``torch.compile`` trace the parts skip their checks (each would break the
        graph): call this eagerly before a compiled call, as the Trainer does.

        Example:
            >>> import torch
            >>> from tensordict import TensorDict
            >>> from torchrl_hdp.modules import Actor
            >>> loss = HDPLoss(None, Actor(5, 2, 0, T_p=8, down_dims=(16, 32)), None, eta=0.0)
            >>> bad = TensorDict({"observation": torch.randn(3, 2, 5),
            ...                   "action": torch.full((3, 8, 2), float("nan"))}, [3])
            >>> loss.check(bad)
            Traceback (most recent call last):
            ...
            ValueError: entry 'action' holds 48 non-finite value(s) (NaN or inf); clean ...
        """
        named = self._named_parts()
        for name in self._active(parts):
            if named[name].check_inputs:
                named[name]._check(tensordict)

    def update_targets(self) -> None:
        """Step every updater (the critic's SoftUpdate first)."""
        for updater in self.updaters:
            updater.step()


def _drop_aliases(module: HDPLoss, state_dict: dict, prefix: str, local_metadata) -> None:
    for key in [k for k in state_dict if k.startswith(tuple(prefix + a for a in _ALIASES))]:
        del state_dict[key]


def _fill_aliases(module: HDPLoss, state_dict: dict, prefix: str, *args) -> None:
    """Fill the aliases from the ``critic_loss.`` entries (so old checkpoints load too)."""
    if module.critic_loss is None:
        return
    src = prefix + "critic_loss."
    for key in [k for k in state_dict if k.startswith(src)]:
        rest = key[len(src) :]
        state_dict[prefix + "actor_loss.critic_loss." + rest] = state_dict[key]
        if rest.startswith("target_qvalue_network_params."):
            state_dict[prefix + rest] = state_dict[key]
