"""Where the time goes, for every performance target that is missed: top ops by self CPU time.

Profiles (``torch.profiler``, CPU) one representative call of each:

- ``policy``: a batch-1 ``HDPPolicy`` call at the paper's Push-T sizes (Guider DDPM 100
  + Actor DDPM 10) — the ≤ 40 ms target and the UNet-sampler ≥ 1.5× target;
- ``bc_step``: a diffusion-BC training step of the paper's Push-T Actor, batch 256;
- ``hdp_step_3d``: the full HDP step of the 3-D setting (point clouds), batch 64 —
  the HDP/BC ≤ 1.3× target.

Writes ``benchmarks/results/profiles.md``.

    python benchmarks/bench_profiles.py [--rows 8] [--quick]
"""

from __future__ import annotations

import argparse

import torch
from torch.profiler import ProfilerActivity, profile
from torchrl.envs.utils import ExplorationType, set_exploration_type

from torchrl_hdp import HDPPolicy

try:
    from benchmarks import bench_modules as bm
    from benchmarks import bench_objectives as bo
    from benchmarks.common import header, write_result
except ImportError:  # run as a script
    import bench_modules as bm
    import bench_objectives as bo
    from common import header, write_result


def top_ops(fn, rows: int, warmup: int = 2) -> tuple[str, float]:
    """A markdown table of the ``rows`` ops with the most self CPU time in one ``fn()``."""
    for _ in range(warmup):
        fn()
    with profile(activities=[ProfilerActivity.CPU]) as prof:
        fn()
    events = sorted(prof.key_averages(), key=lambda e: e.self_cpu_time_total, reverse=True)
    total = sum(e.self_cpu_time_total for e in events) or 1.0
    lines = ["| op | calls | self CPU ms | share |", "|---|---|---|---|"]
    for e in events[:rows]:
        lines.append(f"| `{e.key}` | {e.count} | {e.self_cpu_time_total / 1e3:.1f} | "
                     f"{100 * e.self_cpu_time_total / total:.0f} % |")
    return "\n".join(lines), total / 1e3


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--rows", type=int, default=8)
    p.add_argument("--quick", action="store_true", help="tiny sizes, prints only (CI)")
    args = p.parse_args()
    q = args.quick
    task = bm.TASKS["Push-T"]
    guider, actor = bm.build(task, quick=q)
    policy = HDPPolicy(guider, actor, T_a=8)
    td = bm.inputs(task, 0)

    def plan() -> None:
        with torch.inference_mode(), set_exploration_type(ExplorationType.RANDOM):
            policy(td.clone())

    sections = [("HDPPolicy call, batch 1, Push-T paper sizes (Guider DDPM 100 + Actor DDPM 10)",
                 plan)]
    for name, setting, batch in (("diffusion-BC step, Push-T Actor", "pusht", 256),
                                 ("full HDP step, 3-D setting (256-point clouds)", "3d", 64)):
        bo.TASK.clear()
        bo.TASK.update(bo.TASKS[setting], **({"down_dims": (16, 32)} if q else {}))
        step = bo._make("bc" if setting == "pusht" else "hdp")
        batch_td = bo.make_batch(4 if q else batch, 8 if q else 256)
        sections.append((f"{name}, batch {4 if q else batch}",
                         lambda s=step, b=batch_td: s(b)))
    text = header("Profiles of the missed targets (bench_profiles)")
    text += ("Top ops by self CPU time of one call after two warm-up calls "
             "(`torch.profiler`, CPU).\n")
    for title, fn in sections:
        table, total = top_ops(fn, args.rows)
        text += f"\n### {title}\n\nTotal self CPU time {total:.0f} ms.\n\n{table}\n"
    print(text)
    if not q:
        write_result("profiles", text)


if __name__ == "__main__":
    main()
