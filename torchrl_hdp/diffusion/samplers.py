"""Reverse-process samplers: DDPM (eq. 33/46) and DDIM, with or without gradients.

A sampler takes ``denoise(x_k, k) -> ε̂`` — a closure that already holds the
conditioning (the observation embedding is computed once by the caller, never
once per step) — and returns x⁰. ``k`` is passed as a ``(B,)`` long tensor
filled with the current step.
"""

from __future__ import annotations

import contextlib
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import torch
from torch import Tensor

from ..distributed import batch_randn
from .schedule import NoiseSchedule

__all__ = ["Denoiser", "SamplerConfig", "ddim_loop", "ddim_sample", "ddim_timesteps", "ddpm_loop",
           "chain_steps", "ddpm_sample", "initial_noise", "noise_draws", "sample",
           "sampler_loop"]

Denoiser = Callable[[Tensor, Tensor], Tensor]


def _randn(shape: Sequence[int], like: Tensor, generator: torch.Generator | None) -> Tensor:
    # batch_randn: under a DDP step, this rank's rows of the global batch's draw
    return batch_randn(shape, generator=generator, device=like.device, dtype=like.dtype)


def initial_noise(
    shape: Sequence[int], schedule: NoiseSchedule, x_init: Tensor | None,
    generator: torch.Generator | None, dtype: torch.dtype | None,
) -> Tensor:
    """x^K: ``x_init`` (checked against ``shape``), else a draw from N(0, I) in ``dtype``."""
    if x_init is not None:
        if tuple(x_init.shape) != tuple(shape):
            raise ValueError(f"x_init has shape {tuple(x_init.shape)}, expected {tuple(shape)}")
        return x_init
    # the schedule's buffers are float64; the sample takes the caller's dtype
    dtype = dtype or torch.get_default_dtype()
    return batch_randn(
        shape, generator=generator, device=schedule.betas.device, dtype=dtype
    )


Noise = Callable[[int], Tensor]


def ddpm_loop(
    schedule: NoiseSchedule, *, clip_sample: bool | None = None, variance: str = "fixed_small",
) -> Callable[[Denoiser, Tensor, Noise], Tensor]:
    """The DDPM reverse chain of :func:`ddpm_sample` as ``loop(denoise, x_K, noise) -> x⁰``.

    ``noise(i)`` is the N(0, I) draw added after the chain's ``i``-th denoising step (K − 1
    of them; none after the last). Every coefficient is a python float computed here, so the
    loop is only tensor ops: ``torch.compile`` traces it whole (the planning path's compiled
    loop, :class:`~torchrl_hdp.modules.planning.DenoiserPlans`).

    Example:
        >>> import torch
        >>> loop = ddpm_loop(NoiseSchedule(3))
        >>> loop(lambda x, k: torch.zeros_like(x), torch.ones(1, 2), lambda i: torch.zeros(1, 2))
        tensor([[1., 1.]])
    """
    if variance not in ("fixed_small", "fixed_large"):
        raise ValueError(f"variance must be 'fixed_small' or 'fixed_large', got {variance!r}")
    clip = schedule.clip_sample if clip_sample is None else clip_sample
    bound = schedule.clip_range
    abar, betas = schedule.alphas_cumprod.tolist(), schedule.betas.tolist()
    coeffs = []  # per step, noisiest first: k, then the floats of eq. 34 and the posterior
    for step in range(schedule.num_steps - 1, -1, -1):
        ab, ab_prev, beta = abar[step], (abar[step - 1] if step else 1.0), betas[step]
        var = beta if variance == "fixed_large" else (1 - ab_prev) / (1 - ab) * beta
        coeffs.append((step, -((1 - ab) ** 0.5), ab**-0.5, ab_prev**0.5 * beta / (1 - ab),
                       (1 - beta) ** 0.5 * (1 - ab_prev) / (1 - ab),
                       max(var, 1e-20) ** 0.5 if step else None))

    def loop(denoise: Denoiser, x: Tensor, noise: Noise) -> Tensor:
        batch = x.shape[0] if x.ndim else 1
        for i, (step, c_eps, c_x0, c_mean_x0, c_mean_x, sigma) in enumerate(coeffs):
            k = torch.full((batch,), step, dtype=torch.long, device=x.device)
            eps = denoise(x, k)
            # eq. 34; fused scalar forms (add with alpha): at batch 1 the loop is op-bound
            x0 = torch.add(x, eps, alpha=c_eps).mul_(c_x0)
            if clip:
                x0 = x0.clamp(-bound, bound)
            # posterior mean of q(x^{k-1} | x^k, x̂⁰); unclipped it is eq. 33's mean
            mean = torch.add(x0 * c_mean_x0, x, alpha=c_mean_x)
            x = mean if sigma is None else torch.add(mean, noise(i), alpha=sigma)
        return x

    return loop


