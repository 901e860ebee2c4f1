"""Helpers shared by the HDP losses: their base class, key mixins and module introspection.

The input checks are :mod:`torchrl_hdp._checks` (shared with the modules). Nothing here is
public API; the losses document the behaviour.
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator
from dataclasses import dataclass
from typing import TypedDict

import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey, unravel_key_list
from torch import Tensor, nn
from torchrl.objectives.common import LossModule

__all__ = [
    "ConditionKeys",
    "HDPLossBase",
    "LazyInKeys",
    "LossOptions",
    "SelectableOutKeys",
    "flatten_batch",
    "module_key",
    "uses_point_cloud",
]


class LazyInKeys:
    """``in_keys`` built on first use by ``_set_in_keys`` (and rebuilt after ``set_keys``).

    TorchRL's losses reset ``_in_keys`` to ``None`` when keys change; mixed in
    before ``LossModule``.
    """

    _in_keys: list[NestedKey] | None

    @property
    def in_keys(self) -> list[NestedKey]:
        if self._in_keys is None:
            self._set_in_keys()
        return self._in_keys

    @in_keys.setter
    def in_keys(self, values: list[NestedKey]) -> None:
        self._in_keys = values


class SelectableOutKeys:
    """``select_out_keys`` / ``reset_out_keys`` for a loss: ``out_keys`` is the selection.

    tensordict's hook-based ``select_out_keys`` decides "dispatched or not" from whether every
    in-key is in the input; the HDP losses list optional entries (``noise_level``, ...) among
    their in-keys, so the selection is kept here and applied by :meth:`_select_out`. Mixed in
    before ``LossModule``; the class lists every output in ``_all_out_keys``.
    """

    _all_out_keys: tuple[NestedKey, ...] = ()

    @property
    def out_keys(self) -> list[NestedKey]:
        selected = self.__dict__.get("_selected_out_keys")
        return list(self._all_out_keys if selected is None else selected)

    @out_keys.setter
    def out_keys(self, values: list[NestedKey]) -> None:
        self.select_out_keys(*values)

    def select_out_keys(self, *out_keys: NestedKey):
        """Keep only ``out_keys`` in the output (and in the no-tensordict call's tuple)."""
        keys = unravel_key_list(list(out_keys))
        unknown = [k for k in keys if k not in self._all_out_keys]
        if unknown:
            raise ValueError(
                f"{type(self).__name__} has no output {unknown}; its outputs: "
                f"{list(self._all_out_keys)}"
            )
        self.__dict__["_selected_out_keys"] = keys
        return self

    def reset_out_keys(self):
        """Every output again."""
        self.__dict__["_selected_out_keys"] = None
        return self

    def _select_out(self, out: TensorDictBase) -> TensorDictBase:
        selected = self.__dict__.get("_selected_out_keys")
        return out if selected is None else out.select(*selected, strict=False)


def module_key(module: nn.Module, attr: str, default: NestedKey) -> NestedKey:
    """The key a TensorDict module reads for one role (``observation_key``, ...)."""
    return getattr(module, attr, default)


def uses_point_cloud(module: nn.Module) -> bool:
    """Whether an HDP module was built with a point-cloud encoder."""
    flag = getattr(module, "point_cloud", None)
    if isinstance(flag, bool):
        return flag
    pc_key = getattr(module, "point_cloud_key", "point_cloud")
    return pc_key in list(getattr(module, "in_keys", []))


@dataclass
class ConditionKeys:
    """The input keys every HDP loss reads: the base of their ``_AcceptedKeys``.

    Attributes:
        observation: the observation window O_t. Defaults to ``"observation"``.
        point_cloud: the object point cloud (only if the network uses one).
            Defaults to ``"point_cloud"``.
        objective_contact: the objective contact C_t. Defaults to ``"objective_contact"``.
    """

    observation: NestedKey = "observation"
    point_cloud: NestedKey = "point_cloud"
    objective_contact: NestedKey = "objective_contact"


class LossOptions(TypedDict, total=False):
    """The keyword options every HDP loss takes (defaults in :class:`HDPLossBase` alone):
    ``reduction`` (``"mean"``), ``check_inputs`` (``True``), ``use_prioritized_weights``
    (``"auto"``); each loss's docstring says what they mean for it."""

    reduction: str | None
    check_inputs: bool
    use_prioritized_weights: str | bool


class HDPLossBase(LazyInKeys, SelectableOutKeys, LossModule):
    """What the Guider, critic and actor losses share: the options of :class:`LossOptions`,
    lazy ``in_keys`` rebuilt by ``_set_in_keys`` after :meth:`set_keys`, and the weighted
    reduction of per-sample losses."""

    def __init__(
        self, *, reduction: str | None = None, check_inputs: bool = True,
        use_prioritized_weights: str | bool = "auto",
    ) -> None:
        super().__init__()
        self.reduction = "mean" if reduction is None else reduction
        if self.reduction not in ("mean", "sum", "none"):
            raise ValueError(f"reduction must be 'mean', 'sum' or 'none', got {reduction!r}")
        self.check_inputs = check_inputs
        self.use_prioritized_weights = use_prioritized_weights

    def _set_in_keys(self) -> None:
        raise NotImplementedError

    def _check(self, tensordict: TensorDictBase) -> None:
        """Raise a ``ValueError``/``KeyError`` naming the first bad input entry."""
        raise NotImplementedError

    def _checks_here(self) -> bool:
        """Whether the forward runs the input checks: ``check_inputs``, and not while
        ``torch.compile`` traces it (each check would break the graph; a compiled step runs
        them eagerly first, :meth:`HDPLoss.check <torchrl_hdp.objectives.HDPLoss.check>`)."""
        return self.check_inputs and not torch.compiler.is_compiling()

    def _forward_value_estimator_keys(self, **kwargs) -> None:
        self._set_in_keys()

    def _keep_live(self, module: nn.Module, params_name: str) -> None:
        """Keep ``module``, whose parameters ``convert_to_functional`` just took into
        ``params_name``, for :meth:`_network` (not as a submodule: they would count twice)."""
        self.__dict__["_live"] = (module, params_name, None)

    @contextlib.contextmanager
    def _network(self, functional: nn.Module) -> Iterator[nn.Module]:
        """The network to call: the module itself while the loss's parameters are still its
        own tensors (the same Parameters, buffers on the same storage), else TorchRL's
        functional call, the parameters swapped into the parameter-less copy ``functional``.

        The swap changes nothing while the tensors are the module's, and costs ~0.1 ms a call
        (bench_trainstep, the diffusion-BC step). Checked at every call, so parameters
        replaced or converted (``loss.double()``, a new ``TensorDictParams``) take the swap;
        so does a ``torch.compile`` trace."""
        module, name, own = self.__dict__["_live"]
        params = getattr(self, name)
        if not torch.compiler.is_compiling():
            if own is None:
                named = {**dict(module.named_parameters()), **dict(module.named_buffers())}
                own = [named.get(".".join(k)) for k in params.keys(True, True)]
                self.__dict__["_live"] = (module, name, own)
            leaves = list(params.values(True, True))
            if len(leaves) == len(own) and all(
                    a is b or (b is not None and a.data_ptr() == b.data_ptr()
                               and a.dtype == b.dtype and a.shape == b.shape)
                    for a, b in zip(leaves, own)):
                yield module
                return
        with params.to_module(functional, preserve_module_state=False):
            yield functional

    def _weights(self, tensordict: TensorDictBase, batch_shape: torch.Size) -> Tensor | None:
        """The prioritized-replay weights shaped like the batch, or ``None``."""
        weights = self._maybe_get_priority_weight(tensordict)
        return None if weights is None else weights.reshape(batch_shape)


def flatten_batch(value: Tensor, batch_shape: torch.Size) -> Tensor:
    """``value`` with its leading ``batch_shape`` dims merged into one (the networks' batch)."""
    return value.reshape(batch_shape.numel(), *value.shape[len(batch_shape) :])
