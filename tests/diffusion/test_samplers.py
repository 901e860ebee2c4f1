"""Samplers against step-by-step float64 references written from the equations."""

import math

import pytest
import torch

from torchrl_hdp.diffusion import (
    NoiseSchedule,
    SamplerConfig,
    ddim_sample,
    ddim_timesteps,
    ddpm_sample,
    sample,
)


def _linear_eps(x, k):
    # a fixed, k-dependent "network" so every step matters
    return 0.3 * x + 0.01 * k.to(x.dtype)[:, None]


def _ddpm_reference(x, noises, sched, eps_fn, clip):
    """DDPM written literally: x0 from eq. 34, posterior mean/var (Ho et al. eq. 7)."""
    K = sched.num_steps
    ab = [sched.alphas_cumprod[i].item() for i in range(K)]
    for step in range(K - 1, -1, -1):
        k = torch.full((x.shape[0],), step)
        eps = eps_fn(x, k)
        x0 = (x - math.sqrt(1 - ab[step]) * eps) / math.sqrt(ab[step])
        if clip:
            x0 = x0.clamp(-1, 1)
        abp = ab[step - 1] if step > 0 else 1.0
        beta = 1 - ab[step] / abp
        mean = (math.sqrt(abp) * beta / (1 - ab[step])) * x0 + (
            math.sqrt(1 - beta) * (1 - abp) / (1 - ab[step])
        ) * x
        if step > 0:
            x = mean + math.sqrt((1 - abp) / (1 - ab[step]) * beta) * noises[step]
        else:
            x = mean
    return x


@pytest.mark.parametrize("clip", [False, True])
def test_ddpm_matches_float64_reference_with_same_noise(clip):
    sched = NoiseSchedule(10, clip_sample=clip).double()
    g = torch.Generator().manual_seed(3)
    shape = (4, 3)
    out = ddpm_sample(_linear_eps, shape, sched, generator=g, dtype=torch.float64)
    # replay the generator's draws: x^K first, then one draw per step K-1 … 1
    g = torch.Generator().manual_seed(3)
    x = torch.randn(shape, generator=g, dtype=torch.float64)
    noises = {s: torch.randn(shape, generator=g, dtype=torch.float64) for s in range(9, 0, -1)}
    ref = _ddpm_reference(x, noises, sched, _linear_eps, clip)
    torch.testing.assert_close(out, ref, rtol=0, atol=1e-10)


def test_ddpm_without_clip_follows_eq33_mean():
    # one step of the chain from k = 5 with zero noise is eq. 33's mean
    sched = NoiseSchedule(6, clip_sample=False).double()
    x = torch.randn(2, 3, dtype=torch.float64)
    eps = torch.randn_like(x)
    k = torch.full((2,), 5)
    mean, _ = sched.posterior_mean_variance(sched.predict_x0(x, k, eps), x, k)
    a = 1 - sched.betas[5].item()
    ab = sched.alphas_cumprod[5].item()
    torch.testing.assert_close(mean, (x - (1 - a) / math.sqrt(1 - ab) * eps) / math.sqrt(a))


def test_generator_makes_sampling_reproducible_and_seed_matters():
    sched = NoiseSchedule(10)
    a = ddpm_sample(_linear_eps, (3, 2), sched, generator=torch.Generator().manual_seed(0))
    b = ddpm_sample(_linear_eps, (3, 2), sched, generator=torch.Generator().manual_seed(0))
    c = ddpm_sample(_linear_eps, (3, 2), sched, generator=torch.Generator().manual_seed(1))
    assert torch.equal(a, b)
    assert not torch.allclose(a, c)


def test_ddim_timesteps():
    assert ddim_timesteps(10, 10) == list(range(9, -1, -1))
    assert ddim_timesteps(100, 5) == [80, 60, 40, 20, 0]
    with pytest.raises(ValueError, match="num_inference_steps"):
        ddim_timesteps(10, 11)


