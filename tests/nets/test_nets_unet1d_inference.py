"""The UNet's sampling-loop form (ConditionalUnet1D.prepare) against its own forward.

The reference is the module's ``forward`` (nn.Conv1d / ConvTranspose1d / GroupNorm / Linear), in
float64, so agreement to 1e-10 means the same function, not just a close one.
"""

import ast
from pathlib import Path

import pytest
import torch

import torchrl_hdp.nets
from torchrl_hdp.nets import ConditionalUnet1D

F64 = torch.float64


def unet(**kw) -> ConditionalUnet1D:
    torch.manual_seed(0)
    cfg = dict(input_dim=3, global_cond_dim=5, diffusion_step_embed_dim=16,
               down_dims=(16, 32, 64), n_groups=4)
    cfg.update(kw)
    return ConditionalUnet1D(**cfg).double()


@pytest.mark.parametrize("kw", [
    {}, {"n_res_blocks": 2}, {"cond_predict_scale": False}, {"kernel_size": 3},
    {"down_dims": (8,)}, {"global_cond_dim": 0},
], ids=lambda kw: ",".join(f"{k}={v}" for k, v in kw.items()) or "default")
@pytest.mark.parametrize("B,T", [(1, 16), (3, 8)])
def test_prepared_equals_forward(kw, B, T):
    net = unet(**kw)
    g = torch.randn(B, net.global_cond_dim, dtype=F64) if net.global_cond_dim else None
    x = torch.randn(B, T, 3, dtype=F64)
    steps = [9, 5, 0]
    fn = net.prepare(g, steps, num_steps=10)
    for k in steps:
        kk = torch.tensor([k, 0, 9][:B]) if B > 1 else torch.tensor([k])
        torch.testing.assert_close(fn(x, kk), net(x, kk, g), rtol=1e-10, atol=1e-10)
    # one step for the whole batch (what the samplers pass) broadcasts
    torch.testing.assert_close(fn(x, torch.tensor(5)), net(x, torch.full((B,), 5), g),
                               rtol=1e-10, atol=1e-10)


def test_prepared_gradients_equal_forward():
    """Differentiable: the iterative-denoising ablation backpropagates through it."""
    net = unet()
    g = torch.randn(2, 5, dtype=F64, requires_grad=True)
    x = torch.randn(2, 16, 3, dtype=F64, requires_grad=True)
    k = torch.tensor([3, 7])
    params = [g, x, *net.parameters()]
    ref = torch.autograd.grad((net(x, k, g) ** 2).sum(), params)
    got = torch.autograd.grad((net.prepare(g, [3, 7], 10)(x, k) ** 2).sum(), params)
    for a, b in zip(got, ref):
        torch.testing.assert_close(a, b, rtol=1e-9, atol=1e-10)


def test_actor_sampling_uses_prepared_unet_and_matches_plain_loop():
    """Actor.sample_from (through prepare) equals a DDPM loop calling forward, same noise."""
    from tensordict import TensorDict

    from torchrl_hdp import Actor
    from torchrl_hdp.diffusion import ddpm_sample

    torch.manual_seed(0)
    actor = Actor(5, 2, 3, 2, 16, down_dims=(16, 32), num_diffusion_steps=10).double()
    td = TensorDict(observation=torch.randn(3, 2, 5, dtype=F64),
                    objective_contact=torch.randn(3, 3, dtype=F64), batch_size=[3])
    _, cond = actor.condition_from(td)
    x_init = torch.randn(3, 16, 2, dtype=F64)
    actor.generator = torch.Generator().manual_seed(1)
    _, got = actor.sample_from(td, x_init=x_init.clone())
    ref = ddpm_sample(lambda x, k: actor.denoiser(x, k, cond), (3, 16, 2), actor.schedule,
                      generator=torch.Generator().manual_seed(1), x_init=x_init.clone())
    torch.testing.assert_close(got, ref, rtol=1e-10, atol=1e-10)


def test_prepare_errors():
    net = unet()
    with pytest.raises(ValueError, match=r"global_cond of shape \(B, 5\) is required"):
        net.prepare(None, [0], 10)
    with pytest.raises(ValueError, match=r"global_cond of shape \(B, 5\).*\(2, 4\)"):
        net.prepare(torch.randn(2, 4, dtype=F64), [0], 10)
    with pytest.raises(ValueError, match=r"steps must lie in \[0, 10\)"):
        net.prepare(torch.randn(2, 5, dtype=F64), [10], 10)
    fn = net.prepare(torch.randn(2, 5, dtype=F64), [0], 10)
    with pytest.raises(ValueError, match="horizon T=6 must be divisible by 4"):
        fn(torch.randn(2, 6, 3, dtype=F64), torch.tensor(0))


def test_the_sampling_form_never_imports_the_unet():
    """unet1d imports unet1d_inference (``prepare``); the reverse, even under TYPE_CHECKING or
    inside a function, would make the two a cycle. Both share the blocks' module instead."""
    nets = Path(torchrl_hdp.nets.__file__).parent

    def imported(name: str) -> set[str]:
        tree = ast.parse((nets / f"{name}.py").read_text())
        return {n.module for n in ast.walk(tree) if isinstance(n, ast.ImportFrom) and n.module} | {
            a.name for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names}

    assert "torchrl_hdp.nets.unet1d_inference" in imported("unet1d")
    assert "torchrl_hdp.nets.unet1d" not in imported("unet1d_inference")
    assert not {"torchrl_hdp.nets.unet1d", "torchrl_hdp.nets.unet1d_inference"} & imported(
        "unet1d_blocks")
