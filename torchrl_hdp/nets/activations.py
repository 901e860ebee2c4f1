"""Mish, x · tanh(softplus(x)), computed on the CPU through one exponential.

With n = eˣ, tanh(softplus(x)) = n(n + 2) / (n(n + 2) + 2), and its derivative is
tanh(softplus(x)) + x · (1 − tanh²(softplus(x))) · sigmoid(x), sigmoid(x) = n / (n + 1).
PyTorch's CPU ``mish`` and ``mish_backward`` kernels evaluate softplus and tanh per element:
they were 22 % of a Diffusion Policy training step here (benchmarks/results/profiles.md), and
this form computes the same function in about a quarter of the time at the UNet's sizes
(forward + backward of a (256, 64, 1, 8) tensor: 0.59 vs 2.23 ms, one thread). The forward
keeps tanh(softplus(x)) and sigmoid(x) for the backward (two more tensors per activation).

Where the fused kernel is the better one it is used unchanged: off the CPU (one kernel on a
GPU), inside ``torch.compile`` (inductor fuses it), for small tensors (below
:data:`MIN_NUMEL` elements the seven elementwise ops cost more in dispatch than they save), and
under torch.func transforms (the twin critics' vmap: a vmap-ready form of this Function ran
at half its speed here).
x is clamped at 20 inside the exponential: beyond it tanh(softplus(x)) is 1 in float32 and
float64, and eˣ would overflow.

Example:
    >>> x = torch.linspace(-30, 30, 5000, dtype=torch.float64, requires_grad=True)
    >>> y = mish(x)
    >>> bool(torch.allclose(y, torch.nn.functional.mish(x), atol=1e-12))
    True
    >>> g, = torch.autograd.grad(y.sum(), x)
    >>> ref, = torch.autograd.grad(torch.nn.functional.mish(x).sum(), x)
    >>> bool(torch.allclose(g, ref, atol=1e-12))
    True
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor, nn

__all__ = ["MIN_NUMEL", "Mish", "mish"]

#: below this many elements :func:`mish` calls the fused kernel (dispatch-bound sizes)
MIN_NUMEL = 4096


class _CpuMish(torch.autograd.Function):
    @staticmethod
    def forward(ctx, x: Tensor) -> Tensor:  # noqa: D102
        n = x.clamp(max=20.0).exp_()
        w = (n + 2).mul_(n)
        t = w.div_(w + 2)  # tanh(softplus(x))
        sig = n.div_(n + 1)  # sigmoid(x)
        ctx.save_for_backward(x, t, sig)
        return x * t

    @staticmethod
    def backward(ctx, grad: Tensor) -> Tensor:  # noqa: D102
        x, t, sig = ctx.saved_tensors
        return (1 - t * t).mul_(sig).mul_(x).add_(t).mul_(grad)


def mish(x: Tensor) -> Tensor:
    """Mish of ``x``: the one-exponential form on large CPU tensors, ``F.mish`` elsewhere.

    >>> mish(torch.tensor([0.0, 1.0])).round(decimals=4)
    tensor([0.0000, 0.8651])
    """
    if (x.device.type != "cpu" or x.numel() < MIN_NUMEL or not x.is_floating_point()
            or torch.compiler.is_compiling() or torch._C._are_functorch_transforms_active()):
        return F.mish(x)  # (under vmap / func transforms, e.g. the twin critics: torch's own)
    return _CpuMish.apply(x)


class Mish(nn.Mish):
    """:class:`torch.nn.Mish` through :func:`mish` (a subclass: same state, same repr).

    >>> Mish()(torch.zeros(2))
    tensor([0., 0.])
    """

    def forward(self, input: Tensor) -> Tensor:
        return mish(input)
