import pytest
import torch
from torch import nn

from torchrl_hdp.nets import ConditionalResidualBlock1D, ConditionalUnet1D


def small_unet(**kw) -> ConditionalUnet1D:
    torch.manual_seed(0)
    cfg = dict(
        input_dim=3,
        global_cond_dim=5,
        diffusion_step_embed_dim=16,
        down_dims=(16, 32, 64),
        kernel_size=3,
        n_groups=4,
    )
    cfg.update(kw)
    return ConditionalUnet1D(**cfg)


@pytest.mark.parametrize("T", [8, 16, 32])
@pytest.mark.parametrize("B", [1, 3])
@pytest.mark.parametrize("n_res_blocks", [1, 2])
def test_output_shape(T, B, n_res_blocks):
    net = small_unet(n_res_blocks=n_res_blocks)
    x = torch.randn(B, T, 3)
    out = net(x, torch.randint(0, 10, (B,)), torch.randn(B, 5))
    assert out.shape == (B, T, 3)
    assert torch.isfinite(out).all()


def test_timestep_forms_agree():
    net = small_unet()
    x, c = torch.randn(2, 8, 3), torch.randn(2, 5)
    ref = net(x, torch.tensor([4, 4]), c)
    torch.testing.assert_close(net(x, 4, c), ref)
    torch.testing.assert_close(net(x, torch.tensor(4), c), ref)
    torch.testing.assert_close(net(x, torch.tensor([4.0, 4.0]), c), ref)


def test_horizon_error_message():
    net = ConditionalUnet1D(10, 8, down_dims=(128, 256, 512))
    msg = "horizon T=15 must be divisible by 4 (2 down-samplings for down_dims=(128, 256, 512))"
    with pytest.raises(ValueError) as e:
        net.check_horizon(15)
    assert str(e.value) == msg
    with pytest.raises(ValueError, match=r"horizon T=15 must be divisible by 4"):
        net(torch.randn(1, 15, 10), 0, torch.randn(1, 8))
    net.check_horizon(16)  # fine


def test_input_dim_errors():
    net = small_unet()
    with pytest.raises(ValueError, match=r"input_dim=3.*got \(2, 8, 4\)"):
        net(torch.randn(2, 8, 4), 0, torch.randn(2, 5))
    with pytest.raises(ValueError, match=r"global_cond_dim=5.*got \(2, 6\)"):
        net(torch.randn(2, 8, 3), 0, torch.randn(2, 6))


def test_output_depends_on_cond_and_timestep():
    net = small_unet()
    torch.manual_seed(1)
    x, c = torch.randn(2, 16, 3), torch.randn(2, 5)
    out = net(x, 3, c)
    assert not torch.allclose(out, net(x, 3, c + 1.0), atol=1e-4)
    assert not torch.allclose(out, net(x, 7, c), atol=1e-4)
    # and it is a function of its inputs: the same call is reproducible
    torch.testing.assert_close(out, net(x, 3, c))


def test_n_res_blocks_layout():
    for n in (1, 2):
        net = small_unet(n_res_blocks=n)
        assert all(len(level["blocks"]) == n for level in net.down_modules)
        assert len(net.mid_modules) == n
        assert all(len(level["blocks"]) == n for level in net.up_modules)
        # as many up-samplings as down-samplings
        n_down = sum(isinstance(m, nn.Conv1d) and m.stride == (2,) for m in net.modules())
        n_up = sum(isinstance(m, nn.ConvTranspose1d) for m in net.modules())
        assert n_down == n_up == 2


def test_film_scale_and_bias_by_hand():
    torch.manual_seed(0)
    block = ConditionalResidualBlock1D(4, 8, cond_dim=3, kernel_size=3, n_groups=2)
    scale = torch.linspace(0.5, 2.0, 8)
    bias = torch.linspace(-1.0, 1.0, 8)
    lin = block.cond_encoder[1]
    with torch.no_grad():
        # weights: scale_j = s_j + cond_0 (after Mish), bias_j = b_j
        lin.weight.zero_()
        lin.weight[:8, 0] = 1.0
        lin.bias.copy_(torch.cat([scale, bias]))
    x = torch.randn(2, 4, 6)
    cond = torch.tensor([[0.0, 5.0, -3.0], [1.0, 2.0, 0.0]])
    mish0 = nn.functional.mish(cond[:, 0])  # Mish(0) = 0, Mish(1) = 0.865
    s = scale[None, :, None] + mish0[:, None, None]
    h = block.blocks[0](x)
    expected = block.blocks[1](s * h + bias[None, :, None]) + block.residual_conv(x)
    torch.testing.assert_close(block(x, cond), expected)
    # the residual is a 1x1 conv because channels change
    assert isinstance(block.residual_conv, nn.Conv1d)
    assert block.residual_conv.kernel_size == (1,)


def test_film_bias_only():
    torch.manual_seed(0)
    block = ConditionalResidualBlock1D(8, 8, 3, kernel_size=3, n_groups=2, cond_predict_scale=False)
    assert isinstance(block.residual_conv, nn.Identity)
    assert block.cond_encoder[1].out_features == 8
    x, cond = torch.randn(2, 8, 5), torch.randn(2, 3)
    bias = block.cond_encoder(cond)[..., None]
    expected = block.blocks[1](block.blocks[0](x) + bias) + x
    torch.testing.assert_close(block(x, cond), expected)


def _ncw_reference(net: ConditionalUnet1D, x, k, g):
    """The formulation the channels-last forward replaced: the blocks' own (B, C, T) forward."""
    layout, net.layout = net.layout, "ncw"
    try:
        return net(x, k, g)
    finally:
        net.layout = layout


