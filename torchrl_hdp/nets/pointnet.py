"""Point-cloud encoders: the paper's modified PointNet and the baselines of its Table "Comparison
of 3D encoders" (PointNet, PointNet w/o BN, PointNet++, PointNet++ w/o BN).

Every encoder maps ``points`` of shape (B, N, C) to (B, out_dim). C = 3 x number of
stacked frames: the per-point input stacks the same canonical object point's xyz at
t-1 and t (C = 6 for T_o = 2, paper §IV-B "3D Encoder"), so channels ``[3f:3f+3]``
are frame f and the last three are the most recent frame.

PointNet++ is in :mod:`torchrl_hdp.nets.pointnet2` (its names import from here too).
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
import torch.nn.functional as F
from torch import Tensor, nn
from torch.autograd.function import once_differentiable

from torchrl_hdp.nets._point_layers import PointEncoder, _projection, _shared_mlp

# PointNet++ has its own module; its names stay importable from here
from torchrl_hdp.nets.pointnet2 import PointNet2Encoder, farthest_point_sample, group_points

__all__ = [
    "PointNetEncoder",
    "PointNetBN",
    "PointNet2Encoder",
    "TNet",
    "farthest_point_sample",
    "group_points",
    "make_point_encoder",
    "POINT_ENCODERS",
]


#: points per chunk of the graph-free dense pass (:meth:`PointNetEncoder._pool_without_bias`)
POOL_CHUNK_ROWS = 1024


def _needs_grad(t: Tensor) -> bool:
    """``t.requires_grad``, seen through torch.vmap's wrappers (which always report False)."""
    try:
        from torch._C._functorch import get_unwrapped, is_batchedtensor
    except ImportError:  # pragma: no cover - private API moved: assume a graph is wanted
        return True
    while is_batchedtensor(t):
        t = get_unwrapped(t)
    return t.requires_grad


