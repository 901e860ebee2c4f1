"""HDPCriticLoss: twin-critic TD regression on demo macro-transitions (eqs. 49, 433)."""

from __future__ import annotations

import copy
from dataclasses import dataclass
from typing import TYPE_CHECKING

import torch
from tensordict import TensorDict, TensorDictBase, TensorDictParams
from tensordict.nn import TensorDictModuleBase, dispatch
from tensordict.utils import NestedKey
from torch import Tensor
from torchrl.objectives.utils import (
    ValueEstimators,
    _vmap_func,
    dispatch_value_estimator,
    distance_loss,
)

from .._checks import check_finite, check_last_dim, fetch
from ._utils import (
    ConditionKeys,
    HDPLossBase,
    LossOptions,
    flatten_batch,
    module_key,
    uses_point_cloud,
)

if TYPE_CHECKING:
    from typing_extensions import Unpack

__all__ = ["HDPCriticLoss", "MAJOR_NOISE"]

#: ``noise_level`` value the data pipeline's ActionNoise writes for major noise.
MAJOR_NOISE = 2


def _reset_parameters(module: torch.nn.Module) -> None:
    for m in module.modules():
        if m is not module and hasattr(m, "reset_parameters"):
            m.reset_parameters()


class HDPCriticLoss(HDPLossBase):
    r"""TD loss of HDP's twin critics on demonstrated macro-transitions, eqs. 49 and 433.

    For each of the ``num_qvalue_nets`` heads Q_i (twin critics, each with its
    own target copy Q'_i updated by :class:`~torchrl.objectives.SoftUpdate`)

    .. math::
        y = r + (1 - d)\,\gamma\,\min_i Q'_i(O_{t+T_r}, C'_{t+T_r}, A_{t+T_r})
        \qquad \mathcal{L}_c = \sum_i (Q_i(O_t, C_t, \tilde A_t) - y)^2

    with the **dataset's** next chunk A_{t+T_r} (eq. 49, SARSA-style, as the
    official implementation). TorchRL's conventions: d = ``reached`` or
    ``terminated`` (the macro-transition reached its objective contact, the
    official ``done``; or the env terminated), so a truncated transition
    bootstraps; ``("next", "done")`` is not read. y goes through TorchRL's
    TD(0) value estimator (:meth:`make_value_estimator`, γ a schedulable
    buffer: ``loss.gamma = 0.9``). Ã_t is the critic-only noised copy
    ``noised_action`` that :class:`~torchrl_hdp.data.ActionNoise` writes
    (eq. 431; the clean ``action`` when absent), and samples with
    ``noise_level == 2`` (major noise) regress to y = 0 (eq. 433). The critic
    scores the T_r actions ``[..., T_o-1 : T_o-1+T_r, :]`` of each chunk (its
    ``action_offset``). The per-sample ``td_error`` (max over heads of
    \|Q_i − y\|) is written into the input TensorDict, so a TorchRL
    ``PrioritizedSampler`` is updated with ``rb.update_tensordict_priority(batch)``.

    Twin heads: pass one Critic (``num_qvalue_nets`` copies are made, each
    re-initialised with its layers' own ``reset_parameters``, so the heads
    start from distinct, properly initialised weights) or a list of Critics
    (stacked as given). Note: TorchRL 0.14.1's ``convert_to_functional(module,
    expand_dim=n)`` would instead resample every parameter uniformly in
    [min, max] of the original tensor — distinct but not the layer's own init —
    while a list goes through ``TensorDict.from_modules`` and keeps each
    module's init, which is why a single module is turned into a list here.
    The heads run in one ``torch.vmap`` call (``deactivate_vmap=True`` loops); a
    point-cloud encoder always loops over the heads (faster than vmapped, same values).
    The loss owns the critic parameters (``qvalue_network_params``) and their
    targets (``target_qvalue_network_params``); :class:`HDPActorLoss` holds
    this loss and reads the same tensors.

    Args:
        critic: one :class:`~torchrl_hdp.modules.Critic` or a list of them.

    Keyword Args:
        num_qvalue_nets: number of heads (default 2).
        gamma: discount γ per macro-step (default 0.95).
        loss_function: ``"l2"`` (default, the paper's MSE), ``"l1"`` or ``"smooth_l1"``.
        reduction: ``"mean"`` (default), ``"sum"`` or ``"none"`` (per sample, heads summed).
        check_inputs: check shapes and finiteness, naming the bad key (default ``True``).
        deactivate_vmap: loop over heads instead of ``torch.vmap``.
        use_prioritized_weights: use ``priority_weight`` when present (``"auto"``).

    Input keys (:meth:`set_keys`): ``observation``, ``point_cloud`` (if used),
    ``objective_contact``, ``action``, ``noised_action`` and ``noise_level``
    (optional) and, under ``"next"``, the same observation/contact/action
    entries plus ``reward``, ``reached`` and ``terminated`` (optional; absent
    = False). Outputs: ``loss_qvalue`` and the metrics ``q_value`` (mean over
    heads and batch), ``target_value`` (mean y), ``td_error`` (mean |Q − y|).

    Example:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl.objectives import SoftUpdate
        >>> from torchrl_hdp.modules import Critic
        >>> from torchrl_hdp.objectives import HDPCriticLoss
        >>> critic = Critic(obs_dim=5, action_dim=2, contact_dim=3, T_o=2, T_r=4,
        ...                 hidden_dims=(32, 32))
        >>> loss = HDPCriticLoss(critic, gamma=0.95)
        >>> updater = SoftUpdate(loss, tau=0.005)
        >>> B = 4
        >>> batch = TensorDict({
        ...     "observation": torch.randn(B, 2, 5), "objective_contact": torch.randn(B, 3),
        ...     "action": torch.randn(B, 8, 2),
        ...     "next": {"observation": torch.randn(B, 2, 5),
        ...              "objective_contact": torch.randn(B, 3),
        ...              "action": torch.randn(B, 8, 2), "reward": torch.zeros(B, 1),
        ...              "reached": torch.zeros(B, 1, dtype=torch.bool),
        ...              "terminated": torch.zeros(B, 1, dtype=torch.bool)},
        ... }, [B])
        >>> out = loss(batch)
        >>> out["loss_qvalue"].backward()
        >>> updater.step()
        >>> batch["td_error"].shape  # per sample, for a prioritized buffer
        torch.Size([4])
    """

    @dataclass
    class _AcceptedKeys(ConditionKeys):
        """Configurable keys of :class:`HDPCriticLoss`.

        ``observation``, ``point_cloud`` and ``objective_contact`` come from
        :class:`~torchrl_hdp.objectives._utils.ConditionKeys`; each is read now and under
        ``"next"`` (O_{t+T_r}, C'_{t+T_r}).

        Attributes:
            action: A_t (and ``("next", ·)`` = A_{t+T_r}).
            noised_action: the critic-only noised A_t (eq. 431); absent = ``action``.
            reward: read under ``"next"``. Defaults to ``"reward"``.
            reached: read under ``"next"``: the macro-transition reached its
                objective contact (r = R); no bootstrap. Absent = False.
            terminated: read under ``"next"``: the env terminated; no bootstrap.
                Absent = False. Truncation (``truncated``) bootstraps.
            done: TorchRL's done, given to the value estimator only (TD(0) does
                not read it).
            noise_level: 0 clean, 1 minor, 2 major (eq. 433); absent = clean.
            state_action_value: the critic's output key.
            priority: where the per-sample TD error is written. Defaults to ``"td_error"``.
            priority_weight: importance weights of a prioritized buffer.
        """

        action: NestedKey = "action"
        noised_action: NestedKey = "noised_action"
        reward: NestedKey = "reward"
        reached: NestedKey = "reached"
        terminated: NestedKey = "terminated"
        done: NestedKey = "done"
        noise_level: NestedKey = "noise_level"
        state_action_value: NestedKey = "state_action_value"
        priority: NestedKey = "td_error"
        priority_weight: NestedKey = "priority_weight"

    tensor_keys: _AcceptedKeys
    default_keys = _AcceptedKeys
    _all_out_keys = ("loss_qvalue", "q_value", "target_value", "td_error")
    default_value_estimator = ValueEstimators.TD0
    SUPPORTED_VALUE_ESTIMATORS = (ValueEstimators.TD0,)
    _schedulable_buffers = frozenset({"gamma"})

    qvalue_network: TensorDictModuleBase
    qvalue_network_params: TensorDictParams
    target_qvalue_network_params: TensorDictParams

    def __init__(
        self,
        critic: TensorDictModuleBase | list[TensorDictModuleBase],
        *,
        num_qvalue_nets: int = 2,
        gamma: float = 0.95,
        loss_function: str = "l2",
        deactivate_vmap: bool = False,
        **options: Unpack[LossOptions],
    ) -> None:
        super().__init__(**options)
        if loss_function not in ("l2", "l1", "smooth_l1"):
            raise ValueError(f"unknown loss_function {loss_function!r}")
        if isinstance(critic, (list, tuple)):
            critics = list(critic)
            if len(critics) != num_qvalue_nets:
                num_qvalue_nets = len(critics)
        else:
            critics = [critic]
            for _ in range(num_qvalue_nets - 1):
                twin = copy.deepcopy(critic)
                _reset_parameters(twin)  # distinct, properly initialised head
                critics.append(twin)
        if num_qvalue_nets < 1:
            raise ValueError("num_qvalue_nets must be >= 1")
        self.num_qvalue_nets = num_qvalue_nets
        self.loss_function = loss_function
        self.deactivate_vmap = deactivate_vmap
        self.register_coeff_buffer("gamma", float(gamma))
        ref = critics[0]
        self._use_pc = uses_point_cloud(ref)
        self._use_contact = int(getattr(ref, "contact_dim", 1)) > 0
        self.contact_dim = getattr(ref, "contact_dim", None)
        self.action_dim = getattr(ref, "action_dim", None)
        self.T_r = getattr(ref, "T_r", None)
        self.action_offset = getattr(ref, "action_offset", None)
        # keys the critic module itself reads / writes
        self._net_keys = {
            "observation": module_key(ref, "observation_key", "observation"),
            "point_cloud": module_key(ref, "point_cloud_key", "point_cloud"),
            "objective_contact": module_key(ref, "contact_key", "objective_contact"),
            "action": module_key(ref, "action_key", "action"),
        }
        self._net_out_key = module_key(ref, "out_key", "state_action_value")
        self.convert_to_functional(
            critics, "qvalue_network", expand_dim=num_qvalue_nets, create_target_params=True
        )
        self._in_keys = None
        self._make_vmap()
        self.make_value_estimator(self.default_value_estimator)

    # ------------------------------------------------------------------ keys
    def _make_vmap(self) -> None:
        net = self.qvalue_network
        if callable(getattr(net, "q_value", None)):
            # tensor path: Q = head(features), each vmapped over the stacked params with the
            # inputs shared by the heads (in_dims None); in two parts so HDPLoss can hand the
            # embedding to the actor loss. Point-cloud encoders loop over the heads: vmapped,
            # their per-point layers become bmm + a separate bias add, and a looped critic step
            # at B = N = 256 took 0.84 s against 0.94 s vmapped (same values)
            loop_features = self.deactivate_vmap or bool(
                getattr(getattr(net, "encoder", None), "point_cloud", False)
            )
            self._vmap_features = _vmap_func(
                net,
                (None, None, 0),
                func="features",
                randomness=self.vmap_randomness,
                pseudo_vmap=loop_features,
            )
            self._vmap_head = _vmap_func(
                net,
                (0, None, None, 0),
                func="q_from_features",
                randomness=self.vmap_randomness,
                pseudo_vmap=self.deactivate_vmap,
            )
            self._tensor_path = True
        else:  # any TensorDictModule critic: expand the input TensorDict over the heads
            self._vmap_qvalue = _vmap_func(
                net, randomness=self.vmap_randomness, pseudo_vmap=self.deactivate_vmap
            )
            self._tensor_path = False

    def make_value_estimator(self, value_type: ValueEstimators | None = None, **hyperparams):
        """TorchRL's TD(0) estimator of the target y (the only one: a sample is one
        macro-transition, there is no trajectory for TD(λ)). ``gamma=`` sets :attr:`gamma`.

        The estimator is given a view of the batch whose ``terminated`` entry is
        ``reached | terminated`` (TD(0) has one terminal mask, HDP two reasons not to
        bootstrap) and the min over the target heads as the next value.
        """
        value_type, hp = self._prepare_value_estimator_kwargs(value_type, **hyperparams)
        if value_type is None:
            return self
        hp["gamma"] = float(hp["gamma"])
        estimator = dispatch_value_estimator(
            self,
            value_type,
            supported=self.SUPPORTED_VALUE_ESTIMATORS,
            tensor_keys={"reward": "reward", "done": "done", "terminated": "terminated"},
            value_network=None,
            **hp,
        )
        # γ lives in this loss (one schedulable buffer, one state_dict entry); the estimator
        # is kept out of the module tree and reads it at each call
        self._modules.pop("_value_estimator", None)
        self.__dict__["_value_estimator"] = estimator
        self.gamma = float(estimator.gamma)
        return self

    def _roles(self) -> list[str]:
        roles = ["observation"]
        if self._use_pc:
            roles.append("point_cloud")
        if self._use_contact:
            roles.append("objective_contact")
        roles.append("action")
        return roles

    def _set_in_keys(self) -> None:
        k = self.tensor_keys
        keys: list[NestedKey] = []
        for role in self._roles():
            key = getattr(k, role)
            keys.append(key)
            keys.append(("next", *((key,) if isinstance(key, str) else key)))
        # the optional entries are listed so that the no-tensordict call style can pass them
        keys += [
            ("next", k.reward),
            ("next", k.reached),
            ("next", k.terminated),
            k.noised_action,
            k.noise_level,
        ]
        self._in_keys = keys

    # --------------------------------------------------------------- helpers
    @staticmethod
    def _nested(prefix: str | None, key: NestedKey) -> NestedKey:
        if prefix is None:
            return key
        return (prefix, *((key,) if isinstance(key, str) else key))

    def network_input(
        self, tensordict: TensorDictBase, prefix: str | None = None, action: Tensor | None = None
    ) -> dict[str, Tensor | None]:
        """The critic's inputs by role (flat batch), read with the loss keys.

        Reads under ``prefix`` (e.g. ``"next"``); ``action`` replaces the action
        entry (the noised copy for Q(O_t, C_t, Ã_t)).
        """
        entries: dict[str, Tensor | None] = {
            "observation": None,
            "point_cloud": None,
            "objective_contact": None,
            "action": None,
        }
        for role in self._roles():
            if role == "action" and action is not None:
                entries[role] = action
            else:
                key = self._nested(prefix, getattr(self.tensor_keys, role))
                entries[role] = fetch(tensordict, key, "HDPCriticLoss")
        batch_shape = entries["action"].shape[:-2]
        return {
            role: None if v is None else flatten_batch(v, batch_shape)
            for role, v in entries.items()
        }

    def qvalues(self, inputs: dict[str, Tensor | None], params: TensorDictBase) -> Tensor:
        """Q of every head, shape (num_qvalue_nets, n), with the given stacked params."""
        if self._tensor_path:
            return self._features_and_q(inputs, params)[1]
        n = inputs["action"].shape[0]
        td = TensorDict(
            {self._net_keys[r]: v for r, v in inputs.items() if v is not None}, batch_size=[n]
        ).expand(self.num_qvalue_nets, n)
        return self._vmap_qvalue(td, params).get(self._net_out_key).squeeze(-1)

    def _features_and_q(
        self, inputs: dict[str, Tensor | None], params: TensorDictBase
    ) -> tuple[Tensor, Tensor]:
        """Tensor path: every head's observation embedding and its Q, (heads, n)."""
        feats = self._vmap_features(inputs["observation"], inputs["point_cloud"], params)
        q = self._vmap_head(feats, inputs["objective_contact"], inputs["action"], params)
        return feats, q.squeeze(-1)

    def _check(self, tensordict: TensorDictBase) -> None:
        k = self.tensor_keys
        for prefix in (None, "next"):
            if self._use_contact and self.contact_dim is not None:
                key = self._nested(prefix, k.objective_contact)
                check_last_dim(
                    fetch(tensordict, key, "HDPCriticLoss"),
                    int(self.contact_dim),
                    key,
                    "Critic (contact_dim)",
                )
            key = self._nested(prefix, k.action)
            act = fetch(tensordict, key, "HDPCriticLoss")
            if self.action_dim is not None:
                check_last_dim(act, int(self.action_dim), key, "Critic (action_dim)")
            if self.T_r is not None and act.ndim >= 2:
                need = (
                    int(self.T_r)
                    if act.shape[-2] == self.T_r
                    else (int(self.action_offset or 0) + int(self.T_r))
                )
                if act.shape[-2] < need:
                    raise ValueError(
                        f"entry {key!r} holds {act.shape[-2]} actions: the critic scores "
                        f"T_r={self.T_r} actions from offset {self.action_offset}"
                    )
        noised = tensordict.get(k.noised_action, None)
        clean = tensordict.get(k.action)
        if noised is not None and noised.shape != clean.shape:
            raise ValueError(
                f"entry {k.noised_action!r} has shape {tuple(noised.shape)}, "
                f"the action {tuple(clean.shape)}"
            )
        check_finite(tensordict, self.in_keys)

    def _terminal(self, tensordict: TensorDictBase, n: int, device: torch.device) -> Tensor:
        """reached | terminated, (n, 1) bool: no bootstrap (truncation bootstraps)."""
        k = self.tensor_keys
        out = torch.zeros(n, 1, dtype=torch.bool, device=device)
        for key in (k.reached, k.terminated):
            flag = tensordict.get(self._nested("next", key), None)
            if flag is not None:
                out = out | flag.reshape(n, 1).bool()
        return out

    # --------------------------------------------------------------- forward
    @dispatch
    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        """Compute ``loss_qvalue`` (eqs. 49, 433) and the Q/target/TD-error metrics."""
        return self._select_out(self.loss_and_features(tensordict)[0])

    def loss_and_features(self, tensordict: TensorDictBase) -> tuple[TensorDictBase, Tensor | None]:
        """:meth:`forward`'s output and every head's embedding of O_t (detached, (heads, n, ·);
        ``None`` for a TensorDict-module critic), which :class:`HDPLoss` hands to the actor
        loss's Q term on the same batch."""
        k = self.tensor_keys
        if self._checks_here():
            self._check(tensordict)
        reward = fetch(tensordict, ("next", k.reward), "HDPCriticLoss")
        action = fetch(tensordict, k.action, "HDPCriticLoss")
        batch_shape = action.shape[:-2]
        n = batch_shape.numel()

        with torch.no_grad():
            next_q = (
                self.qvalues(
                    self.network_input(tensordict, "next"), self.target_qvalue_network_params
                )
                .min(0)
                .values
            )  # min over the target heads (eq. 49)
            reward = reward.reshape(n, 1).to(next_q.dtype)
            estimator = self.value_estimator
            estimator.gamma = self.gamma
            ek = estimator.tensor_keys
            terminal = self._terminal(tensordict, n, reward.device)
            view = TensorDict(
                {"next": {ek.reward: reward, ek.done: terminal, ek.terminated: terminal}}, [n]
            )
            # r + γ (1 − d) min_i Q'_i  (eq. 49) through TorchRL's TD(0) estimator
            target = estimator.value_estimate(view, next_value=next_q.unsqueeze(-1)).squeeze(-1)
            noise_level = tensordict.get(k.noise_level, None)
            if noise_level is not None:
                major = noise_level.reshape(n) == MAJOR_NOISE
                target = torch.where(major, torch.zeros_like(target), target)  # eq. 433

        noised = tensordict.get(k.noised_action, None)  # eq. 431: the critic's copy only
        inputs = self.network_input(tensordict, action=noised)
        feats = None
        if self._tensor_path:
            feats, q = self._features_and_q(inputs, self.qvalue_network_params)
            feats = feats.detach()
        else:
            q = self.qvalues(inputs, self.qvalue_network_params)
        loss = distance_loss(q, target.expand_as(q), self.loss_function).sum(0)
        loss = loss.reshape(batch_shape)
        weights = self._weights(tensordict, batch_shape)
        loss = self._reduce_loss(loss, tensordict=tensordict, weights=weights)
        q_d = q.detach()
        abs_err = (q_d - target).abs()
        tensordict.set(k.priority, abs_err.max(0).values.reshape(batch_shape))
        out = TensorDict(
            {
                "loss_qvalue": loss,
                "q_value": q_d.mean(),
                "target_value": target.mean(),
                "td_error": abs_err.mean(),
            },
            batch_size=[],
        )
        return out, feats