@pytest.mark.parametrize("down_dims, n_res_blocks, scale",
                         [((8,), 1, True), ((8, 16), 2, True), ((8, 16, 16), 1, False)])
def test_channels_last_forward_equals_the_ncw_blocks_with_gradients(down_dims, n_res_blocks,
                                                                    scale):
    """float64: the time-major (channels-last 2-D) forward and the (B, C, T) module forward
    agree on outputs and on every gradient (input and parameters) to rounding."""
    torch.manual_seed(0)
    net = ConditionalUnet1D(3, 6, 16, down_dims, n_groups=4, n_res_blocks=n_res_blocks,
                            cond_predict_scale=scale, layout="channels_last").double()
    x = torch.randn(5, 8, 3, dtype=torch.float64, requires_grad=True)
    k, g = torch.randint(0, 10, (5,)), torch.randn(5, 6, dtype=torch.float64)
    weights = torch.randn(5, 8, 3, dtype=torch.float64)  # a loss that weighs every output

    def grads(fn):
        net.zero_grad()
        x.grad = None
        y = fn(net, x, k, g)
        (y * weights).sum().backward()
        return [y.detach(), x.grad.clone()] + [p.grad.clone() for p in net.parameters()]

    ours = grads(lambda n, *a: n(*a))
    ref = grads(_ncw_reference)
    assert ours[0].shape == (5, 8, 3)
    for a, b in zip(ours, ref, strict=True):
        torch.testing.assert_close(a, b, atol=1e-10, rtol=1e-10)


def test_layout_auto_and_bad_layout():
    net = ConditionalUnet1D(2, 0, 16, (8,), n_groups=4)
    assert net.layout == "auto"
    x = torch.randn(2, 4, 2)
    torch.testing.assert_close(net(x, 1), _ncw_reference(net, x, 1, None), atol=1e-6, rtol=1e-5)
    with pytest.raises(ValueError, match=r"layout must be one of \('auto', 'channels_last', "
                                         r"'ncw'\), got 'nwc'"):
        ConditionalUnet1D(2, 0, layout="nwc")


@pytest.mark.parametrize("k, bias, T", [(1, True, 4), (3, True, 7), (5, False, 16), (5, True, 2)])
def test_window_gemm_is_conv1d_with_gradients(k, bias, T):
    """float64: the GEMM over time windows is torch's Conv1d (zero padding k // 2), and so are
    its gradients for the input, the weight and the bias."""
    from torchrl_hdp.nets.unet1d_blocks import to_cl, window_gemm

    torch.manual_seed(0)
    conv = nn.Conv1d(6, 5, k, padding=k // 2, bias=bias).double()
    x = torch.randn(3, 6, T, dtype=torch.float64, requires_grad=True)
    w_out = torch.randn(3, 5, T, dtype=torch.float64)

    def grads(fn):
        conv.zero_grad()
        x.grad = None
        y = fn()
        (y * w_out).sum().backward()
        return [y.detach(), x.grad.clone()] + [p.grad.clone() for p in conv.parameters()]

    ours = grads(lambda: window_gemm(to_cl(x), conv.weight, conv.bias, k // 2).squeeze(2))
    ref = grads(lambda: conv(x))
    for a, b in zip(ours, ref, strict=True):
        torch.testing.assert_close(a, b, atol=1e-12, rtol=1e-12)


def test_unet_with_every_conv_as_window_gemm_equals_the_ncw_blocks(monkeypatch):
    """The channels-last forward with each stride-1 convolution as a GEMM (forced) and with
    none (forced) agree with the (B, C, T) blocks, outputs and gradients, in float64."""
    from torchrl_hdp.nets import unet1d_blocks

    torch.manual_seed(0)
    net = ConditionalUnet1D(3, 6, 16, (8, 16, 32), kernel_size=5, n_groups=4,
                            layout="channels_last").double()
    x = torch.randn(4, 16, 3, dtype=torch.float64, requires_grad=True)
    k, g = torch.randint(0, 10, (4,)), torch.randn(4, 6, dtype=torch.float64)

    def grads(fn):
        net.zero_grad()
        x.grad = None
        y = fn()
        y.pow(2).sum().backward()
        return [y.detach(), x.grad.clone()] + [p.grad.clone() for p in net.parameters()]

    ref = grads(lambda: _ncw_reference(net, x, k, g))
    calls = []
    for force in (True, False):
        monkeypatch.setattr(unet1d_blocks, "gemm_wins",
                            lambda *a, force=force: calls.append(a) or force)
        for a, b in zip(grads(lambda: net(x, k, g)), ref, strict=True):
            torch.testing.assert_close(a, b, atol=1e-10, rtol=1e-10)
    # every stride-1 Conv1d of the net was asked, in both passes
    n_convs = sum(isinstance(m, nn.Conv1d) and m.stride == (1,) for m in net.modules())
    assert len(calls) == 2 * n_convs and n_convs > 10


def test_window_gradients_by_gradcheck_and_twice():
    """The windows' hand-written backward: gradcheck (float64), and a second derivative."""
    from torchrl_hdp.nets.unet1d_blocks import _Windows

    torch.manual_seed(0)
    x = torch.randn(2, 5, 3, dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradcheck(lambda v: _Windows.apply(v, 3, 1), (x,))
    assert torch.autograd.gradgradcheck(lambda v: _Windows.apply(v, 5, 2), (x,))
    # row (b, t) holds x[b, t - 2 .. t + 2], zeros outside: by hand for one row
    w = _Windows.apply(x, 5, 2).view(2, 5, 5, 3)
    torch.testing.assert_close(w[1, 0, 2:], x[1, :3])
    assert not w[1, 0, :2].any()
