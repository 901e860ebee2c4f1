"""Scaling figures: training-step time vs batch size and vs Actor size, planning time vs steps.

1. one training step (forward + backward + fused AdamW) of plain diffusion BC and
   of the full HDP step (Guider + twin Critic + Actor with the Q term, SoftUpdate),
   Push-T setting, paper-size networks, batch 64 … 1024;
2. the same two steps at batch 256 for the paper's Actor (128, 256, 512) and two
   smaller ones (64, 128, 256), (32, 64, 128);
3. batch-1 HDPPolicy latency vs the number of denoising steps (DDIM over the same
   schedules): Actor steps with the Guider fixed at DDIM 10, Guider steps with the
   Actor fixed at DDIM 5.

Every point is the median (min–max) of ``--repeats`` interleaved repeats after a
warm-up. Writes ``benchmarks/results/scaling.md`` and ``benchmarks/scaling.png``.

    python benchmarks/bench_scaling.py [--repeats 3] [--quick]
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

import torch
from torchrl.envs.utils import ExplorationType, set_exploration_type

from torchrl_hdp import HDPPolicy, SamplerConfig

try:
    from benchmarks import bench_modules as bm
    from benchmarks import bench_objectives as bo
    from benchmarks.common import header, write_result
except ImportError:  # run as a script
    import bench_modules as bm
    import bench_objectives as bo
    from common import header, write_result

HERE = Path(__file__).resolve().parent
PAPER_DIMS = (128, 256, 512)


def step_times(batch: int, dims: tuple[int, ...], repeats: int) -> dict[str, list[float]]:
    """Seconds per BC step and per HDP step, interleaved."""
    bo.TASK.clear()
    bo.TASK.update(bo.TASKS["pusht"], down_dims=dims)
    td = bo.make_batch(batch, 0)
    bc, hdp = bo._make("bc"), bo._make("hdp")
    t_bc, t_hdp = bo.time_pair(bc, hdp, td, repeats)
    return {"bc": t_bc, "hdp": t_hdp}


def plan_latency(g_steps: int, a_steps: int, repeats: int, quick: bool) -> list[float]:
    task = bm.TASKS["Push-T"]
    guider, actor = bm.build(task, SamplerConfig("ddim", a_steps), quick)
    guider.sampler = SamplerConfig("ddim", g_steps)
    policy = HDPPolicy(guider, actor, T_a=8)
    td = bm.inputs(task, 0)
    times = []
    with torch.inference_mode(), set_exploration_type(ExplorationType.RANDOM):
        for i in range(repeats + 2):
            t0 = time.perf_counter()
            policy(td.clone())
            if i >= 2:
                times.append((time.perf_counter() - t0) * 1e3)
    return times


def _m(v: list[float]) -> str:
    return f"{statistics.median(v):.3f} ({min(v):.3f}–{max(v):.3f})"


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--quick", action="store_true", help="tiny sizes, 1 repeat, writes nothing")
    args = p.parse_args()
    q = args.quick
    batches = [2, 4] if q else [64, 128, 256, 512, 1024]
    sizes = [(8, 16), (16, 32)] if q else [(32, 64, 128), (64, 128, 256), PAPER_DIMS]
    a_steps = [1, 2] if q else [1, 2, 3, 5, 10]
    g_steps = [1, 2] if q else [5, 10, 25, 50, 100]
    reps = 1 if q else args.repeats
    base_dims = (16, 32) if q else PAPER_DIMS
    base_batch = 4 if q else 256

    by_batch = {b: step_times(b, base_dims, reps) for b in batches}
    by_size = {d: step_times(base_batch, d, reps) for d in sizes}
    by_a = {s: plan_latency(10 if not q else 2, s, max(reps, 5), q) for s in a_steps}
    by_g = {s: plan_latency(s, 5 if not q else 2, max(reps, 5), q) for s in g_steps}

    lines = [header("Scaling (bench_scaling)"),
             "Push-T setting (20-D state, 2-D actions), paper-size Guider (1024-512-256) and "
             "twin Critics (512-256-128); fused AdamW. Seconds per step (median (min–max)).", "",
             f"Training step vs batch size (Actor down dims {base_dims}):", "",
             "| batch | diffusion BC s | full HDP s | HDP/BC | BC ms per sample |",
             "|---|---|---|---|---|"]
    for b, t in by_batch.items():
        ratio = statistics.median([h / c for h, c in zip(t["hdp"], t["bc"])])
        lines.append(f"| {b} | {_m(t['bc'])} | {_m(t['hdp'])} | {ratio:.2f} | "
                     f"{1e3 * statistics.median(t['bc']) / b:.2f} |")
    lines += ["", f"Training step vs Actor size (batch {base_batch}):", "",
              "| Actor down dims | Actor params M | diffusion BC s | full HDP s | HDP/BC |",
              "|---|---|---|---|---|"]
    for d, t in by_size.items():
        bo.TASK.update(down_dims=d)
        n = sum(x.numel() for x in bo.make_actor().parameters()) / 1e6
        ratio = statistics.median([h / c for h, c in zip(t["hdp"], t["bc"])])
        lines.append(f"| {d} | {n:.2f} | {_m(t['bc'])} | {_m(t['hdp'])} | {ratio:.2f} |")
    lines += ["", "Batch-1 HDPPolicy latency (ms) vs denoising steps (paper-size networks, "
              "DDIM over the trained schedules):", "",
              "| varied | steps | latency ms |", "|---|---|---|"]
    lines += [f"| Actor (Guider DDIM 10) | {s} | {_m(v)} |" for s, v in by_a.items()]
    lines += [f"| Guider (Actor DDIM 5) | {s} | {_m(v)} |" for s, v in by_g.items()]
    lines += ["", "![scaling](../scaling.png)"]
    text = "\n".join(lines) + "\n"
    print(text)
    if q:
        return
    write_result("scaling", text)
    plot(by_batch, by_size, by_a, by_g, HERE / "scaling.png")


def plot(by_batch, by_size, by_a, by_g, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    med = statistics.median
    fig, ax = plt.subplots(1, 3, figsize=(14, 4))
    for key, label in (("bc", "diffusion BC"), ("hdp", "full HDP")):
        ax[0].plot(list(by_batch), [med(t[key]) for t in by_batch.values()], "o-", label=label)
        ax[1].plot([str(d) for d in by_size], [med(t[key]) for t in by_size.values()], "o-",
                   label=label)
    ax[0].set(xscale="log", yscale="log", xlabel="batch size", ylabel="s per training step",
              title="training step vs batch")
    ax[1].set(xlabel="Actor down dims", ylabel="s per training step (batch 256)",
              title="training step vs Actor size")
    ax[2].plot(list(by_a), [med(v) for v in by_a.values()], "o-", label="Actor steps (Guider 10)")
    ax[2].plot(list(by_g), [med(v) for v in by_g.values()], "s-", label="Guider steps (Actor 5)")
    ax[2].set(xscale="log", xlabel="denoising steps", ylabel="ms per HDPPolicy call (batch 1)",
              title="planning time vs steps")
    for a in ax:
        a.grid(alpha=0.3)
        a.legend()
    fig.tight_layout()
    tmp = path.with_suffix(".tmp.png")
    fig.savefig(tmp, dpi=110)
    tmp.replace(path)
    plt.close(fig)


if __name__ == "__main__":
    main()
