"""Parameter counts against the paper's appendix Table "Hyperparameters for Networks".

The paper lists Actor 9.5 +- 0.2 M, Guider 1.2 +- 0.1 M, Critic 0.8 +- 0.4 M for its
3-D tasks. Configuration (Can/Square): proprio 13-D, T_o = 2, action 10-D, T_p = 16,
contact 8-D, T_r = 8, point-cloud embedding 256 from PointNetEncoder(6).
"""

import pytest

from torchrl_hdp.nets import ConditionalUnet1D, CriticMLP, DenoisingMLP, PointNetEncoder

PROPRIO, T_O, ACT, CONTACT, T_R, PCD = 13, 2, 10, 8, 8, 256
OBS = T_O * PROPRIO + PCD  # 282


def n_params(*modules) -> int:
    return sum(p.numel() for m in modules for p in m.parameters())


def within(count: int, paper_millions: float, tol: float = 0.15) -> bool:
    return abs(count / 1e6 - paper_millions) <= tol * paper_millions


def test_pointnet_hdp_count():
    # 6*64+64 + 64*128+128 + 128*256+256
    assert n_params(PointNetEncoder(6)) == 41_792


def test_actor_count():
    actor = (
        ConditionalUnet1D(ACT, OBS + CONTACT, 128, (128, 256, 512), n_res_blocks=1),
        PointNetEncoder(6),
    )
    count = n_params(*actor)
    assert count == 10_053_194  # 10.05 M (paper 9.5 +- 0.2 M)
    assert within(count, 9.5)


def test_guider_count():
    count = n_params(DenoisingMLP(CONTACT, OBS), PointNetEncoder(6))
    assert count == 1_260_744  # 1.26 M (paper 1.2 +- 0.1 M)
    assert within(count, 1.2)


def test_critic_count():
    head = lambda: (PointNetEncoder(6), CriticMLP(OBS + CONTACT + T_R * ACT))  # noqa: E731
    count = n_params(*head(), *head())
    assert count == 792_194  # 0.79 M (paper 0.8 +- 0.4 M)
    assert within(count, 0.8)


@pytest.mark.parametrize(
    "n_res_blocks, down_dims, expected",
    [(2, (256, 512, 1024), 63_554_434)],  # Diffusion Policy's Push-T UNet: 63.6 M
)
def test_diffusion_policy_unet_cross_check(n_res_blocks, down_dims, expected):
    net = ConditionalUnet1D(2, 20 * 2, 128, down_dims, n_res_blocks=n_res_blocks)
    assert n_params(net) == expected


def test_official_square_config_counts():
    """The authors' Square config: state 54-D (both frames), the Actor's own point
    encoder 64-128 (128-D embedding); Guider and Critic use 64-128-256.
    With it the Actor lands inside the paper's 9.5 +- 0.2 M."""
    state = 54
    actor = n_params(
        ConditionalUnet1D(ACT, state + 128 + CONTACT, 128, (128, 256, 512), n_res_blocks=1),
        PointNetEncoder(6, channels=(64, 128)),
    )
    assert actor == 9_661_770 and abs(actor / 1e6 - 9.5) <= 0.2
    guider = n_params(DenoisingMLP(CONTACT, state + PCD), PointNetEncoder(6))
    assert guider == 1_289_416 and abs(guider / 1e6 - 1.2) <= 0.1
    critic = 2 * n_params(CriticMLP(state + PCD + CONTACT + T_R * ACT), PointNetEncoder(6))
    assert critic == 820_866 and abs(critic / 1e6 - 0.8) <= 0.4
