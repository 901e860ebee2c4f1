"""The UNet's building blocks: a length-preserving conv block and the FiLM residual block.

Both run over ``(B, C, T)`` sequences (channels first, time last); :class:`ConditionalUnet1D
<torchrl_hdp.nets.unet1d.ConditionalUnet1D>` stacks them, and its sampling-loop form
(:mod:`torchrl_hdp.nets.unet1d_inference`) reads their weights, so they live here, below both.
Each also has ``forward_cl``, the same function on ``(B, C, 1, T)`` activations stored
channels-last (time-major): the UNet's training path on the CPU, where oneDNN's convolutions
run 25-30 % faster, forward and backward, in that layout than on ``(B, C, T)``
(benchmarks/results/profiles.md).

Example:
    >>> block = ConditionalResidualBlock1D(4, 8, cond_dim=3, kernel_size=3, n_groups=2)
    >>> x, cond = torch.randn(2, 4, 6), torch.randn(2, 3)
    >>> scale, bias = block.film(cond)
    >>> h = block.blocks[1](scale * block.blocks[0](x) + bias)
    >>> torch.allclose(block(x, cond), h + block.residual_conv(x))  # out = conv(FiLM(h)) + res
    True
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from torchrl_hdp.nets.activations import Mish, mish

__all__ = ["Conv1dBlock", "ConditionalResidualBlock1D", "conv_cl", "gemm_wins", "to_cl",
           "window_gemm"]


def to_cl(x: Tensor) -> Tensor:
    """``(B, C, T)`` as ``(B, C, 1, T)`` in channels-last storage (a view when ``x`` is
    already time-major, e.g. ``sample.transpose(1, 2)``)."""
    return x.unsqueeze(2).contiguous(memory_format=torch.channels_last)


def gemm_wins(c_in: int, c_out: int, t: int, k: int) -> bool:
    """Whether a GEMM over time windows trains a stride-1 ``Conv1d(c_in, c_out, k)`` on
    ``t`` steps faster than oneDNN's convolution on this layout.

    Measured forward + backward at batch 64 and 256, one thread (trainstep_notes.md, 7): the
    GEMM wins at short horizons, for wide layers and for 1x1 convolutions (oneDNN's fixed
    cost per call), the convolution at long horizons with few channels.
    """
    if k == 1:
        return c_in >= 32
    return t <= 4 or (t <= 8 and c_out >= 64) or (c_in >= 128 and c_out >= 128)


class _Windows(torch.autograd.Function):
    """``x`` (B, T, C) -> its zero-padded time windows ``(B T, k C)``, tap-major: row ``(b, t)``
    is ``x[b, t - p], ..., x[b, t - p + k - 1]`` (zeros outside).

    Each window is a run of whole rows of the padded input, so the forward copies rows (the
    ``(C, k)`` order of a Conv1d's stored weight gathers element by element: 24 vs 4 µs per
    window matrix at batch 1, and slower in training); pair it with the weight as
    ``weight.transpose(1, 2)``. The backward adds the ``k`` taps' gradients back at their
    shifts (``k`` slice adds; autograd's generic ``as_strided`` / ``unfold`` backward was 7 %
    of a DP step, profiles.md)."""

    @staticmethod
    def forward(x: Tensor, k: int, padding: int) -> Tensor:
        B, T, C = x.shape
        zeros = x.new_zeros(B, padding, C)
        xp = torch.cat((zeros, x, zeros), 1)  # contiguous (B, T + 2 p, C)
        return xp.as_strided((B, T, k * C), ((T + 2 * padding) * C, C, 1)).reshape(B * T, k * C)

    @staticmethod
    def setup_context(ctx, inputs, output) -> None:
        x, ctx.k, ctx.padding = inputs
        ctx.shape = x.shape

    @staticmethod
    def backward(ctx, grad: Tensor) -> tuple[Tensor, None, None]:
        B, T, C = ctx.shape
        k, p = ctx.k, ctx.padding
        taps = grad.view(B, T, k, C)
        out = grad.new_zeros(B, T + 2 * p, C)
        for j in range(k):
            out[:, j:j + T] += taps[:, :, j]
        return out[:, p:p + T], None, None


def window_gemm(x: Tensor, weight: Tensor, bias: Tensor | None, padding: int) -> Tensor:
    """A stride-1 1-D convolution of channels-last ``(B, C, 1, T)`` activations as one GEMM:
    the zero-padded time windows ``(B T, k C)`` times the weight in that order ``(k C, C_out)``.

    Channels-last storage is ``(B, T, C)``: each window is a run of whole rows of it, and the
    output ``(B T, C_out)`` is the channels-last ``(B, C_out, 1, T)`` result as it stands.

    >>> conv = nn.Conv1d(3, 4, 5, padding=2).double()
    >>> x = torch.randn(2, 3, 7, dtype=torch.float64)
    >>> y = window_gemm(to_cl(x), conv.weight, conv.bias, 2).squeeze(2)
    >>> torch.allclose(y, conv(x))
    True
    """
    B, C, _, T = x.shape
    c_out, _, k = weight.shape
    xt = x.permute(0, 2, 3, 1).reshape(B, T, C)
    cols = _Windows.apply(xt, k, padding) if k > 1 else xt.reshape(B * T, C)
    w = weight.transpose(1, 2).reshape(c_out, k * C).t()  # (k C, C_out), the windows' order
    y = cols @ w if bias is None else torch.addmm(bias, cols, w)
    return y.view(B, 1, T, c_out).permute(0, 3, 1, 2)


def conv_cl(conv: nn.Conv1d | nn.ConvTranspose1d, x: Tensor) -> Tensor:
    """``conv`` applied to channels-last ``(B, C, 1, T)`` activations: a 2-D convolution
    with a height-1 kernel (the module's own weight, viewed), or on the CPU, where
    :func:`gemm_wins` says so, the same function as :func:`window_gemm`."""
    k = conv.kernel_size[0]
    if (isinstance(conv, nn.Conv1d) and x.device.type == "cpu" and conv.stride[0] == 1
            and conv.dilation[0] == 1 and conv.groups == 1 and conv.padding_mode == "zeros"
            and not isinstance(conv.padding, str) and 2 * conv.padding[0] == k - 1
            and gemm_wins(x.shape[1], conv.out_channels, x.shape[3], k)):
        return window_gemm(x, conv.weight, conv.bias, conv.padding[0])
    w = conv.weight.unsqueeze(2)
    if isinstance(conv, nn.ConvTranspose1d):
        return F.conv_transpose2d(x, w, conv.bias, (1, conv.stride[0]), (0, conv.padding[0]),
                                  (0, conv.output_padding[0]), conv.groups, (1, conv.dilation[0]))
    return F.conv2d(x, w, conv.bias, (1, conv.stride[0]), (0, conv.padding[0]),
                    (1, conv.dilation[0]), conv.groups)


class Conv1dBlock(nn.Module):
    """``Conv1d -> GroupNorm -> Mish`` over a ``(B, C, T)`` sequence, length-preserving.

    Args:
        in_channels: input channels.
        out_channels: output channels (must be divisible by ``n_groups``).
        kernel_size: odd kernel size; padding ``kernel_size // 2`` keeps ``T``.
        n_groups: GroupNorm groups.

    Example:
        >>> block = Conv1dBlock(4, 16, kernel_size=5, n_groups=8)
        >>> block(torch.randn(2, 4, 12)).shape
        torch.Size([2, 16, 12])
    """

    def __init__(self, in_channels: int, out_channels: int, kernel_size: int, n_groups: int = 8):
        super().__init__()
        if kernel_size % 2 != 1:
            raise ValueError(f"kernel_size must be odd to preserve the horizon, got {kernel_size}")
        if out_channels % n_groups:
            raise ValueError(
                f"out_channels={out_channels} must be divisible by n_groups={n_groups} (GroupNorm)"
            )
        self.block = nn.Sequential(
            nn.Conv1d(in_channels, out_channels, kernel_size, padding=kernel_size // 2),
            nn.GroupNorm(n_groups, out_channels),
            Mish(),
        )

    def forward(self, x: Tensor) -> Tensor:
        return self.block(x)

    def forward_cl(self, x: Tensor) -> Tensor:
        """:meth:`forward` on channels-last ``(B, C, 1, T)`` activations."""
        conv, gn, _ = self.block
        return mish(F.group_norm(conv_cl(conv, x), gn.num_groups, gn.weight, gn.bias, gn.eps))


class ConditionalResidualBlock1D(nn.Module):
    """Residual block whose middle is modulated by a conditioning vector (FiLM).

    ``h = Conv1dBlock_0(x)``; from ``cond`` a ``Mish -> Linear`` head predicts a
    per-channel ``scale`` and ``bias`` (``cond_predict_scale=True``, FiLM, Perez et
    al. 2018) or only a ``bias``; ``h = scale * h + bias``; then
    ``out = Conv1dBlock_1(h) + residual(x)``, ``residual`` being a 1x1 conv when the
    channel count changes and the identity otherwise.

    Args:
        in_channels: channels of ``x``.
        out_channels: channels of the output.
        cond_dim: size of ``cond``.
        kernel_size: temporal kernel of both convolutions.
        n_groups: GroupNorm groups.
        cond_predict_scale: predict scale and bias (True) or bias only (False).

    Example:
        >>> block = ConditionalResidualBlock1D(10, 64, cond_dim=32, kernel_size=5)
        >>> block(torch.randn(2, 10, 16), torch.randn(2, 32)).shape
        torch.Size([2, 64, 16])
    """

    def __init__(
        self,
        in_channels: int,
        out_channels: int,
        cond_dim: int,
        kernel_size: int = 5,
        n_groups: int = 8,
        cond_predict_scale: bool = True,
    ) -> None:
        super().__init__()
        self.out_channels = out_channels
        self.cond_predict_scale = cond_predict_scale
        self.blocks = nn.ModuleList(
            [
                Conv1dBlock(in_channels, out_channels, kernel_size, n_groups),
                Conv1dBlock(out_channels, out_channels, kernel_size, n_groups),
            ]
        )
        film_dim = 2 * out_channels if cond_predict_scale else out_channels
        self.cond_encoder = nn.Sequential(Mish(), nn.Linear(cond_dim, film_dim))
        self.residual_conv: nn.Module = (
            nn.Conv1d(in_channels, out_channels, 1)
            if in_channels != out_channels
            else nn.Identity()
        )

    def film(self, cond: Tensor) -> tuple[Tensor, Tensor]:
        """Return ``(scale, bias)``, each ``(B, out_channels, 1)``; scale is 1 without FiLM."""
        emb = self.cond_encoder(cond).unsqueeze(-1)
        if self.cond_predict_scale:
            # Layout [scale | bias] along the channel axis.
            return emb[:, : self.out_channels], emb[:, self.out_channels :]
        return torch.ones_like(emb), emb

    def forward(self, x: Tensor, cond: Tensor) -> Tensor:
        h = self.blocks[0](x)
        scale, bias = self.film(cond)
        h = self.blocks[1](scale * h + bias)
        return h + self.residual_conv(x)

    def forward_cl(self, x: Tensor, cond: Tensor) -> Tensor:
        """:meth:`forward` on channels-last ``(B, C, 1, T)`` activations."""
        h = self.blocks[0].forward_cl(x)
        scale, bias = self.film(cond)
        h = self.blocks[1].forward_cl(scale.unsqueeze(-1) * h + bias.unsqueeze(-1))
        res = x if isinstance(self.residual_conv, nn.Identity) else conv_cl(self.residual_conv, x)
        return h + res