def ddpm_sample(
    denoise: Denoiser,
    shape: Sequence[int],
    schedule: NoiseSchedule,
    *,
    generator: torch.Generator | None = None,
    x_init: Tensor | None = None,
    clip_sample: bool | None = None,
    variance: str = "fixed_small",
    grad: bool = False,
    dtype: torch.dtype | None = None,
) -> Tensor:
    """Ancestral DDPM sampling over all K steps of ``schedule``.

    Each step forms x̂⁰ (eq. 34), optionally clips it, and draws x^{k−1} from the
    posterior q(x^{k−1} | x^k, x̂⁰): without clipping its mean is exactly eq. 33's
    (x^k − β_k/√(1 − ᾱ_k)·ε̂)/√α_k. ``variance="fixed_small"`` (default, as
    diffusers/Diffusion Policy) uses β̃_k; ``"fixed_large"`` uses β_k = 1 − α_k as
    written in eq. 33/46. No noise is added at the last step (k = 0).

    Args:
        denoise: ``(x_k, k) -> ε̂``.
        shape: shape of the sample, batch dims first.
        schedule: the noise schedule the denoiser was trained with.
        generator: makes the initial and per-step noise reproducible.
        x_init: optional x^K (otherwise drawn from N(0, I)).
        clip_sample: override ``schedule.clip_sample``.
        variance: ``"fixed_small"`` or ``"fixed_large"``.
        grad: keep the autograd graph through every step (the iterative Q-loss
            of eq. 46); otherwise run under ``torch.no_grad``.
        dtype: dtype of the drawn x^K (default: torch's default dtype).

    Example:
        >>> import torch
        >>> sched = NoiseSchedule(10)
        >>> x = ddpm_sample(lambda x, k: torch.zeros_like(x), (2, 3), sched,
        ...                 generator=torch.Generator().manual_seed(0))
        >>> x.shape
        torch.Size([2, 3])
    """
    loop = ddpm_loop(schedule, clip_sample=clip_sample, variance=variance)
    with contextlib.nullcontext() if grad else torch.no_grad():
        x = initial_noise(shape, schedule, x_init, generator, dtype)
        return loop(denoise, x, lambda i: _randn(x.shape, x, generator))


def ddim_timesteps(num_train_steps: int, num_inference_steps: int) -> list[int]:
    """The DDIM sub-sequence of train steps, noisiest first ("leading" spacing).

    >>> ddim_timesteps(100, 4)
    [75, 50, 25, 0]
    """
    if not 1 <= num_inference_steps <= num_train_steps:
        raise ValueError(
            f"num_inference_steps must lie in [1, {num_train_steps}], got {num_inference_steps}"
        )
    ratio = num_train_steps // num_inference_steps
    return [i * ratio for i in range(num_inference_steps)][::-1]


