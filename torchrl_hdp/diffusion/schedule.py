"""The noise schedule: betas, alphas and ᾱ as buffers, and the closed-form maps.

Timesteps ``k`` are 0-based indices into the schedule (``k = 0`` is the least
noisy step, ``k = K - 1`` the noisiest), as in diffusers and Diffusion Policy.
The paper writes the same quantities 1-based (α¹ … α^K).
"""

from __future__ import annotations

import math

import torch
from torch import Tensor, nn

from ..distributed import batch_randint

__all__ = ["NoiseSchedule", "betas_for"]

_SCHEDULES = ("squaredcos_cap_v2", "linear")


def betas_for(
    name: str,
    num_steps: int,
    beta_start: float = 1e-4,
    beta_end: float = 2e-2,
    max_beta: float = 0.999,
) -> Tensor:
    """Return the ``num_steps`` betas of a named schedule, in float64.

    ``"squaredcos_cap_v2"`` is the squared-cosine schedule of Nichol & Dhariwal
    (ᾱ(t) = cos²((t + s)/(1 + s)·π/2), s = 0.008, β capped at ``max_beta``),
    the one HDP and Diffusion Policy use; ``"linear"`` spaces β evenly from
    ``beta_start`` to ``beta_end`` (Ho et al.).

    >>> betas_for("linear", 3, 0.1, 0.3).tolist()
    [0.1, 0.2, 0.3]
    """
    if num_steps < 1:
        raise ValueError(f"num_steps must be >= 1, got {num_steps}")
    if name == "linear":
        return torch.linspace(beta_start, beta_end, num_steps, dtype=torch.float64)
    if name == "squaredcos_cap_v2":

        def abar(t: float) -> float:
            return math.cos((t + 0.008) / 1.008 * math.pi / 2) ** 2

        betas = [
            min(1 - abar((i + 1) / num_steps) / abar(i / num_steps), max_beta)
            for i in range(num_steps)
        ]
        return torch.tensor(betas, dtype=torch.float64)
    raise ValueError(f"unknown beta schedule {name!r}; expected one of {_SCHEDULES}")


