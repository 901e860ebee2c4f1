"""Push-T evaluation speed and the score cost of faster samplers.

1. The 50-test-seed evaluation (``torchrl_hdp.eval.evaluate``: envs stepped in
   lock-step in a ``SerialEnv``, one batched policy call for all envs that need a
   new plan) with the ``cpu`` preset's networks, for several batch widths
   (``num_envs``): wall time, target ≤ 2 minutes.
2. Sampler settings that keep the learned distribution (DDIM over the same
   training schedule with fewer steps, for the Guider and the Actor): the score
   on the 50 test seeds of a trained checkpoint, the evaluation time, and the
   batch-1 ``HDPPolicy`` latency of each setting, side by side.

A trained run (``--ckpt``, default ``outputs/pusht_cpu_v2``, from
``python recipes/pusht.py --preset cpu``) is used when it exists; otherwise the
preset's networks are randomly initialised (every episode then runs to the
300-step limit: the slowest case) and no score is reported.

    python benchmarks/bench_eval.py [--ckpt DIR] [--seeds 50] [--quick]
"""

from __future__ import annotations

import argparse
import copy
import time
from pathlib import Path

import torch
from tensordict import TensorDict
from torchrl.envs.utils import ExplorationType, set_exploration_type

from torchrl_hdp import HDPPolicy, SamplerConfig
from torchrl_hdp.envs.pusht import PushTEnv
from torchrl_hdp.envs.pusht_batched import BatchedPushTEnv
from torchrl_hdp.eval import EnvPolicy, evaluate, test_seeds
from torchrl_hdp.recipe import compose, load_policy, make_modules

try:
    from benchmarks.common import fmt, header, time_call, write_result
except ImportError:  # run as a script
    from common import fmt, header, time_call, write_result

ROOT = Path(__file__).resolve().parents[1]

# (label, Guider sampler, Actor sampler); None = the module's own (DDPM over all K steps)
SETTINGS = [
    ("Guider DDPM 100 + Actor DDPM 10 (as trained)", None, None),
    ("Guider DDIM 10 + Actor DDPM 10", SamplerConfig("ddim", 10), None),
    ("Guider DDIM 10 + Actor DDIM 5", SamplerConfig("ddim", 10), SamplerConfig("ddim", 5)),
    ("Guider DDIM 5 + Actor DDIM 3", SamplerConfig("ddim", 5), SamplerConfig("ddim", 3)),
]


def build_policy(ckpt: Path, quick: bool) -> tuple[EnvPolicy, bool]:
    """The trained policy of ``ckpt`` if it exists, else the cpu preset's networks untrained."""
    if (ckpt / "last.pt").exists() and not quick:
        return load_policy(ckpt)[0], True
    cfg = compose("pusht", "hdp", "smoke" if quick else "cpu")
    guider, actor, _ = make_modules(cfg, cfg.task.obs_dim)
    return EnvPolicy(HDPPolicy(guider.eval(), actor.eval(), T_a=cfg.task.T_a), None), False


def with_samplers(policy: EnvPolicy, g: SamplerConfig | None, a: SamplerConfig | None):
    p = copy.deepcopy(policy)
    if g is not None and p.planner.guider is not None:
        p.planner.guider.sampler = g
    if a is not None:
        p.planner.actor.sampler = a
    return p


def run_eval(policy: EnvPolicy, seeds: list[int], num_envs: int, max_steps: int,
             batched: bool = True) -> dict:
    torch.manual_seed(0)
    t0 = time.perf_counter()
    make_batched = (lambda ss: BatchedPushTEnv(ss, max_steps=max_steps)) if batched else None
    res = evaluate(policy.multistep(), lambda s: PushTEnv(seed=s, max_steps=max_steps), seeds,
                   max_steps=max_steps, num_envs=num_envs, make_batched_env=make_batched)
    res["seconds"] = time.perf_counter() - t0
    return res


def latency(policy: EnvPolicy, repeats: int) -> tuple[float, ...]:
    td = TensorDict(observation=torch.rand(1, 2, 20) * 512, batch_size=[1])
    with torch.inference_mode(), set_exploration_type(ExplorationType.RANDOM):
        return time_call(lambda: policy(td.clone()), repeats=repeats)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--ckpt", default=str(ROOT / "outputs" / "pusht_cpu_v2"))
    p.add_argument("--seeds", type=int, default=50)
    p.add_argument("--widths", type=int, nargs="+", default=[10, 25, 50])
    p.add_argument("--quick", action="store_true", help="untrained smoke nets, 2 seeds (CI)")
    args = p.parse_args()
    seeds = test_seeds(2 if args.quick else args.seeds)
    max_steps = 16 if args.quick else 300
    widths = [2] if args.quick else args.widths
    policy, trained = build_policy(Path(args.ckpt), args.quick)
    src = f"trained checkpoint `{Path(args.ckpt).name}`" if trained else "untrained networks"

    lines = [header("Push-T evaluation speed and sampler settings (bench_eval)"),
             f"Policy: the `{'smoke' if args.quick else 'cpu'}` preset's networks ({src}); "
             f"{len(seeds)} test seeds from "
             f"100000, max {max_steps} steps, T_a = 8; `num_envs` envs in lock-step (one "
             "`BatchedPushTEnv`, or a `SerialEnv` of `PushTEnv`s), one batched policy call per "
             "replanning step.", "",
             "| envs | evaluation wall s | score | target | met |", "|---|---|---|---|---|"]
    print("\n".join(lines), flush=True)
    runs = [(w, True) for w in widths] + [(max(widths), False)]
    for width, batched in runs:
        res = run_eval(policy, seeds, width, max_steps, batched)
        kind = f"`BatchedPushTEnv({width})`" if batched else f"`SerialEnv({width})`"
        row = (f"| {kind} | {res['seconds']:.1f} | "
               f"{res['score']:.3f} | ≤ 120 s | {'yes' if res['seconds'] <= 120 else 'no'} |")
        lines.append(row)
        print(row, flush=True)
    best = max(widths)
    lines += ["", f"Sampler settings (evaluation at num_envs = {best}; latency = one batch-1 "
              "`EnvPolicy` call, median (min–max) ms of 10):", "",
              "| setting | score | success | evaluation s | batch-1 latency ms |",
              "|---|---|---|---|---|"]
    for label, g, a in SETTINGS:
        pol = with_samplers(policy, g, a)
        res = run_eval(pol, seeds, best, max_steps)
        score = f"{res['score']:.3f}" if trained else "(untrained)"
        row = (f"| {label} | {score} | {res['success_rate']:.2f} | {res['seconds']:.1f} | "
               f"{fmt(latency(pol, 3 if args.quick else 10))} |")
        lines.append(row)
        print(row, flush=True)
    text = "\n".join(lines) + "\n"
    if not args.quick:
        print(f"wrote {write_result('eval', text)}")


if __name__ == "__main__":
    main()
