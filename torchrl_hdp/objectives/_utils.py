"""Helpers shared by the HDP losses: input checks and module introspection.

Nothing here is public API; the losses document the behaviour.
"""

from __future__ import annotations

from collections.abc import Iterable

import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey, unravel_key_list
from torch import Tensor, nn

__all__ = [
    "LazyInKeys",
    "SelectableOutKeys",
    "check_finite",
    "check_last_dim",
    "get_entry",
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


def _key_str(key: NestedKey) -> str:
    return repr(key) if isinstance(key, tuple) else f"'{key}'"


def get_entry(tensordict: TensorDictBase, key: NestedKey, what: str = "loss") -> Tensor:
    """``tensordict.get(key)`` with an error that names the key and what needs it."""
    value = tensordict.get(key, None)
    if value is None:
        raise KeyError(
            f"the {what} needs the entry {_key_str(key)}, which the input TensorDict lacks "
            f"(its keys: {sorted(map(str, tensordict.keys(True, True)))})"
        )
    return value


def check_finite(tensordict: TensorDictBase, keys: Iterable[NestedKey]) -> None:
    """Raise ``ValueError`` naming the first key whose floating entry holds NaN or inf."""
    for key in keys:
        value = tensordict.get(key, None)
        if isinstance(value, Tensor) and value.is_floating_point():
            # a NaN/inf anywhere makes the sum non-finite: one reduction, no bool mask;
            # only a non-finite sum (or a finite one that overflowed) pays the exact check
            if not bool(torch.isfinite(value.sum())) and not bool(torch.isfinite(value).all()):
                n_bad = int((~torch.isfinite(value)).sum())
                raise ValueError(
                    f"entry {_key_str(key)} holds {n_bad} non-finite value(s) (NaN or inf); "
                    "clean the batch or pass check_inputs=False to skip this check"
                )


def check_last_dim(value: Tensor, expected: int, key: NestedKey, what: str) -> None:
    """Raise ``ValueError`` naming ``key`` when ``value.shape[-1] != expected``."""
    if value.ndim == 0 or value.shape[-1] != expected:
        raise ValueError(
            f"entry {_key_str(key)} has shape {tuple(value.shape)}: the {what} expects a "
            f"last dimension of {expected}"
        )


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
