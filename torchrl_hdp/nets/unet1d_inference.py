"""A sampling-loop form of :class:`~torchrl_hdp.nets.unet1d.ConditionalUnet1D` (same function).

Two things make the plain module slow inside a denoising loop at small batch on CPU:

* every step recomputes each residual block's FiLM head ``Linear(Mish(cat(step_emb(k), g)))``
  although only the step part changes: the head is linear after the elementwise Mish, so it
  splits into a ``g`` part computed once per call and a step part computed once per visited
  step (a table lookup per step);
* at batch 1 PyTorch's ``conv1d`` picks its generic im2col kernel for the short (4-16 step)
  sequences, which costs several times the matrix product it amounts to (bench_profiles:
  ``_slow_conv2d_forward``, 65 % of a planning call). Here activations stay time-major
  ``(B, T, C)``; a convolution of kernel ``K`` is one ``addmm`` of the ``(B*T, C*K)`` windows
  (an overlapping strided view of the padded input, gathered in the weight's own order) with
  the stored weight, never copied; the transposed up-sampling convolution is one matrix
  product and two shifted adds.

Everything is plain differentiable torch, so the result also carries gradients when asked
(the iterative-denoising ablation). Equal to the module's ``forward`` up to float rounding
(tests/nets/test_unet1d_inference.py checks float64 agreement to 1e-10).

Example:
    >>> from torchrl_hdp.nets import ConditionalUnet1D
    >>> net = ConditionalUnet1D(input_dim=2, global_cond_dim=8, down_dims=(16, 32))
    >>> g, x, k = torch.randn(3, 8), torch.randn(3, 16, 2), torch.full((3,), 4)
    >>> fn = net.prepare(g, steps=[4, 2], num_steps=10)
    >>> torch.allclose(fn(x, k), net(x, k, g), atol=1e-5)
    True
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import torch
import torch.nn.functional as F
from torch import Tensor, nn

# The blocks, not the UNet: unet1d imports this module (ConditionalUnet1D.prepare), so this one
# reads the UNet through its attributes and never imports it back.
from torchrl_hdp.nets.quant import PackedLinear, check_weight_format
from torchrl_hdp.nets.unet1d_blocks import ConditionalResidualBlock1D

__all__ = ["UnetPlan", "prepare_unet"]


def _conv_weight(conv: nn.Conv1d, fmt: str = "fp32") -> tuple[PackedLinear, int, int, int]:
    """``(the GEMM (C_in*K) -> C_out with the bias, K, stride, padding)`` of a Conv1d.

    In fp32 the GEMM reads the stored weight as a ``(C_out, C_in*K)`` view, never a copy.
    """
    w = conv.weight  # (C_out, C_in, K)
    lin = PackedLinear(w.reshape(w.shape[0], -1), conv.bias, fmt)
    return lin, w.shape[-1], conv.stride[0], conv.padding[0]


def _conv(x: Tensor, spec: tuple) -> Tensor:
    """Conv1d on time-major ``x`` (B, T, C): one GEMM of the strided windows.

    Window ``(b, t)`` holds ``x_pad[b, t*stride + j, c]`` at ``(c, j)``, the weight's own
    ``(C_in, K)`` order, so the weight is used as it is stored.
    """
    lin, K, stride, pad = spec
    B, T, C = x.shape
    if K == 1:
        return lin(x.reshape(B * T, C)).view(B, T, -1)
    xp = F.pad(x, (0, 0, pad, pad)).contiguous()  # the windows below assume (B, T, C) strides
    T_out = (T + 2 * pad - K) // stride + 1
    cols = xp.as_strided((B, T_out, C, K), ((T + 2 * pad) * C, stride * C, 1, C))
    return lin(cols.reshape(B * T_out, C * K)).view(B, T_out, -1)


def _upsample(x: Tensor, spec: tuple) -> Tensor:
    """ConvTranspose1d(C, C, 4, stride 2, padding 1) on time-major ``x``: length T -> 2T.

    Output position ``o = 2 i - 1 + k`` receives input ``i`` through tap ``k``: even
    ``o = 2m`` from taps 1 (i = m) and 3 (i = m - 1), odd ``o = 2m + 1`` from taps 2 (i = m) and
    0 (i = m + 1).
    """
    lin, b = spec  # lin: C_in -> (C_out, 4), the stored layout
    B, T, C = x.shape
    y = lin(x.reshape(B * T, C)).view(B, T, -1, 4)
    zero = y.new_zeros(B, 1, y.shape[2])
    even = y[..., 1] + torch.cat((zero, y[:, :-1, :, 3]), 1)
    odd = y[..., 2] + torch.cat((y[:, 1:, :, 0], zero), 1)
    return torch.stack((even, odd), 2).reshape(B, 2 * T, -1) + b


def _group_norm_mish(x: Tensor, gn: nn.GroupNorm) -> Tensor:
    """Mish(GroupNorm(x)) on time-major ``x`` (statistics over time and each group's channels).

    The native kernel on the ``(B, C, T)`` view: one fused op where the statistics, the
    normalisation and the affine written out are six (bench_planning: ~0.3 ms of a paper-size
    step); the result is that view transposed back, which the next op reads as it is.
    """
    y = F.group_norm(x.transpose(1, 2), gn.num_groups, gn.weight, gn.bias, gn.eps)
    return F.mish(y).transpose(1, 2)


class _Block:
    """One residual block; its FiLM head's weights, split into the condition's and the step's
    columns, are gathered by :class:`UnetPlan` into one GEMM and one table for all blocks."""

    def __init__(self, block: ConditionalResidualBlock1D, step_mish: Tensor, visited: Tensor,
                 num_steps: int, fmt: str) -> None:
        self.convs = [(_conv_weight(b.block[0], fmt), b.block[1]) for b in block.blocks]
        self.residual = (_conv_weight(block.residual_conv, fmt)
                         if isinstance(block.residual_conv, nn.Conv1d) else None)
        self.scale = block.cond_predict_scale
        self.C = block.out_channels
        lin: nn.Linear = block.cond_encoder[1]
        d = step_mish.shape[-1]
        w_step, self.w_g = lin.weight.split([d, lin.in_features - d], dim=1)
        self.bias = lin.bias
        # Linear(Mish(cat(e, g))) = W_e Mish(e) + W_g Mish(g) + b: Mish is elementwise
        table = step_mish.new_zeros(num_steps, lin.out_features)
        self.table = table.index_copy(0, visited, step_mish @ w_step.t())

    def __call__(self, x: Tensor, film: Tensor) -> Tensor:
        """The block on ``x`` (B, T, C_in) with its FiLM head's output ``film`` (B, 1, F)."""
        (c0, gn0), (c1, gn1) = self.convs
        h = _group_norm_mish(_conv(x, c0), gn0)
        if self.scale:
            h = torch.addcmul(film[..., self.C:], film[..., : self.C], h)
        else:
            h = h + film
        h = _group_norm_mish(_conv(h, c1), gn1)
        return h + (x if self.residual is None else _conv(x, self.residual))


class UnetPlan:
    """The part of the sampling-loop form that no call changes: packed weights, step tables.

    Built once for a net, the diffusion steps a sampler visits and a weight format
    (:data:`~torchrl_hdp.nets.quant.WEIGHT_FORMATS`); then each call only computes the FiLM
    heads' condition part (:meth:`condition`, one small GEMM per block) and runs :meth:`denoise`
    per step. A plan reads the net's weights when it is built (the step tables, the packed
    fp16/int8 copies): after the weights change, build a new one. With ``fmt="fp32"`` it is
    the exact, differentiable path of :func:`prepare_unet`.

    Example:
        >>> from torchrl_hdp.nets import ConditionalUnet1D
        >>> net = ConditionalUnet1D(input_dim=2, global_cond_dim=8, down_dims=(16, 32))
        >>> plan = UnetPlan(net, steps=range(10), num_steps=10)
        >>> g, x, k = torch.randn(3, 8), torch.randn(3, 16, 2), torch.full((3,), 4)
        >>> torch.allclose(plan.denoise(x, k, plan.condition(g)), net(x, k, g), atol=1e-5)
        True
    """

    def __init__(self, net: nn.Module, steps: Sequence[int], num_steps: int,
                 fmt: str = "fp32") -> None:
        self.net = net
        self.fmt = check_weight_format(fmt)
        self.dtype = net.final_conv[1].weight.dtype
        device = net.final_conv[1].weight.device
        if fmt != "fp32" and (self.dtype != torch.float32 or device.type != "cpu"):
            raise ValueError(f"weights={fmt!r} needs a float32 net on the CPU, got "
                             f"{self.dtype} on {device}")
        visited = torch.as_tensor(sorted({int(k) for k in steps}), device=device)
        if len(visited) and (visited.min() < 0 or visited.max() >= num_steps):
            raise ValueError(f"steps must lie in [0, {num_steps}), got {visited.tolist()}")
        step_mish = F.mish(net.diffusion_step_encoder(visited).to(self.dtype))

        def block(b: ConditionalResidualBlock1D) -> _Block:
            return _Block(b, step_mish, visited, num_steps, fmt)

        self.down = [([block(b) for b in level["blocks"]],
                      None if isinstance(level["downsample"], nn.Identity)
                      else _conv_weight(level["downsample"], fmt))
                     for level in net.down_modules]
        self.mid = [block(b) for b in net.mid_modules]
        self.up = []
        for level in net.up_modules:
            t = level["upsample"]  # ConvTranspose1d: weight (C_in, C_out, 4)
            w = t.weight.reshape(t.weight.shape[0], -1)
            self.up.append(([block(b) for b in level["blocks"]],
                            (PackedLinear(w.t(), None, fmt), t.bias)))
        head_block, head_out = net.final_conv
        self.head = (_conv_weight(head_block.block[0], fmt), head_block.block[1],
                     _conv_weight(head_out, fmt))
        self.blocks = [b for level in self.down for b in level[0]] + self.mid + [
            b for level in self.up for b in level[0]]
        # every block's FiLM head at once: one GEMM per call, one table row per step
        self.film_sizes = [b.bias.shape[0] for b in self.blocks]
        self.film_w_g = torch.cat([b.w_g for b in self.blocks])
        self.film_bias = torch.cat([b.bias for b in self.blocks])
        self.film_table = torch.cat([b.table for b in self.blocks], 1)
        self._horizon_ok: set[int] = set()

    def condition(self, global_cond: Tensor | None) -> Tensor:
        """The FiLM heads' condition part ``W_g Mish(g) + b`` for ``global_cond`` (B, cond),
        every block's side by side: (B, F), or (F,) without a condition (``None``)."""
        net = self.net
        if global_cond is not None and global_cond.ndim != 2:
            raise ValueError(f"global_cond must have shape (B, {net.global_cond_dim}), "
                             f"got {tuple(global_cond.shape)}")
        if net.global_cond_dim and (global_cond is None or global_cond.shape[-1] !=
                                    net.global_cond_dim):
            shape = None if global_cond is None else tuple(global_cond.shape)
            raise ValueError(f"global_cond of shape (B, {net.global_cond_dim}) is required, "
                             f"got {shape}")
        if global_cond is None or not net.global_cond_dim:
            return self.film_bias
        return torch.addmm(self.film_bias, F.mish(global_cond.to(self.dtype)), self.film_w_g.t())

    def check(self, x: Tensor) -> None:
        """Raise unless the net takes ``x``'s horizon (checked once per horizon)."""
        T = x.shape[1]
        if T not in self._horizon_ok:
            self.net.check_horizon(T)
            self._horizon_ok.add(T)

    def denoise(self, x: Tensor, k: Tensor, film: Tensor) -> Tensor:
        """ε̂ for ``x`` (B, T, A) at steps ``k`` (B,) or (1,), with :meth:`condition`'s parts."""
        self.check(x)
        return self.forward(x, k, film)

    def forward(self, x: Tensor, k: Tensor, film: Tensor) -> Tensor:
        """:meth:`denoise` without the horizon check (the body a compiler traces)."""
        B = x.shape[0]
        k = k.reshape(-1).expand(B) if k.numel() == 1 else k.reshape(-1)
        h = x.to(self.dtype)
        # this step's FiLM outputs, (B, 1, F) per block: views of one sum
        parts = iter((film + self.film_table.index_select(0, k)).unsqueeze(1)
                     .split(self.film_sizes, -1))
        skips = []
        for blocks, downsample in self.down:
            for b in blocks:
                h = b(h, next(parts))
            skips.append(h)
            if downsample is not None:
                h = _conv(h, downsample)
        for b in self.mid:
            h = b(h, next(parts))
        for blocks, upsample in self.up:
            h = torch.cat((h, skips.pop()), dim=-1)
            for b in blocks:
                h = b(h, next(parts))
            h = _upsample(h, upsample)
        conv, gn, out = self.head
        return _conv(_group_norm_mish(_conv(h, conv), gn), out)

    def bind(self, global_cond: Tensor | None) -> Callable[[Tensor, Tensor], Tensor]:
        """``(x, k) -> ε̂`` for a fixed ``global_cond`` (the sampler's denoiser)."""
        film = self.condition(global_cond)
        return lambda x, k: self.denoise(x, k, film)


def prepare_unet(
    net: nn.Module, global_cond: Tensor | None, steps: Sequence[int], num_steps: int
) -> Callable[[Tensor, Tensor], Tensor]:
    """``(x (B, T, A), k (B,)) -> ε̂`` equal to ``net(x, k, global_cond)``, for the steps given.

    ``net`` is a :class:`~torchrl_hdp.nets.unet1d.ConditionalUnet1D`.

    ``global_cond`` is fixed for the whole loop (``None`` for an unconditional net); ``steps``
    are the diffusion steps the sampler will query (others are not in the step table);
    ``num_steps`` is K. See the module docstring for what is precomputed.

    Example:
        >>> from torchrl_hdp.nets import ConditionalUnet1D
        >>> net = ConditionalUnet1D(input_dim=2, global_cond_dim=0, down_dims=(16,))
        >>> fn = prepare_unet(net, None, steps=range(5), num_steps=5)
        >>> fn(torch.zeros(1, 8, 2), torch.tensor([3])).shape
        torch.Size([1, 8, 2])
    """
    return UnetPlan(net, steps, num_steps).bind(global_cond)
