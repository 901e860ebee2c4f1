import pytest
import torch
from torch import nn

from torchrl_hdp.nets import MLP, CriticMLP, DenoisingMLP


def test_mlp_structure_and_shape():
    net = MLP(6, 2, (16, 8), activation=nn.ReLU)
    linears = [m for m in net if isinstance(m, nn.Linear)]
    assert [(m.in_features, m.out_features) for m in linears] == [(6, 16), (16, 8), (8, 2)]
    assert isinstance(net[-1], nn.Linear)  # no activation on the output
    assert net(torch.randn(4, 6)).shape == (4, 2)
    with pytest.raises(ValueError, match=r"\(\.\.\., 6\)"):
        net(torch.randn(4, 5))


def test_critic_mlp():
    torch.manual_seed(0)
    q = CriticMLP(20)
    assert q(torch.randn(7, 20)).shape == (7, 1)
    widths = [m.out_features for m in q if isinstance(m, nn.Linear)]
    assert widths == [512, 256, 128, 1]
    assert any(isinstance(m, nn.Mish) for m in q)


@pytest.mark.parametrize("step_mlp", [True, False])
def test_denoising_mlp(step_mlp):
    torch.manual_seed(0)
    net = DenoisingMLP(3, 5, hidden_dims=(32, 16), step_embed_dim=8, step_mlp=step_mlp)
    x, c = torch.randn(4, 3), torch.randn(4, 5)
    out = net(x, torch.randint(0, 100, (4,)), c)
    assert out.shape == (4, 3)
    torch.testing.assert_close(net(x, 7, c), net(x, torch.full((4,), 7), c))
    assert not torch.allclose(net(x, 7, c), net(x, 50, c))
    assert not torch.allclose(net(x, 7, c), net(x, 7, c + 1))
    assert net.mlp[0].in_features == 8 + 5 + 3


def test_denoising_mlp_shape_errors():
    net = DenoisingMLP(3, 5, hidden_dims=(8,), step_embed_dim=8)
    with pytest.raises(ValueError, match=r"x_dim=3"):
        net(torch.randn(2, 4), 0, torch.randn(2, 5))
    with pytest.raises(ValueError, match=r"cond_dim=5.*got \(2, 6\)"):
        net(torch.randn(2, 3), 0, torch.randn(2, 6))


@pytest.mark.parametrize("step_mlp", [True, False])
def test_denoising_mlp_prepare_equals_forward(step_mlp):
    """The split first layer gives forward's ε̂ at every visited step (float64, tight)."""
    torch.manual_seed(0)
    net = DenoisingMLP(3, 7, hidden_dims=(32, 16), step_embed_dim=8, step_mlp=step_mlp).double()
    cond, x = torch.randn(4, 7, dtype=torch.float64), torch.randn(4, 3, dtype=torch.float64)
    steps = [9, 6, 3, 0]
    fn = net.prepare(cond, steps, num_steps=10)
    for k in steps:
        kk = torch.full((4,), k)
        torch.testing.assert_close(fn(x, kk), net(x, kk, cond), rtol=1e-12, atol=1e-12)
    with pytest.raises(ValueError, match="cond must have shape"):
        net.prepare(torch.randn(4, 6), steps, num_steps=10)


def test_guider_sampling_uses_prepared_denoiser_and_matches_plain_loop():
    """Guider.sample_from (prepared) equals a plain DDPM loop calling forward, same noise."""
    from tensordict import TensorDict

    from torchrl_hdp import Guider
    from torchrl_hdp.diffusion import ddpm_sample

    torch.manual_seed(0)
    guider = Guider(5, 3, hidden_dims=(32,), num_diffusion_steps=20).double()
    td = TensorDict(observation=torch.randn(3, 2, 5, dtype=torch.float64), batch_size=[3])
    _, cond = guider.condition_from(td)
    x_init = torch.randn(3, 3, dtype=torch.float64)
    g1, g2 = torch.Generator().manual_seed(1), torch.Generator().manual_seed(1)
    guider.generator = g1
    _, got = guider.sample_from(td, x_init=x_init.clone())
    ref = ddpm_sample(lambda x, k: guider.denoiser(x, k, cond), (3, 3), guider.schedule,
                      generator=g2, x_init=x_init.clone())
    torch.testing.assert_close(got, ref, rtol=1e-10, atol=1e-10)
