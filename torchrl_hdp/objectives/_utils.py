"""Helpers shared by the HDP losses: key mixins and module introspection.

The input checks are :mod:`torchrl_hdp._checks` (shared with the modules). Nothing here is
public API; the losses document the behaviour.
"""

from __future__ import annotations

from tensordict import TensorDictBase
from tensordict.utils import NestedKey, unravel_key_list
from torch import nn

__all__ = [
    "LazyInKeys",
    "SelectableOutKeys",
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
