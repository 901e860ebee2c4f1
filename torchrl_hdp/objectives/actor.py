"""HDPActorLoss: diffusion BC (eq. 44) plus the critic's guidance term (eqs. 45–47)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import torch
import torch.nn.functional as F
from tensordict import TensorDict, TensorDictBase, TensorDictParams
from tensordict.nn import TensorDictModuleBase, dispatch
from tensordict.utils import NestedKey
from torch import Tensor
from torchrl.envs.utils import ExplorationType, set_exploration_type

from torchrl_hdp.diffusion import SamplerConfig, sample

from .._checks import check_finite, check_last_dim, fetch
from ..distributed import batch_mean, batch_randn_like
from ._utils import ConditionKeys, HDPLossBase, LossOptions, flatten_batch, uses_point_cloud

if TYPE_CHECKING:  # pragma: no cover
    from typing_extensions import Unpack

    from .critic import HDPCriticLoss

__all__ = ["HDPActorLoss"]

_DENOISING = ("oneshot", "iterative")


class HDPActorLoss(HDPLossBase):
    r"""Actor loss of HDP: ε-MSE (eq. 44) − η·Q(O, C, Â⁰) (eq. 45), with a frozen critic.

    One diffusion step k ~ U{0, …, K−1} and noise z per sample give
    A^k = √ᾱ_k A⁰ + √(1 − ᾱ_k) z (eq. 32) and ε̂ = ε_θ(A^k, k, O, C):

    * ``loss_actor_bc`` = ‖z − ε̂‖² averaged over the chunk (eq. 44);
    * ``loss_actor_q`` = −η · Q_i(O, C, Â⁰) / max(mean|Q_j(O, C, Â⁰)|.detach(), ε),
      the Diffusion-QL normalisation with the heads (i, j) drawn at random
      each call (ε guards a critic whose Q is ~0, e.g. all rewards 0); the
      critic scores Â⁰[:, T_o−1 : T_o−1+T_r] through its ``action_offset``. Â⁰ is

      - ``denoising="oneshot"`` (default, the paper's *snapshot gradient*):
        Â⁰ = (A^k − √(1 − ᾱ_k) ε̂)/√ᾱ_k from the **same** network call (eq. 47);
      - ``denoising="iterative"``: the full reverse chain from x^K ~ N(0, I)
        with gradients through every step (eq. 46, the Diffusion-QL way),
        run with the Actor's sampler and under RANDOM exploration.

    With η = 0 the critic is never called and the loss is plain diffusion BC
    (Diffusion Policy); with an Actor built with ``contact_dim=0`` (no
    objective contact) it is exactly Diffusion Policy's loss.

    **Holding the critic.** Pass the :class:`HDPCriticLoss` that trains the
    critic: this loss holds it as the sub-module ``critic_loss`` and reads
    *its* ``qvalue_network_params`` at every call (the very tensors the critic
    optimiser updates, never a copy), detached, so no gradient reaches the
    critic parameters or its targets. Being a sub-module, the critic follows
    ``.to(...)``, ``deepcopy`` and ``state_dict`` of this loss; but
    ``parameters()`` lists only the actor's, so an optimiser built on
    ``actor_loss.parameters()`` never touches the critic (the critic loss's
    own ``parameters()`` are its optimiser's). A bare Critic module may be
    passed instead (e.g. a pre-trained, frozen critic; held as
    ``critic_network``): its live parameters are used, detached, as a single
    head. :class:`HDPLoss` composes both for you.

    Args:
        actor: the :class:`~torchrl_hdp.modules.Actor`.
        critic: the :class:`HDPCriticLoss` to hold (and read), a Critic module, or
            ``None`` (only allowed with ``eta=0``).

    Keyword Args:
        eta: η, the weight of the Q term (default 1e-3); a schedulable buffer
            (``loss.eta = 1e-2`` updates it in place).
        denoising: ``"oneshot"`` (default) or ``"iterative"``.
        T_r: number of actions the critic scores; must equal the critic's T_r
            (default: the critic's) and fit in the chunk (T_o − 1 + T_r ≤ T_p).
        clip_denoised: clip Â⁰ to the schedule's range before scoring it
            (default: the schedule's ``clip_sample``).
        q_norm_eps: ε of the Q normalisation's denominator (default 1e-6).
        sampler: reverse process for ``"iterative"`` (default: the Actor's).
        reduction: ``"mean"`` (default), ``"sum"`` or ``"none"``.
        check_inputs: check shapes and finiteness, naming the key (default ``True``).
        deactivate_vmap: loop over critic heads instead of ``torch.vmap``.
        use_prioritized_weights: use ``priority_weight`` when present (``"auto"``).

    Input keys (:meth:`set_keys`): ``observation``, ``point_cloud`` (if used),
    ``objective_contact`` (if the Actor uses it), ``action`` (B, T_p, A).
    Outputs: ``loss_actor_bc``, ``loss_actor_q`` and the metrics ``q_actor``
    (mean Q of Â⁰ over heads, detached) and ``eta``.

    Example:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl_hdp.modules import Actor, Critic
        >>> from torchrl_hdp.objectives import HDPActorLoss, HDPCriticLoss
        >>> actor = Actor(obs_dim=5, action_dim=2, contact_dim=3, T_o=2, T_p=8,
        ...               down_dims=(16, 32), num_diffusion_steps=10)
        >>> critic_loss = HDPCriticLoss(Critic(5, 2, 3, T_o=2, T_r=4, hidden_dims=(32,)))
        >>> loss = HDPActorLoss(actor, critic_loss, eta=1e-3, denoising="oneshot")
        >>> batch = TensorDict({"observation": torch.randn(4, 2, 5),
        ...                     "objective_contact": torch.randn(4, 3),
        ...                     "action": torch.rand(4, 8, 2) * 2 - 1}, [4])
        >>> out = loss(batch)
        >>> (out["loss_actor_bc"] + out["loss_actor_q"]).backward()
        >>> len(list(loss.parameters())) == len(list(actor.parameters()))  # the actor's only
        True
    """

    @dataclass
    class _AcceptedKeys(ConditionKeys):
        """Configurable input keys of :class:`HDPActorLoss`.

        ``observation``, ``point_cloud`` and ``objective_contact`` come from
        :class:`~torchrl_hdp.objectives._utils.ConditionKeys`.

        Attributes:
            action: the demonstrated chunk A_t. Defaults to ``"action"``.
            priority_weight: importance weights of a prioritized buffer.
        """

        action: NestedKey = "action"
        priority_weight: NestedKey = "priority_weight"

    tensor_keys: _AcceptedKeys
    default_keys = _AcceptedKeys
    _all_out_keys = ("loss_actor_bc", "loss_actor_q", "q_actor", "eta")
    _schedulable_buffers = frozenset({"eta"})

    actor_network: TensorDictModuleBase
    actor_network_params: TensorDictParams
    target_actor_network_params: TensorDictParams

    def __init__(
        self,
        actor: TensorDictModuleBase,
        critic: HDPCriticLoss | TensorDictModuleBase | None = None,
        *,
        eta: float = 1e-3,
        denoising: str = "oneshot",
        T_r: int | None = None,
        clip_denoised: bool | None = None,
        q_norm_eps: float = 1e-6,
        sampler: SamplerConfig | None = None,
        deactivate_vmap: bool = False,
        **options: Unpack[LossOptions],
    ) -> None:
        from .critic import HDPCriticLoss

        super().__init__(**options)
        if denoising not in _DENOISING:
            raise ValueError(f"denoising must be one of {_DENOISING}, got {denoising!r}")
        self.denoising = denoising
        self.deactivate_vmap = deactivate_vmap
        self.register_coeff_buffer("eta", float(eta))
        if critic is None and float(eta) != 0.0:
            raise ValueError("a critic is needed when eta != 0")

        self.T_o = int(getattr(actor, "T_o", 1))
        self.T_p = int(actor.T_p)
        self.action_dim = int(actor.action_dim)
        self.contact_dim = int(getattr(actor, "contact_dim", 0))
        self._use_pc = uses_point_cloud(actor)
        self.sampler = sampler if sampler is not None else getattr(actor, "sampler", None)
        self.clip_denoised = clip_denoised
        self.q_norm_eps = float(q_norm_eps)

        # the critic: an HDPCriticLoss whose params are read live, or a bare module; a
        # sub-module (follows .to / deepcopy / state_dict), left out of parameters()
        critic_loss = critic if isinstance(critic, HDPCriticLoss) else None
        self.critic_loss = critic_loss
        self.critic_network = critic if critic_loss is None else None
        critic_mod = critic_loss.qvalue_network if critic_loss is not None else critic
        critic_T_r = getattr(critic_mod, "T_r", None) if critic_mod is not None else None
        critic_offset = getattr(critic_mod, "action_offset", self.T_o - 1)
        if T_r is None:
            T_r = critic_T_r
        if T_r is not None:
            T_r = int(T_r)
            if T_r > self.T_p:
                raise ValueError(f"T_r={T_r} exceeds the Actor's prediction horizon T_p={self.T_p}")
            if critic_T_r is not None and T_r != int(critic_T_r):
                raise ValueError(f"T_r={T_r} differs from the critic's T_r={critic_T_r}")
            if critic_offset + T_r > self.T_p:
                raise ValueError(
                    f"the critic scores actions [{critic_offset}:{critic_offset + T_r}] but the "
                    f"Actor predicts only T_p={self.T_p}"
                )
        self.T_r = T_r
        if critic_mod is not None:
            cdim = getattr(critic_mod, "contact_dim", None)
            if cdim is not None and self.contact_dim and int(cdim) != self.contact_dim:
                raise ValueError(
                    f"the critic's contact_dim={cdim} differs from the Actor's {self.contact_dim}"
                )
            adim = getattr(critic_mod, "action_dim", None)
            if adim is not None and int(adim) != self.action_dim:
                raise ValueError(
                    f"the critic's action_dim={adim} differs from the Actor's {self.action_dim}"
                )

        self.convert_to_functional(actor, "actor_network")
        self._keep_live(actor, "actor_network_params")
        self._in_keys = None
        self._make_vmap()

    _CRITIC_PREFIXES = ("critic_loss.", "critic_network.")

    def named_parameters(
        self, prefix: str = "", recurse: bool = True, remove_duplicate: bool = True
    ):
        """The actor's parameters only: the critic it holds is trained by its own loss."""
        for name, param in super().named_parameters(prefix=prefix, recurse=recurse):
            if not name[len(prefix) + bool(prefix) :].startswith(self._CRITIC_PREFIXES):
                yield name, param

    # ------------------------------------------------------------------ keys
    def _make_vmap(self) -> None:
        """No vmapped function of its own: the critic's heads run through
        HDPCriticLoss's vmapped call."""

    def set_vmap_randomness(self, value: str) -> None:
        """Set the vmap randomness of this loss and of the critic loss it holds."""
        super().set_vmap_randomness(value)
        if self.critic_loss is not None:
            self.critic_loss.set_vmap_randomness(value)

    def _set_in_keys(self) -> None:
        k = self.tensor_keys
        keys = [k.observation]
        if self._use_pc:
            keys.append(k.point_cloud)
        if self.contact_dim:
            keys.append(k.objective_contact)
        keys.append(k.action)
        self._in_keys = keys

    @property
    def schedule(self):
        """The Actor's :class:`~torchrl_hdp.diffusion.NoiseSchedule`."""
        return self.actor_network.schedule

    @property
    def shared_critic(self) -> HDPCriticLoss | None:
        """The held :class:`HDPCriticLoss` (``None`` for a bare critic or none)."""
        return self.critic_loss

    # --------------------------------------------------------------- helpers
    def _critic_q(
        self,
        a0: Tensor,
        obs: Tensor,
        pc: Tensor | None,
        contact: Tensor | None,
        critic_features: Tensor | None = None,
    ) -> Tensor:
        """Q of Â⁰ under every head, (heads, n), with the critic frozen (detached params).

        ``critic_features``: every head's embedding of this batch's O_t, from
        :meth:`HDPCriticLoss.loss_and_features` with the same parameters (``HDPLoss`` passes
        it); the heads' encoders then do not run again.
        """
        critic_loss = self.critic_loss
        n = a0.shape[0]
        if critic_loss is not None:
            # frozen: eq. 45 trains θ only (.data: TensorDictParams caches .detach() across .to)
            params = critic_loss.qvalue_network_params.data
            use_contact = contact if critic_loss._use_contact else None
            if critic_features is not None and critic_loss._tensor_path:
                out = critic_loss._vmap_head(critic_features, use_contact, a0, params)
                return out.squeeze(-1)
            inputs = {
                "observation": obs,
                "point_cloud": pc if critic_loss._use_pc else None,
                "objective_contact": use_contact,
                "action": a0,
            }
            return critic_loss.qvalues(inputs, params)
        critic = self.critic_network
        entries = {
            getattr(critic, "observation_key", "observation"): obs,
            getattr(critic, "action_key", "action"): a0,
        }
        if uses_point_cloud(critic):
            entries[getattr(critic, "point_cloud_key", "point_cloud")] = pc
        if int(getattr(critic, "contact_dim", 0)):
            entries[getattr(critic, "contact_key", "objective_contact")] = contact
        params = TensorDict.from_module(critic).detach()
        with params.to_module(critic):
            out = critic(TensorDict(entries, [n]))
        return out.get(getattr(critic, "out_key", "state_action_value")).squeeze(-1)[None]

    def _check(self, tensordict: TensorDictBase) -> None:
        k = self.tensor_keys
        action = fetch(tensordict, k.action, "HDPActorLoss")
        check_last_dim(action, self.action_dim, k.action, "Actor (action_dim)")
        if action.ndim < 2 or action.shape[-2] != self.T_p:
            raise ValueError(
                f"entry {k.action!r} has shape {tuple(action.shape)}: the Actor predicts "
                f"chunks of T_p={self.T_p} actions"
            )
        if self.contact_dim:
            contact = fetch(tensordict, k.objective_contact, "HDPActorLoss")
            check_last_dim(contact, self.contact_dim, k.objective_contact, "Actor (contact_dim)")
        check_finite(tensordict, self.in_keys)

    # --------------------------------------------------------------- forward
    @dispatch
    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        """Compute ``loss_actor_bc`` (eq. 44) and ``loss_actor_q`` (eqs. 45–47)."""
        return self._select_out(self.loss_from(tensordict))

    def loss_from(
        self, tensordict: TensorDictBase, critic_features: Tensor | None = None
    ) -> TensorDictBase:
        """:meth:`forward`, optionally with the critic's embeddings of this batch's O_t
        (``HDPCriticLoss.loss_and_features``; same parameters, so the same Q values)."""
        k = self.tensor_keys
        if self._checks_here():
            self._check(tensordict)
        action = fetch(tensordict, k.action, "HDPActorLoss")
        batch_shape = action.shape[:-2]
        n = batch_shape.numel()
        a0 = flatten_batch(action, batch_shape)
        obs = flatten_batch(fetch(tensordict, k.observation, "HDPActorLoss"), batch_shape)
        pc = contact = None
        if self._use_pc:
            pc = flatten_batch(fetch(tensordict, k.point_cloud, "HDPActorLoss"), batch_shape)
        if self.contact_dim:
            contact = fetch(tensordict, k.objective_contact, "HDPActorLoss")
            contact = contact.reshape(n, contact.shape[-1])

        schedule = self.schedule
        use_q = float(self.eta) != 0.0
        with self._network(self.actor_network) as net:
            kwargs = {}
            if self._use_pc:
                kwargs["point_cloud"] = pc
            if self.contact_dim:
                kwargs["contact"] = contact
            cond = net.condition(obs, **kwargs)  # observation encoder: once per sample
            k_t = schedule.sample_timesteps((n,), device=a0.device)  # random k per sample
            noise = batch_randn_like(a0)  # this rank's rows of the global batch's ε
            a_k = schedule.add_noise(a0, k_t, noise, check_range=False)  # eq. 32
            eps = net.predict_noise(a_k, k_t, cond)
            weights = self._weights(tensordict, batch_shape)
            # eq. 44; the plain batch mean is one fused op (forward and backward)
            fused = (
                self.reduction == "mean"
                and weights is None
                and not any(tensordict.get(m, None) is not None for m in self._loss_mask_keys())
            )
            loss_bc = F.mse_loss(eps, noise) if fused else (eps - noise).pow(2).mean((-2, -1))

            if use_q:
                if self.denoising == "oneshot":
                    a0_hat = schedule.predict_x0(a_k, k_t, eps, check_range=False)  # eq. 47
                else:
                    with set_exploration_type(ExplorationType.RANDOM):
                        a0_hat = sample(  # eq. 46: full reverse chain, with gradients
                            lambda x, kk: net.predict_noise(x, kk, cond),
                            a0.shape,
                            schedule,
                            self.sampler,
                            grad=True,
                        )
                clip = schedule.clip_sample if self.clip_denoised is None else self.clip_denoised
                if clip:
                    a0_hat = a0_hat.clamp(-schedule.clip_range, schedule.clip_range)
        if use_q:
            q = self._critic_q(a0_hat, obs, pc, contact, critic_features)  # critic frozen
            heads = q.shape[0]
            if heads > 1:  # Diffusion-QL: score with one head, normalise by the other
                # a draw from the CPU generator, whatever the default device
                i = torch.randint(heads, (), device="cpu")
                j = (i + 1 + torch.randint(heads - 1, (), device="cpu")) % heads
                if torch.compiler.is_compiling():  # in the graph: no break, no specialising
                    q_i, q_j = q.index_select(0, torch.stack((i, j)).to(q.device)).unbind(0)
                else:  # host-side ints: no device sync
                    q_i, q_j = q[int(i)], q[int(j)]
            else:
                q_i = q_j = q[0]
            # over the global batch under DDP: every rank scales by the same number
            scale = batch_mean(q_j.abs().detach()).clamp_min(self.q_norm_eps)
            loss_q = -self.eta * q_i / scale  # eq. 45
            q_metric = q.detach().mean()
        else:  # already in its reduced shape: a scalar, or one zero per sample
            reduced = self.reduction in ("mean", "sum")
            loss_q = torch.zeros(
                () if reduced else batch_shape, dtype=loss_bc.dtype, device=a0.device
            )
            q_metric = torch.zeros((), device=a0.device)

        if not fused:
            loss_bc = self._reduce_loss(
                loss_bc.reshape(batch_shape), tensordict=tensordict, weights=weights
            )
        if use_q:
            loss_q = (
                loss_q.mean()
                if fused
                else self._reduce_loss(
                    loss_q.reshape(batch_shape), tensordict=tensordict, weights=weights
                )
            )
        # built without TensorDict's per-entry checks: four tensors of known shapes on one
        # device (TorchRL's SAC loss does the same)
        return TensorDict._new_unsafe(
            {
                "loss_actor_bc": loss_bc,
                "loss_actor_q": loss_q,
                "q_actor": q_metric,
                "eta": self.eta.detach().clone(),
            },
            batch_size=torch.Size([]),
        )
