import pytest
import torch
from torch import nn

from torchrl_hdp.nets import (
    POINT_ENCODERS,
    PointNet2Encoder,
    PointNetBN,
    PointNetEncoder,
    TNet,
    farthest_point_sample,
    group_points,
    make_point_encoder,
)

NORM_TYPES = (nn.BatchNorm1d, nn.BatchNorm2d, nn.LayerNorm, nn.GroupNorm, nn.InstanceNorm1d)


def cloud(B=2, N=64, C=6, seed=0):
    g = torch.Generator().manual_seed(seed)
    return torch.rand(B, N, C, generator=g) * 0.2


def small_pn2(**kw):
    cfg = dict(
        n_centres=(16, 8),
        radii=(0.08, 0.16),
        n_neighbours=(8, 8),
        mlps=((8, 16), (16, 16), (16, 32)),
        out_dim=12,
    )
    cfg.update(kw)
    return PointNet2Encoder(6, **cfg)


# --- the paper's encoder -----------------------------------------------------------------


def test_pointnet_hdp_shape_and_default_dims():
    torch.manual_seed(0)
    enc = PointNetEncoder(6)
    assert enc.out_dim == 256
    assert enc(cloud()).shape == (2, 256)
    widths = [m.out_features for m in enc.modules() if isinstance(m, nn.Linear)]
    assert widths == [64, 128, 256]  # no projection when out_dim == channels[-1]
    enc2 = PointNetEncoder(6, channels=(16, 32), out_dim=10)
    assert enc2(cloud()).shape == (2, 10)


def test_pointnet_hdp_has_no_normalisation_and_no_tnet():
    enc = PointNetEncoder(6)
    assert not any(isinstance(m, NORM_TYPES) for m in enc.modules())
    assert not any(isinstance(m, TNet) for m in enc.modules())
    # nothing but the shared layers, their ReLUs and containers: no transform, no norm
    allowed = (PointNetEncoder, nn.Sequential, nn.Linear, nn.ReLU, nn.Identity)
    assert all(type(m) in allowed for m in enc.modules())


def test_pointnet_hdp_permutation_invariant():
    torch.manual_seed(0)
    enc = PointNetEncoder(6)
    x = cloud(N=100)
    perm = torch.randperm(100)
    torch.testing.assert_close(enc(x[:, perm]), enc(x))
    # per-sample: each cloud gets its own permutation
    x2 = torch.stack([x[0, torch.randperm(100)], x[1, torch.randperm(100)]])
    torch.testing.assert_close(enc(x2), enc(x))


def test_pointnet_hdp_sensitive_to_pose_and_size():
    torch.manual_seed(0)
    enc = PointNetEncoder(6)
    x = cloud()
    out = enc(x)
    shift = torch.tensor([0.3, -0.2, 0.1]).repeat(2)  # same translation in both frames
    assert (enc(x + shift) - out).abs().max() > 1e-3
    assert (enc(2.0 * x) - out).abs().max() > 1e-3
    centre = x.mean(1, keepdim=True)
    assert (enc(centre + 1.5 * (x - centre)) - out).abs().max() > 1e-3


def test_max_pool_by_hand():
    enc = PointNetEncoder(in_channels=2, channels=(3,))
    lin = enc.point_mlp[0]
    with torch.no_grad():
        lin.weight.copy_(torch.tensor([[1.0, 0.0], [0.0, -1.0], [1.0, 1.0]]))
        lin.bias.copy_(torch.tensor([0.0, 1.0, -1.0]))
    pts = torch.tensor([[[1.0, 2.0], [3.0, -1.0], [-2.0, 0.5]]])
    # features per point: [x, 1 - y, x + y - 1]
    # p0: [1, -1, 2]; p1: [3, 2, 1]; p2: [-2, 0.5, -2.5] -> max [3, 2, 2]
    torch.testing.assert_close(enc(pts), torch.tensor([[3.0, 2.0, 2.0]]))


