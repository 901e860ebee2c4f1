"""The shared input checks: check_finite raises exactly when an entry holds NaN or inf."""

import pytest
import torch
from tensordict import TensorDict

from torchrl_hdp._checks import check_finite


@pytest.mark.parametrize("bad", [float("nan"), float("inf"), -float("inf"), None])
@pytest.mark.parametrize("dtype", [torch.float32, torch.float64, torch.float16])
def test_check_finite_raises_iff_an_entry_is_not_finite(bad, dtype):
    g = torch.Generator().manual_seed(0)
    value = torch.randn(6, 4, generator=g).to(dtype)
    if bad is not None:
        value[2, 3] = bad
    td = TensorDict({"observation": value, "step": torch.arange(6)}, [6])
    if torch.isfinite(value).all():  # the definition the one-sum shortcut must agree with
        check_finite(td, ["observation", "step"])
    else:
        with pytest.raises(ValueError, match=r"entry 'observation' holds 1 non-finite value"):
            check_finite(td, ["observation", "step"])


def test_a_finite_entry_whose_sum_overflows_passes():
    big = torch.full((4,), 3e38)  # float32: the sum is inf, every value finite
    assert not torch.isfinite(big.sum())
    check_finite(TensorDict({"action": big}, []), ["action"])
