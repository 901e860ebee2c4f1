"""bench_peers runs at tiny size and its equality checks (samples, losses) are real."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch

from benchmarks import bench_peers

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(autouse=True)
def _restore_seed():
    state = torch.get_rng_state()
    yield
    torch.set_rng_state(state)


def test_quick_run_completes_and_writes_table():
    md = bench_peers.main(["--quick"])  # speed is the benchmark's business, not a test's
    assert "diffusion-BC step" in md
    assert "equal loss for the same seed" in md
    if bench_peers.diffusers_available():
        assert md.count("equal samples") == 4


@pytest.mark.parametrize("kind, K, steps", [("ddpm", 10, 10), ("ddpm", 100, 100),
                                            ("ddim", 100, 10)])
def test_samples_equal_diffusers_for_same_noise(kind, K, steps):
    pytest.importorskip("diffusers")
    from torchrl_hdp.diffusion import NoiseSchedule, SamplerConfig, sample

    torch.manual_seed(0)
    net = torch.nn.Sequential(torch.nn.Linear(5, 32), torch.nn.Mish(), torch.nn.Linear(32, 4))

    def eps(x, k):
        k = torch.as_tensor(k).expand(x.shape[0]).to(x.dtype).unsqueeze(-1)
        return net(torch.cat([x, k / K], -1))

    sched = NoiseSchedule(K)
    with torch.inference_mode():
        for seed in range(3):
            ours = sample(eps, (2, 4), sched, SamplerConfig(kind, steps),
                          generator=torch.Generator().manual_seed(seed))
            peer = bench_peers.diffusers_loop(bench_peers.diffusers_scheduler(kind, K), eps,
                                              (2, 4), steps, torch.Generator().manual_seed(seed))
            torch.testing.assert_close(ours, peer, atol=1e-5, rtol=1e-5)
            # different noise gives a different sample: the equality above is not vacuous
            other = bench_peers.diffusers_loop(
                bench_peers.diffusers_scheduler(kind, K), eps, (2, 4), steps,
                torch.Generator().manual_seed(seed + 100))
            assert not torch.allclose(ours, other, atol=1e-3)
