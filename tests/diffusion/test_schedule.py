"""The schedule against float64 formulas written out from the paper and Ho et al."""

import math

import pytest
import torch

from torchrl_hdp.diffusion import NoiseSchedule, betas_for


def _cos_abar(t: float) -> float:
    # Nichol & Dhariwal, eq. 17: f(t) = cos²((t/T + s)/(1 + s) · π/2), s = 0.008
    return math.cos((t + 0.008) / 1.008 * math.pi / 2) ** 2


@pytest.mark.parametrize("K", [10, 100])
def test_squared_cosine_alpha_bar_matches_closed_form(K):
    sched = NoiseSchedule(K).double()
    for k in range(K):
        expected = _cos_abar((k + 1) / K) / _cos_abar(0.0)
        if 1 - _cos_abar((k + 1) / K) / _cos_abar(k / K) > 0.999:
            break  # beyond the β cap the closed form no longer applies
        assert sched.alphas_cumprod[k].item() == pytest.approx(expected, rel=1e-9)


def test_linear_betas_and_products():
    sched = NoiseSchedule(5, "linear", 0.1, 0.5).double()
    betas = [0.1, 0.2, 0.3, 0.4, 0.5]
    abar = 1.0
    for k, b in enumerate(betas):
        abar *= 1 - b
        assert sched.betas[k].item() == pytest.approx(b)
        assert sched.alphas_cumprod[k].item() == pytest.approx(abar)


def test_unknown_schedule_raises():
    with pytest.raises(ValueError, match="unknown beta schedule 'sigmoid'"):
        betas_for("sigmoid", 10)


def test_buffers_follow_dtype_and_state_dict():
    sched = NoiseSchedule(10)
    assert sched.alphas_cumprod.dtype == torch.float64
    assert sched.float().alphas_cumprod.dtype == torch.float32
    x = torch.zeros(2, 3, dtype=torch.float32)
    assert sched.add_noise(x, torch.tensor([1, 2]), x).dtype == torch.float32
    assert set(sched.state_dict()) == {"betas", "alphas", "alphas_cumprod"}


def test_add_noise_per_sample_timestep_matches_eq32():
    torch.manual_seed(0)
    sched = NoiseSchedule(100).double()
    x0 = torch.randn(6, 4, 3, dtype=torch.float64)
    eps = torch.randn_like(x0)
    k = torch.tensor([0, 5, 17, 50, 98, 99])
    out = sched.add_noise(x0, k, eps)
    for i in range(6):
        abar = sched.alphas_cumprod[k[i]].item()
        ref = math.sqrt(abar) * x0[i] + math.sqrt(1 - abar) * eps[i]
        torch.testing.assert_close(out[i], ref, rtol=0, atol=1e-12)


def test_oneshot_inverse_recovers_x0_exactly_in_float64():
    # eq. 32 forward, then eq. 34 / 47 inverse with the true noise: x0 back
    torch.manual_seed(1)
    sched = NoiseSchedule(100).double()
    x0 = torch.randn(32, 16, 2, dtype=torch.float64)
    eps = torch.randn_like(x0)
    k = torch.randint(0, 100, (32,))
    x0_hat = sched.predict_x0(sched.add_noise(x0, k, eps), k, eps)
    torch.testing.assert_close(x0_hat, x0, rtol=0, atol=1e-8)


def test_predict_x0_is_differentiable_in_eps():
    sched = NoiseSchedule(10).double()
    eps = torch.randn(3, 2, dtype=torch.float64, requires_grad=True)
    xk = torch.randn(3, 2, dtype=torch.float64)
    k = torch.tensor([0, 4, 9])
    sched.predict_x0(xk, k, eps).sum().backward()
    expected = -((1 - sched.alphas_cumprod[k]) / sched.alphas_cumprod[k]).sqrt()
    torch.testing.assert_close(eps.grad, expected[:, None].expand(3, 2))


def test_posterior_mean_equals_eq33_and_variance_fixed_small():
    torch.manual_seed(2)
    sched = NoiseSchedule(100).double()
    xk = torch.randn(5, 7, dtype=torch.float64)
    eps = torch.randn_like(xk)
    for step in [1, 10, 50, 99]:
        k = torch.full((5,), step)
        x0 = sched.predict_x0(xk, k, eps)
        mean, var = sched.posterior_mean_variance(x0, xk, k)
        alpha = 1 - sched.betas[step].item()
        abar = sched.alphas_cumprod[step].item()
        abar_prev = sched.alphas_cumprod[step - 1].item()
        eq33 = (xk - (1 - alpha) / math.sqrt(1 - abar) * eps) / math.sqrt(alpha)
        torch.testing.assert_close(mean, eq33, rtol=0, atol=1e-10)
        beta_tilde = (1 - abar_prev) / (1 - abar) * (1 - alpha)
        assert var.flatten()[0].item() == pytest.approx(beta_tilde, rel=1e-12)


def test_timestep_out_of_range_is_named():
    sched = NoiseSchedule(10)
    with pytest.raises(ValueError, match=r"timestep k must lie in \[0, 9\]"):
        sched.add_noise(torch.zeros(2, 1), torch.tensor([3, 10]), torch.zeros(2, 1))
