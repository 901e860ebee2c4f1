"""PointNet++ (single-scale grouping): the baseline "PointNet++" of the paper's Table
"Comparison of 3D encoders", with its farthest point sampling and grouping.

Like every encoder of :mod:`torchrl_hdp.nets.pointnet`, it maps ``points`` (B, N, C) to
(B, out_dim), the last three channels being the most recent frame's xyz.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import Tensor, nn

from torchrl_hdp.nets._point_layers import PointEncoder, _shared_mlp

__all__ = ["PointNet2Encoder", "farthest_point_sample", "group_points"]


@torch.no_grad()
def farthest_point_sample(xyz: Tensor, n_samples: int) -> Tensor:
    """Indices (B, S) of ``S = min(n_samples, N)`` points chosen by farthest point sampling.

    Deterministic: the first point is the one farthest from the cloud's centroid
    (an order-independent choice, unlike "index 0" or a random index), each next
    point maximises its distance to the points already chosen. So the *set* of
    chosen points does not depend on the order of the input points (up to exact
    distance ties). Vectorised over the batch; the loop runs over the S picks.

    Example:
        >>> idx = farthest_point_sample(torch.randn(2, 100, 3), 16)
        >>> idx.shape
        torch.Size([2, 16])
    """
    B, N, _ = xyz.shape
    S = min(n_samples, N)
    batch = torch.arange(B, device=xyz.device)
    d_centroid = (xyz - xyz.mean(dim=1, keepdim=True)).square().sum(-1)
    current = d_centroid.argmax(dim=-1)
    idx = torch.empty(B, S, dtype=torch.long, device=xyz.device)
    min_d = torch.full((B, N), float("inf"), dtype=xyz.dtype, device=xyz.device)
    for i in range(S):
        idx[:, i] = current
        d = (xyz - xyz[batch, current][:, None]).square().sum(-1)
        min_d = torch.minimum(min_d, d)
        current = min_d.argmax(dim=-1)
    return idx


def _gather(points: Tensor, idx: Tensor) -> Tensor:
    """``points[b, idx[b, ...]]`` for (B, N, D) points and (B, ...) indices -> (B, ..., D)."""
    B, _, D = points.shape
    flat = idx.reshape(B, -1, 1).expand(-1, -1, D)
    return points.gather(1, flat).reshape(*idx.shape, D)


@torch.no_grad()
def group_points(
    xyz: Tensor, centres: Tensor, n_neighbours: int, radius: float | None = None
) -> Tensor:
    """Indices (B, S, K) of the neighbours of each centre among ``xyz`` (B, N, 3).

    kNN (``radius=None``): the K = min(n_neighbours, N) nearest points. Ball query:
    the same nearest points, but those farther than ``radius`` are replaced by the
    nearest one, so each group holds at most K distinct points within the ball
    (a centre taken from ``xyz`` is its own nearest point, so a group is never
    empty). Choosing by distance rather than by index keeps the groups independent
    of the point order.

    Example:
        >>> xyz = torch.rand(2, 64, 3)
        >>> group_points(xyz, xyz[:, :8], n_neighbours=16, radius=0.2).shape
        torch.Size([2, 8, 16])
    """
    K = min(n_neighbours, xyz.shape[1])
    # Exact (non-matmul) distances: the choice of neighbours must not flip on rounding.
    d = torch.cdist(centres, xyz, compute_mode="donot_use_mm_for_euclid_dist")
    dist, idx = d.topk(K, dim=-1, largest=False, sorted=True)
    if radius is not None:
        idx = torch.where(dist > radius, idx[..., :1], idx)
    return idx


class _SetAbstraction(nn.Module):
    """One PointNet++ set-abstraction level: FPS centres, grouping, shared MLP, max-pool."""

    def __init__(
        self,
        n_centres: int | None,
        radius: float | None,
        n_neighbours: int,
        in_features: int,
        mlp: Sequence[int],
        use_bn: bool,
    ) -> None:
        super().__init__()
        self.n_centres = n_centres  # None: one group holding every point (global SA)
        self.radius = radius
        self.n_neighbours = n_neighbours
        self.mlp = _shared_mlp((in_features + 3, *mlp), use_bn, dim=2)

    def forward(self, xyz: Tensor, feats: Tensor) -> tuple[Tensor, Tensor]:
        if self.n_centres is None:
            # Absolute xyz (no centring): the global feature keeps the cloud's pose.
            grouped = torch.cat((xyz, feats), dim=-1)[:, None]  # (B, 1, N, 3 + D)
            centres = xyz.mean(dim=1, keepdim=True)
        else:
            centre_idx = farthest_point_sample(xyz, self.n_centres)
            centres = _gather(xyz, centre_idx)  # (B, S, 3)
            idx = group_points(xyz, centres, self.n_neighbours, self.radius)  # (B, S, K)
            local = _gather(xyz, idx) - centres[:, :, None]  # local frame of each group
            grouped = torch.cat((local, _gather(feats, idx)), dim=-1)  # (B, S, K, 3 + D)
        h = self.mlp(grouped.permute(0, 3, 1, 2))  # (B, C', S, K)
        return centres, h.amax(dim=-1).transpose(1, 2)  # (B, S, C')


class PointNet2Encoder(PointEncoder):
    """PointNet++ (single-scale grouping, Qi et al., 2017) encoder: the "PointNet++" baseline
    of the paper's Table "Comparison of 3D encoders" (``use_bn=False``: "PointNet++ w/o BN").

    Two set-abstraction levels (farthest point sampling of centres, ball-query or
    kNN grouping, local xyz + features through a shared MLP, max-pool per group)
    and a global level over the remaining centres, then a Linear to ``out_dim``.
    Sampling and grouping use the most recent frame's xyz (the last three
    channels); every channel of every point is carried as a feature.

    Args:
        in_channels: per-point channels C (>= 3).
        out_dim: output size.
        n_centres: centres of the two SA levels (clamped to the points available).
        radii: ball radii (metres) of the two SA levels; ignored with ``grouping="knn"``.
        n_neighbours: points per group of the two SA levels.
        mlps: shared-MLP widths of the two SA levels and of the global level.
        grouping: ``"ball"`` or ``"knn"``.
        use_bn: BatchNorm after each shared layer.

    Example:
        >>> enc = PointNet2Encoder(in_channels=6).eval()
        >>> enc(torch.rand(2, 256, 6) * 0.1).shape
        torch.Size([2, 256])
    """

    def __init__(
        self,
        in_channels: int = 6,
        out_dim: int = 256,
        n_centres: Sequence[int] = (128, 32),
        radii: Sequence[float] = (0.02, 0.04),
        n_neighbours: Sequence[int] = (16, 32),
        mlps: Sequence[Sequence[int]] = ((32, 32, 64), (64, 64, 128), (128, 128, 256)),
        grouping: str = "ball",
        use_bn: bool = True,
    ) -> None:
        super().__init__(in_channels, out_dim, xyz=True)
        if grouping not in ("ball", "knn"):
            raise ValueError(f"grouping must be 'ball' or 'knn', got {grouping!r}")
        if not (len(n_centres) == len(radii) == len(n_neighbours) == len(mlps) - 1):
            raise ValueError("need one n_centres/radius/n_neighbours per SA level and one more mlp")
        self.use_bn = use_bn
        levels = []
        feat = in_channels
        for s, r, k, mlp in zip(n_centres, radii, n_neighbours, mlps[:-1]):
            levels.append(
                _SetAbstraction(s, r if grouping == "ball" else None, k, feat, mlp, use_bn)
            )
            feat = mlp[-1]
        levels.append(_SetAbstraction(None, None, 0, feat, mlps[-1], use_bn))
        self.levels = nn.ModuleList(levels)
        self.proj = nn.Linear(mlps[-1][-1], out_dim)

    def forward(self, points: Tensor) -> Tensor:
        self._check(points)
        xyz, feats = points[..., -3:], points
        for level in self.levels:
            xyz, feats = level(xyz, feats)
        return self.proj(feats[:, 0])
