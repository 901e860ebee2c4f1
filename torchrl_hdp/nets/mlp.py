"""Multilayer perceptrons: the plain MLP, the Critic's Q-head and the Guider's ε-network."""

from __future__ import annotations

from collections.abc import Callable, Sequence

import torch
from torch import Tensor, nn

from torchrl_hdp.nets.activations import Mish
from torchrl_hdp.nets.embeddings import DiffusionStepEncoder, SinusoidalPosEmb, as_timestep_batch
from torchrl_hdp.nets.mlp_inference import MlpPlan

__all__ = ["MLP", "CriticMLP", "DenoisingMLP"]


class MLP(nn.Sequential):
    """Fully connected network ``Linear -> act -> ... -> Linear`` (no activation at the end).

    Args:
        in_dim: input features.
        out_dim: output features.
        hidden_dims: widths of the hidden layers (may be empty: one Linear).
        activation: callable returning an activation module, e.g. ``nn.Mish``.

    Example:
        >>> net = MLP(16, 4, hidden_dims=(64, 64))
        >>> net(torch.randn(8, 16)).shape
        torch.Size([8, 4])
    """

    def __init__(
        self,
        in_dim: int,
        out_dim: int,
        hidden_dims: Sequence[int],
        activation: Callable[[], nn.Module] = Mish,
    ) -> None:
        layers: list[nn.Module] = []
        last = in_dim
        for width in hidden_dims:
            layers += [nn.Linear(last, width), activation()]
            last = width
        layers.append(nn.Linear(last, out_dim))
        super().__init__(*layers)
        self.in_dim = in_dim
        self.out_dim = out_dim

    def forward(self, x: Tensor) -> Tensor:
        if x.shape[-1] != self.in_dim:
            raise ValueError(
                f"{type(self).__name__} expects input (..., {self.in_dim}), got {tuple(x.shape)}"
            )
        return super().forward(x)


class CriticMLP(MLP):
    """One Q-head of the HDP Critic: ``Q(O_t, C_t, A_t[:T_r])`` as a scalar (paper eq. 49).

    An :class:`MLP` with hidden widths 512-256-128 (appendix, official
    implementation) and one output. The input is the concatenation of the
    observation features (proprio history and point-cloud embedding), the
    objective contact and the first T_r actions flattened; the caller builds it.

    Args:
        in_dim: size of the concatenated input.
        hidden_dims: hidden widths.
        activation: activation module factory.

    Example:
        >>> q = CriticMLP(370)
        >>> q(torch.randn(5, 370)).shape
        torch.Size([5, 1])
    """

    def __init__(
        self,
        in_dim: int,
        hidden_dims: Sequence[int] = (512, 256, 128),
        activation: Callable[[], nn.Module] = Mish,
    ) -> None:
        super().__init__(in_dim, 1, hidden_dims, activation)


class DenoisingMLP(nn.Module):
    """MLP ε-network of the HDP Guider: predicts the noise on a noisy objective contact (eq. 41-42).

    ``eps = MLP(cat(step_emb(k), cond, x))`` with hidden widths 1024-512-256 and
    output ``x_dim``. ``x`` is the noisy contact C^k, ``cond`` the observation
    features (proprio history and point-cloud embedding).

    The step embedding is, by default, the same learned encoder as the Actor's
    UNet (``Sinusoidal -> Linear(d, 4d) -> Mish -> Linear(4d, d)``), as the
    official implementation's Guider does; ``step_mlp=False`` uses the raw
    sinusoidal embedding (about 0.13 M fewer parameters at d = 128).

    Args:
        x_dim: size of the denoised variable (contact dim).
        cond_dim: size of the conditioning vector.
        hidden_dims: hidden widths.
        step_embed_dim: size d of the step embedding.
        activation: activation module factory of the hidden layers.
        step_mlp: learned MLP on top of the sinusoidal embedding (default True).

    Example:
        >>> net = DenoisingMLP(x_dim=8, cond_dim=282)
        >>> net(torch.randn(4, 8), torch.randint(0, 100, (4,)), torch.randn(4, 282)).shape
        torch.Size([4, 8])
    """

    def __init__(
        self,
        x_dim: int,
        cond_dim: int,
        hidden_dims: Sequence[int] = (1024, 512, 256),
        step_embed_dim: int = 128,
        activation: Callable[[], nn.Module] = Mish,
        *,
        step_mlp: bool = True,
    ) -> None:
        super().__init__()
        self.x_dim = x_dim
        self.cond_dim = cond_dim
        self.step_encoder: nn.Module = (
            DiffusionStepEncoder(step_embed_dim) if step_mlp else SinusoidalPosEmb(step_embed_dim)
        )
        self.mlp = MLP(step_embed_dim + cond_dim + x_dim, x_dim, hidden_dims, activation)

    def forward(self, x: Tensor, timestep: Tensor | int | float, cond: Tensor) -> Tensor:
        if x.ndim != 2 or x.shape[-1] != self.x_dim:
            raise ValueError(f"x must have shape (B, x_dim={self.x_dim}), got {tuple(x.shape)}")
        B = x.shape[0]
        if cond.shape != (B, self.cond_dim):
            raise ValueError(
                f"cond must have shape (B={B}, cond_dim={self.cond_dim}), got {tuple(cond.shape)}"
            )
        k = as_timestep_batch(timestep, B, x.device)
        emb = self.step_encoder(k).to(x.dtype)
        return self.mlp(torch.cat((emb, cond, x), dim=-1))

    def prepare(
        self, cond: Tensor, steps: Sequence[int], num_steps: int
    ) -> Callable[[Tensor, Tensor], Tensor]:
        """``(x, k) -> ε̂`` for a fixed ``cond``, for sampling loops that visit ``steps``.

        The first layer is linear in ``cat(step_emb(k), cond, x)``, so it splits into
        three matrix products: the ``cond`` part is computed once here, the step part
        once per visited step (one batched call of the step encoder), and only the
        ``x`` part runs at every step. Equal to :meth:`forward` up to float rounding;
        a sampler then pays a handful of ops per step instead of the step encoder,
        a concatenation and the full first layer.

        Args:
            cond: (B, cond_dim) conditioning.
            steps: the diffusion steps the sampler will query.
            num_steps: K, the size of the step table.

        Example:
            >>> net = DenoisingMLP(x_dim=3, cond_dim=5, hidden_dims=(16,))
            >>> x, c, k = torch.randn(2, 3), torch.randn(2, 5), torch.full((2,), 7)
            >>> fn = net.prepare(c, [7, 3], num_steps=10)
            >>> torch.allclose(fn(x, k), net(x, k, c), atol=1e-6)
            True
        """
        return MlpPlan(self, steps, num_steps).bind(cond)
