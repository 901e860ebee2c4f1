"""Batch-1 inference latency of the Guider, the Actor and the whole HDPPolicy call.

Paper-size networks (appendix "Hyperparameters for Networks") for two tasks:
Push-T (20-D observation, 2-D actions, 3-D contact, no point cloud) and a 3-D
task (13-D proprioception + 1024-point cloud, 10-D actions, 8-D contact).

    python benchmarks/bench_modules.py [--repeats 20] [--threads N] [--quick]
"""

from __future__ import annotations

import argparse

import torch
from tensordict import TensorDict
from torch.utils.flop_counter import FlopCounterMode
from torchrl.envs.utils import ExplorationType, set_exploration_type

from torchrl_hdp import Actor, Guider, HDPPolicy, SamplerConfig

try:
    from benchmarks.common import fmt, header, time_call, write_result
except ImportError:  # run as a script
    from common import fmt, header, time_call, write_result

TASKS = {
    "Push-T": dict(obs_dim=20, action_dim=2, contact_dim=3, point_cloud=False),
    "3-D (Can/Square)": dict(obs_dim=13, action_dim=10, contact_dim=8, point_cloud=True),
}


def build(task: dict, sampler: SamplerConfig | None = None, quick: bool = False):
    dims = (32, 64) if quick else (128, 256, 512)
    hidden = (64, 64) if quick else (1024, 512, 256)
    guider = Guider(task["obs_dim"], task["contact_dim"], 2, point_cloud=task["point_cloud"],
                    hidden_dims=hidden, num_diffusion_steps=100)
    actor = Actor(task["obs_dim"], task["action_dim"], task["contact_dim"], 2, 16,
                  point_cloud=task["point_cloud"], down_dims=dims, num_diffusion_steps=10,
                  sampler=sampler)
    return guider.eval(), actor.eval()


def inputs(task: dict, n_points: int) -> TensorDict:
    g = torch.Generator().manual_seed(0)
    data = {"observation": torch.randn(1, 2, task["obs_dim"], generator=g),
            "objective_contact": torch.randn(1, task["contact_dim"], generator=g)}
    if task["point_cloud"]:
        data["point_cloud"] = torch.randn(1, 2, n_points, 3, generator=g)
    return TensorDict(data, [1])


def read_bandwidth(mib: int = 512, repeats: int = 5) -> float:
    """Single-stream DRAM read rate, GB/s: the best of ``repeats`` sums over ``mib`` MiB."""
    x = torch.ones(mib * 2**18)  # float32: far larger than the L3 cache
    best = time_call(x.sum, repeats=repeats, warmup=1)[1]  # ms, the fastest
    return x.numel() * 4 / (best / 1e3) / 1e9


