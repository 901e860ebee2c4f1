"""GuiderLoss: ε-prediction loss of the Guider on the objective contact (paper eq. 42)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

from tensordict import TensorDict, TensorDictBase, TensorDictParams
from tensordict.nn import TensorDictModuleBase, dispatch
from tensordict.utils import NestedKey

from .._checks import check_finite, check_last_dim, fetch
from ..distributed import batch_randn_like
from ._utils import ConditionKeys, HDPLossBase, LossOptions, flatten_batch, uses_point_cloud

if TYPE_CHECKING:
    from typing_extensions import Unpack

__all__ = ["GuiderLoss"]


class GuiderLoss(HDPLossBase):
    r"""ε-MSE of the Guider's denoiser on the objective contact, eq. 42.

    For each sample a diffusion step k ~ U{0, …, K−1} and a noise z ~ N(0, I) are
    drawn, the demonstrated objective contact C_t is noised to
    C^k = √ᾱ_k C_t + √(1 − ᾱ_k) z (eq. 32) and the loss is

    .. math::  \mathcal{L}_g = \lVert z - \epsilon_\omega(C^k, k, O_t) \rVert^2

    averaged over the contact dimensions (one value per sample), then reduced
    over the batch. The observation encoder runs once per sample
    (``guider.condition``), the denoiser once (``guider.predict_noise``).

    Args:
        guider: the :class:`~torchrl_hdp.modules.Guider` (its parameters are the
            ones trained; the loss holds them functionally, TorchRL-style).

    Keyword Args:
        reduction: ``"mean"`` (default), ``"sum"`` or ``"none"`` (one value per
            sample, shaped like the batch).
        check_inputs: check the contact dimension and that every input entry is
            finite, raising a ``ValueError`` that names the key (default
            ``True``; ``False`` skips the checks for speed).
        use_prioritized_weights: weight samples by ``priority_weight`` when
            present (``"auto"``, default), always (``True``) or never.

    Input keys (configurable with :meth:`set_keys`): ``observation`` (B, T_o,
    obs_dim), ``point_cloud`` (only if the Guider uses one) and
    ``objective_contact`` (B, contact_dim). Output: ``loss_guider``.

    Example:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl_hdp.modules import Guider
        >>> from torchrl_hdp.objectives import GuiderLoss
        >>> guider = Guider(obs_dim=5, contact_dim=3, hidden_dims=(32, 32))
        >>> loss = GuiderLoss(guider)
        >>> batch = TensorDict({
        ...     "observation": torch.randn(4, 2, 5),
        ...     "objective_contact": torch.rand(4, 3) * 2 - 1,
        ... }, [4])
        >>> out = loss(batch)
        >>> out["loss_guider"].shape
        torch.Size([])
        >>> out["loss_guider"].backward()
    """

    @dataclass
    class _AcceptedKeys(ConditionKeys):
        """Configurable input keys of :class:`GuiderLoss`.

        ``observation``, ``point_cloud`` and ``objective_contact`` (here the target C_t)
        come from :class:`~torchrl_hdp.objectives._utils.ConditionKeys`.

        Attributes:
            priority_weight: importance weights of a prioritized buffer.
                Defaults to ``"priority_weight"``.
        """

        priority_weight: NestedKey = "priority_weight"

    tensor_keys: _AcceptedKeys
    default_keys = _AcceptedKeys
    _all_out_keys = ("loss_guider",)

    guider_network: TensorDictModuleBase
    guider_network_params: TensorDictParams
    target_guider_network_params: TensorDictParams

    def __init__(
        self,
        guider: TensorDictModuleBase,
        **options: Unpack[LossOptions],
    ) -> None:
        super().__init__(**options)
        self._use_pc = uses_point_cloud(guider)
        self.contact_dim = int(guider.contact_dim) if hasattr(guider, "contact_dim") else None
        self.convert_to_functional(guider, "guider_network")
        self._keep_live(guider, "guider_network_params")
        self._in_keys = None

    def _make_vmap(self) -> None:
        """Nothing vmapped: one Guider, no ensemble (``set_vmap_randomness`` still works)."""

    def _set_in_keys(self) -> None:
        keys = [self.tensor_keys.observation, self.tensor_keys.objective_contact]
        if self._use_pc:
            keys.insert(1, self.tensor_keys.point_cloud)
        self._in_keys = keys

    @property
    def schedule(self):
        """The Guider's :class:`~torchrl_hdp.diffusion.NoiseSchedule`."""
        return self.guider_network.schedule

    def _check(self, tensordict: TensorDictBase) -> None:
        keys = self.tensor_keys
        if self.contact_dim is not None:
            contact = fetch(tensordict, keys.objective_contact, "GuiderLoss")
            check_last_dim(contact, self.contact_dim, keys.objective_contact, "Guider")
        check_finite(tensordict, self.in_keys)

    @dispatch
    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        """Compute ``loss_guider`` (eq. 42) on a batch of demo tuples."""
        keys = self.tensor_keys
        contact = fetch(tensordict, keys.objective_contact, "GuiderLoss")
        obs = fetch(tensordict, keys.observation, "GuiderLoss")
        pc = fetch(tensordict, keys.point_cloud, "GuiderLoss") if self._use_pc else None
        if self._checks_here():
            self._check(tensordict)
        batch_shape = contact.shape[:-1]
        n = batch_shape.numel()
        # flatten any batch dims: the networks take one flat batch
        contact = contact.reshape(n, contact.shape[-1])
        obs = flatten_batch(obs, batch_shape)
        if pc is not None:
            pc = flatten_batch(pc, batch_shape)

        schedule = self.schedule
        k = schedule.sample_timesteps((n,), device=contact.device)  # random k per sample
        noise = batch_randn_like(contact)  # this rank's rows of the global batch's ε
        c_k = schedule.add_noise(contact, k, noise, check_range=False)  # eq. 32
        # its own Parameters: the plain swap, as TorchRL's DiffusionBCLoss does
        with self._network(self.guider_network) as net:
            cond = net.condition(obs, pc) if self._use_pc else net.condition(obs)
            eps = net.predict_noise(c_k, k, cond)
        loss = (eps - noise).pow(2).mean(-1).reshape(batch_shape)  # eq. 42
        weights = self._weights(tensordict, batch_shape)
        loss = self._reduce_loss(loss, tensordict=tensordict, weights=weights)
        return self._select_out(TensorDict({"loss_guider": loss}, batch_size=[]))