def test_pointnet_hdp_under_vmap():
    torch.manual_seed(0)
    enc = PointNetEncoder(6, channels=(8, 16))
    x = torch.stack([cloud(seed=1), cloud(seed=2)])
    torch.testing.assert_close(torch.vmap(enc)(x), torch.stack([enc(x[0]), enc(x[1])]))


# --- baselines -------------------------------------------------------------------------------


def test_pointnet_bn_structure_and_identity_tnets():
    torch.manual_seed(0)
    enc = PointNetBN(6)
    assert any(isinstance(m, nn.BatchNorm1d) for m in enc.modules())
    assert enc.feature_tnet.k == 64
    enc.eval()
    x = cloud()
    eye3 = torch.eye(3).expand(2, 3, 3)
    torch.testing.assert_close(enc.input_tnet(x.transpose(1, 2)), eye3)
    assert enc(x).shape == (2, 256)
    nobn = PointNetBN(6, use_bn=False)
    assert not any(isinstance(m, NORM_TYPES) for m in nobn.modules())
    assert nobn(x).shape == (2, 256)


def test_pointnet_bn_input_transform_acts_on_every_frame():
    enc = PointNetBN(6, use_bn=False)
    rot = torch.tensor([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]).expand(2, 3, 3)
    x = cloud()
    y = enc._transform_input(x, rot)
    torch.testing.assert_close(y[..., :3], x[..., :3] @ rot)
    torch.testing.assert_close(y[..., 3:], x[..., 3:] @ rot)


@pytest.mark.parametrize("use_bn", [True, False])
def test_pointnet_bn_permutation_invariant_eval(use_bn):
    torch.manual_seed(0)
    enc = PointNetBN(6, use_bn=use_bn)
    with torch.no_grad():  # move T-nets off the identity so they matter
        enc.input_tnet.out.weight.normal_(0, 0.01)
        enc.feature_tnet.out.weight.normal_(0, 0.01)
    enc.eval()
    x = cloud(N=50)
    perm = torch.randperm(50)
    torch.testing.assert_close(enc(x[:, perm]), enc(x), rtol=1e-4, atol=1e-5)


def fps_reference(xyz: torch.Tensor, n: int) -> list[int]:
    """Slow, obvious farthest point sampling of one cloud (N, 3)."""
    pts = xyz.tolist()
    d2 = lambda a, b: sum((p - q) ** 2 for p, q in zip(a, b))  # noqa: E731
    centroid = [sum(c) / len(pts) for c in zip(*pts)]
    chosen = [max(range(len(pts)), key=lambda i: d2(pts[i], centroid))]
    while len(chosen) < n:
        chosen.append(max(range(len(pts)), key=lambda i: min(d2(pts[i], pts[j]) for j in chosen)))
    return chosen


def test_fps_matches_reference_loop():
    xyz = torch.rand(3, 40, 3, generator=torch.Generator().manual_seed(0), dtype=torch.float64)
    idx = farthest_point_sample(xyz, 10)
    assert idx.shape == (3, 10)
    for b in range(3):
        assert idx[b].tolist() == fps_reference(xyz[b], 10)
    assert farthest_point_sample(xyz, 100).shape == (3, 40)  # clamped to N


def test_fps_set_is_order_independent():
    xyz = torch.rand(2, 60, 3, generator=torch.Generator().manual_seed(3))
    perm = torch.randperm(60, generator=torch.Generator().manual_seed(4))
    a = farthest_point_sample(xyz, 12)
    b = farthest_point_sample(xyz[:, perm], 12)
    # same points, in the same order, once mapped back to the original indexing
    assert torch.equal(perm[b], a)


