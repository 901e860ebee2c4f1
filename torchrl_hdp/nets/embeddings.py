"""Embeddings of the diffusion step ``k`` shared by the Actor's UNet and the Guider's MLP."""

from __future__ import annotations

import math

import torch
from torch import Tensor, nn

__all__ = ["DiffusionStepEncoder", "SinusoidalPosEmb", "as_timestep_batch"]


def as_timestep_batch(
    timestep: Tensor | int | float, batch_size: int, device: torch.device
) -> Tensor:
    """Return ``timestep`` as a 1-D tensor of length ``batch_size``.

    Accepts a python number, a 0-d tensor (broadcast to the batch) or a ``(B,)``
    tensor (returned as is, moved to ``device``). Samplers call the networks with
    one python ``int`` per denoising step while losses pass a per-sample ``(B,)``
    tensor, so both must work.
    """
    if not torch.is_tensor(timestep):
        dtype = torch.long if isinstance(timestep, int) else torch.get_default_dtype()
        timestep = torch.tensor(timestep, dtype=dtype, device=device)
    timestep = timestep.to(device)
    if timestep.ndim == 0:
        return timestep.expand(batch_size)
    if timestep.ndim != 1 or timestep.shape[0] not in (1, batch_size):
        raise ValueError(
            f"timestep must be a python number, a 0-d tensor or a tensor of shape "
            f"({batch_size},), got shape {tuple(timestep.shape)}"
        )
    return timestep.expand(batch_size)


class SinusoidalPosEmb(nn.Module):
    """Transformer-style sinusoidal embedding of a scalar diffusion step.

    For ``half = dim // 2`` frequencies ``f_i = 10000^(-i / (half - 1))`` it returns
    ``[sin(k f_0), ..., sin(k f_{half-1}), cos(k f_0), ..., cos(k f_{half-1})]``;
    an odd ``dim`` gets one trailing zero so the output is always ``(B, dim)``.
    The step may be an integer (DDPM index) or a float (continuous time).

    Args:
        dim: size of the embedding (at least 2).

    Example:
        >>> emb = SinusoidalPosEmb(128)
        >>> emb(torch.arange(4)).shape
        torch.Size([4, 128])
    """

    def __init__(self, dim: int) -> None:
        super().__init__()
        if dim < 2:
            raise ValueError(f"SinusoidalPosEmb needs dim >= 2, got {dim}")
        self.dim = dim
        half = dim // 2
        # (half - 1) in the exponent so the lowest frequency is exactly 1/10000
        # (Diffusion Policy's convention); guard half == 1.
        scale = math.log(10000.0) / max(half - 1, 1)
        freqs = torch.exp(-scale * torch.arange(half, dtype=torch.float32))
        # A buffer, not a parameter: it moves with .to(device) and is never trained.
        self.register_buffer("freqs", freqs, persistent=False)

    def forward(self, k: Tensor) -> Tensor:
        if k.ndim != 1:
            raise ValueError(f"SinusoidalPosEmb expects k of shape (B,), got {tuple(k.shape)}")
        args = k.to(self.freqs.dtype)[:, None] * self.freqs[None, :]
        emb = torch.cat((args.sin(), args.cos()), dim=-1)
        if self.dim % 2:
            emb = nn.functional.pad(emb, (0, 1))
        return emb

    def extra_repr(self) -> str:
        return f"dim={self.dim}"


class DiffusionStepEncoder(nn.Module):
    """Learned embedding of the diffusion step: sinusoidal, then a small MLP.

    ``SinusoidalPosEmb(dim) -> Linear(dim, 4 dim) -> Mish -> Linear(4 dim, dim)``,
    the step encoder of Diffusion Policy's UNet, which the HDP Actor and Guider
    both use (official implementation's ``TimestepEncoder``, 128-D).

    Args:
        dim: size of the sinusoidal and of the output embedding.

    Example:
        >>> enc = DiffusionStepEncoder(128)
        >>> enc(torch.tensor([0, 5, 9])).shape
        torch.Size([3, 128])
    """

    def __init__(self, dim: int) -> None:
        super().__init__()
        self.dim = dim
        self.net = nn.Sequential(
            SinusoidalPosEmb(dim),
            nn.Linear(dim, 4 * dim),
            nn.Mish(),
            nn.Linear(4 * dim, dim),
        )

    def forward(self, k: Tensor) -> Tensor:
        return self.net(k)
