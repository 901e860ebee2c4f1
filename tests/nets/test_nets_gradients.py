import pytest
import torch
from torch import nn

from torchrl_hdp.nets import (
    ConditionalUnet1D,
    CriticMLP,
    DenoisingMLP,
    PointNet2Encoder,
    PointNetBN,
    PointNetEncoder,
)


def _case(name):
    torch.manual_seed(0)
    pts = torch.rand(4, 32, 6) * 0.2
    if name == "unet":
        net = ConditionalUnet1D(3, 5, 16, (16, 32), kernel_size=3, n_groups=4, n_res_blocks=2)
        return net, lambda: net(torch.randn(4, 8, 3), torch.randint(0, 10, (4,)), torch.randn(4, 5))
    if name == "denoising_mlp":
        net = DenoisingMLP(3, 5, (16, 16), step_embed_dim=8)
        return net, lambda: net(torch.randn(4, 3), torch.randint(0, 100, (4,)), torch.randn(4, 5))
    if name == "critic_mlp":
        net = CriticMLP(7, (16, 8))
        return net, lambda: net(torch.randn(4, 7))
    if name == "pointnet_hdp":
        net = PointNetEncoder(6, (16, 32), out_dim=8)
        return net, lambda: net(pts)
    if name in ("pointnet", "pointnet_nobn"):
        net = PointNetBN(6, out_dim=8, use_bn=name == "pointnet", channels=(8, 16))
        with torch.no_grad():
            # identity init zeroes the T-nets' last weights, which would zero the
            # gradient of every earlier T-net layer: move them off zero first
            net.input_tnet.out.weight.normal_(0, 0.01)
            net.feature_tnet.out.weight.normal_(0, 0.01)
        return net, lambda: net(pts)
    net = PointNet2Encoder(
        6, 8, (8, 4), (0.1, 0.2), (4, 4), ((8,), (8,), (8,)), use_bn=name == "pointnet2"
    )
    return net, lambda: net(pts)


@pytest.mark.parametrize(
    "name",
    [
        "unet",
        "denoising_mlp",
        "critic_mlp",
        "pointnet_hdp",
        "pointnet",
        "pointnet_nobn",
        "pointnet2",
        "pointnet2_nobn",
    ],
)
def test_gradient_reaches_every_parameter(name):
    net, run = _case(name)
    net.train()
    out = run()
    # a random projection, so no parameter escapes through a symmetric loss
    (out * torch.randn_like(out)).sum().backward()
    for pname, p in net.named_parameters():
        assert p.grad is not None, pname
        assert p.grad.abs().sum() > 0, pname
    assert sum(isinstance(m, nn.Module) for m in net.modules()) > 1