def test_group_points_against_brute_force():
    xyz = torch.rand(1, 30, 3, generator=torch.Generator().manual_seed(5))
    centres = xyz[:, [0, 7]]
    radius, K = 0.35, 6
    idx = group_points(xyz, centres, K, radius)
    knn = group_points(xyz, centres, K)
    for s, c in enumerate(centres[0]):
        d = (xyz[0] - c).norm(dim=-1)
        order = d.argsort()[:K]
        assert set(knn[0, s].tolist()) == set(order.tolist())
        inside = [i for i in order.tolist() if d[i] <= radius]
        assert set(idx[0, s].tolist()) == set(inside)
        assert idx[0, s, 0].item() == order[0].item()  # padding repeats the nearest point


@pytest.mark.parametrize("use_bn", [True, False])
@pytest.mark.parametrize("grouping", ["ball", "knn"])
def test_pointnet2_shape_and_permutation_invariance(use_bn, grouping):
    torch.manual_seed(0)
    enc = small_pn2(use_bn=use_bn, grouping=grouping).eval()
    x = cloud(N=48)
    out = enc(x)
    assert out.shape == (2, 12)
    perm = torch.randperm(48)
    torch.testing.assert_close(enc(x[:, perm]), out, rtol=1e-4, atol=1e-5)
    assert any(isinstance(m, nn.BatchNorm2d) for m in enc.modules()) == use_bn


def test_pointnet2_default_config_runs_on_small_cloud():
    torch.manual_seed(0)
    enc = PointNet2Encoder(6, use_bn=False)
    assert enc(cloud(N=40)).shape == (2, 256)  # fewer points than centres: clamped


# --- shared contract ---------------------------------------------------------------------


def all_encoders():
    torch.manual_seed(0)
    return [
        PointNetEncoder(6, channels=(8, 16)),
        PointNetBN(6, out_dim=16, channels=(8, 16)),
        small_pn2(),
    ]


@pytest.mark.parametrize("enc", all_encoders(), ids=lambda e: type(e).__name__)
def test_input_validation(enc):
    enc.eval()
    with pytest.raises(ValueError, match=r"expected point_cloud of shape \(B, N, 6\)"):
        enc(torch.rand(2, 30, 3))
    with pytest.raises(ValueError, match=r"expected point_cloud of shape \(B, N, 6\)"):
        enc(torch.rand(30, 6))
    for bad in (float("nan"), float("inf")):
        x = cloud(N=30)
        x[1, 4, 2] = bad
        with pytest.raises(ValueError, match="point_cloud contains NaN/inf"):
            enc(x)


def test_make_point_encoder_names():
    assert set(POINT_ENCODERS) == {
        "pointnet_hdp",
        "pointnet",
        "pointnet_nobn",
        "pointnet2",
        "pointnet2_nobn",
    }
    kinds = {
        "pointnet_hdp": (PointNetEncoder, None),
        "pointnet": (PointNetBN, True),
        "pointnet_nobn": (PointNetBN, False),
        "pointnet2": (PointNet2Encoder, True),
        "pointnet2_nobn": (PointNet2Encoder, False),
    }
    for name, (cls, bn) in kinds.items():
        enc = make_point_encoder(name, 6, out_dim=32)
        assert type(enc) is cls and enc.out_dim == 32
        has_bn = any(isinstance(m, NORM_TYPES) for m in enc.modules())
        assert has_bn == bool(bn)
    enc = make_point_encoder("pointnet_hdp", 6)
    assert enc(cloud()).shape == (2, 256)
    with pytest.raises(ValueError, match="pointnet_hdp, pointnet, pointnet_nobn, pointnet2"):
        make_point_encoder("dgcnn", 6)


def test_pointnet_hdp_vmap_over_parameters():
    """Twin critics vmap over stacked parameters; the NaN check still runs there."""
    import copy

    from torch.func import functional_call, stack_module_state

    torch.manual_seed(0)
    encs = [PointNetEncoder(6, channels=(8, 16)) for _ in range(2)]
    params, buffers = stack_module_state(encs)
    base = copy.deepcopy(encs[0]).to("meta")

    def call(p, b, x):
        return functional_call(base, (p, b), (x,))

    x = cloud()
    out = torch.vmap(call, in_dims=(0, 0, None))(params, buffers, x)
    torch.testing.assert_close(out, torch.stack([e(x) for e in encs]))
    x[0, 0, 0] = float("nan")
    with pytest.raises(ValueError, match="point_cloud contains NaN/inf"):
        torch.vmap(call, in_dims=(0, 0, None))(params, buffers, x)


