"""What the point-cloud encoders share: their base class (sizes and input check), the output
projection and the 1x1-convolution MLP."""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import Tensor, nn


def _check_points(points: Tensor, in_channels: int, check_finite: bool = True) -> None:
    """Raise a ValueError unless ``points`` is a finite (B, N, in_channels) tensor."""
    if points.ndim != 3 or points.shape[-1] != in_channels or points.shape[1] == 0:
        raise ValueError(
            f"expected point_cloud of shape (B, N, {in_channels}) with N >= 1, "
            f"got {tuple(points.shape)}"
        )
    if not check_finite or torch.compiler.is_compiling():
        return
    try:
        finite = bool(torch.isfinite(points).all())
    except RuntimeError:
        # Inside torch.vmap over the points a data-dependent check is impossible;
        # the un-vmapped call sites still check.
        return
    if not finite:
        raise ValueError("point_cloud contains NaN/inf")


class PointEncoder(nn.Module):
    """Base of the point-cloud encoders: ``points`` (B, N, in_channels) -> (B, out_dim).

    Holds ``in_channels`` and ``out_dim`` and checks the input of :meth:`forward`
    (shape, and finiteness unless ``check_finite`` is set to False); ``xyz=True``
    refuses fewer than three channels (the encoders that read the xyz of the
    most recent frame).
    """

    check_finite: bool = True

    def __init__(self, in_channels: int, out_dim: int, *, xyz: bool = False) -> None:
        super().__init__()
        if xyz and in_channels < 3:
            raise ValueError(
                f"{type(self).__name__} needs xyz input (in_channels >= 3), got {in_channels}"
            )
        self.in_channels = in_channels
        self.out_dim = out_dim

    def _check(self, points: Tensor) -> None:
        _check_points(points, self.in_channels, self.check_finite)


def _projection(width: int, out_dim: int) -> nn.Module:
    """The pooled feature's map to ``out_dim``: the identity when the widths agree."""
    return nn.Identity() if out_dim == width else nn.Linear(width, out_dim)


def _shared_mlp(
    dims: Sequence[int], use_bn: bool, last_act: bool = True, dim: int = 1
) -> nn.Sequential:
    """1x1 convolutions (Conv1d for dim=1, Conv2d for dim=2), optional BatchNorm, ReLU."""
    conv = nn.Conv1d if dim == 1 else nn.Conv2d
    bn = nn.BatchNorm1d if dim == 1 else nn.BatchNorm2d
    layers: list[nn.Module] = []
    for i, (a, b) in enumerate(zip(dims[:-1], dims[1:])):
        layers.append(conv(a, b, 1))
        if use_bn:
            layers.append(bn(b))
        if last_act or i < len(dims) - 2:
            layers.append(nn.ReLU())
    return nn.Sequential(*layers)
