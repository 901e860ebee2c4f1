"""The observation encoder: T_o frames of low-dim state, plus a point-cloud embedding."""

from __future__ import annotations

import torch
from torch import Tensor, nn

from ..nets import make_point_encoder

__all__ = ["ObservationEncoder"]


class ObservationEncoder(nn.Module):
    """Embeds an observation window O_t into one conditioning vector.

    The low-dim state of the T_o frames is flattened (Diffusion Policy's
    global conditioning); when ``point_cloud=True`` the object point clouds of
    the T_o frames are stacked per point (the same canonical point's xyz at
    t − T_o + 1 … t, so C = 3·T_o channels) and embedded by a point encoder
    (the paper's modified PointNet by default, §IV-B). The embedding is
    computed once per sample by the modules that own an encoder and reused
    across all denoising steps.

    Args:
        obs_dim: size of one frame of low-dim state.
        T_o: number of observation frames.
        point_cloud: whether a point cloud ``(B, T_o, N, 3)`` is given.
        point_encoder: name for :func:`torchrl_hdp.nets.make_point_encoder`.
        point_embed_dim: size of the point-cloud embedding.

    Example:
        >>> enc = ObservationEncoder(13, 2, point_cloud=True)
        >>> enc(torch.randn(4, 2, 13), torch.randn(4, 2, 64, 3)).shape
        torch.Size([4, 282])
    """

    def __init__(self, obs_dim: int, T_o: int = 2, *, point_cloud: bool = False,
                 point_encoder: str = "pointnet_hdp", point_embed_dim: int = 256) -> None:
        super().__init__()
        self.obs_dim = int(obs_dim)
        self.T_o = int(T_o)
        self.point_cloud = bool(point_cloud)
        self.point_net = (
            make_point_encoder(point_encoder, in_channels=3 * self.T_o, out_dim=point_embed_dim)
            if self.point_cloud
            else None
        )
        self.out_dim = self.obs_dim * self.T_o + (point_embed_dim if self.point_cloud else 0)

    def forward(self, observation: Tensor, point_cloud: Tensor | None = None) -> Tensor:
        """``observation`` (B, T_o, obs_dim), ``point_cloud`` (B, T_o, N, 3) → (B, out_dim)."""
        feats = [observation.reshape(observation.shape[0], -1)]
        if self.point_net is not None:
            if point_cloud is None:
                raise ValueError("ObservationEncoder was built with point_cloud=True: pass one")
            B, T, N, _ = point_cloud.shape
            # (B, T_o, N, 3) -> (B, N, T_o*3): one point's trajectory is one input row
            stacked = point_cloud.permute(0, 2, 1, 3).reshape(B, N, T * 3)
            feats.append(self.point_net(stacked))
        return torch.cat(feats, dim=-1)