def ddim_loop(
    schedule: NoiseSchedule, num_inference_steps: int | None = None, *, eta: float = 0.0,
    clip_sample: bool | None = None,
) -> Callable[[Denoiser, Tensor, Noise], Tensor]:
    """The DDIM chain of :func:`ddim_sample` as ``loop(denoise, x_K, noise) -> x⁰``
    (``noise(i)``: the draw after step ``i``, only with ``eta > 0``; see :func:`ddpm_loop`).

    Example:
        >>> import torch
        >>> loop = ddim_loop(NoiseSchedule(10), 2)
        >>> loop(lambda x, k: torch.zeros_like(x), torch.ones(1, 2), None).shape
        torch.Size([1, 2])
    """
    steps = ddim_timesteps(schedule.num_steps, num_inference_steps or schedule.num_steps)
    clip = schedule.clip_sample if clip_sample is None else clip_sample
    bound = schedule.clip_range
    abar = schedule.alphas_cumprod.tolist()
    coeffs = []  # per step: k, eq. 34's floats, √ᾱ_{k'}, the ε̂ weight, σ (None: no draw)
    for i, step in enumerate(steps):
        ab = abar[step]
        ab_prev = abar[steps[i + 1]] if i + 1 < len(steps) else 1.0
        sigma2 = eta**2 * (1 - ab_prev) / (1 - ab) * (1 - ab / ab_prev)
        coeffs.append((step, -((1 - ab) ** 0.5), ab**-0.5, ab_prev**0.5,
                       max(1 - ab_prev - sigma2, 0.0) ** 0.5,
                       sigma2**0.5 if eta > 0 and i + 1 < len(steps) else None))

    def loop(denoise: Denoiser, x: Tensor, noise: Noise | None) -> Tensor:
        batch = x.shape[0] if x.ndim else 1
        for i, (step, c_eps, c_x0, c_prev, c_dir, sigma) in enumerate(coeffs):
            k = torch.full((batch,), step, dtype=torch.long, device=x.device)
            eps = denoise(x, k)
            x0 = torch.add(x, eps, alpha=c_eps).mul_(c_x0)  # eq. 34
            if clip:
                x0 = x0.clamp(-bound, bound)
            x = torch.add(x0 * c_prev, eps, alpha=c_dir)
            if sigma is not None:
                x = torch.add(x, noise(i), alpha=sigma)
        return x

    return loop


def ddim_sample(
    denoise: Denoiser,
    shape: Sequence[int],
    schedule: NoiseSchedule,
    num_inference_steps: int | None = None,
    *,
    eta: float = 0.0,
    generator: torch.Generator | None = None,
    x_init: Tensor | None = None,
    clip_sample: bool | None = None,
    grad: bool = False,
    dtype: torch.dtype | None = None,
) -> Tensor:
    """DDIM sampling (Song et al.) over ``num_inference_steps`` of the train schedule.

    x^{k'} = √ᾱ_{k'} x̂⁰ + √(1 − ᾱ_{k'} − σ²) ε̂ + σ z, with k' the previous step
    of the sub-sequence (ᾱ = 1 past the end) and σ = η·√β̃. With ``eta=0`` the
    step is the deterministic probability-flow update; with all K steps and
    ``eta=1`` it is DDPM with fixed-small variance.

    Example:
        >>> import torch
        >>> sched = NoiseSchedule(100)
        >>> x = ddim_sample(lambda x, k: torch.zeros_like(x), (2, 3), sched, 5,
        ...                 generator=torch.Generator().manual_seed(0))
        >>> x.shape
        torch.Size([2, 3])
    """
    loop = ddim_loop(schedule, num_inference_steps, eta=eta, clip_sample=clip_sample)
    with contextlib.nullcontext() if grad else torch.no_grad():
        x = initial_noise(shape, schedule, x_init, generator, dtype)
        return loop(denoise, x, lambda i: _randn(x.shape, x, generator))


