"""Input checks shared by the TensorDict modules: errors name the key and the shape."""

from __future__ import annotations

from collections.abc import Sequence

import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey
from torch import Tensor


def fetch(td: TensorDictBase, key: NestedKey, owner: str) -> Tensor:
    """``td[key]``, or a KeyError that says which module wanted which key."""
    value = td.get(key, None)
    if value is None:
        raise KeyError(
            f"{owner} needs the key {key!r} in its input TensorDict; "
            f"got keys {sorted(map(str, td.keys(True, True)))}"
        )
    return value


def check_trailing(
    value: Tensor,
    key: NestedKey,
    trailing: Sequence[int | None],
    owner: str,
    *,
    finite: bool = False,
) -> torch.Size:
    """Check ``value.shape[-len(trailing):]`` and return the leading (batch) shape.

    ``None`` in ``trailing`` accepts any size (e.g. the number of points).
    """
    expected = tuple(trailing)
    got = tuple(value.shape)
    ok = len(got) >= len(expected) and all(
        e is None or e == g for e, g in zip(expected, got[len(got) - len(expected):])
    )
    if not ok:
        pretty = ", ".join("N" if e is None else str(e) for e in expected)
        raise ValueError(
            f"{owner}: entry {key!r} must have shape (*batch, {pretty}), got {got}"
        )
    if finite and not torch.isfinite(value).all():
        raise ValueError(f"{owner}: entry {key!r} contains NaN/inf values")
    return torch.Size(got[: len(got) - len(expected)])
