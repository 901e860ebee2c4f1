"""nets.activations.mish: Mish and its derivative from one exponential, checked against torch's
own kernel (the definition x·tanh(softplus(x))) in float64, at the edges, and by gradcheck."""

import torch
import torch.nn.functional as F

from torchrl_hdp.nets.activations import MIN_NUMEL, Mish, mish


def _big(values: torch.Tensor) -> torch.Tensor:
    """``values`` repeated past MIN_NUMEL, so mish takes the one-exponential path."""
    reps = MIN_NUMEL // values.numel() + 1
    return values.repeat(reps).clone().requires_grad_()


def test_values_and_gradients_equal_the_definition_in_float64():
    x = _big(torch.linspace(-40, 40, 801, dtype=torch.float64))
    y = mish(x)
    ref = x * torch.tanh(F.softplus(x))  # the definition, term by term
    torch.testing.assert_close(y, ref, atol=1e-12, rtol=1e-12)
    (g,) = torch.autograd.grad(y.sum(), x)
    (g_ref,) = torch.autograd.grad(F.mish(x).sum(), x)
    torch.testing.assert_close(g, g_ref, atol=1e-12, rtol=1e-12)


def test_edges_overflow_and_non_finite_inputs():
    x = _big(torch.tensor([-1e4, -200.0, -20.0, 0.0, 19.9, 20.0, 20.1, 88.0, 1e4,
                           float("inf"), float("-inf"), float("nan")]))
    y = mish(x)
    ref = F.mish(x)
    same = torch.isnan(ref) == torch.isnan(y)
    assert bool(same.all())
    finite = ~torch.isnan(ref)
    torch.testing.assert_close(y[finite], ref[finite], atol=1e-6, rtol=1e-6)
    (g,) = torch.autograd.grad(y[finite].sum(), x)
    (g_ref,) = torch.autograd.grad(F.mish(x)[finite].sum(), x)
    ok = torch.isfinite(g_ref)
    torch.testing.assert_close(g[ok], g_ref[ok], atol=1e-6, rtol=1e-6)  # 1 above ~20, ~0 below


def test_gradcheck_and_layout():
    x = _big(torch.randn(64, dtype=torch.float64) * 4)
    assert torch.autograd.gradcheck(mish, (x,))
    cl = torch.randn(64, 16, 1, 8).contiguous(memory_format=torch.channels_last)
    out = Mish()(cl)
    assert out.is_contiguous(memory_format=torch.channels_last)
    torch.testing.assert_close(out, F.mish(cl), atol=1e-6, rtol=1e-6)


def test_small_tensors_take_torchs_kernel():
    x = torch.randn(MIN_NUMEL - 1)
    assert torch.equal(mish(x), F.mish(x))  # the fused kernel itself: bit for bit
    assert isinstance(Mish(), torch.nn.Mish) and repr(Mish()) == "Mish()"


def test_under_vmap_as_the_twin_critics_run():
    """torch.func.vmap over stacked inputs (TorchRL's twin critics) with gradients through it."""
    x = (torch.randn(2, MIN_NUMEL + 8, dtype=torch.float64) * 3).requires_grad_()
    y = torch.func.vmap(mish)(x)
    torch.testing.assert_close(y, F.mish(x), atol=1e-12, rtol=1e-12)
    (g,) = torch.autograd.grad(y.sum(), x)
    (g_ref,) = torch.autograd.grad(F.mish(x).sum(), x)
    torch.testing.assert_close(g, g_ref, atol=1e-12, rtol=1e-12)