def _dense_reference(enc, x):
    """The obvious max-pool: the per-point MLP on every point, then amax (autograd through all)."""
    return enc.proj(enc.point_mlp(x).amax(dim=1))


@pytest.mark.parametrize("channels", [(8, 16, 32), (32,)])
def test_pointnet_hdp_gradients_equal_dense_autograd(channels):
    """Winners-only graph: the dense max-pool's values and gradients (no ties in float64)."""
    torch.manual_seed(0)
    enc = PointNetEncoder(6, channels=channels).double()
    x = cloud(B=3, N=50).double().requires_grad_(True)
    g = torch.randn(3, channels[-1], dtype=torch.float64)
    ref_out = _dense_reference(enc, x)
    ref = torch.autograd.grad((ref_out * g).sum(), [x, *enc.parameters()])
    out = enc(x)
    got = torch.autograd.grad((out * g).sum(), [x, *enc.parameters()])
    torch.testing.assert_close(out, ref_out)
    for a, b in zip(got, ref):
        torch.testing.assert_close(a, b, rtol=1e-10, atol=1e-12)


def test_pointnet_hdp_gradients_under_vmap_over_parameters():
    """Twin encoders vmapped over stacked parameters get each one's own dense gradient."""
    import copy

    from torch.func import functional_call, stack_module_state

    torch.manual_seed(1)
    encs = [PointNetEncoder(6, channels=(8, 16)).double() for _ in range(2)]
    params, buffers = stack_module_state(encs)
    base = copy.deepcopy(encs[0]).to("meta")
    x = cloud(B=4, N=40).double()
    out = torch.vmap(lambda p, b: functional_call(base, (p, b), (x,)))(params, buffers)
    out.square().sum().backward()
    for i, enc in enumerate(encs):
        _dense_reference(enc, x).square().sum().backward()
        for name, p in enc.named_parameters():
            torch.testing.assert_close(params[name].grad[i], p.grad, rtol=1e-10, atol=1e-12)


def test_pointnet_hdp_no_graph_path_when_nothing_needs_grad():
    """Frozen encoder, plain points: the output carries no graph (targets, inference)."""
    enc = PointNetEncoder(6, channels=(8, 16)).requires_grad_(False)
    assert not enc(cloud()).requires_grad


def test_pointnet_hdp_no_graph_path_equals_dense_reference():
    """Inference path (bias added after the max, in-place ReLUs) = the obvious dense max-pool."""
    torch.manual_seed(2)
    enc = PointNetEncoder(6, channels=(8, 16, 32), out_dim=12).double()
    x = cloud(B=3, N=50).double()
    with torch.no_grad():
        enc.point_mlp[-1].bias.normal_()  # a large per-channel bias: must not move the max
        torch.testing.assert_close(enc(x), _dense_reference(enc, x), rtol=1e-12, atol=1e-12)


def test_pointnet_hdp_partly_frozen_still_trains_the_rest():
    """Only a lower layer trainable: its gradient is the dense one (not cut by the fast path)."""
    torch.manual_seed(3)
    enc = PointNetEncoder(6, channels=(8, 16)).double()
    enc.point_mlp[-1].requires_grad_(False)
    x = cloud(B=2, N=30).double()
    enc(x).square().sum().backward()
    got = enc.point_mlp[0].weight.grad.clone()
    enc.zero_grad()
    _dense_reference(enc, x).square().sum().backward()
    torch.testing.assert_close(got, enc.point_mlp[0].weight.grad, rtol=1e-10, atol=1e-12)