def gemm_weight_rate(m: int = 4, k: int = 2560, n: int = 512, repeats: int = 50) -> float:
    """GB/s of weights a batch-1 UNet GEMM gets through: ``addmm`` of (m, k) by a (k, n) weight.

    The default is the Actor's widest level (512 channels × kernel 5, T = 4); the weight
    (5.2 MB) is read once per call, so its bytes over the median time is the rate the UNet's
    convolutions see.
    """
    g = torch.Generator().manual_seed(0)
    x, w, b = (torch.randn(m, k, generator=g), torch.randn(n, k, generator=g),
               torch.randn(n, generator=g))  # fmt: skip
    ms = time_call(lambda: torch.addmm(b, x, w.t()), repeats=repeats)[0]
    return w.numel() * 4 / (ms / 1e3) / 1e9


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--repeats", type=int, default=20)
    parser.add_argument("--threads", type=int, default=None)
    parser.add_argument("--quick", action="store_true", help="tiny nets, 3 repeats (CI)")
    args = parser.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    repeats = 3 if args.quick else args.repeats
    n_points = 64 if args.quick else 1024
    rows, floors = [], []
    bandwidth = read_bandwidth(64 if args.quick else 512)
    gemm_rate = gemm_weight_rate(repeats=5 if args.quick else 50)
    with torch.inference_mode(), set_exploration_type(ExplorationType.RANDOM):
        for name, task in TASKS.items():
            td = inputs(task, n_points)
            guider, actor = build(task, quick=args.quick)
            _, ddim10 = build(task, SamplerConfig("ddim", 10), args.quick)
            _, ddim5 = build(task, SamplerConfig("ddim", 5), args.quick)
            ddim10.load_state_dict(actor.state_dict())
            ddim5.load_state_dict(actor.state_dict())
            policy = HDPPolicy(guider, actor, T_a=8)
            fast = {}
            for label, (g_steps, a_steps) in {"10 + 5": (10, 5), "5 + 3": (5, 3)}.items():
                g2, a2 = build(task, SamplerConfig("ddim", a_steps), args.quick)
                g2.sampler = SamplerConfig("ddim", g_steps)
                g2.load_state_dict(guider.state_dict())
                a2.load_state_dict(actor.state_dict())
                fast[label] = HDPPolicy(g2, a2, T_a=8)
            cases = [
                ("Guider, DDPM 100 steps", lambda g=guider, td=td: g(td.clone())),
                ("Actor, DDPM 10 steps", lambda a=actor, td=td: a(td.clone())),
                ("Actor, DDIM 10 steps", lambda a=ddim10, td=td: a(td.clone())),
                ("Actor, DDIM 5 steps", lambda a=ddim5, td=td: a(td.clone())),
                ("HDPPolicy (Guider 100 + Actor 10)",
                 lambda p=policy, td=td: p(td.clone().exclude("objective_contact"))),
                ("HDPPolicy (Guider DDIM 10 + Actor DDIM 5)",
                 lambda p=fast["10 + 5"], td=td: p(td.clone().exclude("objective_contact"))),
                ("HDPPolicy (Guider DDIM 5 + Actor DDIM 3)",
                 lambda p=fast["5 + 3"], td=td: p(td.clone().exclude("objective_contact"))),
            ]
            flops = FlopCounterMode(display=False)
            with flops:
                policy(td.clone().exclude("objective_contact"))
            n_params = sum(p.numel() for p in actor.parameters()) / 1e6
            actor_mb = sum(p.numel() * p.element_size() for p in actor.parameters()) / 1e6
            for label, fn in cases:
                t = time_call(fn, repeats=repeats)
                rows.append(f"| {name} | {label} | {fmt(t)} |")
                print(rows[-1], flush=True)
            rows.append(f"| {name} | (Actor params: {n_params:.2f} M) | |")
            rows.append(f"| {name} | (FLOPs of one default HDPPolicy call: "
                        f"{flops.get_total_flops() / 1e9:.2f} GFLOP) | |")
            # batch 1: every Actor step reads all UNet weights; they do not fit in the L3 cache
            floor, at_gemm = 10 * actor_mb / bandwidth, 10 * actor_mb / gemm_rate  # ms
            floors.append(f"{name}: 10 × {actor_mb:.1f} MB of Actor weights = {floor:.0f} ms "
                          f"at the stream rate, {at_gemm:.0f} ms at the GEMM rate")
            rows.append(f"| {name} | (Actor weight traffic of the 10 steps: {floor:.0f} ms at "
                        f"{bandwidth:.1f} GB/s, {at_gemm:.0f} ms at {gemm_rate:.1f} GB/s) | |")
    md = header("Batch-1 inference latency (bench_modules)")
    md += (f"Median (min–max) of {repeats} calls after 3 warm-up calls, batch 1, CPU, "
           "`torch.inference_mode`, RANDOM exploration.\n\n"
           "| task | call | latency ms |\n|---|---|---|\n" + "\n".join(rows) + "\n\n"
           "These are the modules as built, fp32, no plan settings. The target for the "
           "default-quality plan (Guider DDPM 100 + Actor DDPM 10 in ≤ 40 ms) is judged in "
           "[planning.md](planning.md), where the settings that keep the default's chains "
           "(fp16 Actor weights, compiled chains) are timed side by side and scored. At the "
           "FLOP count above, 40 ms needs a sustained ~25 GFLOP/s of batch-1 GEMMs; the DDIM "
           "rows change the chains (their Push-T score cost: planning.md). "
           "At batch 1 the Actor's GEMMs have one row per time step (M ≤ 16), so each "
           "denoising step reads every UNet weight from memory (they are larger than this "
           f"machine's 8 MiB L3 cache): a plain read of 512 MiB runs at {bandwidth:.1f} GB/s, "
           "but MKL's batch-1 `addmm` of the Actor's widest level (a 5.2 MB weight) gets "
           f"through {gemm_rate:.1f} GB/s of weights. Weight traffic alone: "
           + "; ".join(floors) + ". The rest of a call is the Guider's 100 steps, the "
           "GroupNorm/Mish element-wise work and the small GEMMs' overhead (profile: "
           "`bench_profiles`).\n")
    if not args.quick:
        write_result("modules", md)
    print(md)


if __name__ == "__main__":
    main()
