"""Fixtures of the loss tests."""

from __future__ import annotations

import pytest
import torch
from hdp_loss_helpers import make_batch
from tensordict import TensorDict


@pytest.fixture
def batch() -> TensorDict:
    return make_batch()


@pytest.fixture(autouse=True)
def _seed():
    torch.manual_seed(0)
    yield