class NoiseSchedule(nn.Module):
    """A discrete DDPM noise schedule with ᾱ stored as buffers.

    Holds ``betas``, ``alphas`` (= 1 − β) and ``alphas_cumprod`` (ᾱ) as
    float64 buffers, cast to the sample's dtype on use; ``.to(device)`` moves
    them with the model that owns the schedule. The same object serves
    training (:meth:`add_noise`, eq. 32), the snapshot step
    (:meth:`predict_x0`, eq. 34/47) and the samplers in
    :mod:`torchrl_hdp.diffusion.samplers`, so training and inference cannot
    disagree about the schedule.

    Args:
        num_steps: K, the number of diffusion steps used in training.
        beta_schedule: ``"squaredcos_cap_v2"`` (default) or ``"linear"``.
        beta_start, beta_end: ends of the linear schedule.
        clip_sample: clip x̂⁰ to ``[-clip_range, clip_range]`` while sampling
            (data are normalised to [−1, 1]).
        clip_range: bound used when clipping.

    Example:
        >>> import torch
        >>> sched = NoiseSchedule(10)
        >>> x0 = torch.randn(4, 16, 2)
        >>> k = torch.randint(0, 10, (4,))
        >>> eps = torch.randn_like(x0)
        >>> x_k = sched.add_noise(x0, k, eps)
        >>> torch.allclose(sched.predict_x0(x_k, k, eps), x0, atol=1e-4)
        True
    """

    betas: Tensor
    alphas: Tensor
    alphas_cumprod: Tensor

    def __init__(
        self,
        num_steps: int = 100,
        beta_schedule: str = "squaredcos_cap_v2",
        beta_start: float = 1e-4,
        beta_end: float = 2e-2,
        clip_sample: bool = True,
        clip_range: float = 1.0,
    ) -> None:
        super().__init__()
        self.num_steps = int(num_steps)
        self.beta_schedule = beta_schedule
        self.clip_sample = bool(clip_sample)
        self.clip_range = float(clip_range)
        betas = betas_for(beta_schedule, num_steps, beta_start, beta_end)
        alphas = 1.0 - betas
        # Stored in float64 (ᾱ of the last steps is tiny) and cast to the sample's
        # dtype when gathered; `.to(dtype)` on the owning model still applies.
        self.register_buffer("betas", betas)
        self.register_buffer("alphas", alphas)
        self.register_buffer("alphas_cumprod", torch.cumprod(alphas, 0))

    def extra_repr(self) -> str:
        return (
            f"num_steps={self.num_steps}, beta_schedule={self.beta_schedule!r}, "
            f"clip_sample={self.clip_sample}"
        )

    def _gather(
        self, values: Tensor, k: Tensor | int, like: Tensor, check_range: bool = True
    ) -> Tensor:
        """ᾱ[k] (or any per-step buffer) shaped to broadcast against ``like``."""
        if not isinstance(k, Tensor):
            k = torch.as_tensor(k, device=values.device)
        k = k.to(device=values.device, dtype=torch.long)
        # checked on CPU only: on an accelerator the check would sync every call, and an
        # out-of-range index raises there anyway
        if check_range and k.device.type == "cpu" and k.numel():
            lo, hi = (int(v) for v in torch.aminmax(k))  # one reduction for both ends
            if lo < 0 or hi >= self.num_steps:
                raise ValueError(
                    f"timestep k must lie in [0, {self.num_steps - 1}], got min {lo}, max {hi}"
                )
        out = values[k].to(like.dtype)
        # k has the batch shape; append singleton dims for the sample dims
        return out.reshape(out.shape + (1,) * (like.ndim - out.ndim))

    def sample_timesteps(
        self, batch_shape: torch.Size | tuple[int, ...], generator: torch.Generator | None = None,
        device: torch.device | str | None = None,
    ) -> Tensor:
        """Draw one timestep per sample, uniform over ``[0, K)`` (random k of eq. 42/44).

        Under :func:`torchrl_hdp.distributed.global_batch`, this rank's rows of the global
        batch's draw (so N ranks draw what one process draws).
        """
        return batch_randint(
            self.num_steps, tuple(batch_shape), generator=generator,
            device=device if device is not None else self.betas.device,
        )

    def add_noise(
        self, x0: Tensor, k: Tensor | int, noise: Tensor, check_range: bool = True
    ) -> Tensor:
        """x^k = √ᾱ_k x⁰ + √(1 − ᾱ_k) z (eq. 32), with a per-sample ``k``.

        ``check_range=False`` skips the check that every k lies in [0, K) (for k drawn
        by :meth:`sample_timesteps`, which cannot be out of range).
        """
        abar = self._gather(self.alphas_cumprod, k, x0, check_range)
        return abar.sqrt() * x0 + (1 - abar).sqrt() * noise

    def predict_x0(
        self, x_k: Tensor, k: Tensor | int, eps: Tensor, check_range: bool = True
    ) -> Tensor:
        """x̂⁰ = (x^k − √(1 − ᾱ_k) ε̂) / √ᾱ_k (eq. 34; the oneshot step of eq. 47).

        Differentiable in ``x_k`` and ``eps``: this is the *snapshot gradient*
        path of the actor loss. No clipping is applied here; ``check_range`` as in
        :meth:`add_noise`.
        """
        abar = self._gather(self.alphas_cumprod, k, x_k, check_range)
        return (x_k - (1 - abar).sqrt() * eps) / abar.sqrt()

    def alpha_cumprod_prev(self, k: Tensor | int, like: Tensor) -> Tensor:
        """ᾱ_{k−1}, with ᾱ_{−1} = 1 (the clean end of the chain)."""
        if not isinstance(k, Tensor):
            k = torch.as_tensor(k, device=self.betas.device)
        prev = torch.cat([self.alphas_cumprod.new_ones(1), self.alphas_cumprod])
        return self._gather(prev, k.to(torch.long), like)  # index k of prev = ᾱ_{k-1}

    def posterior_mean_variance(
        self, x0: Tensor, x_k: Tensor, k: Tensor | int
    ) -> tuple[Tensor, Tensor]:
        """Mean and variance of q(x^{k−1} | x^k, x⁰) (Ho et al., eq. 6–7).

        With x⁰ = x̂⁰(ε̂) unclipped, the mean equals eq. 33's
        (x^k − β_k/√(1 − ᾱ_k)·ε̂)/√α_k; the variance is the "fixed small"
        β̃_k = (1 − ᾱ_{k−1})/(1 − ᾱ_k)·β_k.
        """
        abar = self._gather(self.alphas_cumprod, k, x_k)
        abar_prev = self.alpha_cumprod_prev(k, x_k)
        beta = self._gather(self.betas, k, x_k)
        alpha = self._gather(self.alphas, k, x_k)
        coef_x0 = abar_prev.sqrt() * beta / (1 - abar)
        coef_xk = alpha.sqrt() * (1 - abar_prev) / (1 - abar)
        var = (1 - abar_prev) / (1 - abar) * beta
        return coef_x0 * x0 + coef_xk * x_k, var
