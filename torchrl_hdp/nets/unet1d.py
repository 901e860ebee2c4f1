"""1-D temporal UNet with FiLM conditioning: the HDP Actor's ε-network (paper §III-B).

The architecture follows Diffusion Policy's ``ConditionalUnet1D`` (Chi et al., 2023),
which HDP uses as its Actor with down dims (128, 256, 512), kernel 5, GroupNorm 8
and one residual block per level (appendix, "Hyperparameters for Networks").
Convolutions run over the time axis of an action chunk; the observation, the
objective contact and the diffusion step enter every residual block through FiLM.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import torch
from torch import Tensor, nn

from torchrl_hdp.nets.embeddings import DiffusionStepEncoder, as_timestep_batch
from torchrl_hdp.nets.unet1d_blocks import ConditionalResidualBlock1D, Conv1dBlock, conv_cl, to_cl
from torchrl_hdp.nets.unet1d_inference import prepare_unet

__all__ = ["LAYOUTS", "Conv1dBlock", "ConditionalResidualBlock1D", "ConditionalUnet1D"]

#: the forward's activation layouts (see :class:`ConditionalUnet1D`)
LAYOUTS = ("auto", "channels_last", "ncw")


class ConditionalUnet1D(nn.Module):
    """Conditional 1-D UNet predicting the noise ε on an action chunk (HDP Actor, eq. 43-44).

    ``sample`` (B, T, input_dim) is the noisy chunk A^k, ``timestep`` the diffusion
    step k and ``global_cond`` (B, global_cond_dim) everything the chunk is
    conditioned on (observation features, point-cloud embedding, objective contact).
    The conditioning vector of every residual block is
    ``cat(step_encoder(k), global_cond)`` with
    ``step_encoder = SinusoidalPosEmb(d) -> Linear(d, 4d) -> Mish -> Linear(4d, d)``.

    Layout for ``down_dims = (d_0, ..., d_L)``:

    * down level i: ``n_res_blocks`` residual blocks (``d_{i-1} -> d_i``, then
      ``d_i -> d_i``; ``d_{-1} = input_dim``), the result kept as a skip, then a
      stride-2 ``Conv1d(d_i, d_i, 3, 2, 1)`` except at the last level;
    * mid: ``n_res_blocks`` blocks at ``d_L``;
    * up level for i = L..1: concat the skip of level i, ``n_res_blocks`` blocks
      (``2 d_i -> d_{i-1}``, then ``d_{i-1} -> d_{i-1}``), then
      ``ConvTranspose1d(d_{i-1}, d_{i-1}, 4, 2, 1)``. There are L up-samplings for
      the L down-samplings, so the output has the input's horizon; the skip of
      level 0 is not used (as in Diffusion Policy);
    * head: ``Conv1dBlock(d_0, d_0)`` then a 1x1 conv back to ``input_dim``.

    With ``n_res_blocks=2`` this is Diffusion Policy's UNet; HDP's Actor uses 1.
    The horizon T must be divisible by ``2 ** L`` (see :meth:`check_horizon`).

    On the CPU the forward keeps its activations time-major, as channels-last
    ``(B, C, 1, T)`` 2-D convolutions (the blocks' ``forward_cl``): the same function,
    25-30 % less convolution time in training (``layout="ncw"`` runs the blocks' own
    ``(B, C, T)`` forward instead, the formulation it replaced).

    Args:
        input_dim: action dimension A.
        global_cond_dim: size of ``global_cond`` (0 for an unconditional net).
        diffusion_step_embed_dim: size d of the step embedding.
        down_dims: channels per resolution level.
        kernel_size: temporal kernel size (odd).
        n_groups: GroupNorm groups.
        n_res_blocks: residual blocks per down, mid and up stage.
        cond_predict_scale: FiLM with scale and bias (True) or bias only.

    Example:
        >>> net = ConditionalUnet1D(input_dim=10, global_cond_dim=32, down_dims=(32, 64, 128))
        >>> eps = net(torch.randn(4, 16, 10), torch.randint(0, 10, (4,)), torch.randn(4, 32))
        >>> eps.shape
        torch.Size([4, 16, 10])
    """

    def __init__(
        self,
        input_dim: int,
        global_cond_dim: int,
        diffusion_step_embed_dim: int = 128,
        down_dims: Sequence[int] = (128, 256, 512),
        kernel_size: int = 5,
        n_groups: int = 8,
        n_res_blocks: int = 1,
        cond_predict_scale: bool = True,
        layout: str = "auto",
    ) -> None:
        super().__init__()
        if layout not in LAYOUTS:
            raise ValueError(f"layout must be one of {LAYOUTS}, got {layout!r}")
        #: ``"auto"`` (channels-last on the CPU), ``"channels_last"`` or ``"ncw"``
        self.layout = layout
        down_dims = tuple(int(d) for d in down_dims)
        if len(down_dims) < 1:
            raise ValueError("down_dims must have at least one level")
        if n_res_blocks < 1:
            raise ValueError(f"n_res_blocks must be >= 1, got {n_res_blocks}")
        self.input_dim = input_dim
        self.global_cond_dim = global_cond_dim
        self.down_dims = down_dims
        self.n_res_blocks = n_res_blocks

        self.diffusion_step_encoder = DiffusionStepEncoder(diffusion_step_embed_dim)
        cond_dim = diffusion_step_embed_dim + global_cond_dim

        def blocks(first_in: int, out: int) -> nn.ModuleList:
            return nn.ModuleList(
                ConditionalResidualBlock1D(
                    first_in if i == 0 else out,
                    out,
                    cond_dim,
                    kernel_size=kernel_size,
                    n_groups=n_groups,
                    cond_predict_scale=cond_predict_scale,
                )
                for i in range(n_res_blocks)
            )

        all_dims = (input_dim, *down_dims)
        n_levels = len(down_dims)
        self.down_modules = nn.ModuleList()
        for i in range(n_levels):
            is_last = i == n_levels - 1
            self.down_modules.append(
                nn.ModuleDict(
                    {
                        "blocks": blocks(all_dims[i], all_dims[i + 1]),
                        "downsample": nn.Identity()
                        if is_last
                        else nn.Conv1d(all_dims[i + 1], all_dims[i + 1], 3, stride=2, padding=1),
                    }
                )
            )

        self.mid_modules = blocks(down_dims[-1], down_dims[-1])

        self.up_modules = nn.ModuleList()
        for i in reversed(range(1, n_levels)):
            d_in, d_out = down_dims[i], down_dims[i - 1]
            self.up_modules.append(
                nn.ModuleDict(
                    {
                        "blocks": blocks(2 * d_in, d_out),
                        "upsample": nn.ConvTranspose1d(d_out, d_out, 4, stride=2, padding=1),
                    }
                )
            )

        self.final_conv = nn.Sequential(
            Conv1dBlock(down_dims[0], down_dims[0], kernel_size, n_groups),
            nn.Conv1d(down_dims[0], input_dim, 1),
        )

    @property
    def horizon_divisor(self) -> int:
        """The horizon must be a multiple of this (2 ** number of down-samplings)."""
        return 2 ** (len(self.down_dims) - 1)

    def check_horizon(self, T: int) -> None:
        """Raise a ValueError unless horizon ``T`` survives the down/up-samplings exactly."""
        n_down = len(self.down_dims) - 1
        div = self.horizon_divisor
        if T < 1 or T % div:
            raise ValueError(
                f"horizon T={T} must be divisible by {div} "
                f"({n_down} down-samplings for down_dims={self.down_dims})"
            )

    def prepare(
        self, global_cond: Tensor | None, steps: Sequence[int], num_steps: int
    ) -> Callable[[Tensor, Tensor], Tensor]:
        """``(x, k) -> ε̂`` for a fixed ``global_cond``, for sampling loops that visit ``steps``.

        The FiLM heads' condition part is computed once here and their step part once per
        visited step; convolutions run as GEMMs on time-major activations
        (:mod:`torchrl_hdp.nets.unet1d_inference`). Equal to :meth:`forward` up to float
        rounding; differentiable.

        Example:
            >>> net = ConditionalUnet1D(input_dim=2, global_cond_dim=8, down_dims=(16, 32))
            >>> g, x, k = torch.randn(3, 8), torch.randn(3, 16, 2), torch.full((3,), 4)
            >>> torch.allclose(net.prepare(g, [4], 10)(x, k), net(x, k, g), atol=1e-5)
            True
        """
        return prepare_unet(self, global_cond, steps, num_steps)

    def forward(
        self,
        sample: Tensor,
        timestep: Tensor | int | float,
        global_cond: Tensor | None = None,
    ) -> Tensor:
        if sample.ndim != 3 or sample.shape[-1] != self.input_dim:
            raise ValueError(
                f"sample must have shape (B, T, input_dim={self.input_dim}), "
                f"got {tuple(sample.shape)}"
            )
        B, T, _ = sample.shape
        self.check_horizon(T)
        if global_cond is None:
            if self.global_cond_dim:
                raise ValueError(
                    f"global_cond of shape (B, {self.global_cond_dim}) is required, got None"
                )
        elif global_cond.shape != (B, self.global_cond_dim):
            raise ValueError(
                f"global_cond must have shape (B={B}, global_cond_dim={self.global_cond_dim}), "
                f"got {tuple(global_cond.shape)}"
            )

        k = as_timestep_batch(timestep, B, sample.device)
        cond = self.diffusion_step_encoder(k)
        if global_cond is not None and self.global_cond_dim:
            cond = torch.cat((cond, global_cond.to(cond.dtype)), dim=-1)

        channels_last = self.layout == "channels_last" or (
            self.layout == "auto" and sample.device.type == "cpu")
        if channels_last:
            return self._forward_cl(sample, cond)
        x = sample.transpose(1, 2)  # convolutions run over time: (B, A, T)
        skips = []
        for level in self.down_modules:
            for block in level["blocks"]:
                x = block(x, cond)
            skips.append(x)
            x = level["downsample"](x)
        for block in self.mid_modules:
            x = block(x, cond)
        for level in self.up_modules:
            x = torch.cat((x, skips.pop()), dim=1)
            for block in level["blocks"]:
                x = block(x, cond)
            x = level["upsample"](x)
        return self.final_conv(x).transpose(1, 2)

    def _forward_cl(self, sample: Tensor, cond: Tensor) -> Tensor:
        """The forward on channels-last ``(B, C, 1, T)`` activations (time-major storage)."""
        x = to_cl(sample.transpose(1, 2))  # a view: (B, T, A) is already time-major
        skips = []
        for level in self.down_modules:
            for block in level["blocks"]:
                x = block.forward_cl(x, cond)
            skips.append(x)
            if not isinstance(level["downsample"], nn.Identity):
                x = conv_cl(level["downsample"], x)
        for block in self.mid_modules:
            x = block.forward_cl(x, cond)
        for level in self.up_modules:
            x = torch.cat((x, skips.pop()), dim=1)
            for block in level["blocks"]:
                x = block.forward_cl(x, cond)
            x = conv_cl(level["upsample"], x)
        head, out = self.final_conv
        return conv_cl(out, head.forward_cl(x)).squeeze(2).transpose(1, 2)
