"""A sampling-loop form of :class:`~torchrl_hdp.nets.mlp.DenoisingMLP` (same function).

The first layer is linear in ``cat(step_emb(k), cond, x)``, so it splits into three matrix
products: the step part is a table of the visited steps (built once per plan, with the step
encoder run once for all of them), the ``cond`` part is computed once per call, and only the
``x`` part (``x_dim`` columns) runs at every step. The hidden layers can hold their weights in
fp16 or int8 (:mod:`torchrl_hdp.nets.quant`). Equal to the module's ``forward`` up to float
rounding in fp32.

Example:
    >>> from torchrl_hdp.nets import DenoisingMLP
    >>> net = DenoisingMLP(x_dim=3, cond_dim=5, hidden_dims=(16,))
    >>> plan = MlpPlan(net, steps=range(10), num_steps=10)
    >>> x, c, k = torch.randn(2, 3), torch.randn(2, 5), torch.full((2,), 7)
    >>> torch.allclose(plan.denoise(x, k, plan.condition(c)), net(x, k, c), atol=1e-6)
    True
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import torch
import torch.nn.functional as F
from torch import Tensor, nn

# DenoisingMLP's attributes are read, never its class imported: mlp.py imports this module.
from torchrl_hdp.nets.quant import PackedLinear, check_weight_format

__all__ = ["MlpPlan"]


class MlpPlan:
    """The part of the sampling-loop form that no call changes: step table, packed layers.

    ``net`` is a :class:`~torchrl_hdp.nets.mlp.DenoisingMLP`; ``steps`` the diffusion steps a
    sampler visits; ``num_steps`` K; ``fmt`` the hidden layers' weight format. The plan reads
    the weights when it is built: after they change, build a new one. In fp32 it is exact
    and differentiable.

    Example:
        >>> from torchrl_hdp.nets import DenoisingMLP
        >>> net = DenoisingMLP(x_dim=3, cond_dim=5, hidden_dims=(16,))
        >>> fn = MlpPlan(net, [7, 3], num_steps=10, fmt="fp16").bind(torch.randn(2, 5))
        >>> fn(torch.randn(2, 3), torch.full((2,), 3)).shape
        torch.Size([2, 3])
    """

    def __init__(self, net: nn.Module, steps: Sequence[int], num_steps: int,
                 fmt: str = "fp32") -> None:
        self.fmt = check_weight_format(fmt)
        self.x_dim, self.cond_dim = net.x_dim, net.cond_dim
        first, *rest = list(net.mlp)
        if fmt != "fp32" and (first.weight.dtype != torch.float32
                              or first.weight.device.type != "cpu"):
            raise ValueError(f"weights={fmt!r} needs a float32 net on the CPU, got "
                             f"{first.weight.dtype} on {first.weight.device}")
        e = net.step_encoder.dim
        w_step, self.w_cond, w_x = first.weight.split([e, self.cond_dim, self.x_dim], dim=1)
        self.bias = first.bias
        visited = torch.as_tensor(sorted({int(k) for k in steps}), device=first.weight.device)
        if len(visited) and (visited.min() < 0 or visited.max() >= num_steps):
            raise ValueError(f"steps must lie in [0, {num_steps}), got {visited.tolist()}")
        emb = net.step_encoder(visited).to(first.weight.dtype)
        table = first.weight.new_zeros(num_steps, first.out_features)
        self.table = table.index_copy(0, visited, emb @ w_step.t())  # rows of visited steps
        self.w_xt = w_x.t()  # x_dim columns: tiny, kept as they are
        # the functional Mish spares a Module call per layer and step (~1 ms of a 100-step plan)
        self.layers = [PackedLinear(m.weight, m.bias, fmt) if isinstance(m, nn.Linear)
                       else F.mish if isinstance(m, nn.Mish) else m for m in rest]

    def condition(self, cond: Tensor) -> Tensor:
        """The first layer's per-call part ``W_cond cond + b`` (B, H)."""
        if cond.ndim != 2 or cond.shape[-1] != self.cond_dim:
            raise ValueError(
                f"cond must have shape (B, cond_dim={self.cond_dim}), got {tuple(cond.shape)}"
            )
        return torch.addmm(self.bias, cond, self.w_cond.t())

    def check(self, x: Tensor) -> None:
        """Raise unless ``x`` is a (B, x_dim) batch."""
        if x.ndim != 2 or x.shape[-1] != self.x_dim:
            raise ValueError(f"x must have shape (B, x_dim={self.x_dim}), got {tuple(x.shape)}")

    def denoise(self, x: Tensor, k: Tensor, cond_part: Tensor) -> Tensor:
        """ε̂ for ``x`` (B, x_dim) at steps ``k`` (B,), with :meth:`condition`'s part."""
        self.check(x)
        return self.forward(x, k, cond_part)

    def forward(self, x: Tensor, k: Tensor, cond_part: Tensor) -> Tensor:
        """:meth:`denoise` without the shape check (the body a compiler traces)."""
        hidden = torch.addmm(cond_part + self.table.index_select(0, k.reshape(-1)), x,
                             self.w_xt)
        for layer in self.layers:
            hidden = layer(hidden)
        return hidden

    def bind(self, cond: Tensor) -> Callable[[Tensor, Tensor], Tensor]:
        """``(x, k) -> ε̂`` for a fixed ``cond`` (the sampler's denoiser)."""
        part = self.condition(cond)
        return lambda x, k: self.denoise(x, k, part)
