"""bench_trainstep runs at tiny size: every variant steps, and the compiled and re-laid-out
steps give the eager step's first loss for the same weights and seed."""

from __future__ import annotations

import re

import pytest
import torch

from benchmarks import bench_trainstep


@pytest.fixture(autouse=True)
def _restore_seed():
    state = torch.get_rng_state()
    yield
    torch.set_rng_state(state)
    # dynamo keeps what it learnt of the shapes it traced here (dynamic sizes); a later
    # test's compile in the same process (the Trainer's docstring example) then fails
    torch._dynamo.reset()


@pytest.mark.slow  # dynamo traces each compiled variant (aot_eager: no codegen), ~1 min
def test_quick_run_completes_with_equal_first_losses(tmp_path):
    md = bench_trainstep.main(["--quick", "--parts", "dp", "bc", "hdp", "--backend",
                               "aot_eager", "--cache-dir", str(tmp_path)])
    assert md.count("### ") == 4  # DP at Push-T's and at the 3-D shapes, BC, HDP
    # every "Δ" (distance of a variant's first loss to the first variant's) is rounding
    deltas = [float(d) for d in re.findall(r"Δ ([0-9.e+-]+)\)", md)]
    assert len(deltas) == 4 + 2 + 3 + 2 and max(deltas) < 1e-5