def test_ddim_all_steps_equals_deterministic_ode_step():
    # DDIM, η = 0 (Song et al. eq. 12): x_{k-1} = √ᾱ_{k-1} x̂0 + √(1-ᾱ_{k-1}) ε̂
    sched = NoiseSchedule(20, clip_sample=False).double()
    x = torch.randn(3, 4, dtype=torch.float64, generator=torch.Generator().manual_seed(4))
    out = ddim_sample(_linear_eps, x.shape, sched, 20, x_init=x.clone())
    ab = sched.alphas_cumprod.tolist()
    for step in range(19, -1, -1):
        eps = _linear_eps(x, torch.full((3,), step))
        x0 = (x - math.sqrt(1 - ab[step]) * eps) / math.sqrt(ab[step])
        abp = ab[step - 1] if step > 0 else 1.0
        x = math.sqrt(abp) * x0 + math.sqrt(1 - abp) * eps
    torch.testing.assert_close(out, x, rtol=0, atol=1e-10)


def test_ddim_eta1_all_steps_equals_ddpm_fixed_small():
    sched = NoiseSchedule(10, clip_sample=False).double()
    a = ddim_sample(_linear_eps, (5, 2), sched, 10, eta=1.0,
                    generator=torch.Generator().manual_seed(7), dtype=torch.float64)
    b = ddpm_sample(_linear_eps, (5, 2), sched, generator=torch.Generator().manual_seed(7),
                    dtype=torch.float64)
    torch.testing.assert_close(a, b, rtol=0, atol=1e-10)


def test_ddim_few_steps_recovers_point_mass():
    # for data that are a point mass at c, the optimal ε̂ is (x - √ᾱ c)/√(1-ᾱ);
    # any deterministic sampler must land on c exactly
    sched = NoiseSchedule(100, clip_sample=False).double()
    c = torch.tensor([0.25, -0.5], dtype=torch.float64)

    def eps_opt(x, k):
        ab = sched.alphas_cumprod[k][:, None]
        return (x - ab.sqrt() * c) / (1 - ab).sqrt()

    for n in (100, 10, 5):
        out = ddim_sample(eps_opt, (4, 2), sched, n, dtype=torch.float64,
                          generator=torch.Generator().manual_seed(0))
        torch.testing.assert_close(out, c.expand(4, 2), rtol=0, atol=1e-8)
    out = ddpm_sample(eps_opt, (4, 2), sched, generator=torch.Generator().manual_seed(0),
                      dtype=torch.float64)
    torch.testing.assert_close(out, c.expand(4, 2), rtol=0, atol=1e-8)


@pytest.mark.parametrize("kind", ["ddpm", "ddim"])
def test_grad_flag_controls_the_graph(kind):
    sched = NoiseSchedule(5)
    w = torch.tensor(0.5, requires_grad=True)

    def eps(x, k):
        return w * x

    cfg = SamplerConfig(kind, 5)
    out = sample(eps, (2, 3), sched, cfg, generator=torch.Generator().manual_seed(0), grad=True)
    out.sum().backward()
    assert w.grad is not None and w.grad.abs() > 0
    out = sample(eps, (2, 3), sched, cfg, generator=torch.Generator().manual_seed(0))
    assert not out.requires_grad


def test_clipping_bounds_the_final_sample():
    sched = NoiseSchedule(10, clip_sample=True)
    out = ddpm_sample(lambda x, k: -10 * torch.ones_like(x), (8, 2), sched,
                      generator=torch.Generator().manual_seed(0))
    assert out.abs().max() <= 1.0 + 1e-6


def test_bad_sampler_kind_and_x_init_shape():
    with pytest.raises(ValueError, match="sampler kind"):
        SamplerConfig("euler")
    with pytest.raises(ValueError, match="x_init has shape"):
        ddpm_sample(_linear_eps, (2, 3), NoiseSchedule(3), x_init=torch.zeros(2, 2))