@dataclass
class SamplerConfig:
    """Which reverse process a module runs at inference.

    Args:
        kind: ``"ddpm"`` (all K steps) or ``"ddim"``.
        num_inference_steps: DDIM steps (ignored by DDPM); ``None`` = K.
        eta: DDIM stochasticity.
        clip_sample: override the schedule's clipping.

    >>> SamplerConfig("ddim", 5).kind
    'ddim'
    """

    kind: str = "ddpm"
    num_inference_steps: int | None = None
    eta: float = 0.0
    clip_sample: bool | None = None

    def __post_init__(self) -> None:
        if self.kind not in ("ddpm", "ddim"):
            raise ValueError(f"sampler kind must be 'ddpm' or 'ddim', got {self.kind!r}")


def sampler_loop(
    schedule: NoiseSchedule, config: SamplerConfig | None = None,
) -> Callable[[Denoiser, Tensor, Noise | None], Tensor]:
    """The reverse chain ``config`` names (DDPM by default) as ``loop(denoise, x_K, noise)``
    (:func:`ddpm_loop`, :func:`ddim_loop`).

    >>> import torch
    >>> loop = sampler_loop(NoiseSchedule(4), SamplerConfig("ddim", 2))
    >>> loop(lambda x, k: torch.zeros_like(x), torch.ones(1, 2), None).shape
    torch.Size([1, 2])
    """
    config = config or SamplerConfig()
    if config.kind == "ddim":
        return ddim_loop(schedule, config.num_inference_steps, eta=config.eta,
                         clip_sample=config.clip_sample)
    return ddpm_loop(schedule, clip_sample=config.clip_sample)


def chain_steps(schedule: NoiseSchedule, config: SamplerConfig | None = None) -> list[int]:
    """The diffusion steps ``config``'s chain queries the ε-network at, noisiest first: all K
    for DDPM, :func:`ddim_timesteps` for DDIM.

    >>> chain_steps(NoiseSchedule(10), SamplerConfig("ddim", 5))
    [8, 6, 4, 2, 0]
    """
    config = config or SamplerConfig()
    K = schedule.num_steps
    if config.kind == "ddim":
        return ddim_timesteps(K, config.num_inference_steps or K)
    return list(range(K - 1, -1, -1))


def noise_draws(schedule: NoiseSchedule, config: SamplerConfig | None = None) -> int:
    """How many N(0, I) draws :func:`sampler_loop`'s chain takes after x^K (its ``noise(i)``
    for ``i`` in ``range(n)``): K − 1 for DDPM, none for DDIM with ``eta = 0``.

    >>> noise_draws(NoiseSchedule(10)), noise_draws(NoiseSchedule(10), SamplerConfig("ddim", 5))
    (9, 0)
    """
    config = config or SamplerConfig()
    if config.kind == "ddim" and config.eta <= 0:
        return 0
    return len(chain_steps(schedule, config)) - 1


def sample(
    denoise: Denoiser,
    shape: Sequence[int],
    schedule: NoiseSchedule,
    config: SamplerConfig | None = None,
    *,
    generator: torch.Generator | None = None,
    x_init: Tensor | None = None,
    grad: bool = False,
    dtype: torch.dtype | None = None,
) -> Tensor:
    """Run the sampler named by ``config`` (DDPM by default).

    >>> import torch
    >>> sample(lambda x, k: torch.zeros_like(x), (1, 2), NoiseSchedule(4)).shape
    torch.Size([1, 2])
    """
    config = config or SamplerConfig()
    if config.kind == "ddim":
        return ddim_sample(
            denoise, shape, schedule, config.num_inference_steps, eta=config.eta,
            generator=generator, x_init=x_init, clip_sample=config.clip_sample, grad=grad,
            dtype=dtype,
        )
    return ddpm_sample(
        denoise, shape, schedule, generator=generator, x_init=x_init,
        clip_sample=config.clip_sample, grad=grad, dtype=dtype,
    )