def test_pointnet_hdp_chunked_pass_spans_chunks():
    """Clouds split over several chunks (and a short last one) pool like the dense reference."""
    from torchrl_hdp.nets import pointnet

    torch.manual_seed(3)
    enc = PointNetEncoder(6, channels=(8, 16, 32)).double()
    n = 50
    per_chunk = pointnet.POOL_CHUNK_ROWS // n
    x = cloud(B=2 * per_chunk + 3, N=n).double()  # chunks of per_chunk, per_chunk, 3 clouds
    with torch.no_grad():
        torch.testing.assert_close(enc(x), _dense_reference(enc, x), rtol=1e-12, atol=1e-12)
    g = torch.randn(x.shape[0], 32, dtype=torch.float64)
    ref = torch.autograd.grad((_dense_reference(enc, x) * g).sum(), list(enc.parameters()))
    got = torch.autograd.grad((enc(x) * g).sum(), list(enc.parameters()))
    for a, b in zip(got, ref):
        torch.testing.assert_close(a, b, rtol=1e-10, atol=1e-12)


def test_pointnet_hdp_winner_path_equals_both_other_paths():
    """Training path: the graph-free path's values bit for bit, the argmax path's gradients."""
    torch.manual_seed(4)
    enc = PointNetEncoder(6)  # the paper's widths, float32: c_L = 256 > N, many shared winners
    x = cloud(B=5, N=40)
    g = torch.randn(5, 256)
    out = enc(x)
    assert out.requires_grad
    with torch.no_grad():
        assert torch.equal(out, enc(x))
    got = torch.autograd.grad((out * g).sum(), list(enc.parameters()))
    ref = torch.autograd.grad((enc._max_pool_through_argmax(x) * g).sum(), list(enc.parameters()))
    for a, b in zip(got, ref):
        torch.testing.assert_close(a, b, rtol=1e-5, atol=1e-6)


def test_pointnet_hdp_gradients_with_duplicate_points_and_one_point():
    """Ties between identical points: the weights' gradient is still the dense one; N = 1 too."""
    torch.manual_seed(5)
    enc = PointNetEncoder(6, channels=(8, 16, 32)).double()
    x = cloud(B=3, N=20).double()
    x = torch.cat([x, x[:, :7]], dim=1)  # 7 points twice: amax splits, the winner path picks one
    for pts in (x, x[:, :1]):
        g = torch.randn(3, 32, dtype=torch.float64)
        ref = torch.autograd.grad((_dense_reference(enc, pts) * g).sum(), list(enc.parameters()))
        got = torch.autograd.grad((enc(pts) * g).sum(), list(enc.parameters()))
        for a, b in zip(got, ref):
            torch.testing.assert_close(a, b, rtol=1e-10, atol=1e-12)


def test_pointnet_hdp_second_derivative_raises():
    """The winner path's backward is not differentiable: asking for it fails loudly."""
    enc = PointNetEncoder(6, channels=(8, 16))
    x = cloud(B=2, N=10).requires_grad_(True)
    (gx,) = torch.autograd.grad(enc(x).square().sum(), x, create_graph=True)
    with pytest.raises(RuntimeError):
        gx.sum().backward()


def test_pointnet_hdp_only_last_layer_trainable():
    """Lower layers frozen: the winner path still gives the last layer its dense gradient."""
    torch.manual_seed(6)
    enc = PointNetEncoder(6, channels=(8, 16, 32)).double()
    for layer in enc.point_mlp[:-1]:
        layer.requires_grad_(False)
    x = cloud(B=3, N=25).double()
    last = list(enc.point_mlp[-1].parameters())
    got = torch.autograd.grad(enc(x).square().sum(), last)
    ref = torch.autograd.grad(_dense_reference(enc, x).square().sum(), last)
    for a, b in zip(got, ref):
        torch.testing.assert_close(a, b, rtol=1e-10, atol=1e-12)