class PointNetEncoder(PointEncoder):
    """The HDP 3-D encoder: PointNet without input/feature transforms and without normalisation.

    A shared per-point MLP ``Linear(C, c_0) -> ReLU -> ... -> Linear(c_{L-1}, c_L)``
    (equivalent to 1x1 Conv1d layers; no ReLU after the last layer, as in the
    official implementation), then a max-pool over points. The paper (§IV-B)
    removes PointNet's T-nets so the embedding stays sensitive to the object's
    pose, and every normalisation layer so it stays sensitive to its size;
    Table "Comparison of 3D encoders" shows both matter.

    Args:
        in_channels: per-point channels C (3 x stacked frames).
        channels: widths of the shared layers; the pooled feature has ``channels[-1]``.
        out_dim: if given and different from ``channels[-1]``, a final Linear
            projects the pooled feature to ``out_dim``; default ``channels[-1]`` (256).

    Example:
        >>> enc = PointNetEncoder(in_channels=6)
        >>> enc(torch.randn(2, 512, 6)).shape
        torch.Size([2, 256])
    """

    def __init__(
        self,
        in_channels: int = 6,
        channels: Sequence[int] = (64, 128, 256),
        out_dim: int | None = None,
    ) -> None:
        channels = tuple(int(c) for c in channels)
        if not channels:
            raise ValueError("channels must have at least one layer")
        super().__init__(in_channels, channels[-1] if out_dim is None else out_dim)
        layers: list[nn.Module] = []
        last = in_channels
        for i, width in enumerate(channels):
            if i > 0:
                layers.append(nn.ReLU())
            layers.append(nn.Linear(last, width))
            last = width
        self.point_mlp = nn.Sequential(*layers)
        self.proj = _projection(channels[-1], self.out_dim)

    def forward(self, points: Tensor) -> Tensor:
        self._check(points)
        # the layers' own weight attributes, not .parameters(): TorchRL's losses swap plain
        # tensors in (TensorDict.to_module, vmap over stacked heads), which .parameters() does
        # not list - the critic's PointNet then took the graph-free path and never trained
        graph = torch.is_grad_enabled() and (_needs_grad(points) or any(
            _needs_grad(t) for layer in self.point_mlp[::2] for t in (layer.weight, layer.bias)))
        if not graph:
            with torch.no_grad():
                # symmetric max-pool: point order is irrelevant; the last bias is per channel,
                # so max(x + b) = max(x) + b (rounding is monotonic: equal in float too)
                pooled = self._pool_without_bias(points)[0] + self.point_mlp[-1].bias
            return self.proj(pooled)
        if _functorch_active() or torch.compiler.is_compiling():
            # vmap/grad transforms and compiled graphs cannot take the custom backward (or
            # the data-dependent number of winners): autograd through the winners instead
            return self.proj(self._max_pool_through_argmax(points))
        return self.proj(self._max_pool_through_winners(points))

    def _pool_without_bias(
        self, points: Tensor, indices: bool = False
    ) -> tuple[Tensor, Tensor | None]:
        """(B, c_L) channel maxima of the last layer before its bias, and (``indices``) their
        point indices.

        No graph. The same MLP on every point; ReLUs in place and the last bias left out
        (it cannot change a channel's max or argmax): ~10 % of the dense pass. Runs on
        chunks of ~``POOL_CHUNK_ROWS`` points (whole clouds) so each chunk's hidden
        features stay in cache instead of going through memory at (B, N, c_L): 196 vs
        230 ms at B = N = 256 on the 2-core dev machine.
        """
        linears = self.point_mlp[::2]
        n = points.shape[-2]
        values, winners = [], []
        for chunk in points.split(max(1, POOL_CHUNK_ROWS // n), dim=-3):
            h = chunk
            for layer in linears[:-1]:
                h = F.linear(h, layer.weight, layer.bias).relu_()
            h = F.linear(h, linears[-1].weight)
            if indices:  # max with indices: ~10x amax's time (not vectorised), ~15 % of a pass
                best = h.max(dim=-2)
                values.append(best.values)
                winners.append(best.indices)
            else:
                values.append(h.amax(dim=-2))
        if len(values) == 1:
            return values[0], winners[0] if indices else None
        return torch.cat(values, dim=-2), torch.cat(winners, dim=-2) if indices else None

    def _max_pool_through_winners(self, points: Tensor) -> Tensor:
        """The max-pooled feature, with a graph through each cloud's distinct winning points.

        The max-pool's gradient reaches only the point that wins each channel, so
        autograd through all N points spends most of the backward on zeros (the last,
        widest layer is ~80 % of the FLOPs). The values come from the graph-free pass
        (so they equal the dense max exactly); the lower layers re-run with a graph on
        the U distinct winners of each cloud (U <= c_L, typically N/5-N/2), and the last
        layer's backward is two weighted gathers (:class:`_WinnerMaxPool`). A PointNet
        forward + backward at B = N = 256 (``benchmarks/bench_pointnet.py``, 2-core dev
        machine, one thread): 207 ms, against 394 ms for autograd through all c_L winning
        rows (:meth:`_max_pool_through_argmax`) and 701 ms for autograd through every point.
        """
        last, lower = self.point_mlp[-1], self.point_mlp[:-1]
        batch, n, channels = points.shape
        with torch.no_grad():
            values, winner = self._pool_without_bias(points, indices=True)  # (B, c_L) each
            won = torch.zeros(batch, n, dtype=torch.bool, device=points.device)
            won.scatter_(1, winner, True)
            n_distinct = int(won.sum(1).max())
            # each cloud's winners first (in point order), padded with losers to U rows
            rows = won.to(torch.uint8).argsort(dim=1, descending=True, stable=True)
            rows = rows[:, :n_distinct]
            slot = (won.cumsum(1) - 1).gather(1, winner)  # channel d's winner's row in rows
        points = points.gather(1, rows.unsqueeze(-1).expand(batch, n_distinct, channels))
        return _WinnerMaxPool.apply(lower(points), last.weight, last.bias, slot, values)

    def _max_pool_through_argmax(self, points: Tensor) -> Tensor:
        """The same max-pooled feature, with autograd through every channel's winning point.

        For torch.vmap / torch.func transforms and compiled graphs, where
        :meth:`_max_pool_through_winners` cannot run. Finds the winners without a
        graph, re-runs the lower layers on the c_L winning rows with a graph, and takes
        channel d of winner d (an elementwise product with the last weight, summed: the
        einsum form's backward ran as a strided batch-c_L ``bmm``). Values equal the
        dense max up to rounding; gradients equal autograd's except at exact ties (amax
        splits those evenly, this gives them to one point).
        """
        last, lower = self.point_mlp[-1], self.point_mlp[:-1]
        with torch.no_grad():
            winner = self._pool_without_bias(points, indices=True)[1]  # (B, c_L)
        rows = points.gather(-2, winner.unsqueeze(-1).expand(*winner.shape, points.shape[-1]))
        hidden = lower(rows)  # (B, c_L, c_{L-1}): row d is channel d's winning point
        return (hidden * last.weight).sum(-1) + last.bias


def _functorch_active() -> bool:
    """Whether a torch.func transform (vmap, grad, ...) is running."""
    try:
        from torch._C._functorch import maybe_current_level
    except ImportError:  # pragma: no cover - private API moved: take the transform-safe path
        return True
    return maybe_current_level() is not None


class _WinnerMaxPool(torch.autograd.Function):
    """Last layer + max-pool of :class:`PointNetEncoder` from precomputed maxima.

    Forward: ``values + bias``. Backward, with ``g = dL/dpooled`` (B, c_L) and
    ``hidden`` (B, U, c_{L-1}) the lower layers' output on each cloud's distinct
    winners: ``dW[d] = sum_b g[b, d] hidden[b, slot[b, d]]`` and ``dhidden[b, u] =
    sum_{d: slot[b, d] = u} g[b, d] W[d]`` - both ``embedding_bag`` weighted sums, so
    neither the (B, c_L, c_{L-1}) rows of the dense formula nor the zeros of the
    one-hot (B, U, c_L) gradient are formed.
    """

    @staticmethod
    def forward(ctx, hidden: Tensor, weight: Tensor, bias: Tensor, slot: Tensor,
                values: Tensor) -> Tensor:
        ctx.save_for_backward(hidden, weight, slot)
        return values + bias

    @staticmethod
    @once_differentiable  # no double backward: a second derivative raises instead of lying
    def backward(ctx, grad: Tensor):
        hidden, weight, slot = ctx.saved_tensors
        batch, n_rows, width = hidden.shape
        n_out = weight.shape[0]
        grad = grad.contiguous()
        # the winning row of every (cloud, channel) in the flattened (B * U, c_{L-1}) hidden
        row = slot + torch.arange(batch, device=slot.device).unsqueeze(1) * n_rows
        grad_hidden = grad_weight = None
        if ctx.needs_input_grad[1]:
            grad_weight = F.embedding_bag(  # one bag per channel: its B winners, weighted by g
                row.t().reshape(-1), hidden.reshape(batch * n_rows, width),
                torch.arange(n_out, device=row.device) * batch, mode="sum",
                per_sample_weights=grad.t().reshape(-1).to(hidden.dtype))
        if ctx.needs_input_grad[0]:
            flat = row.reshape(-1)
            order = flat.argsort()
            counts = torch.bincount(flat, minlength=batch * n_rows)
            grad_hidden = F.embedding_bag(  # one bag per hidden row: the channels it won
                order % n_out, weight, torch.cumsum(counts, 0) - counts, mode="sum",
                per_sample_weights=grad.reshape(-1)[order].to(weight.dtype),
            ).view(batch, n_rows, width)
        grad_bias = grad.sum(0) if ctx.needs_input_grad[2] else None
        return grad_hidden, grad_weight, grad_bias, None, None


class TNet(nn.Module):
    """PointNet's spatial transformer: predicts a k x k matrix from a (B, C, N) feature map.

    ``shared MLP (C-64-128-1024) -> max-pool -> FC 512 -> FC 256 -> FC k*k``, with
    BatchNorm after every layer but the last when ``use_bn``. The last layer starts
    at zero weight and identity bias so the transform is the identity at
    initialisation (Qi et al., 2017).

    Args:
        k: size of the predicted matrix.
        in_channels: channels C of the input feature map.
        use_bn: BatchNorm layers.

    Example:
        >>> tnet = TNet(k=3, in_channels=6)
        >>> tnet(torch.randn(2, 6, 100)).shape
        torch.Size([2, 3, 3])
    """

    def __init__(self, k: int, in_channels: int, use_bn: bool = True) -> None:
        super().__init__()
        self.k = k
        self.point_mlp = _shared_mlp((in_channels, 64, 128, 1024), use_bn)
        fc: list[nn.Module] = []
        for a, b in ((1024, 512), (512, 256)):
            fc.append(nn.Linear(a, b))
            if use_bn:
                fc.append(nn.BatchNorm1d(b))
            fc.append(nn.ReLU())
        self.fc = nn.Sequential(*fc)
        self.out = nn.Linear(256, k * k)
        nn.init.zeros_(self.out.weight)
        with torch.no_grad():
            self.out.bias.copy_(torch.eye(k).flatten())

    def forward(self, x: Tensor) -> Tensor:
        g = self.point_mlp(x).amax(dim=-1)
        return self.out(self.fc(g)).view(-1, self.k, self.k)


class PointNetBN(PointEncoder):
    """Standard PointNet encoder (Qi et al., 2017): the "PointNet" baseline of the paper's Table
    "Comparison of 3D encoders" (``use_bn=False`` gives "PointNet w/o BN").

    ``input T-net (3x3) -> shared Conv1d(C, c_0) + BN + ReLU -> feature T-net
    (c_0 x c_0, 64x64 by default) -> shared Conv1d layers + BN + ReLU (the last
    without ReLU) -> max-pool``. The 3x3 input transform is applied to the xyz of
    every stacked frame (the same rotation for t-1 and t), not only to the first
    three channels, so the frames stay comparable.

    Args:
        in_channels: per-point channels C (3 x stacked frames if divisible by 3; otherwise
            the input transform acts on the first three channels only).
        out_dim: output size; a final Linear is added when it differs from ``channels[-1]``.
        use_bn: BatchNorm in the encoder and in both T-nets.
        channels: widths of the shared convolutions.

    Example:
        >>> enc = PointNetBN(in_channels=6).eval()
        >>> enc(torch.randn(2, 256, 6)).shape
        torch.Size([2, 256])
    """

    def __init__(
        self,
        in_channels: int = 6,
        out_dim: int = 256,
        use_bn: bool = True,
        channels: Sequence[int] = (64, 128, 256),
    ) -> None:
        channels = tuple(int(c) for c in channels)
        if len(channels) < 2:
            raise ValueError("PointNetBN needs at least two shared layers")
        super().__init__(in_channels, out_dim, xyz=True)
        self.use_bn = use_bn
        self.input_tnet = TNet(3, in_channels, use_bn)
        self.conv1 = _shared_mlp((in_channels, channels[0]), use_bn)
        self.feature_tnet = TNet(channels[0], channels[0], use_bn)
        self.conv_rest = _shared_mlp(channels, use_bn, last_act=False)
        self.proj = _projection(channels[-1], out_dim)

    def _transform_input(self, points: Tensor, trans: Tensor) -> Tensor:
        B, N, C = points.shape
        if C % 3 == 0:
            return (points.reshape(B, N, C // 3, 3) @ trans[:, None]).reshape(B, N, C)
        return torch.cat((points[..., :3] @ trans, points[..., 3:]), dim=-1)

    def forward(self, points: Tensor) -> Tensor:
        self._check(points)
        trans = self.input_tnet(points.transpose(1, 2))  # (B, 3, 3)
        x = self._transform_input(points, trans).transpose(1, 2)  # (B, C, N)
        x = self.conv1(x)
        trans_feat = self.feature_tnet(x)  # (B, c0, c0)
        x = (x.transpose(1, 2) @ trans_feat).transpose(1, 2)
        x = self.conv_rest(x)
        return self.proj(x.amax(dim=-1))


POINT_ENCODERS: dict[str, str] = {
    "pointnet_hdp": "the paper's PointNet: no T-nets, no normalisation (default)",
    "pointnet": "standard PointNet with BatchNorm and T-nets",
    "pointnet_nobn": "standard PointNet with T-nets, without BatchNorm",
    "pointnet2": "PointNet++ (SSG) with BatchNorm",
    "pointnet2_nobn": "PointNet++ (SSG) without BatchNorm",
}


def make_point_encoder(name: str, in_channels: int, out_dim: int = 256, **kw) -> nn.Module:
    """Build one of the paper's point-cloud encoders by name (see ``POINT_ENCODERS``).

    Extra keyword arguments go to the encoder's constructor.

    Example:
        >>> enc = make_point_encoder("pointnet_hdp", in_channels=6)
        >>> enc(torch.randn(2, 128, 6)).shape
        torch.Size([2, 256])
    """
    if name == "pointnet_hdp":
        return PointNetEncoder(in_channels, out_dim=out_dim, **kw)
    if name in ("pointnet", "pointnet_nobn"):
        return PointNetBN(in_channels, out_dim=out_dim, use_bn=name == "pointnet", **kw)
    if name in ("pointnet2", "pointnet2_nobn"):
        return PointNet2Encoder(in_channels, out_dim=out_dim, use_bn=name == "pointnet2", **kw)
    raise ValueError(f"unknown point encoder {name!r}; valid names: {', '.join(POINT_ENCODERS)}")
