"""bench_peers runs at tiny size and its equality checks (samples, losses) are real."""

from __future__ import annotations

import sys
import time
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


def test_lerobot_missing_is_skipped_with_the_install_command(monkeypatch):
    monkeypatch.setitem(sys.modules, "lerobot", None)  # what an environment without it has
    md = bench_peers.main(["--quick", "--parts", "lerobot"])
    assert "LeRobot's DiffusionPolicy was skipped" in md
    assert "bash benchmarks/install_lerobot.sh" in md
    assert "training step" not in md


def test_interleaved_cpu_times_cpu_not_waiting_and_rotates_the_order():
    calls = []

    def busy():
        calls.append("busy")
        t0 = time.process_time()
        while time.process_time() - t0 < 0.02:
            pass

    def idle():
        calls.append("idle")
        time.sleep(0.05)  # waiting costs no CPU time

    def other():
        calls.append("other")

    res = bench_peers.interleaved_cpu({"busy": busy, "idle": idle, "other": other}, repeats=3,
                                      warmup=0)
    assert calls == ["busy", "idle", "other", "idle", "other", "busy", "other", "busy", "idle"]
    assert all(t >= 20 for t in res["busy"]["cpu"])
    assert all(t < 10 for t in res["idle"]["cpu"])
    assert all(t >= 50 for t in res["idle"]["wall"])


def test_lerobot_batch_splits_the_pusht_observation():
    obs = torch.arange(3 * 2 * 20, dtype=torch.float32).view(3, 2, 20)
    act = torch.zeros(3, 16, 2)
    b = bench_peers.lerobot_batch(obs, act)
    # Diffusion Policy's Push-T low-dim layout: 9 keypoints (18 values), then the agent's xy
    assert torch.equal(b["observation.state"], obs[..., 18:20])
    assert torch.equal(b["observation.environment_state"], obs[..., 0:18])
    assert b["action"] is act
    assert b["action_is_pad"].shape == (3, 16) and not b["action_is_pad"].any()
    assert set(bench_peers.lerobot_batch(obs)) == {"observation.state",
                                                   "observation.environment_state"}


def test_lerobot_policy_has_our_unet_size():
    lr = bench_peers.import_lerobot()
    if isinstance(lr, str):
        pytest.skip(lr)
    from torchrl_hdp.modules import Actor

    dims = (16, 32)
    policy, cfg = bench_peers.lerobot_policy(lr, dims, 10)
    ours = Actor(20, 2, 0, 2, 16, down_dims=dims, n_res_blocks=2, num_diffusion_steps=10)
    # the same Diffusion Policy UNet on both sides: two residual blocks per level, FiLM with
    # scale and bias, a 2 x 20 observation condition
    assert sum(p.numel() for p in policy.diffusion.parameters()) == sum(
        p.numel() for p in ours.parameters())
    assert (cfg.horizon, cfg.n_obs_steps, cfg.n_action_steps) == (16, 2, 8)
