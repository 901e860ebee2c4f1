"""Input checks shared by the TensorDict modules and the losses: errors name the key and shape.

On the ground floor (it imports nothing of the package), so ``modules`` and ``objectives``, two
independent layers, check their inputs with the same functions and the same messages.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence

import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey
from torch import Tensor

__all__ = ["check_finite", "check_last_dim", "check_trailing", "fetch"]


def fetch(td: TensorDictBase, key: NestedKey, owner: str) -> Tensor:
    """``td[key]``, or a ``KeyError`` that says which module or loss wanted which key.

    Example:
        >>> from tensordict import TensorDict
        >>> td = TensorDict({"observation": torch.zeros(2, 3)}, [2])
        >>> fetch(td, "observation", "Guider").shape
        torch.Size([2, 3])
        >>> fetch(td, "action", "HDPActorLoss")
        Traceback (most recent call last):
        ...
        KeyError: "HDPActorLoss needs the key 'action' in its input TensorDict; got keys [...]"
    """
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

    ``None`` in ``trailing`` accepts any size (e.g. the number of points); ``finite=True`` also
    refuses NaN/inf.

    Example:
        >>> check_trailing(torch.zeros(4, 2, 6), "observation", (2, 6), "Actor")
        torch.Size([4])
        >>> check_trailing(torch.zeros(4, 6), "observation", (2, 6), "Actor")
        Traceback (most recent call last):
        ...
        ValueError: Actor: entry 'observation' must have shape (*batch, 2, 6), got (4, 6)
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


def check_finite(tensordict: TensorDictBase, keys: Iterable[NestedKey]) -> None:
    """Raise ``ValueError`` naming the first key whose floating entry holds NaN or inf.

    Example:
        >>> from tensordict import TensorDict
        >>> td = TensorDict({"action": torch.tensor([0.0, float("nan")])}, [])
        >>> check_finite(td, ["action"])
        Traceback (most recent call last):
        ...
        ValueError: entry 'action' holds 1 non-finite value(s) (NaN or inf); clean the batch ...
    """
    for key in keys:
        value = tensordict.get(key, None)
        if isinstance(value, Tensor) and value.is_floating_point():
            # a NaN/inf anywhere makes the sum non-finite: one reduction and one host read,
            # the test in Python (torch.isfinite of a scalar is four more ops per entry); only
            # a non-finite sum (or a finite one that overflowed) pays the exact check
            if not math.isfinite(value.sum().item()) and not bool(torch.isfinite(value).all()):
                n_bad = int((~torch.isfinite(value)).sum())
                raise ValueError(
                    f"entry {key!r} holds {n_bad} non-finite value(s) (NaN or inf); "
                    "clean the batch or pass check_inputs=False to skip this check"
                )


def check_last_dim(value: Tensor, expected: int, key: NestedKey, what: str) -> None:
    """Raise ``ValueError`` naming ``key`` when ``value.shape[-1] != expected``.

    Example:
        >>> check_last_dim(torch.zeros(5, 3), 4, "objective_contact", "GuiderLoss")
        Traceback (most recent call last):
        ...
        ValueError: entry 'objective_contact' has shape (5, 3): the GuiderLoss expects a last ...
    """
    if value.ndim == 0 or value.shape[-1] != expected:
        raise ValueError(
            f"entry {key!r} has shape {tuple(value.shape)}: the {what} expects a "
            f"last dimension of {expected}"
        )
