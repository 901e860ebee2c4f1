import math

import pytest
import torch

from torchrl_hdp.nets import DiffusionStepEncoder, SinusoidalPosEmb


def test_sinusoidal_values_match_formula():
    emb = SinusoidalPosEmb(8)
    k = torch.tensor([0, 3, 7])
    out = emb(k)
    half = 4
    expected = torch.empty(3, 8)
    for b, kb in enumerate(k.tolist()):
        for i in range(half):
            f = math.exp(-math.log(10000.0) * i / (half - 1))
            expected[b, i] = math.sin(kb * f)
            expected[b, half + i] = math.cos(kb * f)
    torch.testing.assert_close(out, expected)


@pytest.mark.parametrize("dim", [2, 7, 128])
def test_shape_int_and_float_steps(dim):
    emb = SinusoidalPosEmb(dim)
    assert emb(torch.arange(5)).shape == (5, dim)
    assert emb(torch.rand(5) * 10).shape == (5, dim)
    # distinct steps give distinct embeddings
    e = emb(torch.tensor([1, 2]))
    assert not torch.allclose(e[0], e[1])


def test_rejects_bad_shape():
    with pytest.raises(ValueError, match=r"\(B,\)"):
        SinusoidalPosEmb(8)(torch.zeros(2, 3))


def test_step_encoder_shape():
    torch.manual_seed(0)
    assert DiffusionStepEncoder(16)(torch.tensor([0, 1, 2])).shape == (3, 16)
